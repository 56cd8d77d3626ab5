"""Plausibility of the motion-capture stream: a second line behind authentication (pure).

A pose that decodes (:mod:`rhtl.messages` bounds every field) may still be a lie: a forged
pose from another publisher, a replay, two streams interleaved on one key, or a tracker that
swapped rigid bodies. :class:`PosePlausibility` looks at each new pose against the previous
one and against the autopilot's own estimate, and names the first fault it finds:

* ``time_backwards``: capture time earlier than the previous pose's (a replay, or a second
  stream with another time base);
* ``time_jump``: capture time more than ``max_time_jump_s`` after the previous pose's (a
  stream that stalls that long has landed the vehicle already: mocap_lost at 0.5 s);
* ``seq_backwards``: sequence number below the previous one (two publishers' counters
  interleaved; a real stream only moves forward, with gaps for lost samples);
* ``too_fast``: the step from the previous pose implies a speed no quadrotor of this size
  flies in a lab (``max_speed_mps``, far above the vector field's speeds), allowing
  ``jump_noise_m`` of tracker noise;
* ``estimate_disagrees``: the horizontal distance between the pose and the autopilot's
  LOCAL_POSITION_NED, relative to the offset between the two frames learnt over the first
  ``baseline_samples`` airborne samples, stays above ``max_estimate_gap_m`` for
  ``estimate_gap_for_s``. PX4 checks external vision the same way from its side
  (EKF2's ``EKF2_EVP_GATE``, "gate size for vision position fusion", 5 SD by
  default, read into ``_params->ev_pos_innov_gate`` in src/modules/ekf2/EKF2.cpp): a measurement far from
  the prediction is rejected; here it ends the flight, because a forged pose is the threat.

The flight interface turns a fault into ``mocap_fault``: hold (zero velocity, mocap no longer
trusted), then land. Times are the poses' capture times; the caller passes clock time only
for the estimate window.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from rhtl.messages import MocapPose


@dataclass(frozen=True)
class PlausibilityLimits:
    max_speed_mps: float = 8.0
    jump_noise_m: float = 0.05
    max_estimate_gap_m: float = 0.35
    estimate_gap_for_s: float = 0.3
    baseline_samples: int = 10
    max_time_jump_s: float = 2.0  # longer gaps land on mocap_lost (0.5 s) long before


DEFAULT_PLAUSIBILITY = PlausibilityLimits()


@dataclass(frozen=True)
class PoseFault:
    kind: str  # time_backwards | seq_backwards | too_fast | estimate_disagrees | publisher
    detail: str


class PosePlausibility:
    """Feed every new pose to :meth:`check_pose` and, when the autopilot reports a position,
    :meth:`check_estimate`; each returns a :class:`PoseFault` or None."""

    def __init__(self, limits: PlausibilityLimits = DEFAULT_PLAUSIBILITY) -> None:
        self.limits = limits
        self._last: MocapPose | None = None
        self._offsets: list[tuple[float, float]] = []
        self._gap_since_s: float | None = None

    def check_pose(self, pose: MocapPose) -> PoseFault | None:
        last, self._last = self._last, pose
        if last is None:
            return None
        lim = self.limits
        if pose.t_s < last.t_s:
            return PoseFault(
                "time_backwards",
                f"pose captured at {pose.t_s:.3f} s after one at {last.t_s:.3f} s",
            )
        if pose.t_s - last.t_s > lim.max_time_jump_s:
            return PoseFault(
                "time_jump",
                f"pose captured {pose.t_s - last.t_s:.3f} s after the previous one "
                f"(bound {lim.max_time_jump_s} s)",
            )
        if pose.seq < last.seq:
            return PoseFault("seq_backwards", f"pose seq {pose.seq} after {last.seq}")
        step = math.dist(pose.pos_enu_m, last.pos_enu_m)
        dt = pose.t_s - last.t_s
        if step > lim.jump_noise_m + lim.max_speed_mps * dt:
            speed = math.inf if dt <= 0 else step / dt
            return PoseFault(
                "too_fast",
                f"pose moved {step:.2f} m in {dt * 1000:.0f} ms ({speed:.1f} m/s > "
                f"{lim.max_speed_mps:g} m/s)",
            )
        return None

    def check_estimate(
        self, t_s: float, pose: MocapPose, estimate_enu_m: Sequence[float]
    ) -> PoseFault | None:
        """Compare the pose with the autopilot's estimate (ENU, the autopilot's local frame)."""
        lim = self.limits
        off = (
            estimate_enu_m[0] - pose.pos_enu_m[0],
            estimate_enu_m[1] - pose.pos_enu_m[1],
        )
        if len(self._offsets) < lim.baseline_samples:
            self._offsets.append(off)
            return None
        bx = sorted(o[0] for o in self._offsets)[len(self._offsets) // 2]
        by = sorted(o[1] for o in self._offsets)[len(self._offsets) // 2]
        gap = math.hypot(off[0] - bx, off[1] - by)
        if gap <= lim.max_estimate_gap_m:
            self._gap_since_s = None
            return None
        if self._gap_since_s is None:
            self._gap_since_s = t_s
        if t_s - self._gap_since_s >= lim.estimate_gap_for_s:
            return PoseFault(
                "estimate_disagrees",
                f"motion capture {gap:.2f} m from the autopilot's estimate for "
                f"{t_s - self._gap_since_s:.2f} s (bound {lim.max_estimate_gap_m} m)",
            )
        return None
