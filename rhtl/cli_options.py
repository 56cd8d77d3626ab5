r"""Command-line option groups every process shares, defined once: zenoh, vehicle, speed.

* :func:`add_zenoh_options`: ``--zenoh-listen`` / ``--zenoh-connect`` (repeatable locators).
* :func:`add_vehicle_option`: ``--vehicle NAME`` (the ``<vehicle>`` of :mod:`rhtl.keys`).
* :class:`Speed` and :func:`parse_speed`: a SITL real-time factor, a positive number or
  ``max`` (as fast as possible, which the SITL counts as :data:`MAX_SPEED_FACTOR` when a
  rate has to be planned for).
* :func:`positive_seconds`, :func:`rate_hz`, :func:`seed`: argparse ``type=``\ s for
  durations (at most :data:`MAX_SECONDS`), rates (at most :data:`MAX_RATE_HZ`) and seeds.
  Values no process can honour (``--speed 1e9``, ``--duration-s 1e308``, ``--seed -1``)
  are refused here, before any child starts, not by a child afterwards.

Each refuses bad text with argparse's one-line error naming the option.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass

from rhtl import keys

MAX_SPEED_FACTOR = 20.0  # what "max" is planned as (downsampling rates)
MAX_SPEED = 1000.0  # a numeric real-time factor; beyond it, say 'max'
MAX_SECONDS = 1e7  # about 116 days: a timeout or a mission time, not a typo
MAX_RATE_HZ = 1000.0  # camera and motion capture: at most one sample a physics step
MAX_SEED = 2**32 - 1


@dataclass(frozen=True)
class Speed:
    """A real-time factor; ``factor`` None means as fast as possible (``max``)."""

    factor: float | None

    @property
    def planning_factor(self) -> float:
        return MAX_SPEED_FACTOR if self.factor is None else self.factor

    def __str__(self) -> str:
        return "max" if self.factor is None else f"{self.factor:g}"


def parse_speed(text: str) -> Speed:
    if text == "max":
        return Speed(None)
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (0 < v <= MAX_SPEED):
        raise argparse.ArgumentTypeError(
            f"expected a positive real-time factor up to {MAX_SPEED:g} or 'max', got {text!r}"
        )
    return Speed(v)


def _positive(text: str, what: str, at_most: float = math.inf) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (v > 0 and math.isfinite(v) and v <= at_most):
        most = "" if math.isinf(at_most) else f" up to {at_most:g}"
        raise argparse.ArgumentTypeError(f"expected a positive {what}{most}, got {text!r}")
    return v


def positive_seconds(text: str) -> float:
    return _positive(text, "number of seconds", MAX_SECONDS)


def positive_number(text: str) -> float:
    return _positive(text, "number")


def rate_hz(text: str) -> float:
    return _positive(text, "rate in Hz", MAX_RATE_HZ)


def number_in(
    lo: float, hi: float, what: str = "number", *, above: bool = False
) -> Callable[[str], float]:
    """An argparse ``type=`` for a finite number in [lo, hi] (``above``: in (lo, hi]);
    NaN and infinities are refused, as every numeric option here refuses them."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        ok = (lo < v if above else lo <= v) and v <= hi
        if not ok:  # NaN fails every comparison
            left = "(" if above else "["
            raise argparse.ArgumentTypeError(
                f"expected a {what} in {left}{lo:g}, {hi:g}], got {text!r}"
            )
        return v

    parse.__name__ = what.replace(" ", "_")
    return parse


def int_in(lo: int, hi: int, what: str = "integer") -> Callable[[str], int]:
    """An argparse ``type=`` for an integer in [lo, hi]."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what} {lo}..{hi}, got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"expected {what} {lo}..{hi}, got {text!r}")
        return v

    parse.__name__ = what.replace(" ", "_")
    return parse


probability = number_in(0.0, 1.0, "probability")
CEILING_M = number_in(0.5, 1000.0, "height in metres")  # the room's, for the safety checks
milliseconds = number_in(0.0, 60_000.0, "number of milliseconds")


def seed(text: str) -> int:
    """A random seed, 0..2**32-1."""
    try:
        v = int(text)
    except ValueError:
        v = -1
    if not 0 <= v <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"expected a seed 0..{MAX_SEED}, got {text!r}")
    return v


def tcp_port(text: str) -> int:
    """A TCP port 0-65535 (0: any free one)."""
    try:
        v = int(text)
    except ValueError:
        v = -1
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"expected a TCP port 0-65535, got {text!r}")
    return v


def add_zenoh_options(
    p: argparse.ArgumentParser, listen_help: str | None = None, connect_help: str | None = None
) -> None:
    """``--zenoh-listen`` and ``--zenoh-connect``, repeatable, lists default empty (checked
    later by :func:`rhtl.zenoh_config.make_config`, which knows the security setting)."""
    g = p.add_argument_group("zenoh")
    g.add_argument(
        "--zenoh-listen", action="append", default=[], metavar="LOCATOR",
        help=listen_help or "listen on this zenoh locator, e.g. tcp/0.0.0.0:7447 (repeatable)",
    )  # fmt: skip
    g.add_argument(
        "--zenoh-connect", action="append", default=[], metavar="LOCATOR",
        help=connect_help or "connect to this zenoh peer (repeatable)",
    )  # fmt: skip


def _vehicle(text: str) -> str:
    try:
        keys.mocap_pose(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def add_vehicle_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--vehicle", type=_vehicle, default=keys.DEFAULT_VEHICLE,
        help=f"vehicle name in the zenoh keys (default {keys.DEFAULT_VEHICLE})",
    )  # fmt: skip
