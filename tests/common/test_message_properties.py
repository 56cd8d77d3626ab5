"""Property tests of the wire decoders: hostile bytes raise MessageError and nothing else,
and whatever decodes is within the documented bounds (an attacker's view, not the code's).
"""

from __future__ import annotations

import json
import math
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rhtl.messages import (
    MAX_POS_M,
    MAX_TIME_S,
    QUAT_NORM_TOL,
    CameraFrame,
    ClockTick,
    FloorTruth,
    MessageError,
    MocapPose,
    Observation,
)

DECODERS = [MocapPose, ClockTick, CameraFrame, Observation, FloorTruth]
MAGIC = {MocapPose: b"RPOS", ClockTick: b"RCLK", CameraFrame: b"RFRM"}
POSE = struct.Struct("<4sBxxxQd3d4d")
CLOCK = struct.Struct("<4sBxxxdd")
FRAME = struct.Struct("<4sBxxxQdIIdddd")

SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
any_float = st.floats(allow_nan=True, allow_infinity=True, width=64) | st.sampled_from(
    [0.0, 1.0, -1.0, 1e12, -1e12, 1e300]
)


def _valid(msg: object) -> None:
    """What every decoded message must satisfy, written from the docs, not the code."""
    if isinstance(msg, MocapPose):
        assert math.isfinite(msg.t_s) and abs(msg.t_s) <= MAX_TIME_S
        assert all(math.isfinite(c) and abs(c) <= MAX_POS_M for c in msg.pos_enu_m)
        n = math.sqrt(sum(c * c for c in msg.quat_enu_flu_wxyz))
        assert abs(n - 1.0) <= QUAT_NORM_TOL
    elif isinstance(msg, ClockTick):
        assert math.isfinite(msg.t_s) and 0 <= msg.t_s <= MAX_TIME_S
        assert math.isfinite(msg.speed) and msg.speed >= 0
    elif isinstance(msg, CameraFrame):
        k = msg.intrinsics
        assert k.width >= 1 and k.height >= 1 and msg.image_bgr.shape == (k.height, k.width, 3)
        assert all(math.isfinite(v) for v in (msg.t_s, k.fx, k.fy, k.cx, k.cy))
        assert k.fx > 0 and k.fy > 0
    elif isinstance(msg, Observation):
        assert math.isfinite(msg.t_s) and msg.frame_seq >= 0
        for c in msg.cells:
            assert all(isinstance(i, int) and not isinstance(i, bool) for i in c.cell)
            assert 0.0 <= c.confidence <= 1.0 and isinstance(c.label, str) and c.label
    elif isinstance(msg, FloorTruth):
        assert math.isfinite(msg.t_s)
        for cell, lab in msg.labels:
            assert all(isinstance(i, int) and not isinstance(i, bool) for i in cell)
            assert isinstance(lab, str) and lab


def _decode(cls: type, data: bytes) -> None:
    try:
        msg = cls.from_bytes(data)
    except MessageError:
        return
    _valid(msg)


@SETTINGS
@given(st.binary(max_size=256), st.sampled_from(DECODERS))
def test_random_bytes_raise_only_message_error(data, cls):
    _decode(cls, data)


@SETTINGS
@given(st.binary(max_size=120), st.sampled_from([MocapPose, ClockTick, CameraFrame]))
def test_random_bytes_behind_the_magic_and_version(tail, cls):
    _decode(cls, MAGIC[cls] + b"\x01\x00\x00\x00" + tail)


@SETTINGS
@given(st.integers(0, 2**64 - 1), any_float, st.lists(any_float, min_size=7, max_size=7))
def test_valid_looking_poses(seq, t, vals):
    _decode(MocapPose, POSE.pack(b"RPOS", 1, seq, t, *vals))


@SETTINGS
@given(any_float, any_float)
def test_valid_looking_clock_ticks(t, speed):
    _decode(ClockTick, CLOCK.pack(b"RCLK", 1, t, speed))


@SETTINGS
@given(
    st.integers(0, 2**64 - 1),
    any_float,
    st.integers(0, 40),
    st.integers(0, 40),
    st.lists(any_float, min_size=4, max_size=4),
    st.integers(-3, 3),
)
def test_valid_looking_frames(seq, t, w, h, k, extra):
    pixels = b"\x07" * max(0, w * h * 3 + extra)
    _decode(CameraFrame, FRAME.pack(b"RFRM", 1, seq, t, w, h, *k) + pixels)


json_scalar = (
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8)
)
json_tree = st.recursive(
    json_scalar,
    lambda kids: (
        st.lists(kids, max_size=5) | st.dictionaries(st.text(max_size=6), kids, max_size=4)
    ),
    max_leaves=20,
)


@SETTINGS
@given(
    json_tree,
    json_tree,
    json_tree,
    st.lists(st.lists(json_scalar, min_size=0, max_size=5), max_size=5),
)
def test_valid_looking_observations(t, seq, vc, cells):
    doc = {"t_s": t, "frame_seq": seq, "vehicle_cell": vc, "cells": cells}
    _decode(Observation, json.dumps(doc).encode())


@SETTINGS
@given(json_tree, st.lists(st.lists(json_scalar, min_size=0, max_size=4), max_size=5))
def test_valid_looking_floor_truth(t, labels):
    _decode(FloorTruth, json.dumps({"t_s": t, "labels": labels}).encode())


@pytest.mark.parametrize(
    "data",
    [
        b'{"t_s": 1.0, "frame_seq": 1, "vehicle_cell": [1e400, 0], "cells": []}',
        b'{"t_s": 1.0, "frame_seq": 1, "vehicle_cell": null, "cells": [[Infinity, 0, "a", 1]]}',
        b'{"t_s": NaN, "frame_seq": 1, "vehicle_cell": null, "cells": []}',
        b'{"t_s": 1.0, "frame_seq": 1, "vehicle_cell": null, "cells": [[0, 0, "a", NaN]]}',
        b'{"t_s": 1.0, "frame_seq": 1, "vehicle_cell": null, "cells": [[0, 0, "a", 7]]}',
        b'{"t_s": 1.0, "frame_seq": true, "vehicle_cell": null, "cells": []}',
        b'{"t_s": 1.0, "frame_seq": 1, "vehicle_cell": [0.5, 1], "cells": []}',
        b"[" * 100_000 + b"]" * 100_000,
    ],
)
def test_named_observation_attacks(data):
    with pytest.raises(MessageError):
        Observation.from_bytes(data)


def test_wrong_version_and_length_refused():
    good = MocapPose(1.0, (1.0, 2.0, 1.0), (1.0, 0.0, 0.0, 0.0), 3).to_bytes()
    MocapPose.from_bytes(good)
    with pytest.raises(MessageError, match="version"):
        MocapPose.from_bytes(good[:4] + b"\x02" + good[5:])
    with pytest.raises(MessageError):
        MocapPose.from_bytes(good + b"\x00")
    tick = ClockTick(2.0, 1.0).to_bytes()
    with pytest.raises(MessageError, match="version"):
        ClockTick.from_bytes(tick[:4] + b"\x00" + tick[5:])
    with pytest.raises(MessageError):
        ClockTick.from_bytes(ClockTick(1e12, 1.0).to_bytes())
    for bad in ((math.nan, 0.0, 1.0), (0.0, math.inf, 1.0), (2e4, 0.0, 1.0)):
        with pytest.raises(MessageError):
            MocapPose.from_bytes(MocapPose(1.0, bad, (1.0, 0, 0, 0)).to_bytes())
    with pytest.raises(MessageError, match="unit quaternion"):
        MocapPose.from_bytes(MocapPose(1.0, (0, 0, 1.0), (0.0, 0, 0, 0)).to_bytes())
