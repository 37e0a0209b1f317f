"""Where the main job's interface band comes from (issue 14): record a run, then attribute the
band's damaged sites of a coupled run against an all-MCA run of the same plate.

    cd /work/main && NUMBA_CACHE_DIR=.numba-cache .venv/bin/python \\
        scripts/interface_band_attribution.py record coupled 1.0 /tmp/x-c.npz
    ... record mca 1.0 /tmp/x-m.npz
    ... attribute /tmp/x-c.npz /tmp/x-m.npz [--box x0,x1,y0,y1 (mm)]

``record MODE FACTOR OUT``: the main job (:func:`mca_fem.demo.impact_scene`, one thread) with
the disc's speed multiplied by FACTOR; at every energy record it keeps each lattice site's
first damage time, the growth events' times (coupled) and, every 0.25 µs at most, the sites
of a window around the first zone's bottom edge (x0, y0 [m], v (2,) [m/s], σ_m, σ_eq [Pa],
ebar, damage) with the zone's inner edge at that time.

``attribute C M``: the band (damaged automata within 2 d of the first zone's edge) split into
coupled-only, both and all-MCA-only sites (sites matched within r / 2), each listed with its
position and first damage time; with ``--box`` the mean field of the box's sites in both runs
against time (the same sites at the nearest records).

docs/coupling.md, "The interface measure's own spread".
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

WINDOW = (0.025, 0.055, 0.019, 0.031)  # the recorded sites' box x0, x1, y0, y1 [m]
SNAP_EVERY = 0.25e-6  # [s]


def record(mode: str, factor: float, out: str) -> None:
    """Run the main job in ``mode`` with the disc speed x ``factor``; save the records."""
    import numba

    from mca_fem.bench.adaptive_compare import with_speed_factor
    from mca_fem.demo import impact_scene
    from mca_fem.runner.api import run

    numba.set_num_threads(1)
    scene = with_speed_factor(impact_scene(False), factor)
    first: dict[tuple[int, int], float] = {}
    snaps, snap_t, zones, events = [], [], [], []
    state = {"next": 0.0, "conv": 0}

    def on_record(region) -> None:
        s = region.mca if mode == "coupled" else region
        nb = region.n_body if mode == "coupled" else s.model.n
        t = float(s.state.t)
        if mode == "coupled" and region.conversions != state["conv"]:
            state["conv"] = region.conversions
            events.append(t)
        x0 = np.asarray(s.model.x0)[:nb]
        d = s.damage()[:nb]
        hit = np.flatnonzero(d > 0)
        keys = np.round(x0[hit] / 1e-6).astype(np.int64)
        for k in map(tuple, keys):
            first.setdefault(k, t)
        if t < state["next"]:
            return
        state["next"] = t + SNAP_EVERY
        m = ((x0[:, 0] > WINDOW[0]) & (x0[:, 0] < WINDOW[1]) & (x0[:, 1] > WINDOW[2])
             & (x0[:, 1] < WINDOW[3]))
        st = s.state
        snap_t.append(t)
        snaps.append(np.column_stack([x0[m], st.v[:nb][m], st.sig_m[:nb][m],
                                      st.sig_eq[:nb][m], st.ebar[:nb][m], d[m]]))
        zones.append(np.asarray(region.zone.inner) if mode == "coupled"
                     else np.zeros((0, 2, 2)))

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="interface-band-") as tmp, \
            warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(scene, mode, Path(tmp) / mode, progress=False, on_record=on_record)
    wall = time.perf_counter() - t0
    if mode == "coupled":
        s, nb, outline = res.solver.mca, res.solver.n_body, res.solver.zone_outline_initial
    else:
        s = res.solver
        nb, outline = s.model.n, np.zeros((0, 2, 2))
    name = next(iter(res.summary["projectiles"]))
    keys = np.array(list(first), dtype=np.int64).reshape(-1, 2)
    np.savez_compressed(out, x0=np.asarray(s.model.x0), dmg=s.damage(), n_body=nb,
                        outline=outline, first_keys=keys, first_t=np.array(list(first.values())),
                        ev_t=np.array(events), snap_t=np.array(snap_t),
                        snaps=np.array(snaps, dtype=object), zones=np.array(zones, dtype=object),
                        broken=res.summary["broken_pairs"], crack=res.summary["crack_surface"],
                        vres=res.summary["projectiles"][name]["residual_velocity"][1],
                        wall=wall, status=res.status)
    print(f"{mode} x {factor!r}: {res.status}, broken pairs {res.summary['broken_pairs']}, "
          f"wall {wall:.1f} s -> {out}")


def _first_times(z, x: np.ndarray) -> np.ndarray:
    times = {tuple(k): t for k, t in zip(z["first_keys"], z["first_t"])}
    return np.array([times.get(tuple(k), np.nan) for k in np.round(x / 1e-6).astype(np.int64)])


def _field(zc, zm, box, radius: float) -> None:
    from scipy.spatial import cKDTree

    print(" t [us]  sites  sig_m coupled / all-MCA [MPa] (rms diff)  sig_eq  |v| [m/s]  damaged")
    for k, t in enumerate(zc["snap_t"]):
        j = int(np.argmin(np.abs(zm["snap_t"] - t)))
        a, b = (np.asarray(z["snaps"][i], float) for z, i in ((zc, k), (zm, j)))
        inside = lambda s: ((s[:, 0] > box[0]) & (s[:, 0] < box[1]) & (s[:, 1] > box[2])  # noqa
                            & (s[:, 1] < box[3]))
        a, b = a[inside(a)], b[inside(b)]
        if a.shape[0] == 0 or b.shape[0] == 0:
            continue
        dist, idx = cKDTree(b[:, :2]).query(a[:, :2])
        ok = dist < 0.5 * radius
        a, b = a[ok], b[idx[ok]]
        rms = float(np.sqrt(np.mean((a[:, 4] - b[:, 4]) ** 2))) / 1e6
        va, vb = (np.linalg.norm(s[:, 2:4], axis=1).mean() for s in (a, b))
        print(f"{1e6 * t:7.2f} {ok.sum():5d}  {a[:, 4].mean() / 1e6:8.2f} "
              f"{b[:, 4].mean() / 1e6:8.2f} ({rms:6.2f})  {a[:, 5].mean() / 1e6:7.2f} "
              f"{b[:, 5].mean() / 1e6:7.2f}  {va:6.3f} {vb:6.3f}  {(a[:, 7] > 0).sum():4d} "
              f"{(b[:, 7] > 0).sum():4d}")


def attribute(coupled: str, allmca: str, box: str | None, radius: float = 1.5e-4) -> None:
    """Print the band's attribution (module docstring)."""
    from scipy.spatial import cKDTree

    from mca_fem.coupling.zones import distance_to_facets

    zc, zm = np.load(coupled, allow_pickle=True), np.load(allmca, allow_pickle=True)
    nb = int(zc["n_body"])
    xc, hc = zc["x0"][:nb], zc["dmg"][:nb] > 0
    nbm = zm["x0"].shape[0] - (zc["x0"].shape[0] - nb)  # the same disc automata last
    xm, hm = zm["x0"][:nbm], zm["dmg"][:nbm] > 0
    edge = zc["outline"]
    bc = np.flatnonzero(hc & (distance_to_facets(xc, edge) < 4 * radius))
    bm = np.flatnonzero(hm & (distance_to_facets(xm, edge) < 4 * radius))
    dist, j = cKDTree(xm).query(xc[bc])
    both_c = (dist < 0.5 * radius) & hm[j]
    dist, i = cKDTree(xc).query(xm[bm])
    both_m = (dist < 0.5 * radius) & hc[i]
    print(f"band: coupled {bc.size}, all-MCA {bm.size} (ratio {bc.size / max(bm.size, 1):.3f}); "
          f"coupled only {int((~both_c).sum())}, both {int(both_c.sum())}, all-MCA only "
          f"{int((~both_m).sum())}; growth events at "
          + ", ".join(f"{1e6 * t:.2f}" for t in zc["ev_t"]) + " us")
    for label, x, t in (("coupled only", xc[bc][~both_c], _first_times(zc, xc[bc][~both_c])),
                        ("all-MCA only", xm[bm][~both_m], _first_times(zm, xm[bm][~both_m]))):
        print(f"{label}: x [mm], y [mm], first damaged [us]")
        for k in np.argsort(t):
            print(f"  {1e3 * x[k, 0]:7.2f} {1e3 * x[k, 1]:7.2f} {1e6 * t[k]:7.2f}")
    if box:
        _field(zc, zm, [1e-3 * float(v) for v in box.split(",")], radius)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="what", required=True)
    r = sub.add_parser("record")
    r.add_argument("mode", choices=("coupled", "mca"))
    r.add_argument("factor", type=float)
    r.add_argument("out")
    a = sub.add_parser("attribute")
    a.add_argument("coupled")
    a.add_argument("allmca")
    a.add_argument("--box", default=None, help="x0,x1,y0,y1 [mm]: the mean field there")
    args = p.parse_args(argv)
    if args.what == "record":
        record(args.mode, args.factor, args.out)
    else:
        attribute(args.coupled, args.allmca, args.box)
    return 0


if __name__ == "__main__":
    sys.exit(main())
