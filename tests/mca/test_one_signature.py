"""Each big Numba kernel is called with one set of argument types (one compiled signature, one
cold compile per process): a 3D elastic state (``gpl`` not held) and a yielding one (``gpl``
(S, 3) Fortran order) give the 3D kernels the same types, and 2D plain and fitted mean-strain
weights give the 2D kernels the same ``x0`` (read-only). Structural: the types the solver passes
are recorded on the kernels' calls (each bar is pulled apart: side pass, forces, breaks and the
forces after them all run); the bits are checked by test_slot_layout and the reference tests."""

from dataclasses import replace

import numba
import numpy as np
import pytest

from mca_fem.bench.lattice import excite
from mca_fem.materials import Material
from mca_fem.mca import kernels2d, kernels3d, local_forces
from mca_fem.mca import solver as solver_module
from mca_fem.mca.response import Fracture
from mca_fem.mca.scenes import block
from mca_fem.mca.solver import MCASolver

KERNELS = {
    kernels3d: ("update_sides", "pair_forces", "forces_step", "apply_breaks", "forces_rows"),
    kernels2d: ("update_sides", "mean_strain", "strain_pass", "pair_forces", "forces_step",
                "apply_breaks", "sides_forces"),
    local_forces: ("forces_rows_2d",),
}
E = 100e9


def _pulled_bar(kind: str, cells: tuple, yielding: bool, fitted: bool = False) -> MCASolver:
    """A bar of ``cells`` pulled apart at 200 m/s: it breaks and its fragments touch."""
    plastic = {"yield_stress": 5e7, "hardening": 0.05 * E} if yielding else {}
    mat = Material(E=E, nu=0.3, rho=5000.0, strength=Fracture("strain", eps_crit=1.2e-3),
                   friction=0.3, **plastic)
    model = block(kind, cells, 1e-3, mat)
    if fitted:
        model = replace(model, surface_strain="fitted")
    s = MCASolver(model)
    excite(s, seed=4)
    x = s.model.x0[:, 0]
    lo, hi = x <= x.min() + 1e-4, x >= x.max() - 1e-4
    s.add_bc(lo, "fixed", spin="free")
    vel = np.zeros(model.dim)
    vel[0] = 200.0
    s.add_bc(hi, "velocity", vel, history=lambda t: min(1.0, t / 1e-5))
    return s


def _record(monkeypatch) -> tuple[dict, dict]:
    """Wrap the kernels: each call books its argument types and a count under (module, name)."""
    seen: dict = {}
    calls: dict = {}
    for mod, names in KERNELS.items():
        for name in names:
            kernel = getattr(mod, name)

            def wrapped(*args, _k=kernel, _key=(mod.__name__, name)):
                seen.setdefault(_key, set()).add(tuple(numba.typeof(a) for a in args))
                calls[_key] = calls.get(_key, 0) + 1
                return _k(*args)

            monkeypatch.setattr(mod, name, wrapped)
    return seen, calls


@pytest.mark.parametrize("dim", [3, 2])
def test_elastic_and_yielding_states_give_the_kernels_one_signature(monkeypatch, dim):
    seen, calls = _record(monkeypatch)
    if dim == 3:
        runs = [_pulled_bar("fcc", (6, 3, 3), False), _pulled_bar("fcc", (6, 3, 3), True)]
        assert runs[0].state.gpl.shape[0] == 0 and runs[1].state.gpl.shape[0] > 0
    else:
        runs = [_pulled_bar("hex", (12, 6), True), _pulled_bar("hex", (12, 6), True, True)]
    per_run = []
    for s in runs:
        before = dict(calls)
        for _ in range(8):
            s.step(25)
        assert np.sum(s.state.st == 2) > 0  # broken, fragments in contact: every pass ran
        per_run.append({k for k, c in calls.items() if c > before.get(k, 0)})
    mod = kernels3d if dim == 3 else kernels2d
    for name in ("update_sides", "apply_breaks"):  # both runs met the kernels of both paths
        assert all((mod.__name__, name) in keys for keys in per_run), name
    for key, types in seen.items():
        assert len(types) == 1, (key, types)
    if dim == 3:  # the not-held gpl's stand-in: never written
        for a in solver_module._NO_GPL_3D:
            assert a.flags.f_contiguous and not a.flags.c_contiguous and not a.any()
            assert numba.typeof(a) == numba.typeof(runs[1].state.gpl)
