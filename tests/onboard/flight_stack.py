"""A flight-interface stack on the bundled SITL for the onboard tests: the SITL on free
ports (indoors, configured with the lab parameter set unless told otherwise), a zenoh
session, the SITL's clock, motion capture, and the published setpoints and status."""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from onboard.flight_interface import FlightInterface
from onboard.mocap_forwarder import MocapSubscriber
from rhtl import keys
from rhtl.clock_source import follow_sim_clock
from rhtl.mission import load_mission
from rhtl.zenoh_config import open_session
from sitl.testing import start_sitl

ROOT = Path(__file__).resolve().parents[2]
LAB_PARAMS = {  # the shipped lab parameter sets (onboard.param_sets)
    "px4": ROOT / "onboard" / "params" / "px4_mocap.params",
    "ardupilot": ROOT / "onboard" / "params" / "ardupilot_mocap.parm",
}
MISSION_PATH = ROOT / "missions" / "paper.toml"
MISSION = load_mission(MISSION_PATH)
SPEED = 2.0  # slow enough that a loaded 2-core CI box does not starve the 100 ms mocap watchdog
KEY = "rhtl-test-signing-passphrase"


def serious(failsafes: tuple[dict[str, Any], ...]) -> list[dict[str, Any]]:
    """Failsafes other than a brief motion-capture blip (zero velocity for a few setpoints).
    At --speed 2 the 100 ms watchdog is 50 ms of wall time, which a loaded CI box can
    exceed between two processes; an abort (mocap_lost, 500 ms) still counts."""
    return [f for f in failsafes if f["kind"] != "mocap_stale"]


@dataclass
class Stack:
    handle: Any
    session: Any
    clock: Any
    poses: MocapSubscriber
    setpoints: list[dict[str, Any]]
    status: list[dict[str, Any]]


@contextlib.contextmanager
def sitl_stack(
    autopilot: str = "px4", extra: tuple[str, ...] = (), lab: bool = True
) -> Iterator[Stack]:
    args = ["--params", str(LAB_PARAMS[autopilot])] if lab else []
    handle = start_sitl(
        MISSION_PATH, speed=SPEED, autopilot=autopilot, extra_args=[*args, *extra], timeout_s=30
    )
    try:
        session = open_session(connect=[handle.zenoh_endpoint])
        try:
            clock, _clock_sub = follow_sim_clock(session, 20.0)
            poses = MocapSubscriber(session, clock)
            assert poses.wait_first(10.0) is not None, "no mocap pose from the SITL"
            setpoints: list[dict[str, Any]] = []
            status: list[dict[str, Any]] = []
            subs = [
                session.declare_subscriber(
                    keys.flight_setpoint(),
                    lambda s: setpoints.append(json.loads(s.payload.to_bytes())),
                ),
                session.declare_subscriber(
                    keys.flight_status(), lambda s: status.append(json.loads(s.payload.to_bytes()))
                ),
            ]
            yield Stack(handle, session, clock, poses, setpoints, status)
            for sub in subs:
                sub.undeclare()
            clock.close()
        finally:
            session.close()
    finally:
        handle.stop()


def interface(st: Stack, backend: Any, pose_source: Any = None, **kw: Any) -> FlightInterface:
    return FlightInterface(
        backend,
        MISSION.grid,
        MISSION.vehicle.altitude_m,
        st.clock,
        pose_source or st.poses,
        session=st.session,
        **kw,
    )


@contextlib.contextmanager
def airborne(st: Stack, backend: Any, **kw: Any) -> Iterator[FlightInterface]:
    """A flight interface (see :func:`interface`) that has taken off; on the way out it
    lands and closes ``backend``, whatever happened."""
    fi = interface(st, backend, **kw)
    try:
        fi.take_off()
        yield fi
    finally:
        fi.land()
        backend.close()
