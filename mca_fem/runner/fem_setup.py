"""Mode ``fem``: the scene as one P1 continuum (plane strain in 2D) with the explicit FE solver,
its supports and loads by boundary-group name (:mod:`mca_fem.fem.bcs`), and its impactors and
projectiles as rigid bodies in penalty contact with the boundary
(:mod:`mca_fem.fem.rigid_contact`): a flat punch is a plane and a rigid ball a ball moving at
their constant velocities, a projectile a free rigid disc (2D) or sphere (3D) of its material's
density. No fracture, no friction on the rigid bodies (both warned)."""

from __future__ import annotations

import math
import warnings

__all__ = ["check_fem_scene", "fem_warnings", "fem_records", "rigid_bodies", "build_fem"]


class FemModeWarning(UserWarning):
    """What mode ``fem`` leaves out of a scene (fracture, friction on rigid bodies)."""


def check_fem_scene(scene) -> None:
    """Refuse what mode ``fem`` cannot run: more than one elastic material (ValueError naming
    the groups)."""
    elastic = {(m.E, m.nu, m.rho) for m in scene.materials.values()}
    if len(elastic) != 1:
        raise ValueError(f"mode 'fem' takes one elastic material (the FE model has one; "
                         f"strengths are ignored), the scene's groups differ: "
                         f"{ {n: (m.E, m.nu, m.rho) for n, m in scene.materials.items()} }")


def _breakable(mat) -> bool:
    return getattr(mat.strength, "kind", "none") != "none"


def fem_warnings(scene) -> list[str]:
    """What mode ``fem`` leaves out of ``scene``, one message each: breakable materials (of the
    cell groups and the projectiles: run as elastic) and friction on punches (frictionless)."""
    out = []
    for group, mat in scene.materials.items():
        if _breakable(mat):
            out.append(f"material {mat.name!r} of cell group {group!r} is breakable, but "
                       f"fracture is not modelled in mode 'fem': it is run as elastic")
    for p in scene.projectiles:
        if _breakable(p.material):
            out.append(f"material {p.material.name!r} of projectile {p.name!r} is breakable, "
                       f"but fracture is not modelled in mode 'fem': the projectile is a rigid "
                       f"body there")
    for sup in scene.supports:
        if sup.spin == "free":
            out.append(f"support on {sup.boundary!r}: spin = 'free' concerns the automata's "
                       f"rotations; the P1 continuum of mode 'fem' has none")
    for imp in scene.impactors:
        if getattr(imp, "friction", 0.0) > 0:
            out.append(f"impactor {imp.name!r}: friction {imp.friction} is not modelled in "
                       f"mode 'fem': its contact is frictionless")
    return out


def fem_records(scene) -> list:
    """The scene's supports and loads as FE boundary-condition records (:mod:`mca_fem.fem.bcs`)."""
    from mca_fem.fem import bcs
    from mca_fem.scene import history_function
    from mca_fem.scene_parts import history_integral

    out = []
    for s in scene.supports:
        if s.kind == "rotation":  # a rigid rotation of the group's nodes, rate omega s(t)
            out.append(bcs.Rotation(s.boundary, list(s.centre), s.omega,
                                    history_integral(s.history)))
            continue
        out.append(bcs.Fixed(s.boundary) if s.kind == "fixed" else
                   bcs.Velocity(s.boundary, list(s.velocity), history_function(s.history)))
    for ld in scene.loads:
        h = history_function(ld.history)
        out.append(bcs.Pressure(ld.boundary, ld.value, h) if ld.kind == "pressure" else
                   bcs.Traction(ld.boundary, list(ld.value), h))
    return out


def rigid_bodies(scene) -> list:
    """The scene's impactors (kinematic) then projectiles (free, mass rho pi R^2 per metre in
    2D, rho 4/3 pi R^3 in 3D) as :class:`~mca_fem.fem.rigid_contact.RigidBody` records."""
    from mca_fem.fem.rigid_contact import RigidBody
    from mca_fem.scene import FlatPunch

    out = []
    for imp in scene.impactors:
        if isinstance(imp, FlatPunch):
            out.append(RigidBody(imp.name, "plane", imp.point, imp.velocity, normal=imp.normal))
        else:
            out.append(RigidBody(imp.name, "ball", imp.center, imp.velocity, radius=imp.radius))
    for p in scene.projectiles:
        dim = len(p.center)
        volume = math.pi * p.radius**2 if dim == 2 else 4.0 / 3.0 * math.pi * p.radius**3
        out.append(RigidBody(p.name, "ball", p.center, p.velocity, radius=p.radius,
                             mass=p.material.rho * volume))
    return out


def build_fem(scene, geo):
    """The :class:`~mca_fem.fem.explicit.ExplicitSolver` of ``scene`` on its loaded ``geo``
    (the one material of its cell groups, the scene's safety factor on the stable step, the
    rigid bodies' contact, ``scene.fem.formulation``: the linear or the corotational internal
    force); warns (:class:`FemModeWarning`) what the mode leaves out."""
    from mca_fem.fem import ElasticModel, ExplicitSolver
    from mca_fem.fem.rigid_contact import RigidContact

    for msg in fem_warnings(scene):
        warnings.warn(msg, FemModeWarning, stacklevel=2)
    mat = next(iter(scene.materials.values()))
    bodies = rigid_bodies(scene)
    contacts = [RigidContact(bodies)] if bodies else []
    return ExplicitSolver(ElasticModel.create(geo, mat), fem_records(scene),
                          safety=scene.mca.safety, contacts=contacts,
                          internal_force=scene.fem.internal_force)
