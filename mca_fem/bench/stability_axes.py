"""The FE-size and layer-width axes of ``mca-fem bench stability`` (issue 7).

The conforming strip of :mod:`mca_fem.bench.stability` has FE nodes on every automaton centre
(h_FE = d) and a slab overlap of whole lattice columns. The scenes' ``coupled`` mode is more
general: the zone and the layer are gmsh cell groups, the FE mesh is any P1 mesh over the
layer (:class:`mca_fem.coupling.zones.GroupZone`). This module maps *that* scheme, built by the
coupled mode itself (:func:`mca_fem.coupled_run.build_coupled`), along two more axes, each a
sweep around one default point:

* **FE size in the layer / automaton diameter** h/d (``h_over_d``; default point 1), at the
  default layer width;
* **layer width** in automaton diameters (``layers_d``; default 4 d), at the default h/d.

Scene (:func:`strip_scene`): a steel strip (plane strain) ``L_D`` x ``H_D`` automaton
diameters, r = 0.5 mm, free on all sides, with a full-height MCA zone ``ZONE_D`` d wide in
the middle and a handshake layer on each side of it (the ``rectangle`` builder; a uniform FE
size h everywhere, so that Δt_crit,FE is the layer's). Hex automata fill the zone and the
layer; the rest is FE. A smooth velocity pulse (Gaussian in x, ``PULSE_W`` d wide, at
``PULSE_X`` of the length, 0.3 transverse part, as in the strip map) starts in the left FE
part and crosses the layer into the automata within the run.

Steps: the coupled mode's own choice of subcycles k = floor(Δt_crit,FE / Δt_crit,MCA) (at least
1) for each layout, and Δ = ratio x Δt_crit(k), Δt_crit(k) = min(Δt_crit,FE, k Δt_crit,MCA)
from the unweighted regions (the strip map's definition); above the limit the built solver is
given Δ and k before ``initialise()``, as in the strip map. Criterion, residual and error as in
:mod:`mca_fem.bench.stability` (the error against a k = 1 run of the same layout at
``ref_ratio``). Also ``zone_error``: the displacements at T of the pure-zone automata
against those of the default point's reference run (matched by position): what h/d and the
layer width change in the answer, time stepping apart.

**Unsafe points.** The coupled mode refuses a layer narrower than 2 d and h/d outside
[1/2, 8] (``coupled_run.MIN_LAYER_DIAMETERS``, ``H_OVER_D_MIN/MAX``). Points outside those
limits run only when the plan says ``unsafe`` (both standard plans do); the benchmark then builds
them with ``build_coupled(..., unsafe=True)`` and marks the row ``unsafe``. Without it
the point is recorded as ``refused`` with the coupled mode's message.
"""

from __future__ import annotations

import math
import sys
import tempfile
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from mca_fem.bench.energy_check import advance, displacements

RADIUS = 5e-4  # automaton radius [m]
D = 2 * RADIUS
L_D, H_D, ZONE_D = 96.0, 24.0, 8.0  # strip length, height, zone width [d]
PULSE_X, PULSE_W = 0.22, 8.0  # pulse centre [of L], width [d]


@dataclass(frozen=True)
class AxisPlan:
    """The two sweeps; ``t_end`` in units of Δt_crit,MCA."""

    h_over_d: tuple[float, ...]  # FE size axis (at base_layer)
    layers_d: tuple[float, ...]  # layer widths [d] (at base_h)
    ratios: tuple[float, ...]  # nominal Δt / Δt_crit(k)
    base_h: float = 1.0
    base_layer: float = 4.0
    t_end: float = 100.0
    ref_ratio: float = 0.1
    check: int = 10
    unsafe: bool = True  # run the points outside the coupled mode's limits

    def validate(self) -> None:
        if any(not 0.25 <= h <= 16 for h in self.h_over_d + (self.base_h,)):
            raise ValueError(f"h/d must lie in [0.25, 16], got {self.h_over_d}")
        if any(not 0.5 <= w <= 12 for w in self.layers_d + (self.base_layer,)):
            raise ValueError(f"layer widths must lie in [0.5, 12] d, got {self.layers_d}")
        if not self.ratios or any(not 0 < r <= 10 for r in self.ratios):
            raise ValueError(f"ratios must lie in (0, 10], got {self.ratios}")
        if not (self.t_end > 0 and 0 < self.ref_ratio <= min(self.ratios) and self.check >= 1):
            raise ValueError("t_end > 0, 0 < ref_ratio <= min(ratios) and check >= 1 needed")

    def points(self) -> list[tuple[str, float, float]]:
        """(axis, h/d, layer [d]) of every layout, the default point once (axis "h_over_d")."""
        out = [("h_over_d", h, self.base_layer) for h in self.h_over_d]
        out += [("layer", self.base_h, w) for w in self.layers_d
                if not (w == self.base_layer and self.base_h in self.h_over_d)]
        return out


FULL = AxisPlan(h_over_d=(1.0, 2.0, 4.0, 8.0), layers_d=(1.0, 2.0, 3.0, 4.0, 6.0),
                ratios=(0.25, 0.5, 0.8, 0.9, 0.95, 1.0, 1.02, 1.05, 1.1, 1.2, 1.35, 1.5))
QUICK = AxisPlan(h_over_d=(1.0, 4.0, 8.0), layers_d=(1.0, 4.0), ratios=(0.9, 1.1),
                 t_end=60.0, ref_ratio=0.25)


@dataclass
class AxisRun:
    """One run of the axes (times [s], lengths [d], ratios of the computed limits)."""

    axis: str  # "h_over_d" or "layer"
    h_over_d: float  # nominal FE size / d (the mesh size asked of gmsh)
    h_over_d_measured: float  # the coupled mode's measure: mean longest edge of layer cells / d
    layer_d: float  # nominal layer width [d]
    layer_d_measured: float  # narrowest layer width [d] (GroupZone.width_min)
    unsafe: bool  # outside the coupled mode's limits (built with unsafe=True)
    k: int
    ratio_nominal: float
    ratio: float = math.nan  # Δ / Δt_crit(k) run
    dt: float = math.nan
    dt_fine: float = math.nan
    dt_crit_fe: float = math.nan  # unweighted FE region [s]
    dt_crit_mca: float = math.nan
    binding: str = ""
    automata: int = 0
    fe_dofs: int = 0
    steps_planned: int = 0
    steps: int = 0
    status: str = ""  # "stable" | "unstable" | "refused"
    energy_residual: float = math.nan
    energy_end: float = math.nan
    error: float = math.nan  # vs the k = 1 reference of the same layout
    zone_error: float = math.nan  # pure-zone automata vs the default point's reference
    note: str = ""
    seconds: float = 0.0
    u: np.ndarray | None = field(default=None, repr=False)
    zone_x0: np.ndarray | None = field(default=None, repr=False)
    zone_u: np.ndarray | None = field(default=None, repr=False)

    def row(self) -> dict:
        d = asdict(self)
        for key in ("u", "zone_x0", "zone_u"):
            d.pop(key)
        return d


def strip_scene(h_over_d: float, layer_d: float, t_end: float = 1e-5):
    """The coupled strip of the module docstring: FE size ``h_over_d`` d, layer ``layer_d`` d,
    end time ``t_end`` [s] (unused by the benchmark, which steps the solver itself)."""
    from mca_fem.materials import STEEL
    from mca_fem.scene import MCASettings, MeshBuilder, Output, Scene

    L, H = L_D * D, H_D * D
    x0 = 0.5 * (L - ZONE_D * D)
    h = h_over_d * D
    geo = MeshBuilder("rectangle", {"L": L, "H": H, "h": h, "zone": [x0, 0.0, x0 + ZONE_D * D, H],
                                    "layer": layer_d * D, "h_zone": h})
    return Scene(geo, {"mca_zone": STEEL, "handshake": STEEL, "domain": STEEL},
                 MCASettings(radius=RADIUS, zone="mca_zone"), end_time=t_end,
                 output=Output(frames=1, energy_every=10, progress=False), name="coupled strip")


class Layout:
    """One (h/d, layer) strip: its mesh (loaded once), its limits, and whether the coupled
    mode accepts it (``refusal``: its message when it does not)."""

    def __init__(self, h_over_d: float, layer_d: float, tmp: Path):
        import dolfinx_solver  # noqa: F401  (before dolfinx)

        from mca_fem.fem.geometry import load

        self.h_over_d, self.layer_d, self.tmp = h_over_d, layer_d, tmp
        self.scene = strip_scene(h_over_d, layer_d)
        self.geo = load(self.scene.geometry)
        self.scene.check(self.geo)
        self.refusal: str | None = None  # None: not built yet
        self.lims: tuple[float, float] | None = None  # unweighted Δt_crit (FE, MCA) [s]
        self.h_measured = self.layer_measured = math.nan

    @property
    def unsafe(self) -> bool:
        return bool(self.refusal)

    def build(self, unsafe: bool):
        """The coupled scene as the coupled mode builds it, or None when the mode refuses the
        layer and ``unsafe`` is off. A refused layer is built again with
        ``build_coupled(..., unsafe=True)`` when ``unsafe``. Sets ``refusal``, the measured h/d and width,
        and on the first build ``lims``."""
        from mca_fem.coupled_run import build_coupled
        from mca_fem.fem import ElasticModel, ExplicitSolver

        cs = None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # h/d > 4 warns
            if not self.refusal:
                try:
                    cs = build_coupled(self.scene, self.geo, self.tmp)
                    self.refusal = ""
                except ValueError as err:
                    if not str(err).startswith("mca.layer:"):
                        raise
                    self.refusal = str(err)
            if cs is None and unsafe:
                cs = build_coupled(self.scene, self.geo, self.tmp, unsafe=True)
        if cs is None:
            return None
        self.h_measured = cs.layer_h / D
        self.layer_measured = cs.zone.width_min / D
        if self.lims is None:  # the FE region before the weights (build_coupled's own limit)
            fe = ExplicitSolver(ElasticModel.create(cs.geo_fe, cs.fe.model.material))
            self.lims = (float(fe.dt_crit), float(cs.mca.dt_crit))
        return cs

    def k(self) -> int:
        """The coupled mode's subcycles for this layout (1 before a build)."""
        from mca_fem.coupled_run import subcycling

        return 1 if self.lims is None else subcycling(*self.lims, 1.0)[0]


def _pulse(cs) -> None:
    """The velocity pulse on the FE region [m/s] (module docstring)."""
    X = cs.fe.model.V.tabulate_dof_coordinates()[:, :2]
    L, H = L_D * D, H_D * D
    bump = np.exp(-(((X[:, 0] - PULSE_X * L) / (PULSE_W * D)) ** 2))
    v = np.zeros_like(X)
    v[:, 0] = bump
    v[:, 1] = 0.3 * bump * np.sin(X[:, 1] / H * np.pi)
    cs.fe.state.v.x.array[:] = v.ravel()


def run_point(lay: Layout, axis: str, k: int, ratio: float, plan: AxisPlan) -> AxisRun:
    """One run of layout ``lay`` at k substeps and ``ratio`` x Δt_crit(k)."""
    t0 = time.perf_counter()
    cs = lay.build(plan.unsafe)
    run = AxisRun(axis=axis, h_over_d=lay.h_over_d, h_over_d_measured=lay.h_measured,
                  layer_d=lay.layer_d, layer_d_measured=lay.layer_measured, unsafe=lay.unsafe,
                  k=k, ratio_nominal=ratio)
    if cs is None:
        run.status, run.note = "refused", lay.refusal[:200]
        return run
    fe_crit, mca_crit = lay.lims
    lim = min(fe_crit, k * mca_crit)
    T = plan.t_end * mca_crit
    steps = max(1, math.ceil(T / (ratio * lim) * (1 - 1e-12)))
    cp = cs.coupler
    cp.k, cp.dt = int(k), T / steps
    _pulse(cs)
    cp.initialise()
    status, done, res, note = advance(cp, steps, plan.check)
    run.ratio, run.dt, run.dt_fine = cp.dt / lim, cp.dt, cp.dt / k
    run.dt_crit_fe, run.dt_crit_mca = fe_crit, mca_crit
    run.binding = "FE" if fe_crit <= k * mca_crit else "MCA"
    run.automata, run.fe_dofs = int(cs.mca.model.n), int(cs.fe.state.u.x.array.size)
    run.steps_planned, run.steps, run.status = steps, done, status
    run.energy_residual, run.note = res, note
    if status == "stable":
        run.energy_end = (float(cp.energies()["total"]) - float(cp.e0)) / float(cp.e0)
        run.u = displacements(cp)
        pure = ~cp.coupled.weights.overlap
        m = cs.mca
        run.zone_x0 = np.asarray(m.model.x0)[pure]
        run.zone_u = (m.state.x - np.asarray(m.model.x0))[pure]
    run.seconds = time.perf_counter() - t0
    return run


def _relative(a: np.ndarray | None, b: np.ndarray | None) -> float:
    if a is None or b is None or a.shape != b.shape:
        return math.nan
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def _zone_error(run: AxisRun, base: AxisRun) -> float:
    """Relative L2 of the pure-zone automata's displacements against ``base``'s, over the
    automata of both (matched by reference position to 1e-6 d)."""
    if run.zone_u is None or base.zone_u is None:
        return math.nan
    def key(x: np.ndarray) -> list[tuple]:
        return [tuple(p) for p in np.round(x / (1e-6 * D)).astype(np.int64)]

    where = {p: i for i, p in enumerate(key(base.zone_x0))}
    pairs = [(i, where[p]) for i, p in enumerate(key(run.zone_x0)) if p in where]
    if not pairs:
        return math.nan
    i, j = np.array(pairs).T
    return _relative(run.zone_u[i], base.zone_u[j])


def largest_stable(runs: list[dict]) -> dict[str, float | None]:
    """Per layout: the largest ratio run stable below the smallest unstable one."""
    out: dict[str, float | None] = {}
    for key in dict.fromkeys((r["h_over_d"], r["layer_d"]) for r in runs):
        mine = sorted((r for r in runs if (r["h_over_d"], r["layer_d"]) == key
                       and r["status"] != "refused"), key=lambda r: r["ratio"])
        first_bad = next((r["ratio"] for r in mine if r["status"] != "stable"), math.inf)
        ok = [r["ratio"] for r in mine if r["status"] == "stable" and r["ratio"] < first_bad]
        out[f"h{key[0]:g}_layer{key[1]:g}d"] = max(ok) if ok else None
    return out


def _log(msg: str, quiet: bool) -> None:
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


def collect(plan: AxisPlan = FULL, quiet: bool = False) -> dict:
    """Run both axes of ``plan`` and the references; the ``axes`` entry of the JSON object."""
    plan.validate()
    t0 = time.perf_counter()
    runs, refs = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        todo = plan.points()
        for n, (axis, h, w) in enumerate(todo):
            lay = Layout(h, w, Path(tmp))
            ref = run_point(lay, axis, 1, plan.ref_ratio, plan)
            if ref.status not in ("stable", "refused"):
                raise RuntimeError(f"the reference run (h/d {h:g}, layer {w:g} d, k = 1, "
                                   f"{plan.ref_ratio} Δt_crit) is not stable: {ref.note}")
            refs[(h, w)] = ref
            k = lay.k()
            for ratio in plan.ratios:
                run = run_point(lay, axis, k, ratio, plan)
                run.error = _relative(run.u, ref.u)
                runs.append(run)
                _log(f"  axes [{n + 1}/{len(todo)}] h/d {h:g} ({lay.h_measured:.2f}), layer "
                     f"{w:g} d ({lay.layer_measured:.2f}){' unsafe' if lay.unsafe else ''}, "
                     f"k = {k}, Δt/Δt_crit = {run.ratio:.3f}: {run.status}, residual "
                     f"{run.energy_residual:.2e}, error {run.error:.2e} ({run.seconds:.1f} s)",
                     quiet)
    base = refs.get((plan.base_h, plan.base_layer))
    for r in list(runs) + list(refs.values()):
        r.zone_error = _zone_error(r, base) if base is not None else math.nan
    rows = [r.row() for r in runs]
    return {"plan": asdict(plan), "geometry": {"L_d": L_D, "H_d": H_D, "zone_d": ZONE_D,
                                               "radius_m": RADIUS, "pulse_x": PULSE_X,
                                               "pulse_w_d": PULSE_W},
            "references": [r.row() for r in refs.values()], "runs": rows,
            "largest_stable": largest_stable(rows), "wall_s": time.perf_counter() - t0}


# --------------------------------------------------------------------------- output


def _cell(r: dict) -> str:
    if r["status"] == "refused":
        return "refused"
    if r["status"] != "stable":
        return f"X@{r['steps']}"
    return f"{r['energy_residual']:.0e}/{r['error']:.0e}"


def print_axes(ax: dict) -> None:
    """The axes' tables: per layout, residual/error per ratio (X@n: unstable at FE step n)."""
    p, runs = ax["plan"], ax["runs"]
    ratios = sorted({r["ratio_nominal"] for r in runs})
    print(f"\nFE size and layer width (gmsh-group strip of the coupled mode, {len(runs)} runs, "
          f"{ax['wall_s']:.0f} s; default point h/d = {p['base_h']:g}, layer "
          f"{p['base_layer']:g} d; k = the coupled mode's; cells: energy residual / error, "
          f"X@n unstable at FE step n; * = outside the coupled mode's limits, run unsafe)")
    print(f"{'h/d':>10} {'layer [d]':>12} {'k':>6} | " + " ".join(f"{x:>13.2f}" for x in ratios)
          + " | zone error")
    for key in dict.fromkeys((r["h_over_d"], r["layer_d"]) for r in runs):
        mine = {r["ratio_nominal"]: r for r in runs if (r["h_over_d"], r["layer_d"]) == key}
        r0 = next(iter(mine.values()))
        zone = [r["zone_error"] for r in mine.values() if math.isfinite(r["zone_error"])]
        star = "*" if r0["unsafe"] else " "
        print(f"{key[0]:>4g} ({r0['h_over_d_measured']:4.2f}) {key[1]:>4g} "
              f"({r0['layer_d_measured']:4.2f}){star} {r0['k']:>2} {r0['binding'] or '-':>3} | "
              + " ".join(f"{_cell(mine[x]) if x in mine else '':>13}" for x in ratios)
              + f" | {min(zone):.1e}-{max(zone):.1e}" if zone else " | -")
    print("largest stable Δt/Δt_crit(k): " + ", ".join(
        f"{k} {v:.3f}" if v is not None else f"{k} none" for k, v in ax["largest_stable"].items()))


def plot_axes(ax: dict, panels, norm) -> object:
    """Panels (d) h/d x ratio and (e) layer width x ratio (o stable, X unstable, colour the
    energy residual, red edge: run unsafe), (f) errors against h/d and the layer width at the
    ratio nearest 0.9. Returns the last scatter (for a colour bar)."""
    p, runs = ax["plan"], [r for r in ax["runs"] if r["status"] != "refused"]
    ax_h, ax_w, ax_e = panels
    sc = None
    for axis, panel, key in (("h_over_d", ax_h, "h_over_d"), ("layer", ax_w, "layer_d")):
        sel = [r for r in runs if (r["axis"] == axis or (r["h_over_d"] == p["base_h"]
                                                         and r["layer_d"] == p["base_layer"]))]
        for stable, marker in ((True, "o"), (False, "X")):
            pts = [r for r in sel if (r["status"] == "stable") == stable]
            if not pts:
                continue
            c = [min(max(r["energy_residual"], 1e-7), 1e1) if math.isfinite(r["energy_residual"])
                 else 1e1 for r in pts]
            sc = panel.scatter([r["ratio_nominal"] for r in pts], [r[key] for r in pts], c=c,
                               norm=norm, cmap="viridis", marker=marker, s=42,
                               edgecolors=["r" if r["unsafe"] else "k" for r in pts],
                               linewidths=[1.4 if r["unsafe"] else 0.4 for r in pts])
        vals = sorted({r[key] for r in sel})
        labels = {r[key]: r[f"{key}_measured"] for r in sel}
        panel.set_yticks(vals, [f"{v:g} ({labels[v]:.2f})" for v in vals])
        panel.axvline(1.0, color="r", lw=0.8, ls="--")
        panel.set_xlabel("Δt / Δt_crit(k)")
        panel.grid(True, lw=0.3)
    ax_h.set_ylabel("FE size h/d, nominal (measured)")
    ax_h.set_title(f"(d) FE size, layer {p['base_layer']:g} d; k = the coupled mode's", fontsize=9)
    ax_w.set_ylabel("layer width [d], nominal (measured)")
    ax_w.set_title(f"(e) layer width, h/d = {p['base_h']:g}; red edge: below 2 d, run unsafe",
                   fontsize=9)
    target = min({r["ratio_nominal"] for r in runs}, key=lambda x: abs(x - 0.9))
    for axis, key, m, label in (("h_over_d", "h_over_d_measured", "o", "h/d"),
                                ("layer", "layer_d_measured", "s", "layer width [d]")):
        sel = sorted((r for r in runs if r["ratio_nominal"] == target and r["status"] == "stable"
                      and (r["axis"] == axis or (r["h_over_d"] == p["base_h"]
                                                 and r["layer_d"] == p["base_layer"]))),
                     key=lambda r: r[key])
        if sel:
            x = [r[key] for r in sel]
            ax_e.semilogy(x, [r["error"] for r in sel], m + "-", ms=4,
                          label=f"time-step error vs {label}")
            ax_e.semilogy(x, [max(r["zone_error"], 1e-12) for r in sel], m + "--", ms=4,
                          label=f"zone error vs {label}")
            ax_e.semilogy(x, [r["energy_residual"] for r in sel], m + ":", ms=4,
                          label=f"energy residual vs {label}")
    ax_e.set_xlabel("h/d or layer width [d] (measured)")
    ax_e.set_title(f"(f) stable runs at Δt/Δt_crit = {target:g}; error: vs the layout's k = 1 "
                   "run,\nzone error: pure-zone automata vs the default point's", fontsize=8)
    ax_e.grid(True, which="major", lw=0.3)
    ax_e.legend(fontsize=6.5)
    return sc
