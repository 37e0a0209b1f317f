"""The Kalthoff–Winkler problem of ``mca-fem bench chart``: the crack angle of the edge-notched
plate impact, run all-MCA and coupled, averaged over lattice orientations.

**Scene** (:func:`scene`): the half plate of ``examples/kalthoff_winkler.py`` (100 x 100 mm,
notch on y = 25 mm from x = 0 to 50 mm, 1.4 row spacings wide; maraging steel with the strain
criterion calibrated to G_c = 2.2e4 J/m² at every automaton size; the edge 'impact' (x = 0,
y < 25 mm) driven at 16.5 m/s along x, ramped over 1 µs; 90 µs), run through
:func:`mca_fem.run.run` in mode ``mca`` (all automata) or ``coupled``: automata in a box zone
around the notch tip and the crack path (:data:`ZONES`, 20 and 30 % of the plate) and in a
handshake layer around it (:func:`scene`: ``LAYER`` wide, at least 2.1 d, FE size d; the
chart's runs: :func:`chart_layout`, FE size 1.5 d and a 2.1 d layer), P1 elements elsewhere,
graded from the layer's size to ``H_FAR``. The layer's automata are unbreakable (the scenes'
default).

One difference from the example: the symmetry line y = 0 is a **free edge** here, in both
modes. The example puts a rigid frictionless wall there (it stands in for the mirror plane
while the plate presses on it); in a coupled scene that edge belongs to the continuum, which
has no roller support (a scene's supports prescribe every component), so neither mode gets one
and both solve the same problem. Measured effect on the all-MCA angle: see docs/benchmarks.md.

**Lattice orientation.** A regular lattice cleaves along its rows, so the angle of one run says
more about the lattice than about the model (the example measures 45–90° over orientations).
Each configuration therefore runs the plate turned by −θ for each θ of ``rotations``
(:func:`mca_fem.meshes.scenes.kalthoff_winkler_turned`: the lattice stays on the global axes,
so it is turned by +θ against the plate, as in the example) and reports the mean angle and its
spread (standard deviation).

**Angle** (the example's measure, :func:`mca_fem.crack.crack_report` with the example's
distances): per orientation, the straight line fitted to the path of the crack from the notch
tip (the broken pairs of the initial packing) within 16 mm of the tip, its angle to the notch
line [deg, positive towards the far edge]. Reference (experiment): about 70°, simulations
58–70°, the band 60–75° (shared/design/validation.md).
"""

from __future__ import annotations

import math
import time
import warnings
from pathlib import Path

import numpy as np

from mca_fem.materials import Material

#: zone boxes (x0, y0, x1, y1) [m] in the plate's frame, by name: 20 % and 30 % of the plate
ZONES = {"20%": (0.042, 0.02, 0.082, 0.07), "30%": (0.040, 0.015, 0.090, 0.075)}
LAYER = 4e-3  # handshake-layer width [m] (at least 2.1 automaton diameters)
H_FAR = 5e-3  # FE size away from the layer [m] (coupled)
H_MCA = 2e-3  # mesh size of the all-MCA plate [m] (it only bounds the automata)
EXPERIMENT_DEG = 70.0  # Kalthoff-Winkler, brittle mode (validation.md)
# the example's problem and measure (examples/kalthoff_winkler.py, validation.md)
TIP = (0.05, 0.025)  # notch tip [m], plate frame
IMPACT_SPEED, RAMP, END_TIME = 16.5, 1e-6, 90e-6  # [m/s], [s], [s]
G_C, C_HEX = 2.2e4, 0.93  # fracture energy [J/m^2], G_c rule constant of the hex packing [-]
ANGLE_FIT, START_RADII = 16e-3, 4.0  # angle fit range [m]; notch crack start [radii]


def steel(radius: float) -> Material:
    """Maraging steel (E = 190 GPa, ν = 0.3, ρ = 8000 kg/m³) with the strain criterion
    ε_c = C_hex √(G_c / (E r)) (docs/theory-mca.md) at automaton radius ``radius`` [m]: one
    fracture energy at every size, as in ``examples/kalthoff_winkler.py``."""
    from mca_fem.mca.response import Fracture

    e = 190e9
    return Material(E=e, nu=0.3, rho=8000.0, name="maraging steel",
                    strength=Fracture("strain", eps_crit=C_HEX * math.sqrt(G_C / (e * radius))))


def _turn(theta_deg: float) -> np.ndarray:
    """The 2x2 rotation matrix by ``theta_deg`` [deg] (counter-clockwise)."""
    c, s = math.cos(math.radians(theta_deg)), math.sin(math.radians(theta_deg))
    return np.array([[c, -s], [s, c]])


def layer_width(radius: float) -> float:
    """The handshake-layer width [m] at automaton radius ``radius`` [m]: ``LAYER``, at least
    2.1 automaton diameters (the coupled mode refuses less than 2). :func:`scene`'s default;
    the chart's runs (:func:`run_config`) take :func:`chart_layout` instead."""
    return max(LAYER, 4.2 * radius)


#: FE size over the automaton diameter in zone and layer of the chart's coupled runs
CHART_H_OVER_D = 1.5


def chart_layout(radius: float, layer_d: float = 2.1) -> dict:
    """The chart's coupled layout at automaton radius ``radius`` [m] (issue #17): FE size
    ``CHART_H_OVER_D`` d in zone and layer and a layer of ``layer_d`` d, at least one element
    (the plate: ``layer_d`` = 2.1, the thinnest the coupled mode takes with a margin, 2.1 mm
    at r = 0.5 mm; the elastic bar: 3 d, below which its coarse mesh has a sliver). At h = d
    the FE step of the plate's layer elements (1.10e-7 s at r = 0.5 mm, 1.85e-7 s at 1 mm) is
    below the automata's (1.17e-7, 2.34e-7 s); at 1.5 d the automata step at their own limit,
    as all-MCA. Returns :func:`scene`'s keywords ``h_over_d`` and ``layer`` [m]."""
    d = 2.0 * radius
    return {"h_over_d": CHART_H_OVER_D, "layer": max(layer_d * d, CHART_H_OVER_D * d)}


def scene(radius: float, rotation_deg: float = 0.0, zone: tuple | None = None,
          h_over_d: float = 1.0, layer: float | None = None):
    """The KW half plate at automaton radius ``radius`` [m], turned by −``rotation_deg`` [deg]
    (the lattice by +θ against the plate); with ``zone`` (x0, y0, x1, y1) [m] (plate frame)
    the coupled layout, FE size ``h_over_d`` automaton diameters in the layer."""
    from mca_fem.meshes.scenes import kalthoff_winkler_turned
    from mca_fem.scene import MCASettings, Output, Scene, Support

    mat = steel(radius)
    notch = 1.4 * math.sqrt(3.0) * radius
    if zone is None:
        geometry = kalthoff_winkler_turned(-rotation_deg, H_MCA, h_zone=None, notch_width=notch,
                                           zone=None, layer=0.0)
        materials = {"domain": mat}
    else:
        geometry = kalthoff_winkler_turned(-rotation_deg, H_FAR, h_zone=2 * radius * h_over_d,
                                           notch_width=notch, zone=tuple(zone),
                                           layer=layer_width(radius) if layer is None else layer)
        materials = {"mca_zone": mat, "handshake": mat, "domain": mat.with_(strength=None)}
    v = _turn(-rotation_deg) @ np.array([IMPACT_SPEED, 0.0])
    return Scene(geometry, materials,
                 MCASettings(radius=radius, zone=None if zone is None else "mca_zone"),
                 end_time=END_TIME,
                 supports=[Support("impact", "velocity", v.tolist(), [[0.0, 0.0], [RAMP, 1.0]])],
                 output=Output(frames=1, energy_every=50, progress=False),
                 name="Kalthoff-Winkler half plate")


def crack_angle(solver, radius: float, rotation_deg: float) -> dict:
    """The crack figures of a finished run, measured as the example does
    (:func:`mca_fem.crack.crack_report` from the notch tip along the notch line, both turned
    with the plate; the angle fitted within ``ANGLE_FIT`` of the tip, untimed): ``angle_deg``
    (NaN without a crack), ``broken_pairs``, ``angle_fit_points``, ``from_notch``."""
    from mca_fem.crack import bond_linked, crack_report

    model = solver.model
    turn = _turn(-rotation_deg)
    rep = crack_report(model.x0, model.bonds, ~bond_linked(model, solver.state), radius,
                       turn @ np.asarray(TIP), turn @ np.array([1.0, 0.0]),
                       fit_radii=ANGLE_FIT / radius, start_radii=START_RADII)
    crack = rep["notch_crack"] or rep["main"] or {}
    angle = crack.get("angle_deg")
    return {"angle_deg": math.nan if angle is None else float(angle),
            "broken_pairs": int(rep["broken_pairs"]),
            "angle_fit_points": int(crack.get("angle_fit_points", 0)),
            "from_notch": bool(crack.get("from_notch", False))}


def run_orientation(radius: float, rotation_deg: float, zone: tuple | None, out: Path,
                    **kw) -> dict:
    """One plate (mode ``coupled`` with a ``zone``, else ``mca``) into the folder ``out``: the
    run's cost [s] from its summary (``wall_s``: set-up incl. meshing, and stepping), the
    process CPU time of the whole call (``cpu_s``, outputs included: steadier on a shared
    machine) and its angle.
    ``kw``: more arguments of :func:`scene` (``h_over_d``)."""
    from mca_fem.runner.api import run

    mode = "mca" if zone is None else "coupled"
    t0, c0 = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # LayerCrackWarning, scene.toml notes
        res = run(scene(radius, rotation_deg, zone, **kw), mode, out, progress=False)
    cpu = time.process_time() - c0
    s = res.summary
    solver = res.solver if mode == "mca" else res.solver.mca
    return {"rotation_deg": rotation_deg, "status": s["status"], "setup_s": float(s["setup_s"]),
            "wall_s": float(s["setup_s"] + s["wall_s"]), "total_s": time.perf_counter() - t0,
            "cpu_s": cpu,
            "automata": int(s["automata"]), "dofs": int(s.get("dofs", 0) or 0),
            "steps": int(s["steps"]), "energy_residual": float(s["residual_over_input"]),
            "layer_broken_pairs": int(s.get("layer_broken_pairs", 0) or 0),
            **crack_angle(solver, radius, rotation_deg)}


def run_config(radius: float, zone: tuple | None, rotations, tmp: Path) -> dict:
    """All orientations of one configuration (coupled: :func:`chart_layout`); the summed cost,
    the mean angle and its spread over the orientations with an angle (NaN when none has
    one)."""
    runs = []
    kw = {} if zone is None else chart_layout(radius)
    for rot in rotations:
        runs.append(run_orientation(radius, rot, zone, tmp / f"kw{len(list(tmp.iterdir()))}",
                                    **kw))
    angles = np.array([r["angle_deg"] for r in runs])
    ok = angles[np.isfinite(angles)]
    return {"runs": runs, "angle_deg": float(ok.mean()) if ok.size else math.nan,
            "angle_spread_deg": float(ok.std()) if ok.size else math.nan,
            "angles_measured": int(ok.size),
            "wall_s": sum(r["wall_s"] for r in runs), "setup_s": sum(r["setup_s"] for r in runs),
            "cpu_s": sum(r["cpu_s"] for r in runs),
            "automata": round(float(np.mean([r["automata"] for r in runs]))),
            "dofs": round(float(np.mean([r["dofs"] for r in runs]))),
            "steps": round(float(np.mean([r["steps"] for r in runs]))),
            "energy_residual": max((r["energy_residual"] for r in runs), key=abs),
            "layer_broken_pairs": max(r["layer_broken_pairs"] for r in runs),
            "status": "completed" if all(r["status"] == "completed" for r in runs) else
            next(r["status"] for r in runs if r["status"] != "completed")}
