"""Mode ``fem``: the scene as one P1 continuum (plane strain in 2D) with the explicit FE solver,
its supports and loads by boundary-group name (:mod:`mca_fem.fem.bcs`)."""

from __future__ import annotations

__all__ = ["check_fem_scene", "fem_records", "build_fem"]


def check_fem_scene(scene) -> None:
    """Refuse what mode ``fem`` cannot run: more than one elastic material, impactors or
    projectiles (ValueError naming them)."""
    elastic = {(m.E, m.nu, m.rho) for m in scene.materials.values()}
    if len(elastic) != 1:
        raise ValueError(f"mode 'fem' takes one elastic material (the FE model has one; "
                         f"strengths are ignored), the scene's groups differ: "
                         f"{ {n: (m.E, m.nu, m.rho) for n, m in scene.materials.items()} }")
    if scene.impactors or scene.projectiles:
        raise ValueError("mode 'fem' has no contact: impactors and projectiles need mode 'mca' "
                         "or 'coupled'")


def fem_records(scene) -> list:
    """The scene's supports and loads as FE boundary-condition records (:mod:`mca_fem.fem.bcs`)."""
    from mca_fem.fem import bcs
    from mca_fem.scene import history_function

    out = []
    for s in scene.supports:
        out.append(bcs.Fixed(s.boundary) if s.kind == "fixed" else
                   bcs.Velocity(s.boundary, list(s.velocity), history_function(s.history)))
    for ld in scene.loads:
        h = history_function(ld.history)
        out.append(bcs.Pressure(ld.boundary, ld.value, h) if ld.kind == "pressure" else
                   bcs.Traction(ld.boundary, list(ld.value), h))
    return out


def build_fem(scene, geo):
    """The :class:`~mca_fem.fem.explicit.ExplicitSolver` of ``scene`` on its loaded ``geo``
    (the one material of its cell groups, the scene's safety factor on the stable step)."""
    from mca_fem.fem import ElasticModel, ExplicitSolver

    mat = next(iter(scene.materials.values()))
    return ExplicitSolver(ElasticModel.create(geo, mat), fem_records(scene),
                          safety=scene.mca.safety)
