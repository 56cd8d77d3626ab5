"""Vehicle and controller in-process: hover balances gravity, a velocity step settles with
the documented overshoot, the floor holds the vehicle, runs are deterministic."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rhtl.frames import quat_to_euler
from sitl.attitude_control import Mixer
from sitl.controller import CascadeController, FlightTarget
from sitl.vehicle import Quadrotor, VehicleParams

DT = 1.0 / 250.0


def _fly(vehicle, controller, target, seconds):
    log = []
    for _ in range(round(seconds / DT)):
        cmd = controller.rotor_commands_n(
            vehicle.state, target, DT, integrate=not vehicle.state.on_ground
        )
        vehicle.set_rotor_commands(cmd)
        vehicle.step(DT)
        s = vehicle.state
        log.append(
            (
                s.pos_enu_m.copy(),
                s.vel_enu_mps.copy(),
                s.rotor_thrust_n.copy(),
                s.q_enu_flu_wxyz.copy(),
            )
        )
    return log


@pytest.fixture
def hovering():
    p = VehicleParams()
    v = Quadrotor(p)
    c = CascadeController(p)
    _fly(v, c, FlightTarget(pos_enu_m=(0.0, 0.0, 1.2)), 8.0)
    return p, v, c


def test_params_are_close_to_px4_sih():
    p = VehicleParams()
    assert p.mass_kg == 1.0 and p.inertia_kgm2 == (0.025, 0.025, 0.03)
    assert p.max_thrust_per_rotor_n == 5.0 and p.motor_tau_s == 0.05


def test_hover_thrust_balances_gravity(hovering):
    p, v, _ = hovering
    s = v.state
    assert s.rotor_thrust_n.sum() == pytest.approx(p.mass_kg * p.gravity_mps2, rel=1e-3)
    assert np.allclose(s.rotor_thrust_n, s.rotor_thrust_n.mean(), atol=0.01)  # no torque
    assert s.pos_enu_m[2] == pytest.approx(1.2, abs=0.01)
    assert np.linalg.norm(s.vel_enu_mps) < 0.01
    roll, pitch, _ = quat_to_euler(s.q_enu_flu_wxyz)
    assert abs(roll) < 1e-3 and abs(pitch) < 1e-3


@pytest.mark.parametrize("yaw_enu_rad", [math.nan, math.pi / 2])
def test_velocity_step_settles_with_small_overshoot(hovering, yaw_enu_rad):
    """1 m/s north step from hover (optionally with a simultaneous 90° turn): documented
    overshoot <= 5 %, 90 % rise in <= 0.7 s, within 2 % after 1.5 s, height within 3 cm."""
    _, v, c = hovering
    log = _fly(v, c, FlightTarget(vel_enu_mps=(0.0, 1.0, 0.0), yaw_enu_rad=yaw_enu_rad), 4.0)
    vn = np.array([e[1][1] for e in log])
    z = np.array([e[0][2] for e in log])
    assert vn.max() <= 1.05
    assert np.argmax(vn > 0.9) * DT <= 0.7
    assert np.all(np.abs(vn[int(1.5 / DT) :] - 1.0) < 0.02)
    assert np.all(np.abs(z - 1.2) < 0.03)
    if not math.isnan(yaw_enu_rad):
        assert quat_to_euler(v.state.q_enu_flu_wxyz)[2] == pytest.approx(math.pi / 2, abs=0.02)


def test_floor_holds_a_landed_vehicle():
    p = VehicleParams()
    v = Quadrotor(p, pos_enu_m=(1.0, 2.0, 0.0), yaw_enu_rad=0.3)
    v.set_rotor_commands(np.full(4, 2.0))  # 8 N < weight
    for _ in range(500):
        v.step(DT)
    assert v.state.on_ground and v.state.pos_enu_m[2] == 0.0
    assert np.allclose(v.state.pos_enu_m[:2], (1.0, 2.0))
    assert quat_to_euler(v.state.q_enu_flu_wxyz)[2] == pytest.approx(0.3)
    v.set_rotor_commands(np.full(4, 3.0))  # 12 N > weight: lifts off
    for _ in range(250):
        v.step(DT)
    assert not v.state.on_ground and v.state.pos_enu_m[2] > 0.1


def test_motor_lag_is_first_order():
    p = VehicleParams()
    v = Quadrotor(p)
    v.set_rotor_commands(np.full(4, 5.0))
    steps = round(p.motor_tau_s / DT)
    for _ in range(steps):
        v.step(DT)
    assert v.state.rotor_thrust_n[0] == pytest.approx(
        5.0 * (1 - math.exp(-steps * DT / p.motor_tau_s)), rel=1e-9
    )


def test_mixer_keeps_collective_when_saturated():
    p = VehicleParams()
    mixer = Mixer(p)
    out = mixer.rotor_thrust_n(15.0, np.array([3.0, 0.0, 1.0]))  # far beyond the motors
    assert out.min() >= 0.0 and out.max() <= p.max_thrust_per_rotor_n
    assert out.sum() == pytest.approx(15.0, rel=1e-6)
    alloc = p.allocation_matrix() @ out
    assert alloc[1] > 0  # still rolls the right way


def test_runs_are_deterministic():
    def final():
        p = VehicleParams()
        v = Quadrotor(p)
        c = CascadeController(p)
        _fly(v, c, FlightTarget(pos_enu_m=(0.5, -0.3, 1.0)), 3.0)
        return v.state.pos_enu_m.copy(), v.state.q_enu_flu_wxyz.copy()

    a, b = final(), final()
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def _simulate(seed: int):
    from tests_paths import PAPER_MISSION

    from rhtl.mission import load_mission
    from sitl.app import Simulation, SitlOptions
    from sitl.mavlink_link import UdpUrl

    sim = Simulation(
        load_mission(PAPER_MISSION),
        SitlOptions(
            mavlink=UdpUrl("udpout", "127.0.0.1", 9), gcs=None, camera=False, seed=seed,
            speed=None, gps_fix=True,
        ),
        None,
    )  # fmt: skip
    try:
        for _ in range(300):  # the filter aligns (1 s) and takes the GNSS fix
            sim.step()
        assert sim.truth()["estimator"]["aiding"] == "gps"
        sim.core.arm()
        sim.core.takeoff(1.0)
        for _ in range(500):
            sim.step()
        return sim.truth(), sim.last_mocap
    finally:
        sim.close()


def test_whole_simulation_is_deterministic_per_seed():
    (t1, m1), (t2, m2), (_, m3) = _simulate(7), _simulate(7), _simulate(8)
    assert t1 == t2 and m1 == m2
    assert m1.pos_enu_m != m3.pos_enu_m  # the mocap noise follows the seed
    assert t1["pos_enu_m"][2] == pytest.approx(1.0, abs=0.06)


def test_pacer_slows_down_instead_of_bursting():
    import threading
    import time
    from types import SimpleNamespace

    from sitl.app import Pacer

    sim = SimpleNamespace(links=[], service_mavlink=lambda: None)
    stop = threading.Event()
    pacer = Pacer(2.0, sim, max_lag_wall_s=0.05)
    pacer._wall0 = time.monotonic() - 1.0  # one wall second behind schedule at t = 0
    pacer.wait_for(0.0, stop)
    assert pacer.forgiven_wall_s > 0.9 and pacer.max_lag_wall_s > 0.9
    t0 = time.monotonic()
    pacer.wait_for(0.2, stop)  # 0.2 s of sim time at 2x: 0.1 s of wall time, not a burst
    assert 0.08 < time.monotonic() - t0 < 0.5
    catch_up = Pacer(2.0, sim, max_lag_wall_s=math.inf)
    catch_up._wall0 = time.monotonic() - 1.0
    t0 = time.monotonic()
    catch_up.wait_for(1.0, stop)  # still 0.5 s behind: returns at once to catch up
    assert time.monotonic() - t0 < 0.05 and catch_up.forgiven_wall_s == 0.0
