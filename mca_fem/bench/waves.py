"""Wave transmission through the coupled strip: FE → overlap → MCA → overlap → FE (issue #5).

Set-up (:func:`measure_pwave`). The strip of :mod:`.scenes` (plane strain, free lateral faces,
``rows`` automata high), long FE pieces on both sides; FE size ``fe_size`` · d everywhere
(1: conforming, the FE nodes on the automaton centres; 2: the coarse sub-lattice mesh, a
non-conforming layer). A longitudinal tone burst (carrier wavelength λ, ``cycles`` periods
under a sin² window) is launched by a traction σ_xx(t) on the left end of an **all-FE
reference strip** of the same columns and FE size
(:func:`mca_fem.coupling.scenes.strip_fe_full_mesh`); when the load has ended, the
reference state is copied into the coupled FE region (the packet lies inside the left α = 1
region then: checked) and both runs advance in lockstep with the same Δt. A narrow strip with
free faces carries the strip's longitudinal (S0) mode, whose long-wave speed is
c_strip = sqrt(E/((1−ν²)ρ)); λ = c_strip / f. Lateral modes and dispersion are common to
both runs, which is why energies (not speeds) are compared, and why the reference run is kept.

Measurement (energy fractions at the measurement time t_m, all with the half-step measure
velocity Verlet conserves, ½ m (v² − (Δt/2)² a²) + strain energy):

- regions along x: **left** = FE nodes with x < x_a0 and FE cells with centroid x < x_a0
  (α = 1, before the first overlap); **right** = FE nodes / cells beyond x_b1 (after the second
  overlap); **middle** = everything else: both overlaps' FE share (α-weighted) and all automata.
- E0 = total coupled energy right after the copy (the incident packet, all in the left region).
- reflected R = E_left(t_m)/E0, transmitted T = E_right(t_m)/E0, absorbed A = E_middle(t_m)/E0
  (what is still in, or trapped in, the overlaps and the automata). The three partition the
  coupled energy book exactly, so R + T + A = E(t_m)/E0: it is 1 when nothing is amplified or
  lost (the coupled scheme is conservative: there is no dissipation to hide in the rest).
- t_m: the packet's tail (taken at 0.85 c_strip) has left the second overlap and what the
  second overlap reflected has crossed back into the left region; the lengths of the FE pieces
  are chosen so that nothing (front taken at c_p) has come back from the free strip ends into the
  layer by then (:func:`wave_layout`).
- The reference run gives the same three numbers for an all-FE strip (R_ref, T_ref, A_ref):
  what the set-up itself leaves behind (slow lateral modes, FE dispersion at short λ; for
  λ ≲ 3 h the P1 lumped mesh cannot carry the carrier and most of the launch stays near the
  end). The coupling's own reflection is R − R_ref.

Weights: the coupled solver's default (:data:`mca_fem.coupling.layer.DEFAULT_PAIR_RULE`), or
``pair_rule`` (:func:`couple_with_rule`); ``Transmission.weights_applied`` says whether the
consistent rule's correction was kept.

Run ``python -m mca_fem.bench.waves`` for the λ/d sweep (CSV + PNG into docs/figures;
``--fe-size 2`` for h_FE = 2d).
Lengths in metres, energies per unit thickness [J/m].
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mca_fem.materials import STEEL, Material

from mca_fem.coupling.scenes import StripLayout, strip_fe_full_mesh, strip_fe_mesh, strip_mca_model

C_SLOW = 0.85  # packet tail speed / c_strip used for the measurement time
SWEEP = (2, 3, 4, 6, 8, 10, 15, 20, 30, 40)


def strip_speed(material: Material) -> float:
    """Long-wave speed of a plane-strain strip with free faces, sqrt(E/((1−ν²)ρ)) [m/s]."""
    return math.sqrt(material.E / ((1.0 - material.nu**2) * material.rho))


def shear_speed(material: Material) -> float:
    """Shear-wave speed sqrt(G/ρ) = sqrt(E/(2(1+ν)ρ)) [m/s]."""
    return math.sqrt(material.E / (2.0 * (1.0 + material.nu) * material.rho))


WAVE_KINDS = ("P", "S")


def wave_speed(kind: str, material: Material) -> float:
    """The speed [m/s] a packet of ``kind`` travels at: "P" the strip's longitudinal speed
    (:func:`strip_speed`), "S" the shear speed (:func:`shear_speed`)."""
    if kind not in WAVE_KINDS:
        raise ValueError(f"kind must be one of {WAVE_KINDS}, got {kind!r}")
    return strip_speed(material) if kind == "P" else shear_speed(material)


@dataclass
class WaveTiming:
    """Lengths [m] and times [s] of one transmission run (see :func:`wave_layout`)."""

    wavelength: float
    burst: float  # duration of the launch load T_b [s]
    t_measure: float  # t_m, counted from the start of the launch [s]


def _round_up(n: int, step: int) -> int:
    """The smallest multiple of ``step`` that is ≥ n."""
    return -(-n // step) * step


def wave_layout(lam_d: float, *, radius: float = 5e-4, rows: int = 8, layer: int = 4,
                mca: int = 6, cycles: float = 2.0, material: Material = STEEL,
                kind: str = "P", fe_size: int = 1) -> tuple[StripLayout, WaveTiming]:
    """Strip layout and timing for a packet of carrier wavelength λ = lam_d · d (d = 2r).

    Packet length L_p = cycles · λ; middle M = x_b1 − x_a0; margin 4 d. The left FE piece holds
    the launched packet (front at c_p) and is long enough that the first reflection, after
    bouncing off the free left end, has not re-entered the layer at t_m; the right piece likewise
    for the transmitted front. ``kind``: "P" or "S" (:func:`wave_speed` sets λ and the times).
    ``fe_size``: h_FE / d (:class:`StripLayout`); at 2 the FE column counts are rounded up to
    even ones (``layer`` and ``mca`` must be even)."""
    d = 2.0 * radius
    dx = math.sqrt(3.0) * radius
    c_s = wave_speed(kind, material)
    fast = material.c_p / c_s
    lam = lam_d * d
    lp = cycles * lam
    mid = (2 * layer + mca) * dx
    margin = 4.0 * d
    burst = lp / c_s
    # t_m = T_b + (x_a0 + 2M + margin) / (C_SLOW c_s); need 3 x_a0 > c_p t_m + margin
    k = fast / C_SLOW
    x_a0 = max(fast * lp + margin, (fast * lp + k * (2 * mid + margin) + margin) / (3.0 - k))
    fe_left = _round_up(int(math.ceil(x_a0 / dx)), fe_size)
    x_a0 = fe_left * dx
    t_m = burst + (x_a0 + 2 * mid + margin) / (C_SLOW * c_s)
    x_b1 = x_a0 + mid
    right = 0.5 * (material.c_p * t_m - x_b1) + margin
    fe_right = _round_up(int(math.ceil(right / dx)), fe_size)
    lay = StripLayout(radius=radius, rows=rows, fe_left=fe_left, layer=layer, mca=mca,
                      fe_right=fe_right, fe_size=fe_size)
    return lay, WaveTiming(lam, burst, t_m)


class RegionEnergy:
    """Energies [J/m] of a field on an FE model split into (left, middle, right) by a
    coordinate s(x) at s_lo, s_hi (default s = x): nodal half-step kinetic energy
    ½ m (v² − h² a²) by node position, strain energy ½ ∫ α σ:ε per cell (DG0 assembly, exact
    for P1) by cell centroid. The parts of a solver's own state sum to its
    ½ Σ m (v² − h² a²) + ½ uᵀKu.

    ``coord``: points (n, 3) [m] -> s (n,) [m] (e.g. the distance to a centre for a curved
    layer); :meth:`modes` splits the strain energy into its dilatational (P) and rotational
    (S) parts by the same regions."""

    def __init__(self, solver, x_lo: float, x_hi: float, coord=None):
        import dolfinx.fem as fem
        import ufl

        model = solver.model
        self.solver = solver
        mesh = model.mesh
        coord = (lambda p: p[:, 0]) if coord is None else coord
        q = ufl.TestFunction(fem.functionspace(mesh, ("DG", 0)))
        self.w = fem.Function(model.V)
        w = self.w
        self.form = fem.form(0.5 * model.alpha * ufl.inner(model.sigma(w), ufl.sym(ufl.grad(w)))
                             * q * ufl.dx)
        mu, lam = model.lame()
        g = ufl.grad(w)
        div, curl = g[0, 0] + g[1, 1], g[1, 0] - g[0, 1]
        self.mode_forms = [fem.form(0.5 * model.alpha * c * e * e * q * ufl.dx)
                           for c, e in ((lam + 2.0 * mu, div), (mu, curl))]
        self.q_dofs = q.ufl_function_space().dofmap.list[:, 0]
        ncell = mesh.topology.index_map(mesh.topology.dim).size_local
        cx = mesh.geometry.x[mesh.geometry.dofmaps[0][:ncell]].mean(axis=1)
        self.cell_region = self._code(coord(cx), x_lo, x_hi)
        X = model.V.tabulate_dof_coordinates()
        self.dof_region = np.repeat(self._code(coord(X), x_lo, x_hi), model.dim)
        self.mass = solver.mass

    @staticmethod
    def _code(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
        return np.where(x < lo, 0, np.where(x > hi, 2, 1))

    def field(self, u: np.ndarray, v: np.ndarray, a: np.ndarray, h: float) -> np.ndarray:
        """(left, middle, right) energies of the field (u, v, a) (unrolled dof arrays)."""
        import dolfinx.fem as fem

        self.w.x.array[:] = u
        cells = fem.assemble_vector(self.form).array[self.q_dofs]
        kin = 0.5 * self.mass * (v * v - h * h * a * a)
        return (np.bincount(self.cell_region, cells, minlength=3)
                + np.bincount(self.dof_region, kin, minlength=3))

    def modes(self, u: np.ndarray) -> np.ndarray:
        """(2, 3): the strain energy [J/m] of u split into ½ ∫ α (λ+2μ) (div u)² (row 0, P)
        and ½ ∫ α μ (curl u)² (row 1, S) per region. Their sum differs from ½ ∫ α σ:ε by
        2μ ∫ det ∇u, a boundary term: zero for a field that vanishes on the region's edge
        (a packet inside it); for a travelling packet kinetic = strain energy, so 2 × row 1 is
        its shear-wave energy."""
        import dolfinx.fem as fem

        self.w.x.array[:] = u
        return np.array([np.bincount(self.cell_region,
                                     fem.assemble_vector(f).array[self.q_dofs], minlength=3)
                         for f in self.mode_forms])

    def __call__(self, h: float) -> np.ndarray:
        """(left, middle, right) energies of the solver's state."""
        s = self.solver.state
        return self.field(s.u.x.array, s.v.x.array, s.a.x.array, h)


@dataclass
class Transmission:
    """Energy fractions of one run, of the incident energy E_inc (definitions: module
    docstring); ``ref_*``: the all-FE reference run's own fractions of E_inc."""

    lam_d: float
    lam_h: float  # λ / h_FE
    reflected: float  # R = (E_left − E_left_ref) / E_inc
    scattered: float  # R_s = E_left[u − u_ref] / E_inc (energy of the difference field)
    transmitted: float  # T = E_right / E_inc
    absorbed: float  # A = E_middle / E_inc
    total: float  # R + T + A = 1 + (E(t_m) − E0) / E_inc
    ref_transmitted: float  # E_right_ref / E_inc
    ref_absorbed: float  # E_middle_ref / E_inc
    ref_behind: float  # E_left_ref / E0: launched energy the reference never carried out
    leak: float  # reference energy outside the left region when copied, / E0
    e0: float  # launched energy E0 [J/m]
    steps: int
    n_automata: int
    seconds: float
    fe_size: int = 1  # h_FE / d
    rows: int = 8  # automata rows of the strip
    weights_applied: bool = False  # the consistent rule's correction was kept
    ghost_before: float = float("nan")  # consistent rule: largest ghost force of w⁰ [E A ε]
    ghost_after: float = float("nan")  # … and of the weights used (= before if not applied)


def _dof_map(src_x: np.ndarray, dst_x: np.ndarray, tol: float) -> np.ndarray:
    """Index into src of every dst point (coordinates (n, 3)); raises if one is missing."""
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(src_x[:, :2]).query(dst_x[:, :2])
    if dist.max() > tol:
        raise ValueError(f"FE node not found in the reference mesh (distance {dist.max():.3g} m)")
    return idx


def couple_with_rule(fe, mca, layout: StripLayout, pair_rule: str | None = None,
                     inline_axis: int | None = 0):
    """The common-step :class:`CoupledSolver` of the strip with the pair weights of
    ``pair_rule`` (None: the default rule) and the in-column balance along ``inline_axis``
    (None: off; a no-op where the consistent correction was kept).

    ``CoupledSolver.create`` always uses the default rule; another rule is put in afterwards:
    its weights are computed, balanced, applied, and the constraint kept, which is valid as the
    rules share α and the mass weights (checked; so the constraint's masses are unchanged)."""
    from mca_fem.coupling.layer import apply_weights, balance_inline_pairs, compute_weights
    from mca_fem.coupling.stepper import CoupledSolver

    zone = layout.zone()
    cs = CoupledSolver.create(fe, mca, zone, inline_axis=inline_axis, record=False)
    if pair_rule is None or pair_rule == cs.weights.pair_rule:
        return cs
    w = compute_weights(fe.model, mca.model, mca.state, zone, pair_rule=pair_rule)
    if not (np.array_equal(w.alpha, cs.weights.alpha) and np.array_equal(w.wm, cs.weights.wm)):
        raise RuntimeError("the pair rules disagree on α or the mass weights")
    if inline_axis is not None:
        balance_inline_pairs(w, mca.model, mca.state, inline_axis)
    apply_weights(w, fe, mca)
    cs.weights = w
    cs.initialise()
    return cs


def measure_pwave(lam_d: float, *, radius: float = 5e-4, rows: int = 8, layer: int = 4,
                  mca: int = 6, cycles: float = 2.0, strain: float = 1e-6,
                  material: Material = STEEL, couple=None, kind: str = "P", fe_size: int = 1,
                  pair_rule: str | None = None, inline_axis: int | None = 0) -> Transmission:
    """Reflected / transmitted / absorbed energy fractions of a longitudinal packet of carrier
    wavelength λ = lam_d · d through the coupled strip (h_FE = fe_size · d): module docstring.

    ``strain``: peak strain amplitude of the packet (the load is σ = strain · E / (1 − ν²)).
    ``couple(fe, mca, layout)``: builds the coupled solver (default: the common-step
    :class:`CoupledSolver` by :func:`couple_with_rule` with ``pair_rule`` and ``inline_axis``);
    its ``dt`` is the FE step, which the all-FE reference also takes.
    ``kind="S"``: a shear packet instead, launched by a traction σ_xy(t) = strain · G on the left
    end (λ = c_S / f, c_S = sqrt(G/ρ)); the same regions and fractions."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)

    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.fem.bcs import Traction
    from mca_fem.mca.solver import MCASolver

    t0 = time.perf_counter()
    lay, tim = wave_layout(lam_d, radius=radius, rows=rows, layer=layer, mca=mca,
                           cycles=cycles, material=material, kind=kind, fe_size=fe_size)
    fe = ExplicitSolver(ElasticModel.create(strip_fe_mesh(lay), material, plane="strain"))
    mcas = MCASolver(strip_mca_model(lay, material))
    if couple is None:
        cs = couple_with_rule(fe, mcas, lay, pair_rule, inline_axis)
    else:
        cs = couple(fe, mcas, lay)
    fe_h = 0.5 * cs.dt  # the FE half step of the energy measure
    f = wave_speed(kind, material) / tim.wavelength
    if kind == "P":
        load = (strain * material.E / (1.0 - material.nu**2), 0.0)
    else:  # σ_xy = G γ with the engineering shear strain γ = strain
        load = (0.0, strain * material.E / (2.0 * (1.0 + material.nu)))

    def burst(t: float) -> float:
        if t <= 0.0 or t >= tim.burst:
            return 0.0
        return math.sin(2 * math.pi * f * t) * math.sin(math.pi * t / tim.burst) ** 2

    ref = ExplicitSolver(ElasticModel.create(strip_fe_full_mesh(lay), material, plane="strain"),
                         [Traction("left", load, burst)], dt=cs.dt, track_energy=False)
    n_launch = int(math.ceil(tim.burst / cs.dt)) + 1
    ref.step(n_launch)

    x_lo, x_hi = lay.x(lay.a0), lay.x(lay.b1)
    eps = 1e-6 * radius
    ref_parts = RegionEnergy(ref, x_lo - eps, x_hi + eps)
    launch = ref_parts(fe_h)
    leak = float(launch[1:].sum() / launch.sum())
    # copy the launched packet into the coupled FE region (α = 1 part only)
    Xr = ref.model.V.tabulate_dof_coordinates()
    Xc = cs.fe.model.V.tabulate_dof_coordinates()
    idx = _dof_map(Xr, Xc, 1e-6 * radius)
    keep = np.repeat(Xc[:, 0] < x_lo - eps, 2)
    src = (idx[:, None] * 2 + np.arange(2)).ravel()
    u = np.where(keep, ref.state.u.x.array[src], 0.0)
    v = np.where(keep, ref.state.v.x.array[src], 0.0)
    cs.fe.set_initial(u, v)
    cs.initialise()
    parts = RegionEnergy(cs.fe, x_lo - eps, x_hi + eps)
    e0 = cs.energies()["total"]
    n_meas = int(math.ceil((tim.t_measure - tim.burst) / cs.dt))
    ref_e0 = float(launch.sum())
    cs.step(n_meas)
    ref.step(n_meas)

    book = cs.energies()
    e = parts(fe_h) + np.array([0.0, book["mca_kinetic"] + book["mca_elastic"], 0.0])
    check = abs(e.sum() - book["total"]) / e0
    if check > 1e-9:
        raise RuntimeError(f"region energies do not add up to the energy book ({check:.2e} of E0)")
    er = ref_parts(fe_h)
    e_inc = ref_e0 - er[0]
    sc = cs.fe.state
    diff = [ref_arr.x.array[src] - arr.x.array for ref_arr, arr in
            ((ref.state.u, sc.u), (ref.state.v, sc.v), (ref.state.a, sc.a))]
    scattered = parts.field(*diff, fe_h)[0]
    rep = getattr(cs.weights, "report", None)
    return Transmission(
        lam_d=float(lam_d), lam_h=float(lam_d) / fe_size, reflected=float((e[0] - er[0]) / e_inc),
        scattered=float(scattered / e_inc), transmitted=float(e[2] / e_inc),
        absorbed=float(e[1] / e_inc), total=float((e.sum() - er[0]) / e_inc),
        ref_transmitted=float(er[2] / e_inc), ref_absorbed=float(er[1] / e_inc),
        ref_behind=float(er[0] / ref_e0), leak=leak, e0=float(e0), steps=n_launch + n_meas,
        n_automata=int(mcas.model.n), seconds=time.perf_counter() - t0, fe_size=fe_size,
        rows=rows, weights_applied=bool(getattr(rep, "applied", False)),
        ghost_before=float(getattr(rep, "ghost_before", float("nan"))),
        ghost_after=float(getattr(rep, "ghost_after", float("nan"))))


def sweep_pwave(lams=SWEEP, **kw) -> list[Transmission]:
    """:func:`measure_pwave` for each λ/d in ``lams``."""
    return [measure_pwave(lam, **kw) for lam in lams]


def write_csv(rows: list[Transmission], path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(asdict(rows[0])))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in asdict(r).items()})
    return path


def plot(rows: list[Transmission], path: str | Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lam = [r.lam_d for r in rows]
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.semilogy(lam, [max(r.reflected, 1e-7) for r in rows], "o-", label="reflected R")
    ax.semilogy(lam, [max(1 - r.transmitted, 1e-7) for r in rows], "s-", label="1 − transmitted T")
    ax.semilogy(lam, [max(r.absorbed, 1e-7) for r in rows], "^-", label="absorbed A")
    ax.semilogy(lam, [max(abs(r.total - 1), 1e-10) for r in rows], "x:", label="|R + T + A − 1|")
    ax.semilogy(lam, [max(r.scattered, 1e-7) for r in rows], "d-", label="scattered R_s")
    ax.semilogy(lam, [max(1 - r.ref_transmitted, 1e-7) for r in rows], "s--", color="grey",
                label="all-FE reference: 1 − T_ref")
    ax.axhline(1e-2, color="k", lw=0.6, ls=":")
    ax.axvline(10 * rows[0].fe_size, color="k", lw=0.6, ls=":")
    ax.set_xscale("log")
    ax.set_xticks([2, 3, 4, 6, 10, 20, 40], ["2", "3", "4", "6", "10", "20", "40"])
    ax.minorticks_off()
    size = rows[0].fe_size
    ax.set_xlabel(f"λ / d  (h_FE = {'' if size == 1 else size}d)")
    ax.set_ylabel("energy fraction")
    ax.set_title(title)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> None:
    """The λ/d sweep at 8 rows (``--fe-size``, ``--rows`` to change), CSV + PNG into
    docs/figures (``coupling_pwave`` at h = d, ``coupling_pwave_h2d`` at h = 2d)."""
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fe-size", type=int, default=1, choices=(1, 2), help="h_FE / d")
    ap.add_argument("--rows", type=int, default=8)
    args = ap.parse_args(argv)
    root = Path(__file__).resolve().parents[2] / "docs" / "figures"
    stem = "coupling_pwave" if args.fe_size == 1 else f"coupling_pwave_h{args.fe_size}d"
    if args.rows != 8:
        stem += f"_{args.rows}rows"
    rows = []
    for lam in SWEEP:
        r = measure_pwave(lam, fe_size=args.fe_size, rows=args.rows)
        rows.append(r)
        print(f"λ/d = {lam:5.1f}: R = {r.reflected:+.2e}  R_s = {r.scattered:.2e}  "
              f"T = {r.transmitted:.5f}  A = {r.absorbed:.2e}  R+T+A−1 = {r.total - 1:+.1e}  | "
              f"ref T {r.ref_transmitted:.5f} A {r.ref_absorbed:.1e} behind {r.ref_behind:.1e} | "
              f"{r.steps} steps {r.seconds:.1f} s", flush=True)
    write_csv(rows, root / f"{stem}.csv")
    plot(rows, root / f"{stem}.png", "P packet FE → MCA → FE, plane strain, ν = 0.3")


if __name__ == "__main__":
    main()
