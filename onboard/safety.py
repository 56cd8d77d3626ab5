"""The flight-safety state machine and the checks that drive it (pure: time is passed in).

States: ``disarmed → arming → taking_off → flying ⇄ holding → landing → landed``, and
``emergency`` when the link to the autopilot is lost (then only the autopilot's own
failsafe can act; we report it). Every transition is recorded with its clock time and a
reason, logged, and handed to listeners (the flight interface publishes them on
:func:`rhtl.keys.flight_status`).

Checks, evaluated by the control loop at every setpoint (:meth:`SafetyMonitor.assess`):

* motion capture stale for more than ``mocap_zero_s`` (100 ms) → command zero velocity;
  for more than ``mocap_land_s`` (500 ms) → land;
* planner silent (no new target) for ``planner_silent_s`` → ``holding`` in the current
  cell with the invariance field (the vehicle holds either way; the state says why);
* link lost (no valid message from the autopilot for ``link_lost_s``) → ``emergency``, reported;
* autopilot left the offboard mode on its own → land;
* geocage (grid grown by ``geocage_margin_m``): a setpoint that would carry the vehicle out
  within ``geocage_lookahead_s`` is replaced by a hold, and a vehicle outside it lands.

Decisions return an :class:`Action`; the loop carries it out. Any abort lands.
"""

from __future__ import annotations

import enum
import logging
from collections.abc import Callable
from dataclasses import dataclass

from onboard.errors import OnboardError
from onboard.vector_field import Point, Rect

log = logging.getLogger(__name__)


class State(enum.Enum):
    DISARMED = "disarmed"
    ARMING = "arming"
    TAKING_OFF = "taking_off"
    FLYING = "flying"
    HOLDING = "holding"
    LANDING = "landing"
    LANDED = "landed"
    EMERGENCY = "emergency"


_ALLOWED: dict[State, frozenset[State]] = {
    State.DISARMED: frozenset({State.ARMING}),
    State.ARMING: frozenset({State.TAKING_OFF, State.DISARMED, State.LANDING, State.EMERGENCY}),
    State.TAKING_OFF: frozenset({State.FLYING, State.HOLDING, State.LANDING, State.EMERGENCY}),
    State.FLYING: frozenset({State.HOLDING, State.LANDING, State.EMERGENCY}),
    State.HOLDING: frozenset({State.FLYING, State.LANDING, State.EMERGENCY}),
    State.LANDING: frozenset({State.LANDED, State.EMERGENCY}),
    State.LANDED: frozenset({State.DISARMED, State.ARMING}),
    State.EMERGENCY: frozenset({State.LANDING, State.LANDED, State.DISARMED}),
}

AIRBORNE = frozenset({State.TAKING_OFF, State.FLYING, State.HOLDING})


class Action(enum.Enum):
    FOLLOW = "follow"  # fly the field
    ZERO_VELOCITY = "zero_velocity"  # mocap briefly stale
    HOLD = "hold"  # invariance field in the current cell
    LAND = "land"  # abort
    REPORT = "report"  # link lost: nothing we send arrives


@dataclass(frozen=True)
class SafetyLimits:
    mocap_zero_s: float = 0.1
    mocap_land_s: float = 0.5
    planner_silent_s: float = 2.0
    link_lost_s: float = 1.5
    geocage_margin_m: float = 0.3
    geocage_lookahead_s: float = 0.5


DEFAULT_LIMITS = SafetyLimits()


@dataclass(frozen=True)
class Transition:
    t_s: float
    from_state: State
    to_state: State
    reason: str

    def to_json_dict(self) -> dict[str, object]:
        return {
            "t_s": round(self.t_s, 4),
            "from": self.from_state.value,
            "to": self.to_state.value,
            "reason": self.reason,
        }


@dataclass(frozen=True)
class Verdict:
    action: Action
    reason: str = ""


class IllegalTransition(OnboardError, RuntimeError):
    pass


class SafetyMonitor:
    """Holds the state, the geocage and the failsafe history."""

    def __init__(self, grid_extent: Rect, limits: SafetyLimits = DEFAULT_LIMITS) -> None:
        self.limits = limits
        self.geocage = grid_extent.grown(limits.geocage_margin_m)
        self.state = State.DISARMED
        self.transitions: list[Transition] = []
        self.failsafes: list[dict[str, object]] = []
        self._listeners: list[Callable[[Transition], None]] = []
        self._mocap_zeroing = False

    def add_listener(self, fn: Callable[[Transition], None]) -> None:
        self._listeners.append(fn)

    def transition(self, to: State, t_s: float, reason: str) -> Transition | None:
        """Move to ``to`` (no-op if already there); raises :class:`IllegalTransition`."""
        if to == self.state:
            return None
        if to not in _ALLOWED[self.state]:
            raise IllegalTransition(f"{self.state.value} -> {to.value} is not allowed ({reason})")
        tr = Transition(t_s, self.state, to, reason)
        self.state = to
        self.transitions.append(tr)
        log.info("safety %s -> %s at %.3f s: %s", tr.from_state.value, to.value, t_s, reason)
        for fn in self._listeners:
            fn(tr)
        return tr

    def record_failsafe(self, t_s: float, kind: str, detail: str, dedupe: bool = True) -> None:
        """Record a failsafe (with ``dedupe``, a repeat of the last kind is not recorded)."""
        if dedupe and self.failsafes and self.failsafes[-1]["kind"] == kind:
            return
        self.failsafes.append({"t_s": round(t_s, 4), "kind": kind, "detail": detail})
        log.warning("failsafe %s at %.3f s: %s", kind, t_s, detail)

    # -- checks
    def in_geocage(self, pos_enu_m: Point) -> bool:
        return self.geocage.contains(pos_enu_m)

    def assess(
        self,
        t_s: float,
        mocap_age_s: float | None,
        link_age_s: float | None,
        planner_age_s: float | None,
        pos_enu_m: Point | None,
        offboard: bool = True,
    ) -> Verdict:
        """What the control loop must do now. Records failsafes and transitions.

        ``*_age_s`` are the time since the last mocap pose / heartbeat / planner target
        (None: never). ``offboard`` is False once the autopilot reports another mode."""
        lim = self.limits
        if self.state not in AIRBORNE:
            return Verdict(Action.FOLLOW)
        if link_age_s is None or link_age_s > lim.link_lost_s:
            detail = f"no message from the autopilot for {link_age_s if link_age_s is not None else float('inf'):.2f} s"
            self.record_failsafe(t_s, "link_lost", detail)
            self.transition(
                State.EMERGENCY,
                t_s,
                f"link to the autopilot lost ({detail}); autopilot failsafe in charge",
            )
            return Verdict(Action.REPORT, detail)
        if mocap_age_s is None or mocap_age_s > lim.mocap_land_s:
            detail = (
                "no motion capture"
                if mocap_age_s is None
                else f"motion capture stale for {mocap_age_s * 1000:.0f} ms"
            )
            self.record_failsafe(t_s, "mocap_lost", detail)
            return Verdict(Action.LAND, detail)
        if not offboard:
            self.record_failsafe(t_s, "mode_lost", "autopilot left offboard control")
            return Verdict(Action.LAND, "autopilot left offboard control")
        if mocap_age_s > lim.mocap_zero_s:
            if not self._mocap_zeroing:
                self._mocap_zeroing = True
                detail = f"motion capture stale for {mocap_age_s * 1000:.0f} ms; zero velocity"
                self.record_failsafe(
                    t_s, "mocap_stale", detail, dedupe=False
                )  # gated: once per episode
            return Verdict(Action.ZERO_VELOCITY, "motion capture stale")
        self._mocap_zeroing = False
        if pos_enu_m is not None and not self.in_geocage(pos_enu_m):
            detail = f"position {[round(float(c), 3) for c in pos_enu_m[:2]]} outside the geocage"
            self.record_failsafe(t_s, "geocage", detail)
            return Verdict(Action.LAND, detail)
        if (
            planner_age_s is not None
            and planner_age_s > lim.planner_silent_s
            and self.state == State.FLYING
        ):
            self.transition(
                State.HOLDING,
                t_s,
                f"planner silent for {planner_age_s:.1f} s; holding in the current cell",
            )
        return Verdict(Action.FOLLOW)

    def guard_setpoint(self, pos_enu_m: Point, vel_enu_mps: Point) -> bool:
        """True if following ``vel_enu_mps`` from ``pos_enu_m`` for the look-ahead stays
        inside the geocage; False means the caller must hold instead."""
        dt = self.limits.geocage_lookahead_s
        ahead = (pos_enu_m[0] + vel_enu_mps[0] * dt, pos_enu_m[1] + vel_enu_mps[1] * dt)
        return self.geocage.contains(ahead)
