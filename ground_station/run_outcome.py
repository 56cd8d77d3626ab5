"""The outcome of a run: one status, one reason, one exit code (pure).

``rhtl run`` ends in exactly one of these (``summary.json``'s ``status``; ``end`` names the
abnormal end more finely, ``reason`` says it in words):

==============  ====  ==========================================================
status          exit  when
==============  ====  ==========================================================
``ok``          0     mission time over, no violation, no failsafe that landed
``violated``    4     the tracked vehicle entered an avoidance cell, whatever
                      else happened (the other end is kept in ``end``/``reason``)
``failsafe``    4     a flight failsafe ended the flight (``end`` = its kind:
                      ``mocap_lost``, ``mocap_fault``, ``link_lost``,
                      ``mode_lost``, ``disarmed_in_flight``, ``loop_died``,
                      ``loop_stalled``, ``latency_land``, ``clock_stopped``,
                      ``link_failed``, ...)
``aborted``     4     the planner aborted (no feasible plan, no observation)
``stuck``       4     the planner is stuck
``failed``      1     a part failed (a child exited, the autopilot refused,
                      an exception): ``end`` is ``child_exited``, ``exception``
``interrupted`` 130   Ctrl-C or SIGTERM (the vehicle landed first)
==============  ====  ==========================================================

Design decisions:

* A run with a violation is never ``ok`` (issue 13: 1,908 violations once ended ``ok``), and
  a flight that a failsafe landed is never ``ok`` even if the planner's loop ran to its end.
* Non-terminal failsafes (``mocap_stale``: zero velocity for a moment; ``geocage``: a hold
  instead of a setpoint; ``latency``: a slowdown; ``latency_hold``: a hold) are listed
  but do not change the status.
* Precedence: interrupted and failed keep their exit code (the operator or a broken part is
  the news), but their status becomes ``violated`` when there was a violation, with the
  exit code of the worse of the two (1 stays 1, 130 stays 130).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

EXIT_OK, EXIT_FAILED, EXIT_ABORTED, EXIT_INTERRUPTED = 0, 1, 4, 130

STATUS_EXIT = {
    "ok": EXIT_OK,
    "violated": EXIT_ABORTED,
    "failsafe": EXIT_ABORTED,
    "aborted": EXIT_ABORTED,
    "stuck": EXIT_ABORTED,
    "failed": EXIT_FAILED,
    "interrupted": EXIT_INTERRUPTED,
}

# failsafes after which the flight interface has started a landing (or lost the vehicle)
TERMINAL_FAILSAFES = frozenset(
    {
        "mocap_lost",
        "mocap_fault",
        "link_lost",
        "mode_lost",
        "land_failed",
        "disarmed_in_flight",
        "loop_died",
        "latency_land",
        "loop_stalled",
        "setup",
        "clock_stopped",
        "link_failed",
    }
)


@dataclass(frozen=True)
class Outcome:
    status: str
    reason: str
    end: str  # the finer name of how the run ended ("mission_time_over", a failsafe kind, ...)
    exit_code: int

    def to_json_dict(self) -> dict[str, Any]:
        return {"status": self.status, "reason": self.reason, "end": self.end}


def judged_violations(
    track: Sequence[Mapping[str, Any]] | None, truth: Sequence[Mapping[str, Any]] | None
) -> list[Mapping[str, Any]]:
    """The violations a run is judged on: those of the motion-capture track, or, when it
    shows none, those the SITL saw on the vehicle's true position (marked ``source``). A
    biased or forged tracker can keep the track out of a cell the vehicle flew through; in
    simulation the truth is known, so such a flight is not ``ok`` either."""
    if track:
        return list(track)
    return [{**v, "source": "sitl truth"} for v in truth or ()]


def judge_outcome(
    status: str,
    reason: str,
    violations: Sequence[Mapping[str, Any]],
    failsafes: Sequence[Any],
    end: str = "",
) -> Outcome:
    """The final outcome from the runner's own status, the violations found on the tracked
    path and the flight interface's failsafes."""
    if status not in STATUS_EXIT:
        status, reason, end = "failed", f"unknown run status {status!r}: {reason}", "exception"
    end = end or ("mission_time_over" if status == "ok" else status)
    terminal = [
        f for f in failsafes if isinstance(f, Mapping) and f.get("kind") in TERMINAL_FAILSAFES
    ]
    if status in ("ok", "aborted") and terminal:
        first = terminal[0]
        status, end = "failsafe", str(first["kind"])
        why = f"failsafe {first['kind']} at {first.get('t_s')} s: {first.get('detail', '')}"
        reason = why if not reason else f"{why}; then {reason}"
    code = STATUS_EXIT[status]
    if violations:
        v = violations[0]
        what = f"{len(violations)} violation(s), first in cell {v.get('cell')} at {v.get('t_s')} s"
        if v.get("source"):  # found on the SITL's true position, not on the tracked one
            what += f" (by the {v['source']}; the motion-capture track shows none)"
        reason = what if status == "ok" else f"{what}; run ended {status}: {reason}"
        code = max(code, EXIT_ABORTED) if code != EXIT_FAILED else code
        status = "violated"
    return Outcome(status, reason, end, code)
