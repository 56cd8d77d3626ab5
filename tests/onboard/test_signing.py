"""MAVLink 2 signing: the signature check in the reference order (an attacker's view of
pymavlink's), ``rhtl signing setup`` on both autopilots (PX4's trust on first use and signed
key changes; ArduPilot's unsigned-accepting first channel), and its bad input."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import pytest
from flight_stack import LAB_PARAMS, MISSION_PATH
from pymavlink.dialects.v20 import common as mavlink2

from rhtl.mavlink_signing import use_reference_signature_check
from sitl.testing import start_sitl

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "sitl"))
from sitl_mav_client import MavClient

KEY = hashlib.sha256(b"lab key").digest()


def _signed_frame(key: bytes, timestamp: int, src: tuple[int, int] = (1, 1)) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = timestamp
    return mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav)


def _receiver(reference: bool) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None)
    mav.signing.secret_key = KEY
    mav.signing.timestamp = 1_000_000
    mav.robust_parsing = True
    if reference:
        use_reference_signature_check(mav)
    return mav


@pytest.mark.parametrize("reference", [False, True])
def test_one_forged_packet_cannot_lock_out_the_autopilot(reference: bool) -> None:
    """A packet with the autopilot's ids, a far-future timestamp and a wrong signature.
    pymavlink records the timestamp before it checks the hash, so every genuine packet after
    it is an 'old timestamp' (the oracle: the C library checks the hash first)."""
    rx = _receiver(reference)
    genuine = [_signed_frame(KEY, 1_000_000 + i) for i in range(1, 4)]
    forged = _signed_frame(hashlib.sha256(b"not the key").digest(), 2**47)
    got = [m for m in rx.parse_buffer(genuine[0]) or () if m.get_type() == "HEARTBEAT"]
    rx.parse_buffer(forged)
    for frame in genuine[1:]:
        got += [m for m in rx.parse_buffer(frame) or () if m.get_type() == "HEARTBEAT"]
    assert len(got) == (3 if reference else 1)
    replay = [m for m in rx.parse_buffer(genuine[1]) or () if m.get_type() == "HEARTBEAT"]
    assert replay == []  # a replayed packet is still refused


def _setup(url: str, key: str, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "signing", "setup", "--autopilot", url, "--key", key, *extra],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_px4_trusts_the_first_key_and_changes_it_only_signed() -> None:
    with start_sitl(MISSION_PATH, speed=1.0, timeout_s=30) as h:
        first = _setup(h.mavlink_client_url, "first key")
        assert first.returncode == 0, first.stderr
        assert "unsigned command is refused" in first.stdout
        # an unsigned SETUP_SIGNING with another key is refused now: the new key does not work
        second = _setup(h.mavlink_client_url, "second key", "--timeout", "3")
        assert second.returncode == 1 and "did not take" in second.stderr
        assert h.truth()["signing"]
        cleared = _setup(h.mavlink_client_url, "first key", "--disable")  # signed: allowed
        assert cleared.returncode == 0, cleared.stderr
        assert not h.truth()["signing"]


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_ardupilot_first_channel_accepts_unsigned_the_telemetry_link_does_not() -> None:
    with start_sitl(
        MISSION_PATH, speed=1.0, autopilot="ardupilot", gcs=True, timeout_s=30,
        extra_args=["--params", str(LAB_PARAMS["ardupilot"])],
    ) as h:  # fmt: skip
        out = _setup(h.mavlink_client_url, "lab key")  # link 0: ArduPilot's USB channel
        assert out.returncode == 0, out.stderr
        assert "ArduPilot always does on its first channel" in out.stdout
        radio = MavClient(f"udpin:127.0.0.1:{h.gcs_port}", dialect="ardupilotmega")
        try:
            radio.heartbeat(10.0)
            with pytest.raises(TimeoutError):  # unsigned on the telemetry link: dropped
                radio.command(mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1, timeout_s=2.0)
        finally:
            radio.close()
        signed = MavClient(
            f"udpin:127.0.0.1:{h.gcs_port}", signing_key=KEY, dialect="ardupilotmega"
        )
        try:
            signed.heartbeat(10.0)  # udpin: the vehicle's address is learnt from its packets
            assert signed.command(mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == 0
        finally:
            signed.close()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["setup", "--autopilot", "udpin://0.0.0.0:14540"], "--key"),
        (["setup", "--autopilot", "nope", "--key", "k"], "autopilot URL"),
        (["setup", "--autopilot", "udpin://0.0.0.0:14540", "--key", " "], "passphrase"),
        (
            ["setup", "--autopilot", "udpin://0.0.0.0:14540", "--key", "k", "--mav-sysid", "245"],
            "MAVSDK",
        ),
        ([], "action"),
    ],
)
def test_bad_input_is_one_line_and_status_2(args: list[str], needle: str) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "signing", *args],
        capture_output=True,
        text=True,
        timeout=30,
    )
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and needle in lines[0], r.stderr
