"""The 3D block of ``mca-fem bench coupling`` (issue #17): a steel sphere on a glass block,
coupled, against its two regions stepping alone.

The scene (:func:`sphere_block`): a glass block Lx × Ly × Lz (y up) held on its bottom face,
the MCA zone a box under the middle of its top face with the handshake layer around it (the
``box`` builder), FCC automata of radius r, tetrahedra of ``h_zone`` in zone and layer graded
to ``h`` away; a steel sphere above the impact point (its automata are part of the MCA
region). Full size (the issue's block): 30 × 12 × 30 mm, zone 10 × 5 × 10 mm, r = 0.3 mm,
sphere R = 2.2 mm at 30 m/s; ``--quick``: 12 × 6 × 12 mm, zone 4 × 2 × 4 mm, r = 0.25 mm,
R = 1 mm. The sphere starts 3 r above the block, so the timed steps have no contact.

Figures (:func:`measure_block`): the coupled step (:class:`mca_fem.coupling.MultiRateSolver`
at k = 1, as built by :func:`mca_fem.coupled_run.build_coupled`), the FE step alone (the same
FE region without the coupling) and the MCA step alone (the same automata at rest, contact
search on as in the coupled region; the model without the coupling weights), at the
coupled step's Δt, one thread. The three loops run in turn in ``blocks`` blocks of ``steps`` steps
(one block's loops see the same load of the shared machine); each figure is the median over
the blocks, ``ratio`` = the median of the blocks' coupled / (FE + MCA); ``ratio_vs_alternated``:
against both regions alone stepped in turn in one loop (``alternated_step_s``: what the two
regions cost when they share the caches, before any coupling work). The FE region alone has
the scene's supports and energy book, as the coupled run's. Each loop is timed by
the process's CPU time (one thread: the time the step computed; on a machine loaded by other
jobs the wall time also counts the waits for a core, which fall unevenly on the three loops)
and by the wall clock (``wall``). Target (issue #17): ratio ≤ 1.15. Also the layer's share of
the automata, its constraint rows, the factor's kind and entries and the set-up time.
"""

from __future__ import annotations

import time

import numpy as np

#: the issue's block and the --quick one: (Lx, Ly, Lz, zone_w, zone_h, r, R, h)
SIZES = {"full": (0.030, 0.012, 0.030, 0.010, 0.005, 3e-4, 2.2e-3, 3e-3),
         "quick": (0.012, 0.006, 0.012, 0.004, 0.002, 2.5e-4, 1e-3, 1.5e-3)}


def sphere_block(size: str = "full", layer_d: float = 2.5, h_over_d: float = 2.0,
                 speed: float = 30.0, gap: float = 3.0):
    """The sphere-on-block scene (module docstring) with a layer ``layer_d`` automaton
    diameters wide, FE size ``h_over_d`` × d in zone and layer, the sphere ``gap`` automaton
    radii above the block at ``speed`` [m/s]."""
    from mca_fem.scene import MCASettings, MeshBuilder, Output, Projectile, Scene, Support
    from mca_fem.scene import glass, steel

    if size not in SIZES:
        raise ValueError(f"size must be one of {sorted(SIZES)}, got {size!r}")
    if not (layer_d > 0 and h_over_d > 0):
        raise ValueError(f"layer_d and h_over_d must be > 0, got {layer_d!r}, {h_over_d!r}")
    Lx, Ly, Lz, zw, zh, r, R, h = SIZES[size]
    cx, cz = 0.5 * Lx, 0.5 * Lz
    geo = MeshBuilder("box", {"Lx": Lx, "Ly": Ly, "Lz": Lz, "h": h,
                              "zone": [cx - zw / 2, Ly - zh, cz - zw / 2, cx + zw / 2, Ly,
                                       cz + zw / 2],
                              "layer": layer_d * 2 * r, "h_zone": h_over_d * 2 * r})
    mat = glass(3e-3)
    ball = Projectile([cx, Ly + R + gap * r, cz], R, [0.0, -speed, 0.0], steel(), "ball")
    return Scene(geo, {"mca_zone": mat, "handshake": mat, "domain": mat},
                 MCASettings(radius=r, zone="mca_zone", packing="fcc"), end_time=5e-6,
                 supports=[Support("bottom")], projectiles=[ball],
                 output=Output(frames=2, energy_every=50), name="sphere on a glass block")


def measure_block(size: str = "full", layer_d: float = 2.5, h_over_d: float = 2.0,
                  steps: int = 5, blocks: int = 10) -> dict:
    """The 3D block's figures (module docstring): seconds per step of the coupled scene and of
    its regions alone, their ratio, the layer's share of the automata and the set-up [s]."""
    import tempfile
    import warnings
    from dataclasses import replace
    from pathlib import Path

    import dolfinx_solver  # noqa: F401  (before dolfinx)
    import numba

    from mca_fem.coupled_run import build_coupled
    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.fem.geometry import load
    from mca_fem.mca.solver import MCASolver
    from mca_fem.runner.fem_setup import fem_records

    numba.set_num_threads(1)
    sc = sphere_block(size, layer_d, h_over_d)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cs = build_coupled(sc, load(sc.geometry), Path(tempfile.mkdtemp(prefix="bench3d-")))
    setup = time.perf_counter() - t0
    cp = cs.coupler
    co, con = cp.coupled, cp.constraint
    # the FE region alone as the coupled run builds it: its supports (the block's bottom face)
    # and energy book, without the layer's weights
    geo_fe = cs.geo_fe
    faces = {n for n, (d, _) in geo_fe.groups.items() if d == geo_fe.dim - 1}
    fe_alone = ExplicitSolver(ElasticModel.create(geo_fe, co.fe.model.material),
                              [b for b in fem_records(sc) if b.group in faces],
                              safety=sc.mca.safety, internal_force=sc.fem.internal_force)
    fe_alone.dt = cp.dt
    fe_alone.book_half_step = co.fe.book_half_step
    # the automata alone without the coupling weights: the coupled model carries the layer's
    # mass weights (floored to 1e-3 at its FE-side edge), which without the constraint and
    # with unit pair weights step unstably (NaN after ~60 steps at h = d, slower before)
    mca_alone = MCASolver(replace(co.mca.model, wi=None, wm=None), dt=co.mca.dt,
                          dt_crit=co.mca.dt_crit, contacts=True, allow_unsafe=True)
    def alternated(n: int) -> None:  # both regions in one loop, no coupling
        for _ in range(n):
            fe_alone.step(1)
            mca_alone.step(1)

    loops = (cp.step, fe_alone.step, mca_alone.step, alternated)
    for loop in loops:
        loop(2)  # warm
    t, wall = np.empty((blocks, 4)), np.empty((blocks, 4))
    for b in range(blocks):
        for i, loop in enumerate(loops):
            t1, w1 = time.process_time(), time.perf_counter()
            loop(steps)
            t[b, i] = (time.process_time() - t1) / steps
            wall[b, i] = (time.perf_counter() - w1) / steps
    n = co.mca.model.n
    return {"wall": {"coupled_step_s": float(np.median(wall[:, 0])),
                     "fe_step_s": float(np.median(wall[:, 1])),
                     "mca_step_s": float(np.median(wall[:, 2])),
                     "ratio": float(np.median(wall[:, 0] / (wall[:, 1] + wall[:, 2])))},
            "size": size, "layer_d": layer_d, "h_over_d": h_over_d, "subcycles": cp.k,
            "coupled_step_s": float(np.median(t[:, 0])), "fe_step_s": float(np.median(t[:, 1])),
            "mca_step_s": float(np.median(t[:, 2])),
            "ratio": float(np.median(t[:, 0] / (t[:, 1] + t[:, 2]))),
            "alternated_step_s": float(np.median(t[:, 3])),
            "ratio_vs_alternated": float(np.median(t[:, 0] / t[:, 3])),
            "n_automata": int(n), "n_body": int(cs.n_body), "layer_automata": int(con.L),
            "layer_fraction": con.L / cs.n_body, "layer_rows": int(con.n_rows),
            "ndofs": int(co.fe.state.u.x.array.size), "factor": con.factor.kind,
            "factor_entries": int(con.factor.nnz), "setup_s": setup, "dt_s": cp.dt}


def report(r: dict) -> str:
    """Two lines of text for :func:`measure_block`'s figures."""
    return (f"3D block ({r['size']}, layer {r['layer_d']:g} d, h {r['h_over_d']:g} d): "
            f"{r['n_automata']} automata, {r['layer_automata']} in the layer "
            f"({100 * r['layer_fraction']:.0f} % of the body's), {r['layer_rows']} rows, "
            f"{r['ndofs']} FE dofs, factor {r['factor']} {r['factor_entries']} entries, "
            f"set-up {r['setup_s']:.1f} s\n"
            f"  coupled step {1e3 * r['coupled_step_s']:.2f} ms; FE alone "
            f"{1e3 * r['fe_step_s']:.2f} ms + MCA alone {1e3 * r['mca_step_s']:.2f} ms: "
            f"ratio {r['ratio']:.2f} (target <= 1.15; CPU time; wall clock "
            f"{r['wall']['ratio']:.2f}); against both alternated in one loop "
            f"({1e3 * r['alternated_step_s']:.2f} ms): {r['ratio_vs_alternated']:.2f}")
