"""The base class of the ``ground_station`` package's errors (see :mod:`rhtl.errors`)."""

from __future__ import annotations

from rhtl.errors import RhtlError


class GroundStationError(RhtlError):
    """Base class of the errors of ``ground_station``."""
