"""The onboard autopilot dialects and rhtl's identity, checked against the MAVLink numbers
in the firmware and the MAVLink definitions (not against each other)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.ardupilot_dialect import ArduPilotDialect
from onboard.backend import VisionPose
from onboard.dialect import LOCAL_READY, estimator_missing
from onboard.dialects import dialect_for
from onboard.identity import IdentityError, MavIdentity
from onboard.px4_dialect import Px4Dialect
from rhtl.frames import quat_from_euler


def test_dialects_are_chosen_from_the_heartbeat() -> None:
    assert dialect_for(12).name == "px4"  # MAV_AUTOPILOT_PX4
    assert dialect_for(3).name == "ardupilot"  # MAV_AUTOPILOT_ARDUPILOTMEGA
    assert dialect_for(8) is None  # MAV_AUTOPILOT_INVALID


def test_mode_encodings_are_the_firmwares() -> None:
    px4, ap = Px4Dialect(), ArduPilotDialect()
    # px4_custom_mode.h: main << 16 | sub << 24; OFFBOARD main 6, AUTO 4 with LOITER 3
    assert px4.mode_name(6 << 16) == "OFFBOARD"
    assert px4.mode_name((4 << 16) | (3 << 24)) == "AUTO.LOITER"
    assert px4.set_mode_params("AUTO.TAKEOFF") == (1.0, 4.0, 2.0)
    # ArduCopter mode numbers
    assert ap.mode_name(4) == "GUIDED" and ap.mode_name(9) == "LAND"
    assert ap.set_mode_params("GUIDED") == (1.0, 4.0, 0.0)
    with pytest.raises(KeyError):
        px4.set_mode_params("GUIDED")


def _pose(yaw_ned_rad: float, vel_ned: tuple[float, float, float]) -> VisionPose:
    q = quat_from_euler(0.0, 0.0, yaw_ned_rad)
    return VisionPose(
        t_usec=7, pos_ned_m=(1.0, 2.0, -1.2), quat_ned_frd_wxyz=q, vel_ned_mps=vel_ned
    )


def test_odometry_is_what_each_receiver_fuses() -> None:
    pose = _pose(math.pi / 2, (0.0, 0.5, 0.0))  # facing east, moving east
    px4 = Px4Dialect().odometry(pose)
    ap = ArduPilotDialect().odometry(pose)
    # PX4: LOCAL_NED pose (vision yaw aligned to "north"), BODY_FRD velocity, VISION(2)
    assert (px4["frame_id"], px4["child_frame_id"], px4["estimator_type"]) == (1, 12, 2)
    # ArduPilot handle_odometry: LOCAL_FRD (20) and BODY_FRD (12), nothing else
    assert (ap["frame_id"], ap["child_frame_id"]) == (20, 12)
    for f in (px4, ap):
        assert (f["x"], f["y"], f["z"]) == (1.0, 2.0, -1.2)
        # moving east while facing east is moving forward: +x of the body
        assert np.allclose((f["vx"], f["vy"], f["vz"]), (0.5, 0.0, 0.0), atol=1e-9)
        assert all(math.isnan(f[k]) for k in ("rollspeed", "pitchspeed", "yawspeed"))
        assert (
            f["pose_covariance"][0] == pytest.approx(1e-4) and len(f["velocity_covariance"]) == 21
        )


def test_estimator_flags_say_what_is_missing() -> None:
    assert estimator_missing(LOCAL_READY) == []
    assert "local horizontal position" in estimator_missing(LOCAL_READY & ~8)
    assert "aiding (constant-position mode)" in estimator_missing(LOCAL_READY | 128)
    assert "initialisation" in estimator_missing(LOCAL_READY | 1024)


def test_takeoff_altitude_conventions() -> None:
    assert Px4Dialect().takeoff_param7(1.2, 10.0) == pytest.approx(11.2)  # AMSL
    assert math.isnan(Px4Dialect().takeoff_param7(1.2, None))
    assert ArduPilotDialect().takeoff_param7(1.2, 10.0) == 1.2  # above home


@pytest.mark.parametrize(
    ("sysid", "compid", "owner"),
    [
        (255, 190, "QGroundControl"),
        (245, 190, "MAVSDK's ground"),
        (1, 195, "MAVSDK's companion"),
        (1, 1, "the autopilot"),
    ],
)
def test_identities_of_others_are_refused(sysid: int, compid: int, owner: str) -> None:
    with pytest.raises(IdentityError, match=owner):
        MavIdentity(sysid, compid)


def test_default_identities_say_what_rhtl_is() -> None:
    ground, onboard = MavIdentity.ground(), MavIdentity.onboard()
    assert (ground.sysid, ground.compid, ground.mav_type) == (254, 190, 6)  # MAV_TYPE_GCS
    assert (onboard.sysid, onboard.compid, onboard.mav_type) == (254, 191, 18)  # ONBOARD_CONTROLLER
    with pytest.raises(IdentityError, match=r"1\.\.255"):
        MavIdentity(0, 190)
