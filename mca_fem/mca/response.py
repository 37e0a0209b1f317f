"""Response-function records: how a pair switches from linked to unlinked.

The elastic-plastic response (J2, isotropic or kinematic linear hardening) is set on the
:class:`mca_fem.materials.Material` (``yield_stress``, ``hardening``, ``kinematic``); fracture is a
:class:`Fracture` record in ``Material.strength``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mca_fem.mca import params as P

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
    """

    kind: str = "none"
    eps_crit: float | None = None
    sigma_crit: float | None = None
    sigma_t: float | None = None
    sigma_c: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ValueError(f"Fracture.kind must be one of {sorted(_KINDS)}, got {self.kind!r}")
        need = {"strain": ["eps_crit"], "stress": ["sigma_crit"],
                "drucker_prager": ["sigma_t", "sigma_c"]}.get(self.kind, [])
        for name in need:
            value = getattr(self, name)
            if value is None or not (math.isfinite(value) and value > 0):
                raise ValueError(f"Fracture({self.kind!r}) needs {name} > 0, got {value!r}")
        if self.kind == "drucker_prager" and self.sigma_c < self.sigma_t:
            raise ValueError(
                f"Fracture: sigma_c ({self.sigma_c}) must be >= sigma_t ({self.sigma_t})")

    @property
    def code(self) -> int:
        """Criterion code of the kernels (params.CRIT_*)."""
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
