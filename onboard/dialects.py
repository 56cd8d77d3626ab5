"""The autopilot dialects rhtl flies, and the choice from a heartbeat (the registry above
:mod:`onboard.dialect`, so that the base module imports none of its subclasses)."""

from __future__ import annotations

from onboard.ardupilot_dialect import ArduPilotDialect
from onboard.dialect import AutopilotDialect
from onboard.px4_dialect import Px4Dialect

DIALECTS: tuple[AutopilotDialect, ...] = (Px4Dialect(), ArduPilotDialect())


def dialect_for(mav_autopilot: int) -> AutopilotDialect | None:
    """The dialect of a heartbeat's ``autopilot`` field, None for one rhtl cannot fly."""
    return next((d for d in DIALECTS if d.mav_autopilot == mav_autopilot), None)
