"""Fault injection: MAVLink loss and latency per direction, motion-capture dropouts and
jumps, camera frame drops.

Design decisions:

* One :class:`FaultConfig` (frozen) describes the faults; :class:`FaultInjector` applies it
  and can be reconfigured while running (:meth:`FaultInjector.configure`, thread-safe), from
  the command line (``--mavlink-loss-in`` ...), from Python in-process, or remotely through
  the SITL's zenoh control queryable (see :mod:`sitl.app`).
* "in" is towards the vehicle (client → SITL), "out" is from the vehicle (SITL → client).
* Latency is on the simulated clock, like everything else in the SITL, so it scales with
  ``--speed`` as the rest of the world does.
* Random draws come from the generator the SITL seeds, so a run is reproducible.
* A motion-capture *jump* (``mocap_jump_windows_s``) adds ``mocap_jump_enu_m`` to every
  sample captured in the window, from the one legitimate publisher: what a tracker does
  when it swaps two rigid bodies or relabels markers. It is the fault a consumer can only
  catch by plausibility (the step implies a speed no vehicle flies), not by authentication.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

MAX_LATENCY_S = 60.0  # a latency beyond a minute is a lost link: inject loss instead


@dataclass(frozen=True)
class FaultConfig:
    mavlink_in_loss: float = 0.0  # probability of dropping each packet towards the vehicle
    mavlink_out_loss: float = 0.0  # ... from the vehicle
    mavlink_in_latency_s: float = 0.0
    mavlink_out_latency_s: float = 0.0
    mocap_dropout_rate: float = 0.0  # probability of losing each motion-capture sample
    mocap_dropout_windows_s: tuple[
        tuple[float, float], ...
    ] = ()  # [t0, t1) of sim time with no mocap
    mocap_jump_windows_s: tuple[tuple[float, float], ...] = ()  # [t0, t1): poses offset
    mocap_jump_enu_m: tuple[float, float, float] = (2.0, 0.0, 0.0)  # ... by this much
    camera_drop_rate: float = 0.0  # probability of losing each camera frame

    def __post_init__(self) -> None:
        # values also arrive as JSON from the control queryable: a type is checked before
        # a comparison ("nan" as a string once answered with Python's TypeError text)
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name.endswith(("_loss", "_rate", "_latency_s")) and (
                isinstance(v, bool) or not isinstance(v, int | float)
            ):
                raise ValueError(f"fault {f.name}: expected a number, got {v!r:.40}")
        for name in (
            "mavlink_in_loss",
            "mavlink_out_loss",
            "mocap_dropout_rate",
            "camera_drop_rate",
        ):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"fault {name}: expected a probability in [0, 1], got {v}")
        for name in ("mavlink_in_latency_s", "mavlink_out_latency_s"):
            if not 0.0 <= getattr(self, name) <= MAX_LATENCY_S:
                raise ValueError(
                    f"fault {name}: expected a latency in [0, {MAX_LATENCY_S:g}] s, "
                    f"got {getattr(self, name)}"
                )
        for name in ("mocap_dropout_windows_s", "mocap_jump_windows_s"):
            for w in getattr(self, name):
                if len(w) != 2 or not all(math.isfinite(x) for x in w) or w[1] < w[0]:
                    raise ValueError(
                        f"fault {name}: expected [t0, t1] with t1 >= t0, got {list(w)}"
                    )
        j = self.mocap_jump_enu_m
        if len(j) != 3 or not all(math.isfinite(x) and abs(x) <= 1e3 for x in j):
            raise ValueError(
                f"fault mocap_jump_enu_m: expected [east, north, up] in metres, got {list(j)}"
            )

    def replace(self, **changes: Any) -> FaultConfig:
        """A copy with ``changes``; unknown names raise ValueError."""
        known = {f.name for f in dataclasses.fields(self)}
        for k in changes:
            if k not in known:
                raise ValueError(
                    f"unknown fault {k!r} (expected one of: {', '.join(sorted(known))})"
                )
        try:
            for name in ("mocap_dropout_windows_s", "mocap_jump_windows_s"):
                if name in changes:
                    changes[name] = tuple(tuple(float(x) for x in w) for w in changes[name])
            if "mocap_jump_enu_m" in changes:
                changes["mocap_jump_enu_m"] = tuple(float(x) for x in changes["mocap_jump_enu_m"])
        except (TypeError, ValueError, OverflowError) as exc:
            raise ValueError(f"faults: expected lists of numbers ({exc})") from None
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for name in ("mocap_dropout_windows_s", "mocap_jump_windows_s"):
            d[name] = [list(w) for w in getattr(self, name)]
        d["mocap_jump_enu_m"] = list(self.mocap_jump_enu_m)
        return d


def _in_windows(t_s: float, windows: tuple[tuple[float, float], ...]) -> bool:
    return any(t0 <= t_s < t1 for t0, t1 in windows)


class FaultInjector:
    def __init__(self, config: FaultConfig, rng: np.random.Generator) -> None:
        self._config = config
        self._rng = rng
        self._lock = threading.Lock()
        self.counts = {
            "mavlink_in_dropped": 0,
            "mavlink_out_dropped": 0,
            "mocap_dropped": 0,
            "mocap_jumped": 0,
            "camera_dropped": 0,
        }

    @property
    def config(self) -> FaultConfig:
        return self._config

    def configure(self, **changes: Any) -> FaultConfig:
        with self._lock:
            self._config = self._config.replace(**changes)
            return self._config

    def _draw(self, p: float) -> bool:
        return p > 0.0 and self._rng.random() < p

    def drop_mavlink(self, direction: str) -> bool:
        p = self._config.mavlink_in_loss if direction == "in" else self._config.mavlink_out_loss
        dropped = self._draw(p)
        if dropped:
            self.counts[f"mavlink_{direction}_dropped"] += 1
        return dropped

    def mavlink_latency_s(self, direction: str) -> float:
        return (
            self._config.mavlink_in_latency_s
            if direction == "in"
            else self._config.mavlink_out_latency_s
        )

    def drop_mocap(self, t_s: float) -> bool:
        c = self._config
        dropped = _in_windows(t_s, c.mocap_dropout_windows_s) or self._draw(c.mocap_dropout_rate)
        if dropped:
            self.counts["mocap_dropped"] += 1
        return dropped

    def mocap_jump_enu_m(self, t_s: float) -> tuple[float, float, float] | None:
        """The offset of a sample captured at ``t_s``, or None (no jump then)."""
        c = self._config
        if not _in_windows(t_s, c.mocap_jump_windows_s):
            return None
        self.counts["mocap_jumped"] += 1
        return c.mocap_jump_enu_m

    def drop_camera_frame(self) -> bool:
        dropped = self._draw(self._config.camera_drop_rate)
        if dropped:
            self.counts["camera_dropped"] += 1
        return dropped
