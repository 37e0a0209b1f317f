"""Output: field time series ParaView opens (VTX/ADIOS2 ``.bp`` or XDMF), and checkpoints.

Fields: displacement u [m], velocity v [m/s] (Lagrange) and von Mises stress [Pa] (DG(p-1)).
VTX writes the Lagrange fields to ``<stem>.bp`` and the stress to ``<stem>_stress.bp``;
XDMF writes all to ``<stem>.xdmf`` (+ ``.h5``; P1 models only).

Checkpoints are one ``.npz`` per rank with the local arrays (ghosts included) of the state and
the energy accounts; restarting on the same number of ranks and the same mesh continues the run
bit for bit (the forces are recomputed from the restored state by the same operations).
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np

from .explicit import Energies, ExplicitSolver


class FieldWriter:
    """Time series of u, v and von Mises stress; use as a context manager.

    Args:
        solver: the :class:`ExplicitSolver` whose state is written (or any object with
            ``model`` and ``state``).
        path: output stem, e.g. ``results/run/fields`` (suffix ignored).
        kind: 'vtx' (ADIOS2, default) or 'xdmf'.
    """

    def __init__(self, solver, path: str | Path, kind: str = "vtx"):
        import dolfinx.fem as fem
        import dolfinx.io as dio

        if kind not in ("vtx", "xdmf"):
            raise ValueError(f"kind must be 'vtx' or 'xdmf', got {kind!r}")
        self.solver, self.kind = solver, kind
        model = solver.model
        stem = Path(path).with_suffix("")
        stem.parent.mkdir(parents=True, exist_ok=True)
        # filled (its expression compiled) at the first write: a growing zone's rebuilt scene
        # opens a writer at every event, and one that an event replaces before a frame is due
        # writes nothing
        self.vm = fem.Function(model.stress_space(), name="von_mises")
        comm = model.mesh.comm
        if kind == "vtx":
            self._files = [dio.VTXWriter(comm, stem.with_suffix(".bp"), [solver.state.u,
                                                                          solver.state.v]),
                           dio.VTXWriter(comm, Path(f"{stem}_stress.bp"), [self.vm])]
        else:
            if model.degree != 1:
                raise ValueError("XDMF output needs a P1 model; use kind='vtx' for P2")
            self._files = [dio.XDMFFile(comm, stem.with_suffix(".xdmf"), "w")]
            self._files[0].write_mesh(model.mesh)
        self.paths = [stem.with_suffix(".bp"), Path(f"{stem}_stress.bp")] if kind == "vtx" \
            else [stem.with_suffix(".xdmf")]

    def write(self, t: float | None = None) -> None:
        """Write the current state at time t [s] (default: the state's time)."""
        s = self.solver.state
        t = s.t if t is None else t
        s.u.x.scatter_forward()
        s.v.x.scatter_forward()
        self.solver.model.von_mises(s.u, out=self.vm)
        if self.kind == "vtx":
            for f in self._files:
                f.write(t)
        else:
            for fn in (s.u, s.v, self.vm):
                self._files[0].write_function(fn, t)

    def close(self) -> None:
        for f in self._files:
            f.close()

    def __enter__(self) -> "FieldWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _fingerprint(solver: ExplicitSolver) -> str:
    x = solver.model.V.tabulate_dof_coordinates()
    return hashlib.sha1(np.ascontiguousarray(x).tobytes()).hexdigest()


def _rank_file(path: Path, comm) -> Path:
    return path / f"rank{comm.rank:04d}-of-{comm.size:04d}.npz"


def save_checkpoint(solver: ExplicitSolver, path: str | Path) -> Path:
    """Write the solver's state to the folder ``path`` (one file per rank); return it."""
    path = Path(path)
    comm = solver.model.mesh.comm
    if comm.rank == 0:
        path.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    s = solver.state
    with solver.previous_velocity.localForm() as vp:
        v_prev = vp.array.copy()
    e = asdict(solver.energies)
    np.savez(_rank_file(path, comm), u=s.u.x.array, v=s.v.x.array, v_prev=v_prev,
             t=s.t, step=s.step, dt=solver.dt, e0=solver.initial_energy,
             fingerprint=_fingerprint(solver),
             history=np.array(solver.history), **{f"energy_{k}": v for k, v in e.items()},
             **{f"contact{j}_{k}": v for j, c in enumerate(solver.contacts)
                for k, v in c.state_arrays().items()})
    comm.barrier()
    return path


def load_checkpoint(solver: ExplicitSolver, path: str | Path) -> None:
    """Restore a state written by :func:`save_checkpoint` into ``solver`` (same mesh, ranks, dt).

    Raises:
        ValueError: no file for this rank count, or a different mesh/partition or time step.
    """
    path = Path(path)
    comm = solver.model.mesh.comm
    f = _rank_file(path, comm)
    if not f.is_file():
        raise ValueError(f"{path}: no checkpoint for {comm.size} rank(s) (expected {f.name})")
    d = np.load(f)
    if str(d["fingerprint"]) != _fingerprint(solver) or len(d["u"]) != len(solver.state.u.x.array):
        raise ValueError(f"{f}: written for a different mesh or partition")
    if float(d["dt"]) != solver.dt:
        raise ValueError(f"{f}: written with dt = {float(d['dt'])}, the solver has {solver.dt}")
    s = solver.state
    s.u.x.array[:] = d["u"]
    s.v.x.array[:] = d["v"]
    with solver.previous_velocity.localForm() as vp:
        vp.array[:] = d["v_prev"]
    s.t, s.step = float(d["t"]), int(d["step"])
    solver.initial_energy = float(d["e0"])
    solver.energies = Energies(**{fl.name: float(d[f"energy_{fl.name}"])
                                  for fl in fields(Energies)})
    solver.history = [tuple(r) for r in d["history"]]
    for j, c in enumerate(solver.contacts):  # the rigid bodies (mca_fem.fem.rigid_contact)
        prefix = f"contact{j}_"
        c.restore({k[len(prefix):]: d[k] for k in d.files if k.startswith(prefix)})
    # forces at t_n from the restored state
    solver.compute_acceleration(s.t, solver.previous_velocity)
