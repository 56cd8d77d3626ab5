"""A small pymavlink client for the SITL tests: a reader thread keeps the latest message of
each type, the simulated time (from ``time_boot_ms``), COMMAND_ACKs and STATUSTEXTs, so a
test waits on conditions with timeouts instead of sleeping."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

OFFBOARD = (6, 0)
LOITER = (4, 3)
TAKEOFF = (4, 2)
LAND = (4, 6)
VELOCITY_ONLY = 3527
VELOCITY_YAW = 2503
RTL = (4, 5)
# The outdoor world (a GNSS fix, a usable compass) with the firmware's defaults except the
# take-off height: for tests of the protocol rather than of a mocap-only set-up
OUTDOOR_PX4 = ["--gps", "--param", "MIS_TAKEOFF_ALT=1.2"]
OUTDOOR_ARDUPILOT = ["--gps"]


class MavClient:
    def __init__(
        self,
        url: str,
        signing_key: bytes | None = None,
        dialect: str = "common",
        sysid: int = 245,
        compid: int = 190,
    ) -> None:
        self.conn = mavutil.mavlink_connection(
            url, source_system=sysid, source_component=compid, dialect=dialect
        )
        # MAVLink 2 from the first byte: mavutil's switch on the first received frame would
        # replace the codec (and drop a signing key set up before it)
        from pymavlink.dialects.v20 import ardupilotmega, common

        module = ardupilotmega if dialect == "ardupilotmega" else common
        self.conn.mav = module.MAVLink(self.conn, srcSystem=sysid, srcComponent=compid)
        self.conn.mav.robust_parsing = True
        self.conn.WIRE_PROTOCOL_VERSION = "2.0"
        self.conn.first_byte = False
        self._hb_stop: threading.Event | None = None
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self._cond = threading.Condition()
        self.latest: dict[str, Any] = {}
        self.acks: list[Any] = []
        self.texts: list[tuple[float, str]] = []
        self.sim_time_s = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            t = m.get_type()
            with self._cond:
                if hasattr(m, "time_boot_ms"):
                    self.sim_time_s = max(self.sim_time_s, m.time_boot_ms / 1000.0)
                self.latest[t] = m
                if t == "COMMAND_ACK":
                    self.acks.append(m)
                elif t == "STATUSTEXT":
                    self.texts.append((self.sim_time_s, m.text))
                self._cond.notify_all()

    def close(self) -> None:
        self.stop_heartbeats()
        self._stop.set()
        self._thread.join(1.0)
        self.conn.close()

    def start_heartbeats(self, rate_hz: float = 1.0, mav_type: int = 6) -> None:
        """Heartbeats as a ground station (MAV_TYPE_GCS) from a thread, until stopped."""
        self.stop_heartbeats()
        stop = self._hb_stop = threading.Event()

        def run() -> None:
            while not stop.is_set():
                self.conn.mav.heartbeat_send(mav_type, 8, 0, 0, 4)
                stop.wait(1.0 / rate_hz)

        threading.Thread(target=run, daemon=True).start()

    def stop_heartbeats(self) -> None:
        if self._hb_stop is not None:
            self._hb_stop.set()
            self._hb_stop = None

    def param_set(self, name: str, value: float, ptype: int = 9, timeout_s: float = 3.0) -> Any:
        """PARAM_SET and wait for the echo (ptype 9 REAL32; 6 INT32 is sent as a float value,
        as ArduPilot has it — PX4's INT32 needs :func:`px4_int`)."""
        self.conn.mav.param_set_send(1, 1, name.encode(), value, ptype)
        return self.wait(
            lambda: (m := self.latest.get("PARAM_VALUE")) and m.param_id == name and m,
            timeout_s, f"PARAM_VALUE {name}",
        )  # fmt: skip

    def texts_since(self, n: int) -> list[str]:
        with self._cond:
            return [t for _, t in self.texts[n:]]

    def wait_text(self, fragment: str, since: int, timeout_s: float = 3.0) -> str:
        """The first STATUSTEXT after index ``since`` that contains ``fragment``."""
        return self.wait(
            lambda: next((t for t in self.texts_since(since) if fragment in t), None),
            timeout_s, f"a STATUSTEXT with {fragment!r}",
        )  # fmt: skip

    def wait(self, predicate: Callable[[], Any], timeout_s: float, what: str = "condition") -> Any:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                value = predicate()
                if value:
                    return value
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"timed out after {timeout_s} s waiting for {what}")
                self._cond.wait(min(left, 0.05))

    def wait_sim_time(self, t_s: float, timeout_s: float) -> None:
        self.wait(lambda: self.sim_time_s >= t_s, timeout_s, f"sim time {t_s}")

    def heartbeat(self, timeout_s: float = 10.0) -> Any:
        return self.wait(lambda: self.latest.get("HEARTBEAT"), timeout_s, "HEARTBEAT")

    def ready_outdoors(self, timeout_s: float = 10.0) -> None:
        """The filter has aligned and taken the GNSS fix: a home (which needs a global
        position on both autopilots)."""
        self.wait(lambda: self.latest.get("HOME_POSITION"), timeout_s, "HOME_POSITION")

    @property
    def px4_mode(self) -> tuple[int, int]:
        hb = self.latest["HEARTBEAT"]
        return (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF

    @property
    def armed(self) -> bool:
        return bool(self.latest["HEARTBEAT"].base_mode & 128)

    def command(self, cmd: int, *params: float, timeout_s: float = 5.0) -> int:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        with self._cond:
            n = len(self.acks)
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
        ack = self.wait(
            lambda: next((a for a in self.acks[n:] if a.command == cmd), None),
            timeout_s,
            f"COMMAND_ACK {cmd}",
        )
        return int(ack.result)

    def set_mode_px4(self, mode: tuple[int, int]) -> int:
        return self.command(176, 1, mode[0], mode[1])

    def velocity_ned(
        self, vx: float, vy: float, vz: float, yaw_rad: float | None = None, frame: int = 1
    ) -> None:
        mask = VELOCITY_ONLY if yaw_rad is None else VELOCITY_YAW
        self.conn.mav.set_position_target_local_ned_send(
            int(self.sim_time_s * 1000),
            1,
            1,
            frame,
            mask,
            0,
            0,
            0,
            vx,
            vy,
            vz,
            0,
            0,
            0,
            yaw_rad or 0.0,
            0,
        )

    def local_position(self) -> Any:
        return self.latest.get("LOCAL_POSITION_NED")

    def altitude_m(self) -> float:
        lp = self.local_position()
        return -lp.z if lp is not None else math.nan


def px4_int(value: int) -> float:
    """An INT32 parameter value as PX4 carries it in PARAM_SET's float (byte-wise)."""
    import struct

    return struct.unpack("<f", struct.pack("<i", value))[0]


class VisionSender:
    """The SITL's motion capture (from zenoh) sent back to its MAVLink as vision messages of a
    chosen kind, frames and estimator type, at ``rate_hz`` of wall time — what a flight
    interface forwards, with the knobs the firmware's receivers care about."""

    def __init__(
        self,
        client: MavClient,
        zenoh_endpoint: str,
        kind: str = "ODOMETRY",
        frame_id: int = 1,
        child_frame_id: int = 12,
        estimator_type: int = 2,
        rate_hz: float = 30.0,
    ) -> None:
        from rhtl import keys
        from rhtl.zenoh_config import open_session

        self.client = client
        self.kind, self.frame_id, self.child = kind, frame_id, child_frame_id
        self.estimator_type = estimator_type
        self.period_s = 1.0 / rate_hz
        self.sent = 0
        self._last = 0.0
        self._lock = threading.Lock()
        self.session = open_session(connect=[zenoh_endpoint])
        self._sub = self.session.declare_subscriber(keys.mocap_pose(), self._on_pose)

    def configure(self, **kw: Any) -> None:
        with self._lock:
            for k, v in kw.items():
                setattr(self, k, v)

    def _on_pose(self, sample: Any) -> None:
        from rhtl.frames import enu_to_ned, quat_enu_flu_to_ned_frd, quat_to_euler
        from rhtl.messages import MocapPose

        now = time.monotonic()
        with self._lock:
            if now - self._last < self.period_s:
                return
            self._last = now
            pose = MocapPose.from_bytes(sample.payload.to_bytes())
            x, y, z = enu_to_ned(pose.pos_enu_m)
            q = quat_enu_flu_to_ned_frd(pose.quat_enu_flu_wxyz)
            t_us = int(pose.t_s * 1e6)
            mav = self.client.conn.mav
            if self.kind == "ODOMETRY":
                cov = [0.0001] * 21
                mav.odometry_send(
                    t_us, self.frame_id, self.child, x, y, z, list(q), 0.0, 0.0, 0.0,
                    math.nan, math.nan, math.nan, cov, cov, 0, self.estimator_type, 100,
                )  # fmt: skip
            elif self.kind == "VISION_POSITION_ESTIMATE":
                mav.vision_position_estimate_send(t_us, x, y, z, *quat_to_euler(q))
            else:  # ATT_POS_MOCAP
                mav.att_pos_mocap_send(t_us, list(q), x, y, z)
            self.sent += 1

    def close(self) -> None:
        self._sub.undeclare()
        self.session.close()


class SetpointStreamer:
    """Streams a velocity set point at ``rate_hz`` (wall time, scaled by the SITL speed)
    from a thread until stopped; ``set`` changes it."""

    def __init__(self, client: MavClient, rate_hz: float, frame: int = 1) -> None:
        self.client = client
        self.period_s = 1.0 / rate_hz
        self.frame = frame
        self.v: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.yaw: float | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.sent = 0

    def start(self) -> SetpointStreamer:
        self._thread.start()
        return self

    def set(self, vx: float, vy: float, vz: float, yaw_rad: float | None = None) -> None:
        self.v = (vx, vy, vz)
        self.yaw = yaw_rad

    def _run(self) -> None:
        while not self._stop.is_set():
            self.client.velocity_ned(*self.v, yaw_rad=self.yaw, frame=self.frame)
            self.sent += 1
            self._stop.wait(self.period_s)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
