"""Every zenoh key expression of the stack, built in one place.

Scheme: ``rhtl/<vehicle>/<part>/<topic>`` for per-vehicle data and ``rhtl/sim/<topic>``
for what only a simulator publishes. ``vehicle`` defaults to ``quad``; a lab flying
several vehicles gives each its own name.

:func:`role_traffic` says which process (role) publishes, subscribes to, serves and
queries each key. The zenoh access rules of :mod:`rhtl.security` are generated from it and
nothing else, so a process that starts using a key must be listed there, or a secured run
drops that traffic.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

DEFAULT_VEHICLE = "quad"
_NAME_RE = re.compile(r"^[A-Za-z0-9_\-]+$")


def _check(vehicle: str) -> str:
    if not _NAME_RE.match(vehicle):
        raise ValueError(f"vehicle name {vehicle!r}: expected letters, digits, '_' or '-'")
    return vehicle


def mocap_pose(vehicle: str = DEFAULT_VEHICLE) -> str:
    """Motion-capture rigid-body pose (:class:`rhtl.messages.MocapPose`)."""
    return f"rhtl/{_check(vehicle)}/mocap/pose"


def camera_frame(vehicle: str = DEFAULT_VEHICLE) -> str:
    """Downward camera frames (:class:`rhtl.messages.CameraFrame`)."""
    return f"rhtl/{_check(vehicle)}/camera/frame"


def vision_observation(vehicle: str = DEFAULT_VEHICLE) -> str:
    """What the vision process senses in the window (:class:`rhtl.messages.Observation`)."""
    return f"rhtl/{_check(vehicle)}/vision/observation"


def planner_decision(vehicle: str = DEFAULT_VEHICLE) -> str:
    """The planner's commands to the flight interface
    (:class:`rhtl.onboard_messages.FlightCommand`)."""
    return f"rhtl/{_check(vehicle)}/planner/decision"


def planner_claim(vehicle: str = DEFAULT_VEHICLE) -> str:
    """A fleet planner's claims on service requests, with its reservation (JSON: the
    vehicle's cell and next cell, live claims, released and served requests, the stamp)."""
    return f"rhtl/{_check(vehicle)}/planner/claim"


def planner_heartbeat(vehicle: str = DEFAULT_VEHICLE) -> str:
    """The planner is alive (:class:`rhtl.onboard_messages.PlannerHeartbeat`)."""
    return f"rhtl/{_check(vehicle)}/planner/heartbeat"


def onboard_state(vehicle: str = DEFAULT_VEHICLE) -> str:
    """The flight interface's state at 10 Hz, its heartbeat
    (:class:`rhtl.onboard_messages.OnboardState`)."""
    return f"rhtl/{_check(vehicle)}/onboard/state"


def onboard_arrival(vehicle: str = DEFAULT_VEHICLE) -> str:
    """A command finished: the cell reached (:class:`rhtl.onboard_messages.Arrival`)."""
    return f"rhtl/{_check(vehicle)}/onboard/arrival"


def lockstep_ack(vehicle: str = DEFAULT_VEHICLE) -> str:
    """The flight interface's answer to the SITL's ticks under ``--lockstep``
    (:class:`rhtl.lockstep.LockstepAck`)."""
    return f"rhtl/{_check(vehicle)}/onboard/lockstep"


def lockstep_step(vehicle: str = DEFAULT_VEHICLE) -> str:
    """The SITL's steps under ``--lockstep`` (:class:`rhtl.lockstep.StepTick`)."""
    return f"rhtl/{_check(vehicle)}/sim/lockstep"


def lockstep_planner(vehicle: str = DEFAULT_VEHICLE) -> str:
    """The planner's answer to the SITL's frames under ``--lockstep``
    (:class:`rhtl.lockstep.PlannerAck`)."""
    return f"rhtl/{_check(vehicle)}/planner/lockstep"


def flight_setpoint(vehicle: str = DEFAULT_VEHICLE) -> str:
    """Velocity setpoints sent to the autopilot (JSON), for recording and monitoring."""
    return f"rhtl/{_check(vehicle)}/flight/setpoint"


def flight_status(vehicle: str = DEFAULT_VEHICLE) -> str:
    """Flight-interface safety state and transitions (JSON)."""
    return f"rhtl/{_check(vehicle)}/flight/status"


def sim_clock() -> str:
    """The simulated clock (:class:`rhtl.messages.ClockTick`); real runs publish none."""
    return "rhtl/sim/clock"


def sim_floor() -> str:
    """Ground truth of the projected floor (:class:`rhtl.messages.FloorTruth`)."""
    return "rhtl/sim/floor"


def sim_control() -> str:
    """Queryable for SITL control (fault injection, ground truth) from tests."""
    return "rhtl/sim/control"


# ----------------------------------------------------------------------------- who uses what


@dataclass(frozen=True)
class RoleTraffic:
    """What one role's process does on zenoh. ``publishes`` and ``serves`` are exclusive
    grants: a key no role lists there is one nobody may put or answer."""

    publishes: tuple[str, ...] = ()
    subscribes: tuple[str, ...] = ()
    serves: tuple[str, ...] = ()  # queryables it declares and answers
    queries: tuple[str, ...] = ()  # queryables it may query


def role_traffic(vehicle: str = DEFAULT_VEHICLE) -> dict[str, RoleTraffic]:
    """Each role's traffic, read from the code that declares the publishers, subscribers and
    queryables (``docs/architecture.md`` lists the call sites):

    * ``ground`` (``rhtl run``, ``rhtl fly``): decisions, planner heartbeats, (a fleet)
      claims and (``--lockstep``) its acks out; poses, observations, the onboard state, arrivals, setpoints and status,
      frames (recorded), the clock and the floor in.
    * ``onboard`` (``rhtl onboard``, the flight interface): state, arrivals, setpoints,
      status and (``--lockstep``) its acks out; decisions, planner heartbeats, poses and the clock in.
    * ``vision``: observations out; poses and frames in.
    * ``mocap`` (the motion-capture bridge) and ``camera``: their one stream out.
    * ``sitl``: poses, frames, clock and floor out; serves the control queryable; under
      ``--lockstep`` the flight interface's and the planner's acks and the observations in.
    * ``test``: everything in, and the SITL's control queryable; publishes nothing.
    """
    pose, frame = mocap_pose(vehicle), camera_frame(vehicle)
    observation, decision = vision_observation(vehicle), planner_decision(vehicle)
    claim = planner_claim(vehicle)
    setpoint, status = flight_setpoint(vehicle), flight_status(vehicle)
    heartbeat, state, arrival = (
        planner_heartbeat(vehicle), onboard_state(vehicle), onboard_arrival(vehicle)
    )  # fmt: skip
    lockstep, planner_lockstep = lockstep_ack(vehicle), lockstep_planner(vehicle)
    step = lockstep_step(vehicle)
    table = {
        "ground": RoleTraffic(
            publishes=(decision, heartbeat, claim, planner_lockstep),
            subscribes=(
                *(pose, observation, setpoint, status, state, arrival, frame),
                *(sim_clock(), sim_floor()),
            ),
        ),
        "onboard": RoleTraffic(
            publishes=(setpoint, status, state, arrival, lockstep),
            subscribes=(pose, sim_clock(), decision, heartbeat, step),
        ),
        "vision": RoleTraffic(publishes=(observation,), subscribes=(pose, frame, step)),
        "mocap": RoleTraffic(publishes=(pose,)),
        "camera": RoleTraffic(publishes=(frame,)),
        "sitl": RoleTraffic(
            publishes=(pose, frame, sim_clock(), sim_floor(), step),
            subscribes=(lockstep, planner_lockstep, observation),  # --lockstep: the answers
            serves=(sim_control(),),
        ),
    }
    everything = tuple(dict.fromkeys(k for t in table.values() for k in t.publishes))
    table["test"] = RoleTraffic(subscribes=everything, queries=(sim_control(),))
    return table


def for_every_vehicle(key: str, vehicle: str = DEFAULT_VEHICLE) -> str:
    """``key`` as built for ``vehicle``, with the vehicle as zenoh's ``*``: the key expression
    that matches the same topic of every vehicle (``rhtl/*/mocap/pose``). ``rhtl/sim/*``
    keys are returned as they are."""
    prefix = f"rhtl/{_check(vehicle)}/"
    return "rhtl/*/" + key[len(prefix) :] if key.startswith(prefix) else key
