"""The SITL's fault configuration refuses what it cannot apply, and a motion-capture jump
offsets exactly the samples captured in its window (the same stream, seq unbroken)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rhtl.messages import MocapPose
from sitl.faults import FaultConfig, FaultInjector
from sitl.mocap import MocapConfig, MocapSystem
from sitl.vehicle import VehicleState


@pytest.mark.parametrize(
    ("changes", "says"),
    [
        ({"mocap_jump_windows_s": [[2.0, 1.0]]}, "mocap_jump_windows_s: expected [t0, t1]"),
        ({"mocap_dropout_windows_s": [[0.0, math.nan]]}, "mocap_dropout_windows_s"),
        ({"mocap_jump_windows_s": [[1.0]]}, "mocap_jump_windows_s"),
        ({"mocap_jump_enu_m": [math.inf, 0.0, 0.0]}, "mocap_jump_enu_m: expected [east"),
        ({"mocap_jump_enu_m": [1.0, 0.0]}, "mocap_jump_enu_m"),
        ({"mocap_jump_enu_m": [1e6, 0.0, 0.0]}, "mocap_jump_enu_m"),
        ({"mocap_teleport": 1}, "unknown fault 'mocap_teleport'"),
        # from the control queryable's JSON (an outside tester: a TypeError's text, and a
        # latency no link has, accepted)
        ({"mocap_dropout_rate": "nan"}, "mocap_dropout_rate: expected a number"),
        ({"mavlink_in_latency_s": 1e308}, "mavlink_in_latency_s: expected a latency in [0, 60]"),
        ({"mocap_jump_enu_m": ["x", 0, 0]}, "expected lists of numbers"),
        ({"mocap_dropout_windows_s": [[0, None]]}, "expected lists of numbers"),
    ],
)
def test_bad_faults_are_refused_naming_the_field(changes: dict, says: str) -> None:
    with pytest.raises(ValueError) as exc:
        FaultConfig().replace(**changes)
    assert says in str(exc.value)


def test_a_jump_offsets_only_the_samples_captured_in_its_window() -> None:
    faults = FaultInjector(FaultConfig(), np.random.default_rng(0))
    faults.configure(mocap_jump_windows_s=[[0.1, 0.2]], mocap_jump_enu_m=[2.0, 0.0, 0.0])
    assert faults.config.to_dict()["mocap_jump_enu_m"] == [2.0, 0.0, 0.0]
    out: list[MocapPose] = []
    mocap = MocapSystem(
        MocapConfig(rate_hz=100.0, pos_noise_m=0.0, att_noise_rad=0.0, latency_s=0.0),
        faults,
        np.random.default_rng(1),
        out.append,
    )
    state = VehicleState(pos_enu_m=np.array([1.0, 1.0, 1.2]))
    for k in range(31):
        mocap.step(k * 0.01, state)
    east = {round(p.t_s, 3): p.pos_enu_m[0] for p in out}
    assert [p.seq for p in out] == list(range(31))  # nothing dropped, nothing renumbered
    jumped = sorted(t for t, x in east.items() if x == pytest.approx(3.0))
    assert jumped == [round(0.1 + 0.01 * i, 3) for i in range(10)]  # [0.1, 0.2)
    assert all(east[t] == pytest.approx(1.0) for t in east if t not in jumped)
    assert faults.counts["mocap_jumped"] == 10


def test_the_sitl_command_line_takes_a_jump() -> None:
    from sitl.cli import build_parser

    args = build_parser().parse_args(
        ["m.toml", "--mocap-jump", "5:5.5", "--mocap-jump-m", "0,-1.5,0"]
    )
    assert args.mocap_jump == [(5.0, 5.5)] and args.mocap_jump_m == (0.0, -1.5, 0.0)
