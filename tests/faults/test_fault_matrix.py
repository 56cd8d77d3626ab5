"""The fault matrix, one test per row (slow lane, in CI): each fault against the flight
interface on the bundled SITL, with its expected outcome (see ``fault_matrix.py``)."""

from __future__ import annotations

import pytest
from fault_matrix import BY_NAME, ROWS, check_row, run_row

pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]


@pytest.mark.parametrize("name", [r.name for r in ROWS])
def test_fault_row(name: str) -> None:
    row = BY_NAME[name]
    res = run_row(row)
    check_row(row, res)
    if name == "mavlink_latency_400ms":
        assert res["notes"]["speed_scale"] < 1.0  # slowed down to keep the margin
    if name == "new_udp_senders_mid_flight":
        assert res["notes"]["foreign_datagrams"] >= 50
    if name == "nan_and_garbage_on_every_key":
        assert res["notes"]["clock_jumped"] is False
    if row.safe_kind in ("mocap_lost", "mocap_fault"):
        assert res["time_to_safe_s"] is not None and res["time_to_safe_s"] < 1.5
