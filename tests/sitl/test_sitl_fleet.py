"""``rhtl sitl FLEET.toml``: one MAVLink endpoint and system id per vehicle (PX4's
multi-instance convention, from its source), one world, other vehicles in the camera as
quadrotors, contact reported as a collision."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from rhtl.fleet import load_fleet
from sitl.app import SitlOptions
from sitl.fleet import FleetSimulation, api_port, vehicle_options
from sitl.mavlink_link import UdpUrl
from sitl.testing import free_udp_port, start_sitl

FLEET2 = Path(__file__).resolve().parents[2] / "missions" / "paper_fleet2.toml"


def test_api_ports_and_system_ids_follow_px4s_multi_instance_scripts():
    # ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink: udp_offboard_port_remote=$((14540+px4_instance)),
    # 14549 for instances above 9; rcS: param set MAV_SYS_ID $((px4_instance+1))
    assert [api_port(i) for i in (0, 1, 3, 9, 10, 15)] == [14540, 14541, 14543, 14549, 14549, 14549]
    fleet = load_fleet(FLEET2)
    opts = vehicle_options(fleet, SitlOptions())
    assert [o.mavlink.port for o in opts] == [14540, 14541]
    assert [o.vehicle_name for o in opts] == ["alpha", "bravo"]
    assert [o.param_lines[-1][2] for o in opts] == ["MAV_SYS_ID 1", "MAV_SYS_ID 2"]
    ardu = vehicle_options(fleet, SitlOptions(autopilot="ardupilot"))
    assert ardu[1].param_lines[-1][2] == "SYSID_THISMAV 2"


def _world(camera: bool = False) -> FleetSimulation:
    base = SitlOptions(
        mavlink=UdpUrl("udpout", "127.0.0.1", free_udp_port()),
        gcs=None,
        speed=None,
        camera=camera,
    )
    return FleetSimulation(load_fleet(FLEET2), base, None)


def test_one_clock_one_floor_each_its_own_system_id():
    world = _world()
    try:
        assert [s.dialect.sysid for s in world.sims] == [1, 2]
        assert world.sims[0].floor is world.sims[1].floor
        for _ in range(50):
            world.step()
        assert world.sims[0].t_s == world.sims[1].t_s == pytest.approx(50 / 250)
        stats = world.control({"op": "stats", "vehicle": "bravo"})
        assert stats["fleet"]["collisions"] == []
        with pytest.raises(ValueError, match="unknown vehicle"):
            world.control({"op": "stats", "vehicle": "zulu"})
    finally:
        world.close()


def _place(world: FleetSimulation, name: str, pos) -> None:
    sim = world.sims[world.names.index(name)]
    sim.vehicle.state.pos_enu_m[:] = pos


def test_contact_is_reported_as_a_collision_and_neighbours_are_not():
    world = _world()
    try:
        _place(world, "alpha", (1.0, 1.0, 1.2))
        _place(world, "bravo", (1.6, 1.0, 1.2))  # adjacent cell centres: 0.6 m apart
        world._check_contact(1.0)
        assert world.collisions == []
        assert world.min_distance_m == pytest.approx(0.6)
        _place(world, "bravo", (1.35, 1.0, 1.2))  # rotors overlap
        world._check_contact(2.0)
        world._check_contact(2.004)  # still in contact: one collision, not two
        assert [(c.a, c.b, c.t_s) for c in world.collisions] == [("alpha", "bravo", 2.0)]
        truth = world.control({"op": "truth"})
        assert truth["fleet"]["collisions"][0]["distance_m"] == pytest.approx(0.35)
        _place(world, "bravo", (1.35, 1.0, 0.5))  # below it, not touching
        world._check_contact(3.0)
        assert len(world.collisions) == 1
    finally:
        world.close()


def test_a_vehicle_below_shows_in_the_camera_as_a_quadrotor_not_a_colour():
    world = _world(camera=True)
    try:
        alpha = world.sims[0]
        r = alpha.renderer
        assert r is not None
        pos, q = (2.0, 3.0, 1.2), (1.0, 0.0, 0.0, 0.0)
        labels = alpha.floor.labels()
        plain = r.render(labels, pos, q, np.random.default_rng(0))
        seen = r.render(labels, pos, q, np.random.default_rng(0), others=[(2.3, 3.0, 0.6)])
        changed = np.abs(seen.astype(int) - plain.astype(int)).sum(axis=2) > 30
        assert changed.sum() > 200  # a body and rotors, big at 0.6 m below the camera
        body = seen[changed].astype(int)
        assert np.median(body) < 100  # carbon and grey plastic (edges blend with the floor)
        assert np.median(body.max(axis=1) - body.min(axis=1)) < 12  # grey: no projector hue
        # the vision process does not read it as a request (the cells it hides read
        # unknown, or free where enough lit floor shows; a hidden unsafe cell never reads
        # free: tests/fleet/test_fleet_vision_occlusion.py)
        from vision.classifier import CellClassifier
        from vision.color_table import ColorTable

        m = alpha.mission
        clf = CellClassifier(m.grid, ColorTable.from_mission(m), mount=m.camera.mount)
        model = m.camera_model(r.intrinsics.width, r.intrinsics.height)
        after = {o.cell: o.label for o in clf.classify(seen, model, pos, q)}
        hidden = m.grid.cell_at_enu_m(2.0 + 2 * 0.3, 3.0)  # 1.2 / (1.2 - 0.6) = 2x out
        assert after[hidden] in ("free", "unknown")
        above = r.render(labels, pos, q, np.random.default_rng(0), others=[(2.3, 3.0, 1.8)])
        assert np.array_equal(above, plain)  # above the camera: out of view
    finally:
        world.close()


def _udpin() -> tuple[int, list[socket.socket]]:
    """A port p with p and p + 1 free for UDP (held until the SITL starts)."""
    for _ in range(20):
        p = free_udp_port()
        socks = []
        try:
            for q in (p, p + 1):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind(("127.0.0.1", q))
                socks.append(s)
            return p, socks
        except OSError:
            for s in socks:
                s.close()
    raise RuntimeError("no two free UDP ports in a row")


def test_rhtl_sitl_fleet_one_endpoint_and_system_id_per_vehicle():
    port, holders = _udpin()
    for s in holders:
        s.close()
    links = [mavutil.mavlink_connection(f"udpin:127.0.0.1:{port + i}") for i in range(2)]
    sitl = start_sitl(FLEET2, speed="max", extra_args=["--mavlink", f"udpout:127.0.0.1:{port}"])
    try:
        vehicles = sitl.ready["vehicles"]
        assert [(v["name"], v["sysid"]) for v in vehicles] == [("alpha", 1), ("bravo", 2)]
        assert [v["mavlink"] for v in vehicles] == [
            f"udpout:127.0.0.1:{port}",
            f"udpout:127.0.0.1:{port + 1}",
        ]
        for i, link in enumerate(links):
            deadline = time.monotonic() + 10.0
            hb = None
            while hb is None and time.monotonic() < deadline:
                hb = link.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            assert hb is not None, f"no heartbeat on {port + i}"
            assert hb.get_srcSystem() == i + 1
    finally:
        sitl.stop()
        for link in links:
            link.close()
