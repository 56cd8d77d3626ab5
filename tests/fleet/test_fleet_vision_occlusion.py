"""Another vehicle between a camera and the floor reads as *unknown*, never *free*, even
when the cell it hides is an avoidance cell (issue 16: "an unsafe cell hidden under another
vehicle must never read free").

The frames are the fleet SITL's own renders (:mod:`sitl.camera`: the other vehicle drawn as
a carbon frame and grey rotor discs of the bundled quadrotor's size, through the lens
model), classified by the vision process's classifier. The oracle is the floor the SITL
painted: for each hidden cell we made unsafe, the label must not be ``free``; cells no
vehicle hides must read as painted. The vehicle is placed on the ray from the camera to the
cell's centre, so it hides that cell whatever its height; 0.2-0.3 m below the camera
(another vehicle flying lower) it covers the whole sampled region, the case the
classifier used to read as free floor (its grey is achromatic like the free floor)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rhtl.fleet import load_fleet
from sitl.app import SitlOptions
from sitl.fleet import FleetSimulation
from sitl.mavlink_link import UdpUrl
from sitl.testing import free_udp_port
from vision.classifier import CellClassifier
from vision.color_table import ColorTable

FLEET2 = Path(__file__).resolve().parents[2] / "missions" / "paper_fleet2.toml"
CAM = (2.0, 3.0, 1.2)
LEVEL = (1.0, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def world():
    base = SitlOptions(
        mavlink=UdpUrl("udpout", "127.0.0.1", free_udp_port()), gcs=None, speed=None, camera=True
    )
    w = FleetSimulation(load_fleet(FLEET2), base, None)
    yield w
    w.close()


def _on_ray_to(grid, cell, z_m: float) -> tuple[float, float, float]:
    """A point at height ``z_m`` on the ray from the camera to the centre of ``cell``."""
    cx, cy = grid.center_enu_m(cell)
    f = (CAM[2] - z_m) / CAM[2]
    return (CAM[0] + (cx - CAM[0]) * f, CAM[1] + (cy - CAM[1]) * f, z_m)


@pytest.mark.parametrize("cell", [(3, 4), (3, 5), (4, 4), (4, 5)])
@pytest.mark.parametrize("z_m", [0.7, 0.9, 1.0])
def test_an_unsafe_cell_hidden_under_another_vehicle_never_reads_free(world, cell, z_m):
    sim = world.sims[0]
    r, m = sim.renderer, sim.mission
    assert r is not None
    labels = dict(sim.floor.labels())
    assert cell not in labels  # painted free, made unsafe here
    labels[cell] = "unsafe"
    clf = CellClassifier(m.grid, ColorTable.from_mission(m), mount=m.camera.mount)
    model = m.camera_model(r.intrinsics.width, r.intrinsics.height)
    other = _on_ray_to(m.grid, cell, z_m)
    seen = r.render(labels, CAM, LEVEL, np.random.default_rng(0), others=[other])
    plain = r.render(labels, CAM, LEVEL, np.random.default_rng(0))
    changed = np.abs(seen.astype(int) - plain.astype(int)).sum(axis=2) > 30
    assert changed.sum() > 200  # the vehicle is in the frame
    got = {o.cell: o.label for o in clf.classify(seen, model, CAM, LEVEL)}
    assert got[cell] in ("unsafe", "unknown"), (cell, z_m, got[cell])
    # and what no vehicle hides still reads as painted (the rule is not "all unknown")
    bare = {o.cell: o.label for o in clf.classify(plain, model, CAM, LEVEL)}
    assert bare[cell] == "unsafe"
    far = [c for c in bare if max(abs(c[0] - cell[0]), abs(c[1] - cell[1])) >= 3]
    assert far and all(got[c] == bare[c] for c in far)
    assert all(bare[c] == labels.get(c, "free") for c in bare)
