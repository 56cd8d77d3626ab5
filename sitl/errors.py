"""The base class of the ``sitl`` package's errors (see :mod:`rhtl.errors`)."""

from __future__ import annotations

from rhtl.errors import RhtlError


class SitlError(RhtlError):
    """Base class of the errors of ``sitl``."""
