"""The changing part of an MCA region: flat arrays, and a checkpoint that round-trips exactly.

Per automaton (N rows): ``x, v (N,dim)`` [m, m/s]; orientation ``rot`` (2D angle (N,) [rad];
3D unit quaternion (N,4)) and ``rot_prev`` (at the last force evaluation); ``om`` (2D (N,), 3D (N,3))
[rad/s]; ``f (N,dim)`` [N], ``trq`` (like om) [N m] (2D: per unit thickness); ``ebar`` mean
strain; ``sig`` Love--Weber stress (2D (N,4) xx,yy,xy,zz; 3D (N,6) xx,yy,zz,yz,xz,xy) [Pa];
``sig_m, sig_eq`` [Pa]; ``eps_p`` accumulated plastic strain; ``back`` back-stress [Pa];
``zoff`` (2D) plastic offset of s_zz [Pa]; energy accumulators per automaton ``w_plastic,
w_friction, w_broken`` [J].

Per slot (N*cap rows, see :mod:`mca_fem.mca.topology`): ``nbr, mir`` (int32), ``st`` (int8,
params.FREE/LINKED/CONTACT), ``r0`` reference distance [m], ``epl`` plastic pair strain,
``gpl`` plastic shear strain of the side (shaped like tau; used by the strain criterion's total
measure), ``tau`` shear traction (2D (S,) scalar in the pair frame; 3D (S,3) vector) [Pa],
``mom`` specific moment [Pa m], ``nprev (S,dim)`` pair direction at the last force
evaluation, ``wp`` coupling weight, ``heal`` time pressed beyond the healing pressure [s].

Optional slot state (3D): the plastic strains ``epl`` and ``gpl`` are held only when a material
of the model yields and ``heal`` only when one heals (:func:`ensure_slot_state`); otherwise they
are empty, (0,), (0, 3) and (0,), and the kernels never read them (an empty ``epl`` reads as
zero: the same bits; a 3D ``gpl`` not held reaches the kernels as a Fortran-order stand-in whose
length is not the slot count, ``MCASolver._kernel_gpl``: Numba types an empty array
C-contiguous, and each kernel would compile a second signature). The pair-side coupling
weights ``wp`` (3D) are held only once weights are put in (:func:`hold_pair_weights`,
``MCASolver.set_weights``); empty, (0,), they read as 1 (``1.0 * a`` is ``a``: the same bits).
Likewise the per-automaton clipped tensile contact forces ``fclip`` (3D) are held only once
the region may hold contact pairs (``MCASolver`` allocates them; until then they are all zero
and never read). 2D states hold all of them always. A distributed region holds them all
(:func:`full_slot_state`).

Layout: the 3D slot vectors ``tau, mom, nprev, gpl`` (S, 3) are held in Fortran order (each
component contiguous across the slots: ``tau[s, c]`` at ``s + c S``), so that the kernels'
slot loops read each component as one stream (:mod:`mca_fem.mca.kernels3d`). Every array
assigned to one of them is converted once (:meth:`MCAState.__setattr__`: a creator that builds
them in C order, ``np.concatenate`` or ``np.zeros((S, 3))``, gets the layout on assignment);
NumPy indexing is unchanged, and the kernels give the same bits in either layout. 2D slot
arrays ((S,) and ``nprev`` (S, 2)) keep C order.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from mca_fem.mca import params as P
from mca_fem.mca.model import MCAModel
from mca_fem.mca.topology import build_slots

FORMAT = "mca-fem-mca-state-1"
SLOT_VECTORS = frozenset(("tau", "mom", "nprev", "gpl"))  # 3D (S, 3): Fortran order


def slot_vector_layout(a: np.ndarray) -> np.ndarray:
    """``a`` in the layout of a 3D slot vector: Fortran order when it is (S, 3) (a copy only
    when it is not already), unchanged otherwise (2D slot arrays, empty ones)."""
    if a.ndim == 2 and a.shape[1] == 3 and not a.flags.f_contiguous:
        return np.asfortranarray(a)
    return a


@dataclass(eq=False)
class MCAState:
    """All arrays that change in a run, plus time, step count and boundary energy sums."""

    t: float
    step: int
    x: np.ndarray
    v: np.ndarray
    rot: np.ndarray
    rot_prev: np.ndarray
    om: np.ndarray
    f: np.ndarray
    trq: np.ndarray
    fclip: np.ndarray
    ebar: np.ndarray
    sig: np.ndarray
    sig_m: np.ndarray
    sig_eq: np.ndarray
    eps_p: np.ndarray
    back: np.ndarray
    zoff: np.ndarray
    w_plastic: np.ndarray
    w_friction: np.ndarray
    w_broken: np.ndarray
    e_boundary: np.ndarray  # (3,) [constraint work, external work, absorbed] [J]
    w_clip: np.ndarray  # (1,) work of the clipped tensile contact forces [J]
    nbr: np.ndarray
    mir: np.ndarray
    count: np.ndarray
    st: np.ndarray
    r0: np.ndarray
    epl: np.ndarray
    gpl: np.ndarray
    tau: np.ndarray
    mom: np.ndarray
    nprev: np.ndarray
    wp: np.ndarray
    heal: np.ndarray  # (S,) time an unlinked pair has been pressed beyond the healing pressure [s]
    wtau: np.ndarray  # wall shear tractions (2D (N,W); 3D (N,W,3)) [Pa]
    w_walls: np.ndarray  # (N,) work done by moving walls [J]

    def __setattr__(self, name: str, value) -> None:
        """Set a field; a 3D slot vector (:data:`SLOT_VECTORS`) is stored in Fortran order."""
        if name in SLOT_VECTORS and isinstance(value, np.ndarray):
            value = slot_vector_layout(value)
        object.__setattr__(self, name, value)

    def copy(self) -> "MCAState":
        """A deep copy (each array in its own layout)."""
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        return MCAState(**{k: (v.copy(order="K") if isinstance(v, np.ndarray) else v)
                           for k, v in kw.items()})

    def arrays(self) -> dict[str, np.ndarray]:
        """The state's arrays by name."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if isinstance(getattr(self, f.name), np.ndarray)}


def holds_plastic_shear(model: MCAModel) -> bool:
    """True when a state of ``model`` holds the per-slot plastic strains ``epl`` and ``gpl``
    (2D always; 3D when a material yields)."""
    return model.dim == 2 or bool(np.any(model.mat[:, P.YIELD] > 0.0))


def holds_healing(model: MCAModel) -> bool:
    """True when a state of ``model`` holds the per-slot healing clock ``heal`` (2D always; 3D
    when a material heals)."""
    return model.dim == 2 or bool(np.any(model.mat[:, P.HEAL_P] > 0.0))


def ensure_slot_state(state: MCAState, model: MCAModel) -> None:
    """Give ``state`` the optional slot arrays ``model`` needs (zeros, allocated in place when
    they are empty: a state made for an elastic model handed to a yielding one); arrays it
    holds already are kept (the slot count is the state's own, ``st``)."""
    ns = state.st.shape[0]
    tshape = (ns,) if model.dim == 2 else (ns, 3)
    if holds_plastic_shear(model) and state.gpl.shape[0] != ns:
        state.gpl = np.zeros(tshape, order="F" if model.dim == 3 else "C")
    if holds_plastic_shear(model) and state.epl.shape[0] != ns:
        state.epl = np.zeros(ns)
    if holds_healing(model) and state.heal.shape[0] != ns:
        state.heal = np.zeros(ns)


def hold_pair_weights(state: MCAState) -> np.ndarray:
    """``state.wp`` (S,), allocated as ones when it is empty (a 3D state without coupling
    weights): for code that writes weights into it."""
    ns = state.st.shape[0]
    if state.wp.shape[0] != ns:
        state.wp = np.ones(ns)
    return state.wp


def full_slot_state(state: MCAState) -> MCAState:
    """``state`` with every optional slot array held (zeros, ``wp`` ones, where it was empty): a
    new object sharing the other arrays, or ``state`` itself when nothing is missing (a
    distributed region lays its slot arrays out by their first dimension)."""
    ns = state.st.shape[0]
    missing = {}
    if state.gpl.shape[0] != ns:
        missing["gpl"] = np.zeros((ns,) + state.tau.shape[1:], order="F")  # 1D: the same
    if state.epl.shape[0] != ns:
        missing["epl"] = np.zeros(ns)
    if state.heal.shape[0] != ns:
        missing["heal"] = np.zeros(ns)
    if state.wp.shape[0] != ns:
        missing["wp"] = np.ones(ns)
    if state.fclip.shape[0] != state.x.shape[0]:
        missing["fclip"] = np.zeros(state.x.shape)
    return replace(state, **missing) if missing else state


def initial_state(model: MCAModel) -> MCAState:
    """The unstressed state at rest in the reference configuration, bonds linked."""
    n, dim, cap = model.n, model.dim, model.capacity
    nbr, mir, count = build_slots(n, model.bonds, cap)
    ns = n * cap
    st = np.where(nbr >= 0, P.LINKED, P.FREE).astype(np.int8)
    x = np.array(model.x0, dtype=np.float64, copy=True)
    r0 = np.zeros(ns)
    vo = "F" if dim == 3 else "C"  # the slot vectors' layout (module docstring): no copy
    nprev = np.zeros((ns, dim), order=vo)
    used = nbr >= 0
    rows = np.repeat(np.arange(n), cap)[used]
    d = x[nbr[used]] - x[rows]
    dist = np.linalg.norm(d, axis=1)
    r0[used] = dist
    for c in range(dim):  # a column at a time: no (P, dim) temporary in the set-up's peak
        nprev[used, c] = d[:, c] / dist
    rot = np.zeros(n) if dim == 2 else np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    rshape = (n,) if dim == 2 else (n, 3)
    nsig = 4 if dim == 2 else 6
    tshape = (ns,) if dim == 2 else (ns, 3)
    return MCAState(
        t=0.0, step=0, x=x, v=np.zeros((n, dim)), rot=rot, rot_prev=rot.copy(),
        om=np.zeros(rshape), f=np.zeros((n, dim)), trq=np.zeros(rshape),
        fclip=np.zeros((n if dim == 2 else 0, dim)), ebar=np.zeros(n), sig=np.zeros((n, nsig)), sig_m=np.zeros(n),
        sig_eq=np.zeros(n), eps_p=np.zeros(n), back=np.zeros((n, nsig)), zoff=np.zeros(n),
        w_plastic=np.zeros(n), w_friction=np.zeros(n), w_broken=np.zeros(n),
        e_boundary=np.zeros(3), w_clip=np.zeros(1), nbr=nbr, mir=mir, count=count, st=st, r0=r0,
        epl=np.zeros(ns if holds_plastic_shear(model) else 0),
        gpl=np.zeros(tshape if holds_plastic_shear(model) else (0, 3), order=vo),
        tau=np.zeros(tshape, order=vo), mom=np.zeros(tshape, order=vo), nprev=nprev,
        wp=np.ones(ns if dim == 2 else 0),
        heal=np.zeros(ns if holds_healing(model) else 0),
        wtau=np.zeros((n, 0)) if dim == 2 else np.zeros((n, 0, 3)),
        w_walls=np.zeros(n),
    )


def save_state(state: MCAState, path: str | Path, meta: dict | None = None) -> Path:
    """Write the state to ``path`` (.npz), atomically (a temporary file renamed into place).

    The arrays are stored bit for bit; ``meta`` (JSON-serialisable) is stored beside them.
    """
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(".npz")
    tmp = path.with_name(path.name + ".part")
    header = {"format": FORMAT, "t": state.t, "step": state.step, "meta": meta or {}}
    with open(tmp, "wb") as fh:
        np.savez(fh, __header__=np.frombuffer(json.dumps(header).encode(), dtype=np.uint8),
                 **state.arrays())
    tmp.replace(path)
    return path


def load_state(path: str | Path) -> tuple[MCAState, dict]:
    """Read a state written by :func:`save_state`; returns (state, meta).

    A checkpoint written before the plastic shear strain ``gpl`` existed loads with gpl = 0
    (exact for elastic materials; a yielding one restarts with its plastic shear forgotten)."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"checkpoint file {path} does not exist")
    with np.load(path) as data:
        try:
            header = json.loads(bytes(data["__header__"]).decode())
        except KeyError:
            raise ValueError(f"{path} is not an mca-fem MCA checkpoint (no header)") from None
        if header.get("format") != FORMAT:
            raise ValueError(f"{path}: unknown checkpoint format {header.get('format')!r}")
        arrays = {k: data[k] for k in data.files if k != "__header__"}
    names = {f.name for f in fields(MCAState)} - {"t", "step"}
    if "gpl" not in arrays and "tau" in arrays:
        arrays["gpl"] = np.zeros_like(arrays["tau"])
    missing = names - arrays.keys()
    if missing:
        raise ValueError(f"{path}: checkpoint lacks arrays {sorted(missing)}")
    state = MCAState(t=float(header["t"]), step=int(header["step"]), **{k: arrays[k] for k in names})
    return state, header["meta"]
