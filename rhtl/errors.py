"""The base of every error rhtl raises on purpose: :class:`RhtlError`.

Each package has its own base under it (``onboard.errors.OnboardError``,
``ground_station.errors.GroundStationError``, ``sitl.errors.SitlError``,
``vision.errors.VisionError``, ``mocap.errors.MocapError``); every specific error also keeps
the built-in class its callers catch (``ValueError`` for bad input, ``RuntimeError`` for a
failure at run time, ``TimeoutError``), so ``except RhtlError`` catches everything rhtl
raises deliberately and nothing else.
"""

from __future__ import annotations


class RhtlError(Exception):
    """Base class of rhtl's own errors."""
