"""Material records and the moduli and wave speeds derived from them (SI units throughout)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any


#: Largest Poisson's ratio of a breakable material (``strength`` set) [-]. In the many-body
#: MCA law a broken pair leaves its automata's mean strain, which changes their pressure energy
#: (1/2) dim^2 lam V0 ebar^2 by an amount of order lam e^2/N_c. Near incompressibility that
#: gain exceeds the energy the pair held, so a break releases negative energy and the
#: fragmentation feeds itself (the glass bar of examples/cases/bar_tension.toml: broken energy
#: > 0 up to nu = 0.48, < 0 from 0.49; at nu = 0.4999999 it shatters and the run stops,
#: whatever the step). The axial pair of a bulk automaton in uniaxial tension turns negative
#: at nu = 0.472 (2D hex) and 0.470 (3D FCC): 0.45 keeps a margin for surface automata.
#: Unbreakable materials may come as close to 0.5 as wanted (the stable step holds:
#: docs/theory-mca.md).
NU_MAX_BREAKABLE = 0.45


def _check_positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


@dataclass(frozen=True)
class Material:
    """An isotropic material.

    Attributes:
        E: Young's modulus [Pa], > 0.
        nu: Poisson's ratio [-], in (-1, 0.5); at most ``NU_MAX_BREAKABLE`` = 0.45 with fracture.
        rho: mass density [kg/m^3], > 0.
        name: label used in outputs.
        yield_stress: initial yield stress sigma_y [Pa] of J2 plasticity; None = elastic.
        hardening: plastic hardening modulus H [Pa] (tangent modulus E_t = E H / (E + H)).
        kinematic: True = linear kinematic (Prager) hardening, False = isotropic.
        strength: fracture parameters, see :class:`mca_fem.mca.response.Fracture`; None = unbreakable.
        friction: Coulomb friction coefficient mu [-] of unlinked (contact) pairs.
        healing_pressure: an unlinked pair pressed at least this hard [Pa] for ``healing_time``
            [s] without a break relinks (healing under sustained pressure); None = never.
        healing_time: duration [s] of the sustained pressure that heals.
        contact_onset: pair compression e_s [-] over which an unlinked pair's normal stiffness
            rises from 0 to the P-wave modulus lam + 2G (a C1 contact onset, so that rattling
            debris does not gain energy in the explicit step; 0 = the linear law).
    """

    E: float
    nu: float
    rho: float
    name: str = "material"
    yield_stress: float | None = None
    hardening: float = 0.0
    kinematic: bool = False
    strength: object | None = None
    friction: float = 0.3
    healing_pressure: float | None = None
    healing_time: float = 0.0
    contact_onset: float = 2e-3

    def __post_init__(self) -> None:
        _check_positive("E", self.E)
        _check_positive("rho", self.rho)
        if not (isinstance(self.nu, (int, float)) and -1.0 < self.nu < 0.5):
            raise ValueError(f"nu (Poisson's ratio) must lie in (-1, 0.5), got {self.nu!r}")
        if self.nu > NU_MAX_BREAKABLE and getattr(self.strength, "kind", "none") != "none":
            raise ValueError(
                f"nu = {self.nu!r} with fracture: a breakable material needs nu <= "
                f"{NU_MAX_BREAKABLE} (near incompressibility a pair break raises the pressure "
                "energy of its automata more than the pair held, and the fragmentation runs "
                "away); use nu <= 0.45 or no fracture")
        if self.yield_stress is not None:
            _check_positive("yield_stress", self.yield_stress)
        if not (math.isfinite(self.hardening) and self.hardening >= 0):
            raise ValueError(f"hardening must be a finite number >= 0 [Pa], got {self.hardening!r}")
        if not (math.isfinite(self.friction) and self.friction >= 0):
            raise ValueError(f"friction must be a finite number >= 0, got {self.friction!r}")
        if self.healing_pressure is not None:
            _check_positive("healing_pressure", self.healing_pressure)
        if not (isinstance(self.contact_onset, (int, float)) and math.isfinite(self.contact_onset)
                and 0 <= self.contact_onset < 0.1):
            raise ValueError(f"contact_onset must be a number in [0, 0.1) [-], got "
                             f"{self.contact_onset!r}")
        if not (math.isfinite(self.healing_time) and self.healing_time >= 0):
            raise ValueError(f"healing_time must be a finite number >= 0 [s], got {self.healing_time!r}")

    @classmethod
    def from_bulk_shear(cls, K: float, G: float, rho: float, **kw: Any) -> "Material":
        """Build from the bulk modulus K [Pa] and shear modulus G [Pa] (3D moduli)."""
        _check_positive("K", K)
        _check_positive("G", G)
        E = 9.0 * K * G / (3.0 * K + G)
        nu = (3.0 * K - 2.0 * G) / (2.0 * (3.0 * K + G))
        return cls(E=E, nu=nu, rho=rho, **kw)

    def with_(self, **changes: Any) -> "Material":
        """A copy with some fields changed."""
        return replace(self, **changes)

    @property
    def G(self) -> float:
        """Shear modulus [Pa]."""
        return self.E / (2.0 * (1.0 + self.nu))

    @property
    def lam(self) -> float:
        """First Lamé parameter lambda [Pa] (3D / plane strain)."""
        return self.E * self.nu / ((1.0 + self.nu) * (1.0 - 2.0 * self.nu))

    @property
    def K(self) -> float:
        """3D bulk modulus K = lambda + 2G/3 [Pa] (used in 2D plane strain too)."""
        return self.E / (3.0 * (1.0 - 2.0 * self.nu))

    @property
    def c_p(self) -> float:
        """P-wave speed sqrt((lambda + 2G)/rho) [m/s] (3D and plane strain)."""
        return math.sqrt((self.lam + 2.0 * self.G) / self.rho)

    @property
    def c_s(self) -> float:
        """S-wave speed sqrt(G/rho) [m/s]."""
        return math.sqrt(self.G / self.rho)

    @property
    def c_bar(self) -> float:
        """Thin-rod wave speed sqrt(E/rho) [m/s]."""
        return math.sqrt(self.E / self.rho)

    @property
    def c_rayleigh(self) -> float:
        """Rayleigh surface-wave speed [m/s], root of the Rayleigh cubic in (c/c_s)^2."""
        k2 = (self.c_s / self.c_p) ** 2
        # (2 - x)^2 - 4 sqrt(1 - x) sqrt(1 - k2 x) = 0 with x = (c/c_s)^2, root in (0, 1)
        lo, hi = 1e-9, 1.0 - 1e-12
        f = lambda x: (2 - x) ** 2 - 4 * math.sqrt(1 - x) * math.sqrt(1 - k2 * x)
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if f(lo) * f(mid) <= 0:
                hi = mid
            else:
                lo = mid
        return self.c_s * math.sqrt(0.5 * (lo + hi))


STEEL = Material(E=190e9, nu=0.3, rho=8000.0, name="maraging steel")
