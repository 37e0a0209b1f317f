"""Plane P and S packets crossing a handshake band obliquely (issue 18, item 4).

Set-up (:func:`measure_oblique`). A plane-strain body meshed by gmsh with a uniform size h
(h = d or 2d, d = 2r the automaton diameter, as the scenes' layers), crossed by a band: a
pure-MCA zone ``mca_d`` diameters wide between two handshake layers ``layer_d`` wide, the
continuum on both sides. The band is **straight** (s = x) or **curved** (a ring of mid radius
R = ``curvature`` · λ (default 30) about a centre on the incident side, s = |x − c| − R). A packet of
carrier wavelength λ = ``lam_h`` · h (``cycles`` periods under a cos² window along its
direction n, flat over 2λ across it with cos² tapers of λ: a plane packet 4λ wide) is put into
the continuum on the incident side as the exact travelling plane wave of the continuum,
u = A p g(n·x), v = −c A p g'(n·x) (P: p = n, c = c_P; S: p ⊥ n, c = c_S), its axis meeting the
band's mid line s = 0 at the point P0 under the angle θ to the band's normal there.

The **all-FE reference** is the same mesh with the zone meshed as continuum (α = 1
everywhere), started from the same field and stepped with the same Δt. The coupled run is the
common-step :class:`mca_fem.coupling.stepper.CoupledSolver` (weights by the default rule,
α from :class:`mca_fem.coupling.zones.GroupZone`, as the scenes build them).

Energy book at the measurement time t_m (half-step measure; regions by s: **left** s < s_a0 (the
continuum before the band, α = 1), **right** s > s_b1, **middle** the layers' FE share and all
automata; they sum to the coupled book to 1e-9):

- E_inc = E0 − E_left,ref (what the reference carried out of the incident side by t_m);
- reflected R = (E_left − E_left,ref)/E_inc, scattered R_s = E_left[u − u_ref]/E_inc (the
  energy of the difference field on the incident side, the reflection proper);
- transmitted T = E_right/E_inc; absorbed A = E_middle/E_inc: what stays in the layers and the
  automata (trapped, or the slow tail not yet through);
- R + T + A = 1 + (E(t_m) − E0)/E_inc: 1 when nothing is amplified (the scheme is conservative).
- mode conversion: the rotational (S) and dilatational (P) parts of the strain energy,
  ½ ∫ μ (curl u)² and ½ ∫ (λ+2μ)(div u)² (:meth:`RegionEnergy.modes`); for a travelling packet
  the kinetic energy equals the strain energy, so twice the part is that wave type's energy.
  ``conv_T`` = the energy of the converted type (S for a P packet, P for an S packet) on the
  right, / E_inc, coupled and reference (the reference's is the packet's own content: its
  transverse window and the FE dispersion); ``conv_dT`` and ``conv_R`` = the converted type's
  energy of the difference field u − u_ref on the right (transmitted converted wave) and on
  the left (reflected converted wave): the conversion the layer adds. ``split_check`` =
  2 (P + S parts) / energy of the reference's right region (1 when the split is exact).

t_m: the packet's support (its tail at 0.85 c) has passed s_b1 + 4d, plus the time a
reflection from the far layer needs to come back across the band. The domain is the box the
support sweeps by t_m (front at c) grown by 2λ, so nothing comes back from its free edges.

Run ``python -m mca_fem.bench.oblique_waves`` for the sweep (CSV + PNG into docs/figures).
Lengths in metres, energies per unit thickness [J/m].
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mca_fem.bench.waves import RegionEnergy
from mca_fem.materials import STEEL, Material

C_SLOW = 0.85  # packet tail speed / c for the measurement time
KINDS = ("straight", "curved")
WAVES = ("P", "S")
ANGLES = (30.0, 45.0, 60.0)


@dataclass
class ObliqueLayout:
    """Geometry [m] and timing [s] of one oblique run (:func:`oblique_layout`).

    s-coordinates of the band: s_a0 < s_a1 (first layer), s_b0 < s_b1 (second layer); the
    pure-MCA zone between s_a1 and s_b0. ``centre``: the curved band's centre (None: straight).
    ``x0``: packet centre at t = 0; ``n``, ``p``: direction and polarisation; ``lo``, ``hi``: the
    domain box."""

    kind: str
    wave: str
    theta: float  # [deg]
    radius: float
    h: float
    lam: float
    speed: float
    s_a0: float
    s_a1: float
    s_b0: float
    s_b1: float
    R: float  # mid radius of a curved band [m] (inf: straight)
    centre: tuple | None
    x0: np.ndarray
    n: np.ndarray
    p: np.ndarray
    length: float  # packet length along n [m]
    flat: float  # half-width of the flat part across n [m]
    taper: float  # width of each cos² taper across n [m]
    lo: np.ndarray
    hi: np.ndarray
    t_measure: float

    def s(self, x: np.ndarray) -> np.ndarray:
        """The band coordinate s (N,) [m] of points (N, ≥2)."""
        x = np.asarray(x, float)
        if self.centre is None:
            return x[:, 0]
        return np.hypot(x[:, 0] - self.centre[0], x[:, 1] - self.centre[1]) - self.R


def _support(length: float, half_width: float, n: np.ndarray, k: int = 25) -> np.ndarray:
    """Offsets (k², 2) [m] of points covering a packet's support (a rectangle along n)."""
    t = np.array([-n[1], n[0]])
    a, b = np.meshgrid(np.linspace(-0.5, 0.5, k) * length, np.linspace(-1, 1, k) * half_width)
    return a.ravel()[:, None] * n + b.ravel()[:, None] * t


def oblique_layout(kind: str, wave: str, theta: float, *, radius: float = 5e-4,
                   h_over_d: float = 1.0, lam_h: float = 10.0, layer_d: float = 6.0,
                   mca_d: float = 6.0, cycles: float = 2.0, curvature: float = 30.0,
                   material: Material = STEEL) -> ObliqueLayout:
    """The layout of a ``wave`` ("P" or "S") packet under ``theta`` [deg] (0 ≤ θ < 80) through a
    ``kind`` ("straight" or "curved") band: module docstring. ``curvature``: R / λ of a curved
    band's mid line."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if wave not in WAVES:
        raise ValueError(f"wave must be one of {WAVES}, got {wave!r}")
    if not 0.0 <= theta < 80.0:
        raise ValueError(f"theta must lie in [0, 80) degrees, got {theta!r}")
    if h_over_d <= 0 or lam_h <= 0 or layer_d <= 0 or mca_d <= 0:
        raise ValueError("h_over_d, lam_h, layer_d and mca_d must be > 0")
    d = 2.0 * radius
    h = h_over_d * d
    lam = lam_h * h
    lam_e, mu = material.lam, material.E / (2.0 * (1.0 + material.nu))
    speed = math.sqrt((lam_e + 2 * mu) / material.rho) if wave == "P" else math.sqrt(mu / material.rho)
    band = 2 * layer_d * d + mca_d * d
    s_a0, s_b1 = -0.5 * band, 0.5 * band
    s_a1, s_b0 = s_a0 + layer_d * d, s_b1 - layer_d * d
    th = math.radians(theta)
    n = np.array([math.cos(th), math.sin(th)])
    p = n.copy() if wave == "P" else np.array([-n[1], n[0]])
    R = curvature * lam if kind == "curved" else math.inf
    centre = (-R, 0.0) if kind == "curved" else None
    length, flat, taper = cycles * lam, lam, lam
    lay = ObliqueLayout(kind, wave, float(theta), radius, h, lam, speed, s_a0, s_a1, s_b0, s_b1,
                        R, centre, np.zeros(2), n, p, length, flat, taper, np.zeros(2),
                        np.zeros(2), 0.0)
    sup = _support(length, flat + taper, n)
    margin = 4.0 * d
    # start: the first distance back along n at which the support's largest s is margin
    # before s_a0 (a scan: s is not monotonic along a ray through a curved band)
    back, step = 0.0, 0.1 * d
    while lay.s(sup - back * n).max() > s_a0 - margin:
        back += step
        if back > 1e3 * band:
            raise RuntimeError("no start position before the band found")
    lay.x0 = -back * n
    # tail through the band (support at C_SLOW c), then a far-layer reflection back
    dt = 0.2 * d / speed
    t = 0.0
    while lay.s(lay.x0 + sup + C_SLOW * speed * t * n).min() < s_b1 + margin:
        t += dt
        if t * speed > 1e3 * band:
            raise RuntimeError("the packet does not cross the band (check the angle)")
    theta_eff = min(math.radians(theta + (10.0 if kind == "curved" else 0.0)), math.radians(80))
    t_m = t + (band + margin) / (C_SLOW * speed * math.cos(theta_eff))
    # the domain: what the support sweeps at speed c by t_m, plus 2λ
    sweep = np.concatenate([lay.x0 + sup + speed * tt * n for tt in np.linspace(0, t_m, 40)])
    pad = 2.0 * lam
    lay.lo, lay.hi = sweep.min(axis=0) - pad, sweep.max(axis=0) + pad
    lay.t_measure = t_m
    if kind == "curved" and lay.lo[0] + R < 0:
        raise ValueError("the curved band's centre lies inside the domain: raise curvature")
    return lay


def builder(lay: ObliqueLayout):
    """gmsh builder of the layout's body: cell groups 'mca_zone' (s_a1 < s < s_b0),
    'handshake' (the two layers) and 'domain'; boundaries 'left', 'right', 'bottom', 'top';
    uniform size h."""
    from mca_fem.meshes.occ import add_groups, classify, on_plane, outer_boundary

    (x0, y0), (x1, y1) = lay.lo, lay.hi

    def build(model) -> None:
        import gmsh

        occ = model.occ
        rect = occ.addRectangle(x0, y0, 0, x1 - x0, y1 - y0)
        tools = []
        for s in (lay.s_a0, lay.s_a1, lay.s_b0, lay.s_b1):
            if lay.centre is None:
                tools.append((2, occ.addRectangle(x0 - 1.0, y0 - 1.0, 0, s - x0 + 1.0,
                                                  y1 - y0 + 2.0)))
            else:
                r = lay.R + s
                tools.append((2, occ.addDisk(lay.centre[0], lay.centre[1], 0, r, r)))
        occ.fragment([(2, rect)], tools)
        occ.synchronize()
        tol = 1e-5 * max(x1 - x0, y1 - y0)  # OCC pads bounding boxes by ~1e-7 m
        for dim, tag in model.getEntities(2):  # what lies outside the rectangle goes
            bb = model.getBoundingBox(dim, tag)
            if bb[0] < x0 - tol or bb[3] > x1 + tol or bb[1] < y0 - tol or bb[4] > y1 + tol:
                occ.remove([(dim, tag)], recursive=True)
        occ.synchronize()
        groups: dict[str, list[int]] = {"mca_zone": [], "handshake": [], "domain": []}
        for _, tag in model.getEntities(2):
            s = []
            for _, c in model.getBoundary([(2, tag)], oriented=False):
                a, b = model.getParametrizationBounds(1, abs(c))
                pts = np.array(model.getValue(1, abs(c), list(np.linspace(a[0], b[0], 7))))
                s.append(lay.s(pts.reshape(-1, 3)))
            s = np.concatenate(s)
            mid = 0.5 * (s.min() + s.max())
            name = ("mca_zone" if lay.s_a1 < mid < lay.s_b0 else
                    "handshake" if lay.s_a0 < mid < lay.s_b1 else "domain")
            groups[name].append(tag)
        add_groups(model, 2, groups)
        rules = {"left": on_plane(0, x0, tol), "right": on_plane(0, x1, tol),
                 "bottom": on_plane(1, y0, tol), "top": on_plane(1, y1, tol)}
        add_groups(model, 1, classify(model, 1, outer_boundary(model, 2), rules))
        model.mesh.setSize(model.getEntities(0), lay.h)
        gmsh.option.setNumber("Mesh.MeshSizeMax", lay.h)

    return build


def packet(lay: ObliqueLayout, X: np.ndarray, strain: float) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) (N, 2) [m, m/s] of the plane packet at the points X (N, ≥2) at t = 0: peak strain
    ``strain`` (amplitude A = strain λ / 2π)."""
    x = np.asarray(X, float)[:, :2] - lay.x0
    t = np.array([-lay.n[1], lay.n[0]])
    xi, eta = x @ lay.n, np.abs(x @ t)
    k = 2 * math.pi / lay.lam
    L = lay.length
    inside = np.abs(xi) < 0.5 * L
    env = np.where(inside, np.cos(math.pi * xi / L) ** 2, 0.0)
    denv = np.where(inside, -math.pi / L * np.sin(2 * math.pi * xi / L), 0.0)
    g = np.sin(k * xi) * env
    dg = k * np.cos(k * xi) * env + np.sin(k * xi) * denv
    w = np.where(eta <= lay.flat, 1.0,
                 np.where(eta < lay.flat + lay.taper,
                          np.cos(0.5 * math.pi * (eta - lay.flat) / lay.taper) ** 2, 0.0))
    amp = strain / k
    return amp * (g * w)[:, None] * lay.p, -lay.speed * amp * (dg * w)[:, None] * lay.p


@dataclass
class Oblique:
    """Energy fractions of one oblique run, of E_inc (module docstring); ``ref_*`` the all-FE
    reference's."""

    kind: str
    wave: str
    theta: float
    h_over_d: float
    lam_h: float
    reflected: float
    scattered: float
    scattered_T: float  # E_right[u − u_ref] / E_inc: forward scattering (phase, distortion)
    transmitted: float
    absorbed: float
    total: float
    book_error: float  # R + T + A − 1 (total − 1 to full precision)
    ref_transmitted: float
    ref_absorbed: float
    ref_behind: float  # E_left,ref / E0
    conv_T: float  # converted wave type's energy on the right / E_inc, coupled
    ref_conv_T: float  # … reference
    conv_dT: float  # converted type's energy of the difference field on the right / E_inc
    conv_R: float  # converted type's energy of the difference field on the left / E_inc
    split_check: float  # 2 (P + S) strain parts of the reference's right region / its energy
    e0: float
    steps: int
    n_automata: int
    n_fe_nodes: int
    weights_applied: bool
    seconds: float


def _node_map(src: np.ndarray, dst: np.ndarray, tol: float) -> np.ndarray:
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(src[:, :2]).query(dst[:, :2])
    if dist.max() > tol:
        raise ValueError(f"FE node not found in the reference mesh ({dist.max():.3g} m)")
    return idx


def measure_oblique(kind: str, wave: str, theta: float, *, radius: float = 5e-4,
                    h_over_d: float = 1.0, lam_h: float = 10.0, strain: float = 1e-6,
                    material: Material = STEEL, **layout) -> Oblique:
    """R, R_s, T, A and the mode conversion of a plane ``wave`` packet under ``theta`` [deg]
    through a ``kind`` band (module docstring); ``layout``: more :func:`oblique_layout`
    keywords."""
    import dolfinx_solver  # noqa: F401  (before dolfinx)

    from mca_fem.coupling.stepper import CoupledSolver
    from mca_fem.coupling.zones import GroupZone
    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.fem.geometry import load, restrict
    from mca_fem.mca.geometry_fill import fill_groups
    from mca_fem.mca.model import build_model
    from mca_fem.mca.solver import MCASolver

    t0 = time.perf_counter()
    lay = oblique_layout(kind, wave, theta, radius=radius, h_over_d=h_over_d, lam_h=lam_h,
                         material=material, **layout)
    geo = load(builder(lay))
    zone = GroupZone.create(geo, "mca_zone", "handshake")
    geo_fe = restrict(geo, ["domain", "handshake"])
    pk, _ = fill_groups(geo, ["mca_zone", "handshake"], radius, "hex", origin=lay.lo)
    mca = MCASolver(build_model(pk, material))
    fe = ExplicitSolver(ElasticModel.create(geo_fe, material, plane="strain"), track_energy=False)
    cs = CoupledSolver.create(fe, mca, zone, record=False)
    ref_model = ElasticModel.create(geo, material, plane="strain")
    ref = ExplicitSolver(ref_model, dt=cs.dt, allow_unsafe=True, track_energy=False)
    if cs.dt > ref.dt_crit:
        raise RuntimeError(f"the common step {cs.dt:.4g} s exceeds the reference's limit "
                           f"{ref.dt_crit:.4g} s")
    h = 0.5 * cs.dt
    eps = 1e-6 * radius
    lo_s, hi_s = lay.s_a0 - eps, lay.s_b1 + eps
    Xr = ref.model.V.tabulate_dof_coordinates()
    Xc = cs.fe.model.V.tabulate_dof_coordinates()
    ur, vr = packet(lay, Xr, strain)
    uc, vc = packet(lay, Xc, strain)
    left_c = lay.s(Xc) < lo_s
    if np.abs(uc[~left_c]).max(initial=0.0) > 0 or np.abs(ur[lay.s(Xr) >= lo_s]).max(initial=0.0) > 0:
        raise RuntimeError("the packet does not start inside the incident region")
    ref.set_initial(ur.ravel(), vr.ravel())
    cs.fe.set_initial(uc.ravel(), vc.ravel())
    cs.initialise()
    parts = RegionEnergy(cs.fe, lo_s, hi_s, lay.s)
    ref_parts = RegionEnergy(ref, lo_s, hi_s, lay.s)
    e0 = cs.energies()["total"]
    ref_e0 = float(ref_parts(h).sum())
    if abs(ref_e0 - e0) > 1e-12 * e0:
        raise RuntimeError(f"the two runs start with different energies ({ref_e0:.6g}, {e0:.6g})")
    steps = int(math.ceil(lay.t_measure / cs.dt))
    cs.step(steps)
    ref.step(steps)
    book = cs.energies()
    e = parts(h) + np.array([0.0, book["mca_kinetic"] + book["mca_elastic"], 0.0])
    if abs(e.sum() - book["total"]) > 1e-9 * e0:
        raise RuntimeError("region energies do not add up to the energy book")
    er = ref_parts(h)
    e_inc = ref_e0 - er[0]
    idx = _node_map(Xr, Xc, 1e-6 * radius)
    src = (idx[:, None] * 2 + np.arange(2)).ravel()
    sc, sr = cs.fe.state, ref.state
    diff = [r.x.array[src] - c.x.array for r, c in ((sr.u, sc.u), (sr.v, sc.v), (sr.a, sc.a))]
    scattered = parts.field(*diff, h)
    conv = 1 if wave == "P" else 0  # row of the converted type in RegionEnergy.modes
    m_c = parts.modes(sc.u.x.array)
    m_r = ref_parts.modes(sr.u.x.array)
    m_d = parts.modes(diff[0])
    rep = getattr(cs.weights, "report", None)
    return Oblique(
        kind=kind, wave=wave, theta=float(theta), h_over_d=float(h_over_d), lam_h=float(lam_h),
        reflected=float((e[0] - er[0]) / e_inc), scattered=float(scattered[0] / e_inc),
        scattered_T=float(scattered[2] / e_inc),
        transmitted=float(e[2] / e_inc), absorbed=float(e[1] / e_inc),
        total=float((e.sum() - er[0]) / e_inc), book_error=float((e.sum() - ref_e0) / e_inc),
        ref_transmitted=float(er[2] / e_inc),
        ref_absorbed=float(er[1] / e_inc), ref_behind=float(er[0] / ref_e0),
        conv_T=float(2 * m_c[conv, 2] / e_inc), ref_conv_T=float(2 * m_r[conv, 2] / e_inc),
        conv_dT=float(2 * m_d[conv, 2] / e_inc), conv_R=float(2 * m_d[conv, 0] / e_inc),
        split_check=float(2 * m_r[:, 2].sum() / er[2]), e0=float(e0), steps=steps,
        n_automata=int(mca.model.n), n_fe_nodes=int(Xc.shape[0]),
        weights_applied=bool(getattr(rep, "applied", False)),
        seconds=time.perf_counter() - t0)


def write_csv(rows: list[Oblique], path: str | Path) -> Path:
    """The rows as CSV (floats to 6 significant digits)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(asdict(rows[0])))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v)
                        for k, v in asdict(r).items()})
    return path


def read_csv(path: str | Path) -> list[Oblique]:
    """The rows of :func:`write_csv`."""
    import dataclasses

    types = {f.name: f.type for f in dataclasses.fields(Oblique)}
    conv = {"str": str, "float": float, "int": int, "bool": lambda v: v == "True"}
    with Path(path).open() as fh:
        return [Oblique(**{k: conv[types[k]](v) for k, v in row.items()})
                for row in csv.DictReader(fh)]


def plot(rows: list[Oblique], path: str | Path) -> Path:
    """Against θ, one panel per wave type: R_s (the reflection), the converted wave type the
    layer adds (transmitted: conv_dT, reflected: conv_R) and, grey, the converted type's
    content of the reference's transmitted packet (its own, from the transverse window).
    Markers: straight (o) / curved (s) band; lines: h = d (solid) / 2d (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    series = (("scattered", "C0", "R_s (reflected)"), ("conv_R", "C2", "converted, reflected"),
              ("conv_dT", "C1", "converted, transmitted (u − u_ref)"),
              ("ref_conv_T", "grey", "converted type in the reference's packet"))
    fig, axes = plt.subplots(1, 2, figsize=(10.0, 4.2), sharey=True)
    for ax, wave in zip(axes, WAVES):
        for kind, mark in (("straight", "o"), ("curved", "s")):
            for hd, ls in ((1.0, "-"), (2.0, "--")):
                sel = sorted((r for r in rows if (r.wave, r.kind, r.h_over_d) == (wave, kind, hd)),
                             key=lambda r: r.theta)
                if not sel:
                    continue
                th = [r.theta for r in sel]
                for name, color, _ in series:
                    ax.semilogy(th, [max(getattr(r, name), 1e-7) for r in sel], mark + ls,
                                color=color, ms=4, lw=1)
        ax.axhline(1e-2, color="k", lw=0.6, ls=":")
        ax.set_xlabel("incidence θ [deg]")
        conv = "S" if wave == "P" else "P"
        ax.set_title(f"{wave} packet (converted: {conv}), λ/h = {rows[0].lam_h:g}")
        ax.set_xticks(ANGLES)
    axes[0].set_ylabel("energy fraction of E_inc")
    handles = [Line2D([], [], color=c, label=lab) for _, c, lab in series]
    handles += [Line2D([], [], color="k", marker="o", ls="none", label="straight band"),
                Line2D([], [], color="k", marker="s", ls="none", label="curved band"),
                Line2D([], [], color="k", ls="-", label="h = d"),
                Line2D([], [], color="k", ls="--", label="h = 2d")]
    axes[1].legend(handles=handles, fontsize=7, loc="lower right")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> None:
    """The sweep (kinds × waves × angles × h/d), CSV + PNG into docs/figures
    (``coupling_oblique``)."""
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--h-over-d", type=float, nargs="+", default=[1.0, 2.0])
    ap.add_argument("--kinds", nargs="+", default=list(KINDS), choices=KINDS)
    ap.add_argument("--waves", nargs="+", default=list(WAVES), choices=WAVES)
    ap.add_argument("--angles", type=float, nargs="+", default=list(ANGLES))
    ap.add_argument("--lam-h", type=float, default=10.0)
    ap.add_argument("--stem", default="coupling_oblique")
    ap.add_argument("--replot", action="store_true", help="only redraw the PNG from the CSV")
    args = ap.parse_args(argv)
    root = Path(__file__).resolve().parents[2] / "docs" / "figures"
    if args.replot:
        plot(read_csv(root / f"{args.stem}.csv"), root / f"{args.stem}.png")
        return
    rows = []
    for hd in args.h_over_d:
        for kind in args.kinds:
            for wave in args.waves:
                for th in args.angles:
                    r = measure_oblique(kind, wave, th, h_over_d=hd, lam_h=args.lam_h)
                    rows.append(r)
                    print(f"{kind:8s} {wave} {th:4.0f}° h={hd:g}d: R = {r.reflected:+.2e} "
                          f"R_s = {r.scattered:.2e} T = {r.transmitted:.5f} (ref "
                          f"{r.ref_transmitted:.5f}) A = {r.absorbed:.2e} R+T+A−1 = "
                          f"{r.book_error:+.1e} conv T {r.conv_T:.2e} (ref {r.ref_conv_T:.2e}) "
                          f"R {r.conv_R:.2e} | {r.n_automata} automata {r.n_fe_nodes} nodes "
                          f"{r.steps} steps {r.seconds:.0f} s", flush=True)
                    write_csv(rows, root / f"{args.stem}.csv")
    plot(rows, root / f"{args.stem}.png")


if __name__ == "__main__":
    main()
