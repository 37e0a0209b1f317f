"""``mca.zone = "auto"`` under ``mpiexec``: refused up front on every rank (the automatic zone
starts a growing zone, which runs on one rank only so far)."""

from __future__ import annotations

from dataclasses import replace

import pytest
from mpi4py import MPI

from mca_fem import run
from mca_fem.scene import MCASettings, MeshBuilder, glass, plate_impact

pytestmark = pytest.mark.mpi
COMM = MPI.COMM_WORLD


def test_the_automatic_zone_is_refused_on_every_rank(shared_dir):
    base = plate_impact(speed=20.0, frames=1, uniform=True)
    scene = replace(base, geometry=MeshBuilder("rectangle", {"L": 0.06, "H": 0.03, "h": 3e-3}),
                    materials={"domain": glass(1e-3)},
                    mca=MCASettings(radius=base.mca.radius, zone="auto"))
    with pytest.raises(ValueError, match=rf"mca.zone = \"auto\": .* {COMM.size} MPI ranks"):
        run(scene, "coupled", shared_dir / "auto-refused", progress=False)
    COMM.Barrier()
    assert not (shared_dir / "auto-refused").exists()
