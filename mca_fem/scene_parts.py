"""The records a :class:`~mca_fem.scene.Scene` is made of: the geometry builder by name,
supports and loads by boundary-group name, rigid impactors, projectiles, automaton settings,
output settings, the notch; and the checks of single values they share. Each record checks
itself when it is made (``__post_init__``); units SI."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from mca_fem.materials import Material

__all__ = ["HistoryLike", "SUPPORT_KINDS", "SPIN_MODES", "FORMULATIONS", "LOAD_KINDS",
           "PACKINGS", "finite_number", "finite_vector", "checked_history", "history_function",
           "history_integral", "MeshBuilder", "Support", "Load", "FlatPunch", "RigidBall",
           "Projectile", "MCASettings", "FEMSettings", "Output", "Notch", "growth_on"]

HistoryLike = Callable[[float], float] | Sequence[Sequence[float]] | None
SUPPORT_KINDS = ("fixed", "velocity", "rotation")
SPIN_MODES = ("held", "free")
FORMULATIONS = ("linear", "corotational")
LOAD_KINDS = ("traction", "pressure")
PACKINGS = {2: ("hex", "square"), 3: ("fcc", "hcp", "sc")}


def finite_number(name: str, value, *, positive: bool = False, nonneg: bool = False) -> float:
    """``value`` as a float; ValueError naming ``name`` unless finite (and > 0 with
    ``positive``, >= 0 with ``nonneg``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if positive and not value > 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if nonneg and not value >= 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return float(value)


def finite_vector(name: str, value, dims: tuple[int, ...] = (2, 3)) -> tuple[float, ...]:
    """``value`` as a tuple of floats of a length in ``dims``; ValueError naming ``name``
    otherwise."""
    try:
        vec = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a vector of {' or '.join(map(str, dims))} numbers, "
                         f"got {value!r}") from None
    if len(vec) not in dims or not all(math.isfinite(v) for v in vec):
        raise ValueError(f"{name} must be a finite vector of {' or '.join(map(str, dims))} "
                         f"numbers, got {value!r}")
    return vec


def checked_history(name: str, history: HistoryLike) -> HistoryLike:
    """A callable, None, or a table ((t0, s0), (t1, s1), ...) with t increasing [s]."""
    if history is None or callable(history):
        return history
    try:
        table = tuple((float(t), float(s)) for t, s in history)
    except (TypeError, ValueError):
        raise ValueError(f"{name}.history must be a function of t or a table [[t, scale], ...], "
                         f"got {history!r}") from None
    if not table:
        raise ValueError(f"{name}.history table is empty")
    ts = [t for t, _ in table]
    if not all(math.isfinite(t) and math.isfinite(s) for t, s in table):
        raise ValueError(f"{name}.history must hold finite numbers, got {history!r}")
    if any(b <= a for a, b in zip(ts, ts[1:])) or ts[0] < 0:
        raise ValueError(f"{name}.history times must be >= 0 and strictly increasing, got {ts}")
    return table


def history_function(history: HistoryLike) -> Callable[[float], float] | None:
    """The scale factor s(t) [-] of a history: the callable itself, or the piecewise-linear
    interpolation of a table (held constant before the first and after the last point)."""
    if history is None or callable(history):
        return history
    ts = np.array([t for t, _ in history])
    ss = np.array([s for _, s in history])
    return lambda t: float(np.interp(t, ts, ss))


def history_integral(history: HistoryLike) -> Callable[[float], float] | None:
    """S(t) = ∫₀ᵗ s(τ) dτ [s] of a history s(t) [-] (None for None: S = t): exact for a
    table (piecewise linear, held before its first and after its last point); a callable is
    integrated by adaptive quadrature (relative 1e-12). A rate scaled by s(t) turns by the
    rate times S(t)."""
    if history is None:
        return None
    if callable(history):
        from scipy.integrate import quad

        return lambda t: float(quad(history, 0.0, t, epsabs=0.0, epsrel=1e-12, limit=200)[0]) \
            if t > 0 else float(t * history(0.0))
    ts = np.array([t for t, _ in history], float)
    ss = np.array([s for _, s in history], float)
    cum = np.concatenate([[ts[0] * ss[0]],
                          ts[0] * ss[0] + np.cumsum(0.5 * np.diff(ts) * (ss[1:] + ss[:-1]))])

    def integral(t: float) -> float:
        if t <= ts[0]:
            return float(t * ss[0])
        k = int(np.searchsorted(ts, t, side="right")) - 1
        if k >= ts.size - 1:
            return float(cum[-1] + (t - ts[-1]) * ss[-1])
        a = t - ts[k]
        slope = (ss[k + 1] - ss[k]) / (ts[k + 1] - ts[k])
        return float(cum[k] + a * ss[k] + 0.5 * a * a * slope)

    return integral


@dataclass(frozen=True)
class MeshBuilder:
    """A geometry from a builder of :mod:`mca_fem.meshes` by name, with its keyword arguments
    (lengths [m]), e.g. ``MeshBuilder("rectangle", {"L": 0.02, "H": 0.004, "h": 1e-3})``.
    Serialisable to TOML, unlike an arbitrary callable."""

    name: str
    args: Mapping[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from mca_fem import meshes

        builders = sorted(n for n in meshes.__all__ if n not in ("box_field", "threshold",
                                                                 "use_fields"))
        if self.name not in builders:
            raise ValueError(f"geometry builder {self.name!r} is not one of mca_fem.meshes' "
                             f"builders {builders}")
        object.__setattr__(self, "args", dict(self.args))

    def __call__(self, model) -> None:
        from mca_fem import meshes

        try:
            build = getattr(meshes, self.name)(**self.args)
        except TypeError as err:
            raise ValueError(f"geometry builder {self.name!r}: {err}") from None
        build(model)


@dataclass(frozen=True)
class Support:
    """A support on a boundary group (a rotation also on a cell group).

    Attributes:
        boundary: boundary physical-group name; for "rotation" also a cell group (all of its
            nodes and automata are driven: a rigid body motion of that part).
        kind: "fixed" (v = 0), "velocity" (v = velocity * history(t) [m/s]) or "rotation" (a
            rigid rotation about ``centre`` at the angular velocity omega * history(t): the
            path x(t) = c + Q(omega S(t)) (X - c), S(t) = ∫₀ᵗ history, so v = ω × (x − c);
            the automata's spin is omega * history(t)).
        velocity: (dim,) [m/s], for "velocity".
        centre: (dim,) [m], the centre of a "rotation".
        omega: angular velocity [rad/s] of a "rotation": a number in 2D (about z), a vector
            (3,) in 3D.
        history: scale factor s(t) [-]: a function of t [s] or a table ((t, s), ...) [s, -]
            interpolated linearly; None = 1.
        spin: automata only: "held" (default: a fixed or velocity support holds the automata's
            rotation, a rotation support prescribes it) or "free" (the supported automata turn
            under the torques of their neighbours). The continuum (P1) has no rotations.
    """

    boundary: str
    kind: str = "fixed"
    velocity: Sequence[float] | None = None
    history: HistoryLike = None
    centre: Sequence[float] | None = None
    omega: float | Sequence[float] | None = None
    spin: str = "held"

    def __post_init__(self) -> None:
        where = f"support on {self.boundary!r}"
        if self.kind not in SUPPORT_KINDS:
            raise ValueError(f"{where}: kind must be one of {SUPPORT_KINDS}, got {self.kind!r}")
        if self.spin not in SPIN_MODES:
            raise ValueError(f"{where}: spin must be one of {SPIN_MODES}, got {self.spin!r}")
        if self.kind == "velocity":
            if self.velocity is None:
                raise ValueError(f"{where}: kind 'velocity' needs velocity")
            object.__setattr__(self, "velocity", finite_vector(f"{where}: velocity",
                                                               self.velocity))
        elif self.velocity is not None:
            raise ValueError(f"{where}: kind {self.kind!r} takes no velocity")
        if self.kind == "rotation":
            if self.centre is None:
                raise ValueError(f"{where}: kind 'rotation' needs centre (dim,) [m]")
            if self.omega is None:
                raise ValueError(f"{where}: kind 'rotation' needs omega [rad/s] (a number in "
                                 f"2D, a vector of 3 in 3D)")
            object.__setattr__(self, "centre", finite_vector(f"{where}: centre [m]",
                                                             self.centre))
            if isinstance(self.omega, (int, float)) and not isinstance(self.omega, bool):
                omega = finite_number(f"{where}: omega [rad/s]", self.omega)
            else:
                try:
                    omega = finite_vector(f"{where}: omega [rad/s]", self.omega, (3,))
                except ValueError:
                    raise ValueError(f"{where}: omega [rad/s] must be a number (2D, about z) "
                                     f"or a vector of 3 numbers (3D), got {self.omega!r}"
                                     ) from None
            object.__setattr__(self, "omega", omega)
        else:
            for key in ("centre", "omega"):
                if getattr(self, key) is not None:
                    raise ValueError(f"{where}: kind {self.kind!r} takes no {key} (only "
                                     f"'rotation' does)")
        object.__setattr__(self, "history", checked_history(where, self.history))

    def rotation_dim(self) -> int | None:
        """The dimension a rotation's omega and centre fit (2 or 3; None when they disagree or
        the support is no rotation)."""
        if self.kind != "rotation":
            return None
        dim = 2 if isinstance(self.omega, float) else 3
        return dim if len(self.centre) == dim else None


@dataclass(frozen=True)
class Load:
    """A surface load on a boundary group, scaled by history(t).

    Attributes:
        boundary: boundary physical-group name (outer boundary).
        kind: "traction" (value: vector (dim,) [Pa]) or "pressure" (value: scalar p [Pa],
            traction -p n with n the outward normal).
        value: see kind.
        history: as :attr:`Support.history`.
    """

    boundary: str
    kind: str
    value: float | Sequence[float]
    history: HistoryLike = None

    def __post_init__(self) -> None:
        where = f"load on {self.boundary!r}"
        if self.kind not in LOAD_KINDS:
            raise ValueError(f"{where}: kind must be one of {LOAD_KINDS}, got {self.kind!r}")
        if self.kind == "pressure":
            object.__setattr__(self, "value", finite_number(f"{where}: value (pressure [Pa])",
                                                      self.value))
        else:
            object.__setattr__(self, "value", finite_vector(f"{where}: value (traction [Pa])",
                                                      self.value))
        object.__setattr__(self, "history", checked_history(where, self.history))


@dataclass(frozen=True)
class FlatPunch:
    """A rigid flat punch: a moving plane (infinite, frictional) pressing on the body.

    Attributes:
        point: (dim,) a point of the punch face at t = 0 [m]; must lie outside the body.
        normal: (dim,) normal of the face pointing into the body [-] (normalised).
        velocity: (dim,) constant velocity of the punch [m/s].
        friction: Coulomb coefficient of the automata on the face [-], >= 0.
        name: label of its force in outputs.
    """

    point: Sequence[float]
    normal: Sequence[float]
    velocity: Sequence[float]
    friction: float = 0.0
    name: str = "punch"

    def __post_init__(self) -> None:
        for attr in ("point", "normal", "velocity"):
            object.__setattr__(self, attr, finite_vector(f"impactor {self.name!r}: {attr}",
                                                   getattr(self, attr)))
        if len({len(self.point), len(self.normal), len(self.velocity)}) != 1:
            raise ValueError(f"impactor {self.name!r}: point, normal and velocity must have the "
                             "same number of components")
        norm = math.sqrt(sum(v * v for v in self.normal))
        if norm == 0:
            raise ValueError(f"impactor {self.name!r}: normal must be non-zero")
        object.__setattr__(self, "normal", tuple(v / norm for v in self.normal))
        finite_number(f"impactor {self.name!r}: friction", self.friction, nonneg=True)

    def approach_speed(self) -> float:
        """Speed of the face along its normal, towards the body [m/s]."""
        return float(np.dot(self.velocity, self.normal))


@dataclass(frozen=True)
class RigidBall:
    """A rigid frictionless ball (2D: a disc/cylinder, 3D: a sphere) moving at a constant
    velocity (kinematic, infinite mass, like :class:`FlatPunch`); see :mod:`mca_fem.mca.balls`.

    Attributes:
        center: (dim,) centre at t = 0 [m]; the ball must start clear of the body.
        radius: radius R [m], > 0.
        velocity: (dim,) constant velocity [m/s], non-zero; it must reach the body before the
            end time.
        name: label of its force in outputs (loads.csv ``<name>_force_<x|y|z>``: the force of
            the body on the ball; ``<name>_disp_*``: its travel).
    """

    center: Sequence[float]
    radius: float
    velocity: Sequence[float]
    name: str = "ball"

    def __post_init__(self) -> None:
        where = f"impactor {self.name!r}"
        for attr in ("center", "velocity"):
            object.__setattr__(self, attr, finite_vector(f"{where}: {attr}", getattr(self, attr)))
        if len(self.center) != len(self.velocity):
            raise ValueError(f"{where}: center and velocity must have the same number of "
                             "components")
        object.__setattr__(self, "radius", finite_number(f"{where}: radius [m]", self.radius,
                                                   positive=True))
        if not any(self.velocity):
            raise ValueError(f"{where}: velocity must be non-zero")


@dataclass(frozen=True)
class Projectile:
    """A deformable projectile: a disc (2D) or ball (3D) of automata, its own MCA body (no pair
    linked to the target at the start), flying at ``velocity``.

    Attributes:
        center: (dim,) centre at t = 0 [m]; the projectile must start clear of the body.
        radius: radius R of the disc/ball [m] (at least two automaton radii).
        velocity: (dim,) initial velocity [m/s], pointing towards the body.
        material: its :class:`Material` (fracture allowed: it may shatter too).
        name: label in outputs (loads.csv columns ``<name>_vel_<x|y|z>``, summary.json).
    """

    center: Sequence[float]
    radius: float
    velocity: Sequence[float]
    material: Material
    name: str = "projectile"

    def __post_init__(self) -> None:
        where = f"projectile {self.name!r}"
        for attr in ("center", "velocity"):
            object.__setattr__(self, attr, finite_vector(f"{where}: {attr}", getattr(self, attr)))
        if len(self.center) != len(self.velocity):
            raise ValueError(f"{where}: center and velocity must have the same number of "
                             "components")
        finite_number(f"{where}: radius [m]", self.radius, positive=True)
        if not isinstance(self.material, Material):
            raise ValueError(f"{where}: material must be a Material, got {self.material!r}")
        if not any(self.velocity):
            raise ValueError(f"{where}: velocity must be non-zero")

    @property
    def speed(self) -> float:
        """|velocity| [m/s]."""
        return math.sqrt(sum(v * v for v in self.velocity))


@dataclass(frozen=True)
class MCASettings:
    """How the body is filled with automata (``mca`` mode: all of it; ``coupled``: the zone).

    Attributes:
        radius: automaton radius r [m].
        packing: lattice kind ("hex", "square" in 2D; "fcc", "hcp", "sc" in 3D).
        zone: cell group of the MCA zone (coupled mode); ``"auto"``: the first zone from a
            pre-analysis of the scene as a coarse continuum (:mod:`mca_fem.zone_auto`; the
            mesh is made again around it and the zone grows, ``grow`` on); or None.
        layer: cell group of the handshake layer around the zone (coupled mode).
        layer_breakable: let the pairs in the handshake layer break (coupled mode); by default
            the layer's automata keep the zone material without its fracture criterion.
        band: boundary groups act on the automata within ``band`` radii of the group's facets,
            measured from the nearest automaton [-] (default 1: the outer layer of a lattice).
        c_moment: moment stiffness coefficient of the pair law [-].
        safety: time step as a fraction of the computed stable step [-], in (0, 1].
        fine_ratio: coupled mode, multi-rate with element groups: the layer's FE cells and
            those up to ``fine_ratio`` times their height step with the automata, the far field
            at its own stable step (:mod:`mca_fem.coupling.graded`); None (default): every FE
            cell at the step of the smallest (>= 1 when given) [-].
        grow: coupled mode: the zone grows with the fracture during the run
            (:mod:`mca_fem.zone_growth`; serial and MPI): continuum cells become automata where a crack
            approaches the layer or an impactor approaches the continuum. None (default,
            absent in a case file): "auto", resolved when the run is built
            (:func:`growth_on`): on in coupled mode for a scene with a breakable material, a
            projectile or an impactor; True or False always wins.
        grow_crack_distance: damaged automata this close to the layer's inner edge make the
            zone grow [automaton diameters].
        grow_margin: the cells within this distance of a trigger join the zone [diameters].
        grow_lookahead: impactors are looked ahead by this many automaton steps of travel
            (and at least two FE steps; :func:`mca_fem.zone_growth.contact_reach`) [-].
        grow_fe_fraction: continuum cells whose strain is over this fraction of their
            material's automata strength join the zone [-] (in (0, 1]).
        grow_crack_ahead: a crack that triggers grows the zone along its own direction by
            its run at the Rayleigh speed in this many automaton steps, at most 5 % of the
            body per event (:mod:`mca_fem.zone_reach`) [-] (>= 0; 0: only the margin around
            the crack).
        auto_threshold: ``zone = "auto"``: cells whose peak strain in the pre-analysis is over
            this fraction of their material's automata strength are in the first zone [-]
            (in (0, 10]).
        auto_margin: the first zone reaches this far beyond those cells and beyond every
            contact site of the pre-analysis [automaton diameters] (> 0).
        auto_layer: the width of the handshake layer around the first zone [diameters]
            (>= 2 + auto_h_over_d).
        auto_h_over_d: FE element size in the first zone and its layer over the automaton
            diameter [-] (in [0.5, 4]).
        auto_coarse: the pre-analysis' element size [automaton diameters] (>= 1; at most
            1.5 radii of a projectile or rigid ball; the scene's own mesh when it has that
            size within 25 %).
    """

    radius: float
    packing: str = "hex"
    zone: str | None = None
    layer: str = "handshake"
    layer_breakable: bool = False
    band: float = 1.0
    c_moment: float = 0.25
    safety: float = 0.9
    fine_ratio: float | None = None
    grow: bool | None = None
    grow_crack_distance: float = 4.0
    grow_margin: float = 6.0
    grow_lookahead: float = 20.0
    grow_fe_fraction: float = 0.9
    grow_crack_ahead: float = 50.0
    auto_threshold: float = 1.0
    auto_margin: float = 6.0
    auto_layer: float = 4.0
    auto_h_over_d: float = 1.0
    auto_coarse: float = 8.0

    def __post_init__(self) -> None:
        finite_number("mca.radius [m]", self.radius, positive=True)
        if self.zone is not None and not (isinstance(self.zone, str) and self.zone):
            raise ValueError(f"mca.zone must be the name of a cell group, \"auto\" (the first "
                             f"zone from a pre-analysis) or none, got {self.zone!r}")
        for name in ("auto_threshold", "auto_margin", "auto_layer", "auto_h_over_d",
                     "auto_coarse"):
            finite_number(f"mca.{name}", getattr(self, name), positive=True)
        if self.auto_coarse < 1.0:
            raise ValueError(f"mca.auto_coarse must be at least 1 (the pre-analysis' element "
                             f"size in automaton diameters), got {self.auto_coarse!r}")
        if self.auto_threshold > 10.0:
            raise ValueError(f"mca.auto_threshold must lie in (0, 10] (a fraction of the "
                             f"strength), got {self.auto_threshold!r}")
        if not 0.5 <= self.auto_h_over_d <= 4.0:
            raise ValueError(f"mca.auto_h_over_d must lie in [0.5, 4] (FE size over the "
                             f"automaton diameter in the zone and layer), got "
                             f"{self.auto_h_over_d!r}")
        if self.auto_layer < 2.0 + self.auto_h_over_d:
            raise ValueError(f"mca.auto_layer must be at least 2 + mca.auto_h_over_d = "
                             f"{2.0 + self.auto_h_over_d:g} automaton diameters (the layer is "
                             f"at least 2 diameters wide after its cells), got "
                             f"{self.auto_layer!r}")
        if self.grow is not None and not isinstance(self.grow, bool):
            raise ValueError(f"mca.grow must be true, false or absent (auto: on in coupled "
                             f"mode for a breakable material, a projectile or an impactor), "
                             f"got {self.grow!r}")
        for name in ("grow_crack_distance", "grow_margin", "grow_lookahead",
                     "grow_fe_fraction"):
            finite_number(f"mca.{name}", getattr(self, name), positive=True)
        finite_number("mca.grow_crack_ahead", self.grow_crack_ahead, nonneg=True)
        if self.grow_fe_fraction > 1.0:
            raise ValueError(f"mca.grow_fe_fraction must lie in (0, 1] (a fraction of the "
                             f"strength), got {self.grow_fe_fraction!r}")
        if self.fine_ratio is not None and finite_number("mca.fine_ratio", self.fine_ratio,
                                                   positive=True) < 1:
            raise ValueError(f"mca.fine_ratio must be >= 1 (a height ratio), got "
                             f"{self.fine_ratio!r}")
        finite_number("mca.band [radii]", self.band, positive=True)
        finite_number("mca.c_moment", self.c_moment, nonneg=True)
        s = finite_number("mca.safety", self.safety, positive=True)
        if s > 1:
            raise ValueError(f"mca.safety must lie in (0, 1], got {s!r}")
        if not isinstance(self.layer_breakable, bool):
            raise ValueError(f"mca.layer_breakable must be true or false, got "
                             f"{self.layer_breakable!r}")
        kinds = PACKINGS[2] + PACKINGS[3]
        if self.packing not in kinds:
            raise ValueError(f"mca.packing must be one of {kinds}, got {self.packing!r}")


@dataclass(frozen=True)
class FEMSettings:
    """How the continuum is modelled (modes ``fem`` and ``coupled``).

    Attributes:
        formulation: "linear" (default: small strains, the stored stiffness K u) or
            "corotational" (finite rotations, small strains: P1 elements with the polar rotation
            of each cell, :mod:`mca_fem.fem.corotational`; a body rotated rigidly carries no
            stress; costlier per step, docs/fem.md).
    """

    formulation: str = "linear"

    def __post_init__(self) -> None:
        if self.formulation not in FORMULATIONS:
            raise ValueError(f"fem.formulation must be one of {FORMULATIONS}, got "
                             f"{self.formulation!r}")

    @property
    def internal_force(self) -> str:
        """The :class:`~mca_fem.fem.explicit.ExplicitSolver` ``internal_force`` option."""
        return "corotational" if self.formulation == "corotational" else "matvec"


@dataclass(frozen=True)
class Output:
    """Output settings (no physics).

    Attributes:
        frames: number of automata VTU frames after the initial one (>= 1).
        energy_every: steps between energy/load records and stability checks (>= 1).
        progress: show the live progress bar.
    """

    frames: int = 20
    energy_every: int = 20
    progress: bool = True

    def __post_init__(self) -> None:
        for name in ("frames", "energy_every"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"output.{name} must be an integer >= 1, got {v!r}")
        if not isinstance(self.progress, bool):
            raise ValueError(f"output.progress must be true or false, got {self.progress!r}")


@dataclass(frozen=True)
class Notch:
    """A named notch (or pre-crack) of the geometry, for the crack report of
    :mod:`mca_fem.crack`; it changes nothing in the run itself (the notch is cut in the mesh).

    Attributes:
        name: label in outputs.
        tip: (dim,) position of the notch tip [m]; it must lie within the mesh's bounds.
        direction: (dim,) the notch line at the tip, pointing into the body [-] (any length
            > 0; kept as given, :attr:`unit` is the normalised vector). The crack angle is
            measured from it.
    """

    name: str
    tip: Sequence[float]
    direction: Sequence[float]

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"notch.name must be a non-empty string, got {self.name!r}")
        for attr in ("tip", "direction"):
            object.__setattr__(self, attr, finite_vector(f"notch.{attr}", getattr(self, attr)))
        if len(self.tip) != len(self.direction):
            raise ValueError(f"notch.tip and notch.direction must have the same number of "
                             f"components, got {len(self.tip)} and {len(self.direction)}")
        if not any(self.direction):
            raise ValueError("notch.direction must be non-zero")

    @property
    def unit(self) -> np.ndarray:
        """The unit notch direction (dim,) [-]."""
        d = np.asarray(self.direction, float)
        return d / np.linalg.norm(d)


def growth_on(scene, mode: str) -> bool:
    """Whether the zone grows in a run of ``scene`` (a :class:`~mca_fem.scene.Scene`) in
    ``mode`` ("mca", "fem", "coupled"): ``scene.mca.grow`` when given (True or False); else
    ("auto", None) on in coupled mode when any material of the body can break (a fracture
    criterion of a kind other than "none") or the scene has a projectile or an impactor (every
    contact then happens with automata), off otherwise. Never on outside coupled mode."""
    if mode != "coupled":
        return False
    grow = scene.mca.grow
    if grow is not None:
        return bool(grow)
    breakable = any(m.strength is not None and getattr(m.strength, "kind", None) != "none"
                    for m in scene.materials.values())
    return breakable or bool(scene.projectiles) or bool(scene.impactors)
