"""Cyclic tension-compression of a titanium-like specimen with linear kinematic hardening, in
``mca`` mode: does the hysteresis loop of the automata close, and is it as wide as J2 theory
says?

**The specimen.** A 2D plane-strain layer [0, L] x [0, H] of hexagonally packed automata, much
taller than it is thick (H = 6 L), bonded to two rigid grips: the zigzag outer layer of
automata on 'left' is held, the one on 'right' moves along x with a prescribed velocity. Both
grips also hold the automata in y. Away from the free edges y = 0 and y = H, the middle of such
a layer is in **uniaxial strain**: eps_xx = eps(t), eps_yy = 0 (the grips forbid lateral
contraction, as the glued platens of a confined test do) and eps_zz = 0 (plane strain). The
free edges disturb a band about L wide; the *gauge* is the middle third, 2 L away from them.

**The material.** Ti-6Al-4V-like: E = 110 GPa, nu = 0.34, rho = 4430 kg/m^3, J2 plasticity
with initial yield stress sigma_y = 800 MPa and linear kinematic (Prager) hardening of modulus
H = 10 GPa (``Material(yield_stress=, hardening=, kinematic=True)``). G = E / (2 (1 + nu)),
K = E / (3 (1 - 2 nu)).

**Loading.** The right grip follows a triangle wave of strain between +-e_a, e_a = 2 e_y (e_y
below): three cycles 0 -> +e_a -> -e_a -> 0, the first of which starts on the virgin curve. The
grip velocity is +-v, a velocity support scaled by a history table (``strain_cycles``); each
reversal ramps it from +v to -v linearly over a fifth of a quarter cycle, so no shock enters the
layer. At v = 2 m/s a quarter cycle lasts about 57 P-wave transits of the layer: the loading is
quasi-static (at v = 1 m/s the loop width differs by less than 0.1 %).

**Closed form (uniaxial strain, J2, linear kinematic hardening).** Under eps = diag(e, 0, 0)
the deviatoric strain, the plastic strain and the back-stress are all axisymmetric about x:

    dev eps = e (2/3, -1/3, -1/3),  eps_p = p (1, -1/2, -1/2),  beta = b (2/3, -1/3, -1/3),

so the stress deviator is s = q (2/3, -1/3, -1/3) with the *signed equivalent stress*

    q = sigma_xx - sigma_yy = 2 G e - 3 G p        (sigma_eq = |q|),

and Prager's rule d beta = (2/3) H d eps_p gives b = H p. The yield condition is
|q - b| = sigma_y. The mean stress K e is elastic (plastic flow keeps the volume), so
sigma_xx = K e + (2/3) q. The J2 model therefore reduces *exactly* to a 1D bilinear kinematic
model for q(e):

* elastic slope 2G; first yield at e_y = sigma_y / (2G) (= 0.975 %);
* plastic slope M_t = 2 G H / (3G + H) (from dq = 2G de - 3G dp = H dp);
* an elastic range of 2 sigma_y after every reversal, so the loop is stable from the first
  reversal on: cycles 2 and 3 (and the falling half of cycle 1) coincide.

For a stable loop between the strains e_min and e_max (range De = e_max - e_min > sigma_y / G)
the q-range is Dq = 2 sigma_y + M_t (De - sigma_y / G), and the **loop width** -- the distance
between the two zero-q strains, which lie on elastic branches while |q| < 2 sigma_y -- is

    w = De - Dq / (2G) = (De - sigma_y / G) * 3G / (3G + H).

The example takes De from the gauge strain measured in each cycle, so w is a prediction, not a
fit.

**What is measured.** Every 20 steps: the gauge strain eps_xx (least-squares slope of the
automata x-displacements over the gauge), eps_yy (to check the state: below 3e-4, against
eps_xx up to 2e-2) and the mean Love-Weber stress of the gauge automata, all of which have
complete neighbourhoods. The cycles are cut where the grip displacement rises through zero.
The checks (``--ci``) are

* width: w_measured / w_closed in cycles 2 and 3 equal to 1 within 5 % (measured 1.008 and
  1.009; 1.008 in cycle 1 too);
* closure: the largest gap between the loops of cycles 2 and 3 in the plane
  (eps_xx / e_y, q / sigma_y) below 3 % (measured 1.4 %). The loop drifts up by about
  0.01 sigma_y per cycle, a ratchet of the finite-deformation pair geometry at strains of 2 %
  (docs/theory-mca.md reports 2e-3 sigma_y per cycle at e_y = 2e-3);
* the energy book: boundary work = stored + plastic + kinetic energy, residual below 1 % of the
  work (measured 0.18 %).

The curve itself departs from the small-strain closed form by up to 9 % of sigma_y, also at
finite strain: the elastic slope of q is 2-4 % steeper than 2G at e = 0.2-0.8 %, so yield comes
at 0.95 e_y, and the drift adds to the peaks. The width is the distance between two parallel
elastic branches at q = 0, so neither effect changes it by more than 1 %.

**The figure** (``loop.png``): q / sigma_y against eps_xx / e_y for the three cycles, with the
closed-form 1D model driven by the same measured gauge strain (dashed).

Run ``python examples/cyclic_titanium.py [--ci] [--out DIR]``. ``--ci``: r = 0.25 mm, a
5 x 30 mm layer of 746 automata, 11,212 steps (about 6 s on one thread); without it
r = 0.125 mm (2,891 automata, 23,069 steps, about 1 min; widths 0.997 and 0.998 of the closed
form, closure 1.1 % sigma_y, residual 0.10 %). The outputs in ``--out``:
``loop.csv`` (time, strains, stresses, grip force and displacement), ``loop.png``,
``energy.csv``/``energy.png``, the automata series ``automata.pvd`` (with the plastic strain
``eps_p`` and ``q`` per automaton) and ``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from mca_fem.materials import Material
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver
from mca_fem.scene import history_function

PROGRAM = "examples/cyclic_titanium.py"
#: Ti-6Al-4V-like, linear kinematic hardening (SI units)
TITANIUM = Material(E=110e9, nu=0.34, rho=4430.0, name="titanium", yield_stress=800e6,
                    hardening=10e9, kinematic=True)
#: the checks: loop width over the closed form (reference 1, tolerance 5 %, validation.md);
#: closure of cycles 2 and 3 [sigma_y]; energy residual over the work put in
WIDTH_BAND, CLOSURE_TOL, RESIDUAL_TOL = 0.05, 0.03, 0.01


# --------------------------------------------------------------------------- closed form


def yield_strain(mat: Material) -> float:
    """First-yield strain e_y = sigma_y / (2G) of uniaxial strain [-]."""
    return mat.yield_stress / (2.0 * mat.G)


def closed_form_width(mat: Material, strain_range: float) -> float:
    """Width w [-] of the stable loop of uniaxial strain over the range De [-] (docstring)."""
    g, h = mat.G, mat.hardening
    if strain_range <= mat.yield_stress / g:
        raise ValueError(f"strain range {strain_range:.4g} does not reverse-yield the loop "
                         f"(needs > sigma_y / G = {mat.yield_stress / g:.4g})")
    return (strain_range - mat.yield_stress / g) * 3.0 * g / (3.0 * g + h)


def closed_form_q(mat: Material, strain: np.ndarray) -> np.ndarray:
    """q = sigma_xx - sigma_yy [Pa] of the 1D bilinear kinematic model along a strain path
    (R,) [-] starting unstressed (post-processing: a loop over the R records)."""
    g, h, sy = mat.G, mat.hardening, mat.yield_stress
    q, b, e_old = 0.0, 0.0, 0.0
    out = np.empty(len(strain))
    for k, e in enumerate(strain):
        q += 2.0 * g * (e - e_old)
        over = abs(q - b) - sy
        if over > 0:  # radial return of the 1D model: dp = over / (3G + H)
            dp = math.copysign(over / (3.0 * g + h), q - b)
            q -= 3.0 * g * dp
            b += h * dp
        out[k], e_old = q, e
    return out


# --------------------------------------------------------------------------- set-up


def specimen(radius: float, cells: tuple[int, int], material: Material):
    """The layer: (model, left grip, right grip, gauge) with the automata index arrays (M,).

    ``cells`` = (lattice cells across x, along y): the layer is 2r cells_x by sqrt(3) r cells_y
    [m]. The grips are the zigzag outer layers at x min / x max, the gauge the automata of the
    middle third in y that are not in a grip."""
    cx, cy = cells
    if cx < 4 or cy < 3 * cx:
        raise ValueError(f"cells must be (cells_x >= 4, cells_y >= 3 cells_x) for a gauge free "
                         f"of edge effects, got {cells}")
    model = block("hex", cells, radius, material)
    x = model.x0
    left = np.flatnonzero(x[:, 0] < x[:, 0].min() + 1.5 * radius)
    right = np.flatnonzero(x[:, 0] > x[:, 0].max() - 1.5 * radius)
    mid = 0.5 * (x[:, 1].min() + x[:, 1].max())
    span = np.ptp(x[:, 1])
    in_grip = np.zeros(model.n, bool)
    in_grip[left] = in_grip[right] = True
    gauge = np.flatnonzero((np.abs(x[:, 1] - mid) < span / 6) & ~in_grip)
    return model, left, right, gauge


def strain_cycles(amplitude: float, free_length: float, speed: float, cycles: int,
                  reversal: float = 0.1) -> tuple[list[list[float]], float, float]:
    """Velocity history of the grip for a triangle wave of strain (a table [[t, scale], ...]).

    The grip moves at +-``speed`` [m/s] between the displacements +-u_a, u_a = amplitude x
    free_length [m]. It starts from rest and every reversal turns the velocity linearly over
    2 ramp, ramp = ``reversal`` x u_a / speed [s] (a ramp of length l travels l/2 less than the
    full speed would). The peaks are at t_1 = u_a / v + ramp and then every
    D = 2 u_a / v + ramp; after ``cycles`` cycles (0 -> +u_a -> -u_a -> 0) the grip stops at
    zero displacement, slowing down over the last ramp.

    Returns (table, ramp [s], end time [s])."""
    if not (amplitude > 0 and free_length > 0 and speed > 0 and cycles >= 1
            and 0 < reversal < 0.5):
        raise ValueError("need amplitude, free_length, speed > 0, cycles >= 1 and "
                         f"0 < reversal < 0.5; got {amplitude}, {free_length}, {speed}, {cycles},"
                         f" {reversal}")
    u_a = amplitude * free_length
    ramp = reversal * u_a / speed
    first, half = u_a / speed + ramp, 2.0 * u_a / speed + ramp
    table = [[0.0, 0.0], [ramp, 1.0]]
    sign = 1.0
    for k in range(2 * cycles):  # the peaks +u_a, -u_a, ...
        t = first + k * half
        table += [[t - ramp, sign], [t + ramp, -sign]]
        sign = -sign
    end = first + (2 * cycles - 1) * half + u_a / speed + ramp
    table += [[end - ramp, 1.0], [end, 0.0]]
    return table, ramp, end


def cycle_bounds(rec: dict[str, np.ndarray], end: float, ramp: float) -> np.ndarray:
    """Start and end times [s] of the cycles (C + 1,): 0, the times where the grip displacement
    rises through zero (before the final stop, which starts at end - ramp), and the end."""
    t, u = rec["time"], rec["grip_disp_x"]
    k = np.flatnonzero((u[:-1] < 0) & (u[1:] >= 0) & (t[1:] < end - ramp))
    rise = t[k] - u[k] * (t[k + 1] - t[k]) / (u[k + 1] - u[k])
    return np.r_[0.0, rise, end]


def prepare_out(out: Path) -> Path:
    """An empty folder, or one holding a previous run of this example (replaced)."""
    from mca_fem.io.folders import prepare_example_out

    return prepare_example_out(out, "summary.json", PROGRAM)


# --------------------------------------------------------------------------- the run


COLUMNS = ("time", "eps_xx", "eps_yy", "sigma_xx", "sigma_yy", "sigma_zz", "sigma_xy",
           "grip_force_x", "grip_disp_x")


def run_cycles(radius: float, cells: tuple[int, int], speed: float, cycles: int, out: Path,
               amplitude_over_ey: float = 2.0, every: int = 20, frames: int = 24) -> dict:
    """Build the specimen, cycle it and record the gauge; returns the records and set-up."""
    from mca_fem.io.automata import AutomataSeries, automata_fields
    from mca_fem.io.energy import EnergyLog

    mat = TITANIUM
    model, left, right, gauge = specimen(radius, cells, mat)
    x0 = model.x0
    free = float(np.ptp(x0[:, 0])) - radius  # between the inner rows of the two grips
    table, ramp, end = strain_cycles(amplitude_over_ey * yield_strain(mat), free, speed, cycles)
    solver = MCASolver(model, checkpoint_dir=out)
    solver.add_bc(left, "fixed", name="left")
    solver.add_bc(right, "velocity", [speed, 0.0], history_function(table), name="right")
    # least-squares plane u = c0 + c1 (x - xm) + c2 (y - ym) over the gauge: row 1 is d/dx
    xg = x0[gauge] - x0[gauge].mean(axis=0)
    fit = np.linalg.pinv(np.column_stack([np.ones(gauge.size), xg]))
    rows: list[tuple[float, ...]] = []
    energy = EnergyLog(out / "energy.csv")
    series = AutomataSeries(out, "automata")
    frame_every = max(1, int(end / solver.dt) // (every * frames))

    def record(s: MCASolver) -> None:
        st = s.state
        grad = fit @ (st.x[gauge] - x0[gauge])  # (3, 2): constant, d/dx, d/dy of (ux, uy)
        sig = st.sig[gauge].mean(axis=0)  # xx, yy, xy, zz
        rows.append((st.t, grad[1, 0], grad[2, 1], sig[0], sig[1], sig[3], sig[2],
                     float(st.f[right, 0].sum()), float((st.x[right, 0] - x0[right, 0]).mean())))
        energy.record(s)
        if (len(rows) - 1) % frame_every == 0:
            pts, data = automata_fields(s)
            data.update(eps_p=st.eps_p.copy(), q=st.sig[:, 0] - st.sig[:, 1])
            series.write_arrays(pts, data, st.t)

    record(solver)
    wall0 = time.perf_counter()
    solver.run(end, check_every=every, on_check=record)
    wall = time.perf_counter() - wall0
    energy.write()
    return {"records": {c: np.array([r[k] for r in rows]) for k, c in enumerate(COLUMNS)},
            "solver": solver, "ramp": ramp, "end": end, "wall_s": wall, "gauge": gauge.size,
            "free_length": free, "table": table}


# --------------------------------------------------------------------------- figures


def zero_crossings(strain: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Strains [-] where q changes sign (linear interpolation between records)."""
    k = np.flatnonzero(np.sign(q[:-1]) * np.sign(q[1:]) < 0)
    return strain[k] - q[k] * (strain[k + 1] - strain[k]) / (q[k + 1] - q[k])


def loop_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance from a point of polyline ``a`` (R, 2) to polyline ``b`` (S, 2)."""
    p0, p1 = b[:-1], b[1:]
    seg = p1 - p0
    rel = a[:, None, :] - p0[None, :, :]
    s = np.clip((rel * seg).sum(-1) / np.maximum((seg * seg).sum(-1), 1e-300), 0.0, 1.0)
    d = np.linalg.norm(rel - s[..., None] * seg[None], axis=-1)
    return float(d.min(axis=1).max())


def loop_figures(rec: dict[str, np.ndarray], bounds: np.ndarray, t_last: float,
                 mat: Material = TITANIUM) -> dict:
    """Per cycle (``bounds``, from :func:`cycle_bounds`): strain range, measured and closed-form
    width, q extremes; the closure of cycles 2 and 3 and the largest departure from the
    closed-form 1D model [sigma_y].

    The closure is the largest gap between the loops of cycles 2 and 3 in the plane
    (eps_xx / e_y, q / sigma_y), in which the elastic branches have slope 1: it compares the
    curves, not the times, so the small elastic ringing of the gauge after a reversal does not
    count. It is measured from every record of cycle 3 up to ``t_last`` [s] (where the grip
    starts its final stop) to the polyline of cycle 2."""
    t, e = rec["time"], rec["eps_xx"]
    q = rec["sigma_xx"] - rec["sigma_yy"]
    ey, sy = yield_strain(mat), mat.yield_stress
    out = {"cycles": []}
    for c in range(bounds.size - 1):
        inside = (t >= bounds[c]) & (t <= bounds[c + 1])
        zeros = zero_crossings(e[inside], q[inside])
        de = float(np.ptp(e[inside]))
        entry = {"cycle": c + 1, "strain_range": de, "q_max_over_sy": float(q[inside].max() / sy),
                 "q_min_over_sy": float(q[inside].min() / sy),
                 "width_closed": closed_form_width(mat, de)}
        if zeros.size >= 2:  # the falling and the rising zero of q
            entry["width"] = float(zeros.max() - zeros.min())
            entry["width_ratio"] = entry["width"] / entry["width_closed"]
        out["cycles"].append(entry)
    if bounds.size >= 4:
        pts = np.column_stack([e / ey, q / sy])
        second = pts[(t >= bounds[1]) & (t <= bounds[2])]
        third = pts[(t >= bounds[2]) & (t <= min(bounds[3], t_last))]
        out["closure_over_sy"] = loop_gap(third, second)
    out["departure_from_closed_form_over_sy"] = float(np.abs(q - closed_form_q(mat, e)).max()
                                                      / sy)
    return out


def plot_loop(rec: dict[str, np.ndarray], bounds: np.ndarray, path: Path, title: str,
              mat: Material = TITANIUM) -> Path:
    """q / sigma_y against eps_xx / e_y per cycle, with the closed-form 1D model (dashed)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    ey, sy = yield_strain(mat), mat.yield_stress
    t, e = rec["time"], rec["eps_xx"]
    q = rec["sigma_xx"] - rec["sigma_yy"]
    fig, ax = plt.subplots(figsize=(7.0, 5.2), dpi=110)
    for c in range(bounds.size - 1):
        inside = (t >= bounds[c]) & (t <= bounds[c + 1])
        ax.plot(e[inside] / ey, q[inside] / sy, lw=2.2 - 0.5 * c, label=f"MCA gauge, cycle {c + 1}")
    ax.plot(e / ey, closed_form_q(mat, e) / sy, "k--", lw=1.0,
            label="closed form (1D bilinear kinematic, same strain)")
    ax.axhline(0, color="k", lw=0.5)
    ax.axvline(0, color="k", lw=0.5)
    ax.set_xlabel(r"gauge strain $\varepsilon_{xx}$ / $e_y$   ($e_y = \sigma_y/2G$ = "
                  f"{100 * ey:.3f} %)")
    ax.set_ylabel(r"$q = \sigma_{xx} - \sigma_{yy}$ / $\sigma_y$   ($\sigma_y$ = "
                  f"{sy / 1e6:.0f} MPa)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def write_loop_csv(rec: dict[str, np.ndarray], path: Path) -> None:
    lines = [",".join(COLUMNS)]
    lines += [",".join(repr(float(rec[c][k])) for c in COLUMNS) for k in range(rec["time"].size)]
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ci", action="store_true", help="small specimen, assert the figures")
    parser.add_argument("--out", type=Path, default=Path("results/examples/cyclic_titanium"))
    args = parser.parse_args()

    import numba

    numba.set_num_threads(1)  # a small scene: one thread is fastest on a shared machine
    out = prepare_out(args.out)
    radius, cells = (2.5e-4, (10, 70)) if args.ci else (1.25e-4, (20, 140))
    cycles, speed = 3, 2.0
    res = run_cycles(radius, cells, speed, cycles, out)
    rec, solver = res["records"], res["solver"]
    bounds = cycle_bounds(rec, res["end"], res["ramp"])
    if bounds.size != cycles + 1:
        raise SystemExit(f"cyclic_titanium: found {bounds.size - 1} cycles in the grip record, "
                         f"expected {cycles}")
    figs = loop_figures(rec, bounds, res["end"] - res["ramp"])
    book = solver.energies()
    residual = book["residual"] / book["boundary"]
    write_loop_csv(rec, out / "loop.csv")
    from mca_fem.io.energy import read_energy_csv
    from mca_fem.io.plots import plot_energy

    plot_energy(read_energy_csv(out / "energy.csv"), out / "energy.png",
                title="cyclic titanium layer: energy balance")
    widths = [c.get("width_ratio", float("nan")) for c in figs["cycles"]]
    plot_loop(rec, bounds, out / "loop.png",
              f"Ti-like layer in uniaxial strain, linear kinematic hardening ({solver.model.n} "
              f"automata)\nloop width / closed form = {widths[1]:.3f}, {widths[2]:.3f} (cycles "
              f"2, 3); cycles 2 and 3 {100 * figs['closure_over_sy']:.1f} % sigma_y apart")
    summary = {"program": PROGRAM, "automata": solver.model.n, "gauge_automata": res["gauge"],
               "radius_m": radius, "steps": solver.state.step, "dt_s": solver.dt,
               "wall_s": res["wall_s"], "grip_speed_m_per_s": speed,
               "yield_strain": yield_strain(TITANIUM), "max_abs_eps_yy": float(np.abs(
                   rec["eps_yy"]).max()), "energies_J_per_m": book,
               "residual_over_work": residual, **figs}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"{solver.model.n} automata, {solver.state.step} steps in {res['wall_s']:.1f} s; loop "
          f"width / closed form: " + ", ".join(f"{w:.4f}" for w in widths)
          + f" (cycles 1-3); closure of cycles 2 and 3: {100 * figs['closure_over_sy']:.2f} % "
          f"sigma_y; energy residual {100 * residual:+.3f} % of the work; outputs in {out}")
    if args.ci:
        bad = [f"cycle {k + 1}: width ratio {w:.4f} not in 1 ± {WIDTH_BAND}"
               for k, w in enumerate(widths[1:], start=1) if not abs(w - 1) <= WIDTH_BAND]
        if not figs["closure_over_sy"] <= CLOSURE_TOL:
            bad.append(f"closure {figs['closure_over_sy']:.4f} sigma_y > {CLOSURE_TOL}")
        if not abs(residual) <= RESIDUAL_TOL:
            bad.append(f"energy residual {residual:.2e} of the work > {RESIDUAL_TOL}")
        if bad:
            raise SystemExit("cyclic_titanium: " + "; ".join(bad))


if __name__ == "__main__":
    main()
