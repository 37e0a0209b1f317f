"""The fixed part of an MCA region: automata, materials, and the initial pair topology.

``MCAModel`` holds what does not change during a run (masses, radii, material table, reference
positions, coupling weights on automata); :class:`mca_fem.mca.state.MCAState` holds what does.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mca_fem.materials import Material
from mca_fem.mca import params as P
from mca_fem.mca.packing import Packing, check_points
from mca_fem.mca.pair_search import forget_kept_search
from mca_fem.mca.response import Fracture


#: default slots per automaton beyond N_c, by dimension (:func:`build_model`)
SPARE_SLOTS = {2: 2, 3: 0}


def material_table(materials: list[Material], c_moment: float) -> np.ndarray:
    """The kernels' material table (n_materials, params.N_PARAM) float64.

    Args:
        materials: the materials, indexed by the automata's material id.
        c_moment: moment stiffness coefficient, k_m = c_moment G r per unit area [-], >= 0.
    """
    if not materials:
        raise ValueError("materials must name at least one Material")
    if not (np.isfinite(c_moment) and c_moment >= 0):
        raise ValueError(f"c_moment must be a finite number >= 0, got {c_moment!r}")
    tab = np.zeros((len(materials), P.N_PARAM))
    for row, m in zip(tab, materials):
        row[P.E], row[P.NU], row[P.RHO] = m.E, m.nu, m.rho
        row[P.G], row[P.LAM], row[P.K] = m.G, m.lam, m.K
        row[P.YIELD] = m.yield_stress or 0.0
        row[P.HARD] = m.hardening
        row[P.KINEMATIC] = 1.0 if m.kinematic else 0.0
        frac = m.strength if m.strength is not None else Fracture()
        if not isinstance(frac, Fracture):
            raise ValueError(f"Material.strength must be a Fracture record or None, got {frac!r}")
        row[P.CRIT], row[P.CRIT_A], row[P.CRIT_B] = frac.code, frac.a, frac.b
        row[P.FRICTION] = m.friction
        row[P.C_MOMENT] = c_moment
        row[P.HEAL_P] = m.healing_pressure or 0.0
        row[P.HEAL_T] = m.healing_time
        row[P.CONTACT_ONSET] = m.contact_onset
    return tab


#: the mean strain of surface automata (:attr:`MCAModel.surface_strain`)
SURFACE_STRAINS = ("plain", "fitted")


@dataclass(eq=False)
class MCAModel:
    """Automata of one packing, their materials and the initial (bonded) topology.

    Attributes:
        packing: the lattice the automata come from (radius r, N_c, V0, S0).
        materials: list of :class:`Material`; ``mid (N,)`` int32 gives each automaton's.
        mat: the kernels' material table (n_materials, N_PARAM).
        mass (N,) [kg or kg/m in 2D], inertia (N,) [kg m^2 (/m in 2D)], rad (N,) [m],
        vol (N,) [m^3 or m^2]: per automaton.
        capacity: slots per automaton (N_c plus room for new contacts).
        bonds (P,2) int (int32 from :func:`build_model`): the initially linked pairs, i < j.
        wi (N,): coupling weight on mass and on the pressure term (1 outside a handshake).
        wm (N,) or None: mass weight when it differs from ``wi`` (the coupling floors the mass
            weight of automata whose energy weight is 0 at the layer's edge); None = ``wi``.
        surface_strain: the mean strain of automata with fewer than N_c linked pairs,
            ``"plain"`` (default: (1/N_c) sum e, the missing pairs count 0) or ``"fitted"``
            (2D only: energy-exact per-slot weights from the reference directions, so that an
            isochoric strain gives 0 as in the bulk; :func:`mca_fem.mca.surface.star_weights_2d`,
            docs/theory-mca.md "The mean strain of a surface automaton").
    """

    packing: Packing
    materials: list[Material]
    mid: np.ndarray
    mat: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    rad: np.ndarray
    vol: np.ndarray
    capacity: int
    bonds: np.ndarray
    c_moment: float
    wi: np.ndarray = field(default=None)  # type: ignore[assignment]
    wm: np.ndarray | None = None
    surface_strain: str = "plain"

    def __post_init__(self) -> None:
        if self.wi is None:
            self.wi = np.ones(self.n)
        if self.surface_strain not in SURFACE_STRAINS:
            raise ValueError(f"surface_strain must be one of {SURFACE_STRAINS}, got "
                             f"{self.surface_strain!r}")
        if self.surface_strain == "fitted" and self.dim != 2:
            raise ValueError("surface_strain='fitted' is 2D only (kernels3d keeps the plain "
                             f"mean strain); got a {self.dim}D model")

    @property
    def n(self) -> int:
        """Number of automata N."""
        return self.packing.n

    @property
    def dim(self) -> int:
        """Spatial dimension (2: plane strain per unit thickness, 3)."""
        return self.packing.dim

    @property
    def n_rot(self) -> int:
        """Rotational degrees of freedom per automaton (1 in 2D, 3 in 3D)."""
        return 1 if self.dim == 2 else 3

    @property
    def x0(self) -> np.ndarray:
        """Reference positions (N, dim) [m]."""
        return self.packing.points

    def inverse_masses(self) -> tuple[np.ndarray, np.ndarray]:
        """1/(w_i m_i) and 1/(w_i J_i) (N,) for the kicks (w = ``wm`` when set, else ``wi``)."""
        w = self.wi if self.wm is None else self.wm
        return 1.0 / (w * self.mass), 1.0 / (w * self.inertia)


def build_model(
    packing: Packing,
    materials: Material | list[Material],
    mid: np.ndarray | None = None,
    c_moment: float = 0.25,
    spare_slots: int | None = None,
    inertia_factor: float | None = None,
) -> MCAModel:
    """Make the model of a packing: bonds every nearest-neighbour pair (linked).

    Args:
        packing: automata centres and lattice geometry.
        materials: one material, or a list indexed by ``mid``.
        mid (N,) int: material of each automaton (default all 0).
        c_moment: moment stiffness k_m = c_moment G r per unit contact area [-].
        spare_slots: slots per automaton beyond N_c for new contacts; default 2 in 2D, 0 in 3D
            (a 3D slot holds ~90 B: the contact search grows the rows when a contact needs
            room, keeping every side at its position, so the results do not depend on it).
        inertia_factor: J = factor m r^2; default 1/2 (2D disc) or 2/5 (3D ball).
    """
    mats = [materials] if isinstance(materials, Material) else list(materials)
    if not all(isinstance(m, Material) for m in mats):
        raise ValueError("materials must be a Material or a list of Material records")
    n = packing.n
    if n == 0:
        raise ValueError("the packing holds no automaton (empty region)")
    check_points(packing.points, packing.radius)
    mid = np.zeros(n, np.int32) if mid is None else np.asarray(mid, np.int32)
    if mid.shape != (n,):
        raise ValueError(f"mid must have shape ({n},) (one material id per automaton), got {mid.shape}")
    if mid.min() < 0 or mid.max() >= len(mats):
        raise ValueError(f"mid must lie in [0, {len(mats) - 1}] (the materials given)")
    if spare_slots is None:
        spare_slots = SPARE_SLOTS[packing.dim]
    if not (isinstance(spare_slots, int) and spare_slots >= 0):
        raise ValueError(f"spare_slots must be an integer >= 0, got {spare_slots!r}")
    tab = material_table(mats, c_moment)
    rho = tab[mid, P.RHO]
    vol = np.full(n, packing.cell_volume)
    mass = rho * vol
    rad = np.full(n, packing.radius)
    if inertia_factor is None:
        inertia_factor = 0.5 if packing.dim == 2 else 0.4
    if not inertia_factor > 0:
        raise ValueError(f"inertia_factor must be > 0, got {inertia_factor!r}")
    inertia = inertia_factor * mass * rad**2
    bonds = packing.bonds()
    forget_kept_search()  # the set-up's searches are done: the kept one must not outlive it
    if n < 2**31:  # int32: the list is kept with the model (48 against 96 B per automaton in 3D)
        bonds = bonds.astype(np.int32)
    most = int(np.bincount(np.asarray(bonds).ravel(), minlength=n).max()) if len(bonds) else 0
    return MCAModel(
        packing=packing, materials=mats, mid=mid, mat=tab, mass=mass, inertia=inertia, rad=rad,
        vol=vol, capacity=max(packing.n_c + spare_slots, most), bonds=bonds, c_moment=c_moment,
    )


def sites_model(points: np.ndarray, bonds: np.ndarray, kind: str, radius: float,
                materials: list[Material], mid: np.ndarray, c_moment: float) -> MCAModel:
    """The model :func:`build_model` makes of a packing of these sites, its bonds given: the
    automata of a grown zone in their own order (:func:`mca_fem.runner.automata_setup.
    extended_body_model`) and the restart that rebuilds them (``mca_fem.growth_restart``).

    Args:
        points (N, dim) [m]: the automata's centres on one lattice of ``kind`` and ``radius``
            [m] (not checked for overlaps: the caller's sites are distinct lattice sites).
        bonds (P, 2) int: every nearest-neighbour pair (i < j, sorted lexicographically, as
            :meth:`Packing.bonds` gives them); the surface flags follow from their counts.
        materials, mid (N,), c_moment: as :func:`build_model`.
    """
    from mca_fem.mca.packing import lattice_geometry

    points = np.ascontiguousarray(points, np.float64)
    n = points.shape[0]
    bonds = np.asarray(bonds)
    if bonds.ndim != 2 or bonds.shape[1] != 2:
        raise ValueError(f"bonds must have shape (P, 2), got {bonds.shape}")
    geo = lattice_geometry(kind, radius)
    if points.ndim != 2 or points.shape[1] != geo.dim or n == 0:
        raise ValueError(f"points must have shape (N>0, {geo.dim}), got {points.shape}")
    deg = np.bincount(bonds.ravel().astype(np.int64), minlength=n)
    surf = deg < geo.n_c
    points.setflags(write=False)
    surf.setflags(write=False)
    pk = Packing(points, float(radius), kind, geo.dim, geo.n_c, geo.cell_volume,
                 geo.contact_area, surf)
    tab = material_table(list(materials), c_moment)
    mid = np.asarray(mid, np.int32)
    if mid.shape != (n,) or mid.min() < 0 or mid.max() >= len(materials):
        raise ValueError(f"mid must have shape ({n},) with values in [0, {len(materials) - 1}]")
    vol = np.full(n, pk.cell_volume)
    mass = tab[mid, P.RHO] * vol
    rad = np.full(n, pk.radius)
    inertia = (0.5 if pk.dim == 2 else 0.4) * mass * rad**2
    if n < 2**31:
        bonds = bonds.astype(np.int32)
    most = int(deg.max()) if bonds.size else 0
    return MCAModel(packing=pk, materials=list(materials), mid=mid, mat=tab, mass=mass,
                    inertia=inertia, rad=rad, vol=vol,
                    capacity=max(pk.n_c + SPARE_SLOTS[pk.dim], most), bonds=bonds,
                    c_moment=c_moment)
