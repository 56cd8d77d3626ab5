"""Command-line option groups every process shares, defined once: zenoh, vehicle, speed.

* :func:`add_zenoh_options`: ``--zenoh-listen`` / ``--zenoh-connect`` (repeatable locators).
* :func:`add_vehicle_option`: ``--vehicle NAME`` (the ``<vehicle>`` of :mod:`rhtl.keys`).
* :class:`Speed` and :func:`parse_speed`: a SITL real-time factor, a positive number or
  ``max`` (as fast as possible, which the SITL counts as :data:`MAX_SPEED_FACTOR` when a
  rate has to be planned for).
* :func:`positive_seconds`: an argparse ``type=`` for durations.

Each refuses bad text with argparse's one-line error naming the option.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

from rhtl import keys

MAX_SPEED_FACTOR = 20.0  # what "max" is planned as (downsampling rates)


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
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(
            f"expected a positive real-time factor or 'max', got {text!r}"
        )
    return Speed(v)


def _positive(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected a positive {what}, got {text!r}")
    return v


def positive_seconds(text: str) -> float:
    return _positive(text, "number of seconds")


def positive_number(text: str) -> float:
    return _positive(text, "number")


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
