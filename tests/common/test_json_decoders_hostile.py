"""Every JSON decoder of network input, each field replaced by each hostile literal.

Issue 13 asked that decoding foreign bytes raise only ``MessageError``. The earlier property
tests drew JSON through ``json.dumps`` of Python values, so they never produced what an
attacker types by hand: ``NaN`` and ``Infinity`` (which Python's ``json`` accepts),
``1e400`` (parsed as inf), a 400-digit integer (``float()`` of it raises ``OverflowError``)
or a 5000-digit one (``int()`` of it raises ``ValueError``). An outside review found six
decoders raising ``OverflowError``/``ValueError`` that way and the recorder papering over it
with its own wider ``except``. The oracle here is brute force over a small space (every
field of a valid message × every literal below, plus the whole document replaced) and a
check, written from the documents, that whatever decodes is finite.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import Any

import pytest

from ground_station.recording import SETPOINT_TOPIC, STATUS_TOPIC, decode_flight_doc
from rhtl.messages import FloorTruth, MessageError, Observation
from rhtl.onboard_messages import (
    ONBOARD_STATES,
    Arrival,
    FlightCommand,
    OnboardState,
    PlannerHeartbeat,
)

HOSTILE = [
    "NaN", "Infinity", "-Infinity", "1e400", "-1e400", "9" * 400, "-" + "9" * 400,
    "9" * 5000, "1e308", "-1e308", "1" + "0" * 25, "true", "null", '"x"', "[]", "{}",
    '"' + "x" * 5000 + '"', "[" * 50 + "]" * 50, '{"a": NaN}', "[NaN, Infinity]",
]  # fmt: skip

VALID: dict[str, tuple[Callable[[bytes], Any], bytes]] = {
    "observation": (
        Observation.from_bytes,
        b'{"t_s": 1.5, "frame_seq": 3, "vehicle_cell": [1, 2], "cells": [[1, 2, "unsafe", 0.9]]}',
    ),
    "floor truth": (FloorTruth.from_bytes, b'{"t_s": 2.0, "labels": [[1, 2, "unsafe"]]}'),
    "flight command": (
        FlightCommand.from_bytes,
        FlightCommand("p", 1, "move", (1, 2), (3, 4), sent_mono_s=12.5).to_bytes(),
    ),
    "planner heartbeat": (PlannerHeartbeat.from_bytes, PlannerHeartbeat("p", 3, 7.0).to_bytes()),
    "onboard state": (
        OnboardState.from_bytes,
        OnboardState(
            3.0, "flying", (1, 2), 2, 1, "p", stats={"setpoint_hz": 50.0, "failsafes": []}
        ).to_bytes(),
    ),
    "arrival": (Arrival.from_bytes, Arrival(2, (1, 2), 4.0).to_bytes()),
    "setpoint": (
        lambda b: decode_flight_doc(b, SETPOINT_TOPIC),
        b'{"t_s": 1.0, "vel_enu_mps": [0.1, 0.0, 0.0]}',
    ),
    "status": (
        lambda b: decode_flight_doc(b, STATUS_TOPIC),
        b'{"t_s": 1.0, "transition": {"from": "holding", "to": "flying"}}',
    ),
}


def _finite_everywhere(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, int) and not isinstance(value, bool):
        return abs(value) < 2**64
    if isinstance(value, dict):
        return all(_finite_everywhere(v) for v in value.values())
    if isinstance(value, list | tuple):
        return all(_finite_everywhere(v) for v in value)
    if hasattr(value, "__dataclass_fields__"):
        return all(_finite_everywhere(getattr(value, f)) for f in value.__dataclass_fields__)
    return True


def _mutants(valid: bytes) -> list[bytes]:
    """The document with each top-level field (and each field of a nested object) replaced
    by each hostile literal, as raw text (json.dumps could not write most of them)."""
    doc = json.loads(valid)
    out = [h.encode() for h in HOSTILE]
    paths: list[tuple[str, ...]] = []
    for k, v in doc.items():
        paths.append((k,))
        if isinstance(v, dict):
            paths.extend((k, k2) for k2 in v)
    marker = "__HOSTILE__"
    for path in paths:
        d = json.loads(valid)
        target = d
        for k in path[:-1]:
            target = target[k]
        target[path[-1]] = marker
        text = json.dumps(d)
        out.extend(text.replace(f'"{marker}"', h).encode() for h in HOSTILE)
    return out


@pytest.mark.parametrize("name", sorted(VALID))
def test_a_valid_message_decodes(name: str) -> None:
    decode, valid = VALID[name]
    assert _finite_everywhere(decode(valid))


@pytest.mark.parametrize("name", sorted(VALID))
def test_every_hostile_field_is_message_error_or_finite(name: str) -> None:
    decode, valid = VALID[name]
    refused = 0
    for data in _mutants(valid):
        try:
            msg = decode(data)
        except MessageError:
            refused += 1
            continue
        except Exception as exc:  # the defect under test: any other type
            pytest.fail(f"{name}: {data[:120]!r} raised {type(exc).__name__}: {exc}")
        assert _finite_everywhere(msg), (name, data[:120], msg)
    assert refused > len(HOSTILE)  # the whole-document replacements at least


def test_an_onboard_state_names_a_state_of_the_flight_interface() -> None:
    from onboard.safety import State

    assert set(ONBOARD_STATES) == {s.value for s in State}
    doc = json.loads(VALID["onboard state"][1])
    doc["state"] = "bogus"
    with pytest.raises(MessageError, match="state"):
        OnboardState.from_bytes(json.dumps(doc).encode())


@pytest.mark.parametrize("t", [1e300, -1e300, 1e11])
def test_times_beyond_the_bound_are_refused(t: float) -> None:
    with pytest.raises(MessageError):
        Arrival.from_bytes(json.dumps({"seq": 1, "cell": [1, 2], "t_s": t}).encode())
    with pytest.raises(MessageError):
        PlannerHeartbeat.from_bytes(
            json.dumps({"planner_id": "p", "last_seq": 0, "sent_mono_s": t}).encode()
        )


def test_what_the_stack_sends_is_what_the_strict_door_takes() -> None:
    """The strict decoder must not turn a sender's NaN statistic (no samples yet) into a
    refused state message, which the planner would count as a lost flight interface."""
    import math

    state = OnboardState(
        2.0, "landed", (1, 2), 3, 3, "p",
        stats={"setpoint_period_ms_p99": math.nan, "failsafes": [{"t_s": math.inf}]},
    )  # fmt: skip
    back = OnboardState.from_bytes(state.to_bytes())
    assert back.stats == {"setpoint_period_ms_p99": None, "failsafes": [{"t_s": None}]}
