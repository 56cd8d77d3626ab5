"""The base class of the ``vision`` package's errors (see :mod:`rhtl.errors`)."""

from __future__ import annotations

from rhtl.errors import RhtlError


class VisionError(RhtlError):
    """Base class of the errors of ``vision``."""
