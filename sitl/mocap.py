"""Simulated motion capture: the rigid body's pose at 120 Hz of simulated time.

Design decisions:

* Samples are taken from the true state at capture times ``k / rate_hz`` and stamped with
  the capture time ``t_s``; they are delivered ``latency_s`` later (as a real system's
  processing and network delay), so a consumer sees ``now - t_s ≈ latency``.
* Noise: isotropic Gaussian on the position (``pos_noise_m``, 1 σ per axis) and a small
  random rotation (``att_noise_rad``, 1 σ per axis) on the attitude. Optitrack reaches
  sub-millimetre precision; the defaults are 0.5 mm and 0.002 rad.
* Frame: ENU world (the grid frame of the mission), body FLU, quaternion (w, x, y, z) —
  exactly :class:`rhtl.messages.MocapPose`, the same message the real Optitrack bridge sends.
* Dropouts come from :class:`sitl.faults.FaultInjector`: a dropped sample is never sent and
  its sequence number is skipped, so consumers can count the gap. So do jumps: a sample
  captured in a jump window is offset (a tracker that swapped rigid bodies).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rhtl.frames import quat_multiply
from rhtl.messages import MocapPose
from sitl.faults import FaultInjector
from sitl.vehicle import VehicleState


@dataclass(frozen=True)
class MocapConfig:
    rate_hz: float = 120.0
    pos_noise_m: float = 0.0005
    att_noise_rad: float = 0.002
    latency_s: float = 0.005

    def __post_init__(self) -> None:
        if self.rate_hz <= 0:
            raise ValueError(f"mocap rate_hz: expected > 0, got {self.rate_hz}")
        if self.pos_noise_m < 0 or self.att_noise_rad < 0 or self.latency_s < 0:
            raise ValueError("mocap noise and latency: expected values >= 0")


class MocapSystem:
    def __init__(
        self,
        config: MocapConfig,
        faults: FaultInjector,
        rng: np.random.Generator,
        publish: Callable[[MocapPose], None],
    ) -> None:
        self.config = config
        self._faults = faults
        self._rng = rng
        self._publish = publish
        self._period_s = 1.0 / config.rate_hz
        self._k = 0  # index of the next capture
        self._pending: deque[tuple[float, MocapPose]] = deque()
        self.published = 0
        self._noise = np.empty((0, 6))
        self._noise_i = 0

    def step(self, t_s: float, state: VehicleState) -> None:
        """Capture every sample due by ``t_s`` (from the state at this step) and deliver those
        whose latency has elapsed."""
        while self._k * self._period_s <= t_s + 1e-9:
            t_cap = self._k * self._period_s
            seq = self._k
            self._k += 1
            if self._faults.drop_mocap(t_cap):
                continue
            self._pending.append((t_cap + self.config.latency_s, self._sample(t_cap, seq, state)))
        while self._pending and self._pending[0][0] <= t_s + 1e-9:
            _, pose = self._pending.popleft()
            self._publish(pose)
            self.published += 1

    def _sample(self, t_s: float, seq: int, state: VehicleState) -> MocapPose:
        c = self.config
        if self._noise_i >= len(self._noise):  # draw noise in blocks: one RNG call per second
            self._noise = self._rng.standard_normal((128, 6))
            self._noise_i = 0
        noise = self._noise[self._noise_i]
        self._noise_i += 1
        pos = state.pos_enu_m
        if c.pos_noise_m > 0:
            pos = pos + c.pos_noise_m * noise[:3]
        jump = self._faults.mocap_jump_enu_m(t_s)
        if jump is not None:
            pos = pos + np.asarray(jump)
        q = tuple(float(x) for x in state.q_enu_flu_wxyz)
        if c.att_noise_rad > 0:
            rv = c.att_noise_rad * noise[3:]
            angle = float(np.linalg.norm(rv))
            if angle > 0:
                ax = rv / angle
                dq = (math.cos(angle / 2), *(math.sin(angle / 2) * ax))
                q = quat_multiply(q, dq)
        return MocapPose(
            t_s=t_s,
            pos_enu_m=(float(pos[0]), float(pos[1]), float(pos[2])),
            quat_enu_flu_wxyz=q,  # type: ignore[arg-type]
            seq=seq,
        )
