"""The bundled software-in-the-loop quadrotor: rigid-body dynamics, a PX4-like (or
ArduPilot-like) autopilot speaking MAVLink on UDP, motion capture and a rendered downward
camera over the projected floor, published on zenoh on a simulated clock.

Parts (each injected into the next, nothing global):

* :mod:`sitl.vehicle` — the 6-DOF rigid body (truth), ENU world / FLU body.
* :mod:`sitl.position_control`, :mod:`sitl.attitude_control`, :mod:`sitl.controller` — the
  cascade of the paper's Sec. V-B.
* :mod:`sitl.autopilot` — behaviours (take-off, hold, external set point, land, RTL) and
  their timers; :mod:`sitl.estimator` — which estimates exist, from which sources;
  :mod:`sitl.params` — firmware defaults, reboot-required values, parameter files;
  :mod:`sitl.px4_dialect` / :mod:`sitl.ardupilot_dialect` — every firmware rule (modes,
  requirements, vision routing, origin/home, failsafes, streams, signing), each citing its
  source function, behind :class:`sitl.dialect.AutopilotDialect`.
* :mod:`sitl.mavlink_link` (UDP endpoint, signing, faults) and :mod:`sitl.mavlink_server`
  (telemetry, commands, params, time sync).
* :mod:`sitl.mocap`, :mod:`sitl.floor`, :mod:`sitl.camera`, :mod:`sitl.faults`.
* :mod:`sitl.app` (the loop and zenoh outputs), :mod:`sitl.cli` (``rhtl sitl``) and
  :mod:`sitl.testing` (start it from tests on free ports).

Frames: the world is ENU = the motion-capture frame = the mission's grid frame. The vehicle
starts landed at the centre of the mission's start cell heading +x (east). On MAVLink,
LOCAL_POSITION_NED is NED in the estimator's local frame (the vision frame indoors, the
start point outdoors); GLOBAL_POSITION_INT and HOME_POSITION exist only once an EKF origin
does (outdoors the first fix sets it at the start point, indoors SET_GPS_GLOBAL_ORIGIN).
"""
