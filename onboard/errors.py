"""The base class of the ``onboard`` package's errors (see :mod:`rhtl.errors`)."""

from __future__ import annotations

from rhtl.errors import RhtlError


class OnboardError(RhtlError):
    """Base class of the errors of ``onboard``."""
