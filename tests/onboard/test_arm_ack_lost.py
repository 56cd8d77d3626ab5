"""A lost ARM acknowledgement is settled by the heartbeat (issue 13: the runner exited with
the vehicle armed because the ACK, not the vehicle, decided)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from onboard.backend import BackendError
from onboard.dialects import dialect_for
from onboard.mavlink_backend import MavlinkBackend
from rhtl.clock import ManualClock


class AckLessPort:
    """Every COMMAND_ACK lost; the heartbeat reports ``armed_after`` commands later."""

    def __init__(self, clock: ManualClock, arms: bool, result: int | None = None) -> None:
        self.clock, self.arms, self.result = clock, arms, result
        self.dialect = dialect_for(mavlink2.MAV_AUTOPILOT_PX4)
        self.sent: list[tuple[int, tuple[float, ...]]] = []
        self.armed = False

    def command_result(self, command: int, params: tuple[float, ...], timeout_s: float = 3.0):
        self.sent.append((command, params))
        self.armed = self.arms
        return self.result

    def heartbeat(self) -> tuple[Any, float]:
        flag = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        mode = self.dialect.set_mode_params("AUTO.LOITER")
        hb = SimpleNamespace(base_mode=flag, custom_mode=int(mode[1]) << 16 | int(mode[2]) << 24)
        return hb, self.clock.now_s()

    def wait(self, pred, timeout_s: float, what: str) -> None:
        end = self.clock.now_s() + timeout_s
        while not pred():
            if self.clock.now_s() >= end:
                raise BackendError(f"timed out after {timeout_s:.1f} s waiting for {what}")
            self.clock.advance(0.1)

    def last_texts(self, n: int = 3) -> list[str]:
        return ["Arming denied: not ready"]


def _backend(port: AckLessPort) -> MavlinkBackend:
    b = MavlinkBackend("udpin://127.0.0.1:1", port.clock)
    b.port = port  # type: ignore[assignment]
    return b


@pytest.mark.parametrize("arms", [True, False])
def test_arm_without_ack_asks_the_heartbeat(arms: bool) -> None:
    port = AckLessPort(ManualClock(), arms)
    b = _backend(port)
    b._mode_name = lambda: "AUTO.LOITER"  # type: ignore[method-assign]
    if arms:
        b.arm()
        assert b.telemetry is not None and b._armed()
    else:
        with pytest.raises(BackendError, match="heartbeat does not report armed"):
            b.arm(timeout_s=1.0)
    assert port.sent[0][0] == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM


def test_a_refused_arm_names_the_result_and_the_reason() -> None:
    port = AckLessPort(ManualClock(), False, result=mavlink2.MAV_RESULT_DENIED)
    b = _backend(port)
    b._mode_name = lambda: "AUTO.LOITER"  # type: ignore[method-assign]
    with pytest.raises(BackendError, match=r"DENIED.*not ready"):
        b.arm()
    assert len(port.sent) == 1  # refused once, not sent again


class ModePort(AckLessPort):
    """Every COMMAND_ACK lost; DO_SET_MODE takes effect (``obeys``) or not, as the
    heartbeat then shows."""

    def __init__(self, clock: ManualClock, obeys: bool) -> None:
        super().__init__(clock, arms=False)
        self.obeys = obeys
        self.custom_mode = int(self.dialect.set_mode_params("AUTO.LOITER")[1]) << 16

    def command_result(self, command: int, params: tuple[float, ...], timeout_s: float = 3.0):
        self.sent.append((command, params))
        if command == mavlink2.MAV_CMD_DO_SET_MODE and self.obeys:
            self.custom_mode = int(params[1]) << 16 | int(params[2]) << 24
        return None

    def heartbeat(self) -> tuple[Any, float]:
        return SimpleNamespace(base_mode=0, custom_mode=self.custom_mode), self.clock.now_s()


@pytest.mark.parametrize("obeys", [True, False])
def test_a_mode_change_without_ack_asks_the_heartbeat(obeys: bool) -> None:
    """An outside review: at 20 % loss each way all three ACKs of DO_SET_MODE are lost
    about 4.7 % of the time, and the flight aborted although the mode had changed."""
    port = ModePort(ManualClock(), obeys)
    b = _backend(port)
    if obeys:
        b.set_mode("OFFBOARD")
        assert b._mode_name() == "OFFBOARD"
    else:
        with pytest.raises(BackendError, match="heartbeat does not report mode OFFBOARD"):
            b.set_mode("OFFBOARD", timeout_s=1.0)
    assert [c for c, _ in port.sent] == [mavlink2.MAV_CMD_DO_SET_MODE]
