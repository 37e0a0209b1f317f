"""Response-function records: how a pair switches from linked to unlinked.

The elastic-plastic response (J2, isotropic or kinematic linear hardening) is set on the
:class:`mca_fem.materials.Material` (``yield_stress``, ``hardening``, ``kinematic``); fracture is a
:class:`Fracture` record in ``Material.strength``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mca_fem.mca import params as P

_MEASURES = ("total", "elastic")

_KINDS = {
    "none": P.CRIT_NONE,
    "strain": P.CRIT_STRAIN,
    "stress": P.CRIT_STRESS,
    "drucker_prager": P.CRIT_DRUCKER_PRAGER,
}


@dataclass(frozen=True)
class Fracture:
    """Linked -> unlinked switching criterion of a material.

    Attributes:
        kind: "none"; "strain" (equivalent pair strain > eps_crit, tension only); "stress"
            (pair-averaged von Mises stress > sigma_crit with the pair in tension);
            "drucker_prager" (``(a+1)/2 seq + 1.5 (a-1) sm > sigma_c``, a = sigma_c/sigma_t, on
            the automaton invariants averaged over the pair).
        eps_crit: critical equivalent strain [-] ("strain").
        sigma_crit: critical equivalent stress [Pa] ("stress").
        sigma_t, sigma_c: uniaxial tensile and compressive strengths [Pa] ("drucker_prager").
        measure: the equivalent pair strain of "strain" (docs/theory-mca.md, "Strain
            criterion"): "total" (default) counts the pair's whole strain, elastic and plastic
            (normal and shear), so that a uniaxial bar breaks when its axial strain reaches
            eps_crit whether it yields or not; "elastic" takes the shear part from the elastic
            traction only (tau / 2G), which the J2 return shrinks, so that a yielding pair
            reaches eps_crit late or never. The two are identical while the material is
            elastic. Only for kind "strain".
    """

    kind: str = "none"
    eps_crit: float | None = None
    sigma_crit: float | None = None
    sigma_t: float | None = None
    sigma_c: float | None = None
    measure: str = "total"

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ValueError(f"Fracture.kind must be one of {sorted(_KINDS)}, got {self.kind!r}")
        need = {"strain": ["eps_crit"], "stress": ["sigma_crit"],
                "drucker_prager": ["sigma_t", "sigma_c"]}.get(self.kind, [])
        for name in need:
            value = getattr(self, name)
            if value is None or not (math.isfinite(value) and value > 0):
                raise ValueError(f"Fracture({self.kind!r}) needs {name} > 0, got {value!r}")
        if self.measure not in _MEASURES:
            raise ValueError(f"Fracture.measure must be one of {list(_MEASURES)}, "
                             f"got {self.measure!r}")
        if self.measure != "total" and self.kind != "strain":
            raise ValueError(f"Fracture.measure applies to kind 'strain' only, got kind "
                             f"{self.kind!r} with measure {self.measure!r}")
        if self.kind == "drucker_prager" and self.sigma_c < self.sigma_t:
            raise ValueError(
                f"Fracture: sigma_c ({self.sigma_c}) must be >= sigma_t ({self.sigma_t})")

    @property
    def code(self) -> int:
        """Criterion code of the kernels (params.CRIT_*)."""
        if self.kind == "strain" and self.measure == "elastic":
            return P.CRIT_STRAIN_ELASTIC
        return _KINDS[self.kind]

    @property
    def a(self) -> float:
        """First kernel parameter: eps_crit, sigma_crit or sigma_t."""
        return float({"strain": self.eps_crit, "stress": self.sigma_crit,
                      "drucker_prager": self.sigma_t}.get(self.kind) or 0.0)

    @property
    def b(self) -> float:
        """Second kernel parameter: sigma_c (Drucker-Prager), else 0."""
        return float(self.sigma_c or 0.0) if self.kind == "drucker_prager" else 0.0
