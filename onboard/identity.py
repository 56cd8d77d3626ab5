"""rhtl's own MAVLink identity: system id, component id and the heartbeat type it sends.

Design decisions:

* Never someone else's by default. QGroundControl is system 255, component 190
  (``MAV_COMP_ID_MISSIONPLANNER``, ``gcsMavlinkSystemID`` default 255); MAVSDK's ground
  station 245/190 and its companion computer 1/195 (``mavsdk_impl.h``). An autopilot answers
  a command with a COMMAND_ACK addressed to the sender's (system, component), so two
  programs with one identity on one link cannot tell whose acknowledgement arrived. rhtl
  is 254 by default — 254/190 on the ground, 254/191 (``MAV_COMP_ID_ONBOARD_COMPUTER``)
  next to the autopilot — and refuses an identity that is QGroundControl's, MAVSDK's or
  the autopilot's own.
* The heartbeat says what rhtl is: ``MAV_TYPE_GCS`` when it runs on the ground station,
  ``MAV_TYPE_ONBOARD_CONTROLLER`` on the vehicle's companion computer. It matters to the
  autopilots: PX4's data-link-loss failsafe (``NAV_DLL_ACT``) watches heartbeats of type GCS
  (``Commander::dataLinkCheck``, ``telemetry_status.heartbeat_type_gcs``), and ArduPilot's GCS
  failsafe watches the system id in ``SYSID_MYGCS`` (``GCS::sysid_is_gcs``) — set it to rhtl's
  system id so that losing rhtl lands the vehicle (``rhtl preflight`` checks it).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from onboard.errors import OnboardError

DEFAULT_SYSID = 254
COMPID_GROUND = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
COMPID_ONBOARD = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
TAKEN: dict[tuple[int, int], str] = {
    (255, 190): "QGroundControl's",
    (245, 190): "MAVSDK's ground station's",
    (1, 195): "MAVSDK's companion computer's",
    (1, 1): "the autopilot's",
}


class IdentityError(OnboardError, ValueError):
    """An identity rhtl must not use (one line, names the option)."""


@dataclass(frozen=True)
class MavIdentity:
    sysid: int = DEFAULT_SYSID
    compid: int = COMPID_GROUND
    mav_type: int = mavlink.MAV_TYPE_GCS

    def __post_init__(self) -> None:
        if not 1 <= self.sysid <= 255:
            raise IdentityError(f"--mav-sysid {self.sysid}: expected 1..255")
        if not 1 <= self.compid <= 255:
            raise IdentityError(f"--mav-compid {self.compid}: expected 1..255")
        owner = TAKEN.get((self.sysid, self.compid))
        if owner is not None:
            raise IdentityError(
                f"--mav-sysid {self.sysid} --mav-compid {self.compid} is {owner} identity: "
                "acknowledgements would be ambiguous; choose another"
            )

    @classmethod
    def ground(cls, sysid: int = DEFAULT_SYSID, compid: int = COMPID_GROUND) -> MavIdentity:
        """rhtl on the ground station: heartbeats of type GCS."""
        return cls(sysid, compid, mavlink.MAV_TYPE_GCS)

    @classmethod
    def onboard(cls, sysid: int = DEFAULT_SYSID, compid: int = COMPID_ONBOARD) -> MavIdentity:
        """rhtl on the vehicle's companion computer: heartbeats of type ONBOARD_CONTROLLER."""
        return cls(sysid, compid, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)

    def __str__(self) -> str:
        kind = "GCS" if self.mav_type == mavlink.MAV_TYPE_GCS else f"type {self.mav_type}"
        return f"{self.sysid}/{self.compid} ({kind})"


DEFAULT_IDENTITY = MavIdentity()
