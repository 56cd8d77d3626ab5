"""Wire messages: exact round trips and clear errors on foreign bytes."""

import numpy as np
import pytest

from rhtl.messages import (
    CameraFrame,
    CameraIntrinsics,
    CellObservation,
    ClockTick,
    FloorTruth,
    MessageError,
    MocapPose,
    Observation,
)


def test_pose_round_trip():
    p = MocapPose(
        t_s=12.5, pos_enu_m=(1.0, -2.0, 1.2), quat_enu_flu_wxyz=(0.9, 0.1, -0.2, 0.3), seq=42
    )
    assert MocapPose.from_bytes(p.to_bytes()) == p


def test_clock_round_trip():
    t = ClockTick(t_s=3.25, speed=5.0)
    assert ClockTick.from_bytes(t.to_bytes()) == t


def test_frame_round_trip_and_shape_check():
    k = CameraIntrinsics(8, 6, 100.0, 100.0, 4.0, 3.0)
    img = np.random.default_rng(0).integers(0, 255, (6, 8, 3), dtype=np.uint8)
    f = CameraFrame(t_s=1.0, seq=7, intrinsics=k, image_bgr=img)
    g = CameraFrame.from_bytes(f.to_bytes())
    assert g.intrinsics == k and g.seq == 7 and g.t_s == 1.0
    assert np.array_equal(g.image_bgr, img)
    with pytest.raises(MessageError):
        CameraFrame(t_s=1.0, seq=1, intrinsics=k, image_bgr=img[:, :4]).to_bytes()
    with pytest.raises(MessageError):
        CameraFrame.from_bytes(f.to_bytes()[:-1])


def test_json_messages_round_trip():
    o = Observation(
        t_s=2.0,
        frame_seq=3,
        vehicle_cell=(3, 1),
        cells=(CellObservation((3, 1), "photo", 0.99), CellObservation((4, 1), "unknown", 0.0)),
    )
    assert Observation.from_bytes(o.to_bytes()) == o
    ft = FloorTruth(t_s=1.0, labels=(((3, 8), "unsafe"),))
    assert FloorTruth.from_bytes(ft.to_bytes()) == ft


@pytest.mark.parametrize("cls", [MocapPose, ClockTick, CameraFrame, Observation, FloorTruth])
def test_foreign_bytes_raise_message_error(cls):
    for junk in (b"", b"garbage", b"\xff\xfe" * 40, b"[1, 2]"):
        with pytest.raises(MessageError):
            cls.from_bytes(junk)


def test_a_message_of_another_version_is_refused_not_misread() -> None:
    from rhtl.messages import ClockTick, MessageError, MocapPose

    for msg in (MocapPose(1.0, (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), 7), ClockTick(2.0, 1.0)):
        data = bytearray(msg.to_bytes())
        assert type(msg).from_bytes(bytes(data)) == msg
        data[4] = 2  # the version byte after the magic
        with pytest.raises(MessageError, match="version 2"):
            type(msg).from_bytes(bytes(data))
