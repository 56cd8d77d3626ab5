"""The run's outcome: never ``ok`` with a violation or after a failsafe landing."""

import pytest

from ground_station.run_outcome import judge_outcome

V = [{"cell": [3, 4], "t_s": 12.0}] * 3
LAND = [{"t_s": 5.0, "kind": "mocap_lost", "detail": "stale"}]
STALE = [{"t_s": 5.0, "kind": "mocap_stale", "detail": "zero"}]


@pytest.mark.parametrize(
    ("status", "violations", "failsafes", "want_status", "want_code"),
    [
        ("ok", [], [], "ok", 0),
        ("ok", [], STALE, "ok", 0),
        ("ok", V, [], "violated", 4),  # issue 13: 1,908 violations ended "ok"
        ("aborted", V, [], "violated", 4),
        ("ok", [], LAND, "failsafe", 4),
        ("aborted", [], LAND, "failsafe", 4),
        ("stuck", [], [], "stuck", 4),
        ("failed", V, [], "violated", 1),
        ("interrupted", V, [], "violated", 130),
        ("interrupted", [], [], "interrupted", 130),
        ("nonsense", [], [], "failed", 1),
    ],
)
def test_outcome_table(status, violations, failsafes, want_status, want_code):
    o = judge_outcome(status, "why", violations, failsafes)
    assert (o.status, o.exit_code) == (want_status, want_code)
    if violations:
        assert "3 violation(s)" in o.reason and "[3, 4]" in o.reason
    if failsafes is LAND:
        assert o.end == "mocap_lost" and "mocap_lost" in o.reason
