"""Every bad-input case of the issue gives a MissionError naming the file, the key and
what was expected (and the CLI turns it into one line and exit status 2)."""

from __future__ import annotations

import pytest

from rhtl.mission import (
    AfterVisit,
    AtStep,
    AtTime,
    MissionError,
    load_mission,
    parse_mission,
)

GOOD = """
name = "m"
[grid]
size = [11, 12]
cell_m = 0.6
origin_enu_m = [1.0, 2.0]
[static]
photo = [[3, 1]]
upload = [[5, 10], [9, 7]]
[vehicle]
start = [3, 1]
sensing = [5, 5]
altitude_m = 1.2
[spec]
global = "[]<> photo && [](photo -> (photo U (!photo U upload)))"
avoid = ["unsafe"]
service = { assist = 0, extinguish = 1 }
[[dynamic]]
request = "unsafe"
cells = [[3, 8], [4, 8]]
[[dynamic]]
request = "assist"
cells = [[9, 2]]
appear = { after_visit = [9, 7] }
[[dynamic]]
request = "extinguish"
cells = [[9, 4]]
appear = { at_step = 40 }
[[dynamic]]
request = "extinguish"
cells = [[1, 4]]
appear = { at_s = 30.0 }
"""


def test_good_mission_parses_with_all_fields():
    m = parse_mission(GOOD, source="good.toml")
    assert m.grid.size == (11, 12) and m.grid.origin_enu_m == (1.0, 2.0)
    assert m.static_label == {(3, 1): "photo", (5, 10): "upload", (9, 7): "upload"}
    assert m.spec.priority == {"assist": 0, "extinguish": 1}
    assert [d.appear for d in m.dynamic] == [None, AfterVisit((9, 7)), AtStep(40), AtTime(30.0)]
    assert m.color_table["photo"] == (0, 200, 0)
    assert m.grid.cell_at_enu_m(1.0 + 0.6 * 3.5, 2.0 + 0.6 * 1.2) == (3, 1)
    assert m.grid.center_enu_m((0, 0)) == pytest.approx((1.3, 2.3))


def test_optional_fields_default():
    m = parse_mission(
        "[grid]\nsize = [4, 4]\n[static]\nphoto = [[1, 1]]\n[vehicle]\nstart = [0, 0]\nsensing = [3, 3]\n"
        '[spec]\nglobal = "[]<> photo"\n',
        source="d.toml",
        default_name="d",
    )
    assert (m.name, m.grid.cell_m, m.grid.origin_enu_m, m.vehicle.altitude_m, m.dynamic) == (
        "d",
        0.6,
        (0.0, 0.0),
        1.0,
        (),
    )
    assert m.spec.avoid == () and m.spec.service == ()


def _edit(old: str, new: str) -> str:
    assert old in GOOD, old
    return GOOD.replace(old, new, 1)


BAD = [
    ("not TOML", "[grid\nsize = 3", "", "not valid TOML"),
    (
        "missing [grid]",
        _edit("[grid]\nsize = [11, 12]\ncell_m = 0.6\norigin_enu_m = [1.0, 2.0]\n", ""),
        "[grid]",
        "missing section",
    ),
    (
        "missing [vehicle]",
        _edit("[vehicle]\nstart = [3, 1]\nsensing = [5, 5]\naltitude_m = 1.2\n", ""),
        "[vehicle]",
        "missing section",
    ),
    ("missing [spec]", GOOD.split("[spec]")[0], "[spec]", "missing section"),
    (
        "missing [static]",
        _edit("[static]\nphoto = [[3, 1]]\nupload = [[5, 10], [9, 7]]\n", ""),
        "[static]",
        "missing section",
    ),
    ("missing grid size", _edit("size = [11, 12]\n", ""), "[grid].size", "missing key"),
    (
        "missing global",
        _edit('global = "[]<> photo && [](photo -> (photo U (!photo U upload)))"\n', ""),
        "[spec].global",
        "missing key",
    ),
    (
        "static cell outside",
        _edit("photo = [[3, 1]]", "photo = [[11, 1]]"),
        "[static].photo[0]",
        "outside the grid",
    ),
    (
        "start outside",
        _edit("start = [3, 1]", "start = [3, -1]"),
        "[vehicle].start",
        "outside the grid",
    ),
    (
        "dynamic cell outside",
        _edit("cells = [[3, 8], [4, 8]]", "cells = [[3, 8], [4, 12]]"),
        "[[dynamic]] #1.cells[1]",
        "outside the grid",
    ),
    (
        "after_visit outside",
        _edit("after_visit = [9, 7]", "after_visit = [99, 7]"),
        "[[dynamic]] #2.appear.after_visit",
        "outside the grid",
    ),
    (
        "two static requests on a cell",
        _edit("upload = [[5, 10], [9, 7]]", "upload = [[5, 10], [3, 1]]"),
        "[static].upload",
        "already holds static request 'photo'",
    ),
    (
        "even window",
        _edit("sensing = [5, 5]", "sensing = [5, 4]"),
        "[vehicle].sensing",
        "odd window sizes > 1",
    ),
    (
        "too small window",
        _edit("sensing = [5, 5]", "sensing = [1, 5]"),
        "[vehicle].sensing",
        "odd window sizes > 1",
    ),
    (
        "priority a string",
        _edit("assist = 0,", 'assist = "high",'),
        "[spec].service.assist",
        "integer priority",
    ),
    (
        "priority a float",
        _edit("assist = 0,", "assist = 0.5,"),
        "[spec].service.assist",
        "integer priority",
    ),
    (
        "priority a bool",
        _edit("assist = 0,", "assist = true,"),
        "[spec].service.assist",
        "integer priority",
    ),
    (
        "unknown appear trigger",
        _edit("appear = { at_step = 40 }", "appear = { at_minute = 4 }"),
        "[[dynamic]] #3.appear",
        "unknown trigger 'at_minute'",
    ),
    (
        "two appear triggers",
        _edit("appear = { at_step = 40 }", "appear = { at_step = 40, at_s = 1.0 }"),
        "[[dynamic]] #3.appear",
        "exactly one trigger",
    ),
    (
        "negative at_step",
        _edit("appear = { at_step = 40 }", "appear = { at_step = -1 }"),
        "[[dynamic]] #3.appear.at_step",
        ">= 0",
    ),
    (
        "avoided and serviced",
        _edit('avoid = ["unsafe"]', 'avoid = ["unsafe", "assist"]'),
        "[spec].service.assist",
        "both avoided and serviced",
    ),
    ("unknown top-level key", "colour = 3\n" + GOOD, "colour", "unknown key"),
    (
        "unknown grid key",
        _edit("cell_m = 0.6", "cell_size = 0.6"),
        "[grid].cell_size",
        "unknown key",
    ),
    (
        "unknown vehicle key",
        _edit("altitude_m = 1.2", "height = 1.2"),
        "[vehicle].height",
        "unknown key",
    ),
    (
        "unknown spec key",
        _edit('avoid = ["unsafe"]', 'avoid = ["unsafe"]\nprio = 1'),
        "[spec].prio",
        "unknown key",
    ),
    (
        "unknown dynamic key",
        _edit('request = "unsafe"', 'request = "unsafe"\nwhen = 3'),
        "[[dynamic]] #1.when",
        "unknown key",
    ),
    (
        "dynamic request not in spec",
        _edit('request = "unsafe"', 'request = "flood"'),
        "[[dynamic]] #1.request",
        "neither in [spec].avoid nor in [spec].service",
    ),
    (
        "dynamic on a static cell",
        _edit("cells = [[3, 8], [4, 8]]", "cells = [[9, 7]]"),
        "[[dynamic]] #1.cells",
        "holds static request 'upload'",
    ),
    (
        "start on an unsafe cell",
        _edit("cells = [[3, 8], [4, 8]]", "cells = [[3, 8], [4, 8]]").replace(
            "start = [3, 1]", "start = [3, 8]"
        ),
        "[[dynamic]] #1.cells",
        "start cell [3, 8] holds avoidance request",
    ),
    (
        "upper-case request",
        _edit("photo = [[3, 1]]", "Photo = [[3, 1]]"),
        "[static].Photo",
        "lower case",
    ),
    (
        "static and dynamic at once",
        _edit('avoid = ["unsafe"]', 'avoid = ["unsafe", "photo"]'),
        "[spec]",
        "static (in [static]) and dynamic",
    ),
    (
        "cell not a pair",
        _edit("photo = [[3, 1]]", "photo = [[3, 1, 2]]"),
        "[static].photo[0]",
        "pair",
    ),
    ("negative cell size", _edit("cell_m = 0.6", "cell_m = -0.6"), "[grid].cell_m", "positive"),
    (
        "avoid not a list",
        _edit('avoid = ["unsafe"]', 'avoid = "unsafe"'),
        "[spec].avoid",
        "list of request names",
    ),
]


@pytest.mark.parametrize(("case", "text", "key", "expected"), BAD, ids=[b[0] for b in BAD])
def test_bad_input_names_file_key_and_expectation(case, text, key, expected):
    with pytest.raises(MissionError) as info:
        parse_mission(text, source="bad.toml")
    msg = str(info.value)
    assert msg.startswith("bad.toml: "), msg
    assert key in msg and expected in msg, msg
    assert "\n" not in msg


def test_load_mission_errors(tmp_path):
    with pytest.raises(MissionError, match="no such file"):
        load_mission(tmp_path / "missing.toml")
    p = tmp_path / "bad.toml"
    p.write_bytes(b"[grid]\nsize = [1, 2]\ncell_m = = 3\n")
    with pytest.raises(MissionError, match=r"bad.toml: not valid TOML .*line"):
        load_mission(p)


CUSTOM = """
[grid]
size = [6, 6]
[static]
a = [[1, 1]]
b = [[2, 2]]
[vehicle]
start = [0, 0]
sensing = [3, 3]
[spec]
global = "[]<> a && []<> b"
avoid = ["wall"]
"""


def test_requests_without_a_paper_colour_get_distinct_spare_colours() -> None:
    table = parse_mission(CUSTOM, source="c.toml").color_table
    assert set(table) == {"a", "b", "wall", "free"}
    assert len(set(table.values())) == 4


def test_a_colour_for_a_name_the_mission_does_not_use_is_refused() -> None:
    with pytest.raises(
        MissionError, match=r"c\.toml: \[colors\]\.foo: 'foo' is not a request of this mission"
    ):
        parse_mission(CUSTOM + '[colors]\nfoo = "#123456"\n', source="c.toml")


def test_an_explicit_colour_wins_and_clashes_are_refused() -> None:
    m = parse_mission(CUSTOM + '[colors]\nwall = "#f0dc00"\n', source="c.toml")
    assert m.color_table["wall"] == (240, 220, 0)
    with pytest.raises(MissionError, match=r"\[colors\]\.b: same colour as 'a'"):
        parse_mission(CUSTOM + '[colors]\na = "#102030"\nb = "#102030"\n', source="c.toml")


def test_oversized_and_deeply_nested_missions_are_refused_at_the_door(tmp_path):
    """Issue 13: /dev/zero was read until memory ran out, 2000x2000 grids were accepted,
    nested arrays raised RecursionError (exit 1)."""
    import os
    from pathlib import Path

    from rhtl.mission import MissionError, load_mission, parse_mission

    paper = Path(__file__).resolve().parents[2] / "missions" / "paper.toml"
    PAPER_TEXT = paper.read_text()
    if os.path.exists("/dev/zero"):
        with pytest.raises(MissionError, match="larger than"):
            load_mission("/dev/zero")
    big = tmp_path / "big.toml"
    big.write_text(PAPER_TEXT.replace("size = [", "size = [2000, 2000] # [", 1))
    with pytest.raises(MissionError, match=r"\[grid\]\.size.*too large"):
        load_mission(big)
    with pytest.raises(MissionError, match="nested"):
        parse_mission("x = " + "[" * 5000 + "]" * 5000)
    with pytest.raises(MissionError, match="nested"):
        parse_mission("x = " + "[" * 20 + "]" * 20)
    with pytest.raises(MissionError, match="sensing"):
        parse_mission(PAPER_TEXT.replace("sensing = [", "sensing = [41, 41] # [", 1))
    parse_mission(PAPER_TEXT)  # the paper's mission itself is fine
