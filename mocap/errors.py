"""The base class of the ``mocap`` package's errors (see :mod:`rhtl.errors`)."""

from __future__ import annotations

from rhtl.errors import RhtlError


class MocapError(RhtlError):
    """Base class of the errors of ``mocap``."""
