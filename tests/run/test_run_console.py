"""The terminal of ``rhtl run``: a status block redrawn in place on a TTY (the test replays
the two ANSI sequences it uses on a line buffer, as a terminal would), plain lines
otherwise, every line within 80 columns, and the phase taken from the flight interface's
own reports."""

from __future__ import annotations

import io
import json
import re

from ground_station.run_console import RunConsole, summary_lines

DECISION = {
    "step": 12,
    "t_s": 31.25,
    "input_cell": [10, 11],
    "next_cell": [9, 11],
    "target_cell": [10, 10],
    "status": "ok",
    "serviced": ["extinguish_the_very_long_request_name"],
    "plan_ms": 3.5,
}


class FakeTty(io.StringIO):
    def isatty(self) -> bool:
        return True


def screen(raw: str) -> list[str]:
    """Replay the two sequences the console uses (CSI n F: cursor n lines up to column 0,
    CSI 2 K: erase the line) on a list of lines; return what a terminal would show."""
    lines: list[str] = [""]
    row = 0
    for token in re.split(r"(\x1b\[\d*[FK]|\n)", raw):
        if not token:
            continue
        if token == "\n":
            row += 1
            if row == len(lines):
                lines.append("")
        elif m := re.fullmatch(r"\x1b\[(\d*)F", token):
            row = max(0, row - int(m.group(1) or 1))
        elif token == "\x1b[2K":
            lines[row] = ""
        else:
            lines[row] += token
    return [x for x in lines if x]


def feed(console: RunConsole) -> None:
    console.phase("connecting", "waiting for motion capture and vision")
    for to in ("arming", "taking_off", "flying"):
        console.on_status({"transition": {"to": to, "reason": "x" * 100}})
    for i in range(120):
        console.on_setpoint(
            {"t_s": 30.0 + i * 0.02, "vel_ned_mps": [0.3, 0.4, 0.0], "mode": "move"}
        )
    console.decision(DECISION)
    console.decision({**DECISION, "step": 13, "serviced": ["photo"]})
    console.on_status({"failsafe": {"kind": "mocap_stale", "reason": "no pose for 0.3 s"}})
    console.on_status({"transition": {"to": "landing", "reason": "mission time over"}})


def test_tty_block_updates_in_place_within_80_columns() -> None:
    out = FakeTty()
    console = RunConsole(out, redraw_s=0.0)
    feed(console)
    console.close()
    shown = screen(out.getvalue())
    assert len(shown) == len(console.block()) == 6  # redrawn over itself, not appended
    assert all(len(x) <= 80 for x in shown), shown
    assert shown[0].startswith("rhtl run  landing")
    assert "(10,11) -> (9,11)" in shown[1] and "target (10,10)" in shown[1]
    assert "extinguish_the_very_long_request_name 1 photo 1" in shown[2]
    assert "p50" in shown[3] and "max 3.5 ms" in shown[3]
    assert "50 Hz" in shown[4] and "0.50 m/s" in shown[4]
    assert shown[5].startswith("  failsafe 1 (last mocap_stale")


def test_plain_lines_when_not_a_tty() -> None:
    out = io.StringIO()
    feed(RunConsole(out))
    lines = out.getvalue().splitlines()
    assert "\x1b" not in out.getvalue()
    assert all(len(x) <= 80 for x in lines), lines
    phases = [x.split(":")[0] for x in lines if not x.startswith((" ", "FAILSAFE"))]
    assert phases == ["connecting", "arming", "take-off", "flying", "landing"]
    assert any(x.strip().startswith("31.2s step 12 (10,11)->(9,11)") for x in lines)
    assert "FAILSAFE mocap_stale: no pose for 0.3 s" in lines


def test_garbage_on_the_flight_keys_is_ignored() -> None:
    out = io.StringIO()
    console = RunConsole(out)
    cbs = console.zenoh_listeners()

    class Sample:
        def __init__(self, data: bytes) -> None:
            self.payload = type("P", (), {"to_bytes": lambda _self: data})()

    for cb in cbs.values():
        for junk in (b"\xff", b"[]", b'{"t_s": NaN}', b'{"transition": 3}'):
            cb(Sample(junk))
    assert out.getvalue() == ""
    status_key = next(k for k in cbs if k.endswith("status"))
    cbs[status_key](Sample(json.dumps({"transition": {"to": "arming"}}).encode()))
    assert out.getvalue() == "arming\n"


def test_summary_is_short_and_human() -> None:
    summary = {
        "status": "violated",
        "reason": "entered an avoided cell",
        "flight_s": 150.04,
        "decisions": 87,
        "served": [{"request": "photo"}, {"request": "upload"}, {"request": "photo"}],
        "violations": [{"cell": [3, 7]}],
        "min_distance_to_avoid_m": 0.0,
        "failsafes": [{"kind": "mocap_stale"}, {"kind": "mocap_stale"}],
        "planner_ms": {"p50": 1.2, "max": 9.0},
        "setpoint_hz": 49.9,
    }
    lines = summary_lines(summary, "runs/x")
    assert len(lines) == 6 and all(len(x) <= 80 for x in lines)
    assert lines[0].startswith("rhtl run: violated (entered an avoided cell), 150.0 s")
    assert "photo 2 upload 1" in lines[1]
    assert "1 violations" in lines[2] and "mocap_stale 2" in lines[3]
    assert not any(x.lstrip().startswith("{") for x in lines)  # no JSON
