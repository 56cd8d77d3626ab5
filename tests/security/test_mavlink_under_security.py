"""Under ``--security`` the lab's MAVLink key signs the vehicle's side: the SITL (standing in
for the autopilot) is started with nothing but ``RHTL_SECURITY``, and an attacker on the
same machine who sends an unsigned command gets no answer, while a client holding the
lab's key (what ``rhtl onboard`` reads from its own role directory) is obeyed."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from rhtl.security.environment import lab_signing_key_hex
from sitl.testing import start_sitl

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "sitl"))
from sitl_mav_client import MavClient

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "missions" / "paper.toml"


def test_each_mavlink_role_reads_the_one_lab_key(lab: Path) -> None:
    keys = {
        role: lab_signing_key_hex({"RHTL_SECURITY": str(lab), "RHTL_SECURITY_ROLE": role})
        for role in ("ground", "onboard", "sitl")
    }
    assert len(set(keys.values())) == 1 and all(k and len(k) == 64 for k in keys.values())
    assert lab_signing_key_hex({"RHTL_SECURITY": str(lab), "RHTL_SECURITY_ROLE": "vision"}) is None
    assert lab_signing_key_hex({}) is None


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_an_unsigned_command_to_a_secured_vehicle_is_refused(lab: Path) -> None:
    env = {**os.environ, "RHTL_SECURITY": str(lab)}
    key = bytes.fromhex(
        lab_signing_key_hex({"RHTL_SECURITY": str(lab), "RHTL_SECURITY_ROLE": "onboard"}) or ""
    )
    with start_sitl(
        PAPER, speed=1.0, timeout_s=30, env=env, extra_args=["--zenoh-listen", "none"]
    ) as h:
        attacker = MavClient(h.pymavlink_url)
        try:
            attacker.heartbeat(10.0)  # the vehicle's address is learnt from its packets
            with pytest.raises(TimeoutError):  # unsigned: dropped, no ACK
                attacker.command(mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1, timeout_s=3.0)
        finally:
            attacker.close()
        signed = MavClient(h.pymavlink_url, signing_key=key)
        try:
            signed.heartbeat(10.0)
            assert signed.command(mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == 0
        finally:
            signed.close()
