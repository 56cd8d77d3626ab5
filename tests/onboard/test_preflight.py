"""``rhtl preflight`` against the strict SITL set up wrong (the firmware's defaults) and
set up right (the lab parameter set, or after ``--fix --reboot``), both autopilots; its bad
input; and the shipped parameter sets against the rules they are rendered from.

The firmware defaults asserted here are the firmware's own (PX4 ``ekf2/module.yaml``,
``commander_params.c``, navigator params; ArduPilot ``AP_VisualOdom``, ``AP_NavEKF_Source``,
``Copter`` ``Parameters.cpp``), written down independently of the SITL's tables."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import pytest
from flight_stack import LAB_PARAMS, MISSION_PATH

from onboard.ardupilot_dialect import ArduPilotDialect
from onboard.dialect import LabContext
from onboard.param_sets import FILES, param_file, render
from onboard.px4_dialect import Px4Dialect
from sitl.testing import start_sitl

PX4_DEFAULTS = {
    "EKF2_EV_CTRL": "0", "EKF2_HGT_REF": "1", "EKF2_EV_DELAY": "0", "EKF2_GPS_CTRL": "7",
    "EKF2_MAG_TYPE": "0", "COM_OBL_RC_ACT": "0", "COM_OF_LOSS_T": "1", "NAV_DLL_ACT": "0",
    "NAV_RCL_ACT": "2", "RTL_RETURN_ALT": "60", "MIS_TAKEOFF_ALT": "2.5", "COM_RCL_EXCEPT": "0",
}  # fmt: skip
ARDUPILOT_DEFAULTS = {
    "VISO_TYPE": "0", "EK3_SRC1_POSXY": "3", "EK3_SRC1_VELXY": "3", "EK3_SRC1_POSZ": "1",
    "EK3_SRC1_VELZ": "3", "EK3_SRC1_YAW": "1", "VISO_DELAY_MS": "10", "GUID_TIMEOUT": "3",
    "FS_GCS_ENABLE": "0", "SYSID_MYGCS": "255", "FS_EKF_ACTION": "1", "ARMING_CHECK": "1",
    "RTL_ALT": "1500",
}  # fmt: skip
# defaults that are right for a mocap-only flight as they are
FINE_AS_SHIPPED = {"COM_OF_LOSS_T", "COM_RCL_EXCEPT", "EK3_SRC1_POSZ", "VISO_DELAY_MS",
                   "GUID_TIMEOUT", "FS_EKF_ACTION", "ARMING_CHECK"}  # fmt: skip
REBOOT = {"px4": {"EKF2_HGT_REF", "EKF2_EV_DELAY", "EKF2_MAG_TYPE"}, "ardupilot": {"VISO_TYPE"}}


def preflight(handle: Any, *args: str) -> tuple[int, dict[str, Any]]:
    out = subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "preflight", "--autopilot", handle.mavlink_client_url,
         "--zenoh-connect", handle.zenoh_endpoint, "--json", *args],
        capture_output=True, text=True, timeout=90,
    )  # fmt: skip
    assert out.stdout, out.stderr
    return out.returncode, json.loads(out.stdout)


def rows(report: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {r["parameter"]: r for r in report["rows"]}


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize(
    ("autopilot", "defaults"), [("px4", PX4_DEFAULTS), ("ardupilot", ARDUPILOT_DEFAULTS)]
)
def test_a_vehicle_out_of_the_box_is_caught_and_fixed(
    autopilot: str, defaults: dict[str, str]
) -> None:
    with start_sitl(MISSION_PATH, speed=1.0, autopilot=autopilot, timeout_s=30) as h:
        rc, report = preflight(h)
        assert rc == 1 and not report["ok"] and report["autopilot"] == autopilot
        got = rows(report)
        for name, value in defaults.items():
            assert got[name]["value"] == value, (name, got[name])
            want = "ok" if name in FINE_AS_SHIPPED else "WRONG"
            assert got[name]["verdict"] == want, (name, got[name])
        assert got["vision fused"]["verdict"] == "WRONG"
        assert got["streams"]["verdict"] == "ok"
        # --fix writes them; the reboot-required ones wait for a reboot, on the vehicle too
        rc, report = preflight(h, "--fix")
        assert rc == 1 and set(report["reboot_needed"]) == REBOOT[autopilot]
        assert set(h.truth()["params_pending_reboot"]) == REBOOT[autopilot]
        fixed = rows(report)
        assert all(
            fixed[n]["verdict"].startswith("fixed") for n in defaults if n not in FINE_AS_SHIPPED
        )
        assert all(fixed[n]["verdict"] == "fixed, reboot" for n in REBOOT[autopilot])
        rc, report = preflight(h, *(["--reboot"] if autopilot == "px4" else ["--fix", "--reboot"]))
        assert rc == 0 and report["ok"], [r for r in report["rows"] if r["verdict"] != "ok"]
        assert h.truth()["boots"] == 1 and h.truth()["params_pending_reboot"] == []
        assert rows(report)["vision fused"]["verdict"] == "ok"
        rc, report = preflight(h)  # and it stays right
        assert rc == 0 and all(r["verdict"] == "ok" for r in report["rows"])


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_the_lab_parameter_set_passes_and_the_table_says_why() -> None:
    with start_sitl(
        MISSION_PATH, speed=1.0, autopilot="ardupilot", timeout_s=30,
        extra_args=["--params", str(LAB_PARAMS["ardupilot"])],
    ) as h:  # fmt: skip
        out = subprocess.run(
            [sys.executable, "-m", "rhtl.cli", "preflight", "--autopilot", h.mavlink_client_url,
             "--zenoh-connect", h.zenoh_endpoint],
            capture_output=True, text=True, timeout=90,
        )  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].split() == ["parameter", "value", "recommended", "verdict", "why"]
    assert lines[-1] == "ardupilot: ready for a mocap-only flight"
    fs = next(line for line in lines if line.startswith("FS_GCS_ENABLE"))
    assert "5 (Land)" in fs and "ok" in fs and "failsafe_gcs_check" in fs


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--autopilot", "udp:1.2.3.4"], "autopilot URL"),
        (
            ["--autopilot", "udpin://0.0.0.0:14540", "--mav-sysid", "255"],
            "QGroundControl's identity",
        ),
        (["--autopilot", "udpin://0.0.0.0:14540", "--altitude-m", "2.8"], "--altitude-m 2.8"),
        (["--autopilot", "udpin://0.0.0.0:14540", "--mission", "/nonexistent.toml"], "nonexistent"),
        ([], "--autopilot"),
    ],
)
def test_bad_input_is_one_line_and_status_2(args: list[str], needle: str) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "rhtl.cli", "preflight", *args],
        capture_output=True,
        text=True,
        timeout=30,
    )
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_shipped_parameter_sets_are_the_rules_rendered() -> None:
    for autopilot, (cls, _) in FILES.items():
        assert param_file(autopilot).read_text(encoding="utf-8") == render(cls()), (
            f"{param_file(autopilot)} is stale: python -m onboard.param_sets"
        )


def test_rules_accept_their_recommendation_and_refuse_the_firmware_default() -> None:
    ctx = LabContext()
    for dialect, defaults in (
        (Px4Dialect(), PX4_DEFAULTS),
        (ArduPilotDialect(), ARDUPILOT_DEFAULTS),
    ):
        rules = dialect.preflight_rules(ctx)
        assert {r.name for r in rules} == set(defaults)
        for r in rules:
            assert r.ok(r.recommended), r.name
            assert r.ok(float(defaults[r.name])) == (r.name in FINE_AS_SHIPPED), r.name
    # the context moves the values that depend on the room and the mission
    high = {
        r.name: r for r in Px4Dialect().preflight_rules(LabContext(altitude_m=2.0, ceiling_m=4.0))
    }
    assert high["MIS_TAKEOFF_ALT"].recommended == 2.0 and high["RTL_RETURN_ALT"].ok(3.5)
    ap = {r.name: r for r in ArduPilotDialect().preflight_rules(LabContext(gcs_sysid=200))}
    assert ap["SYSID_MYGCS"].ok(200) and not ap["SYSID_MYGCS"].ok(254)


def test_every_rule_exists_in_the_sitl_with_the_firmware_default() -> None:
    from sitl.ardupilot_dialect import _params as ap_params
    from sitl.px4_dialect import _params as px4_params

    for params, defaults in ((px4_params(), PX4_DEFAULTS), (ap_params(), ARDUPILOT_DEFAULTS)):
        table = {p.name: p for p in params}
        for name, value in defaults.items():
            assert name in table, name
            assert table[name].default == pytest.approx(float(value)), name
