"""The vision process: camera frames and motion-capture poses in, one observation out per
frame, on zenoh.

Two parts, so the logic is testable without sockets:

* :class:`VisionPipeline` (no I/O): frame + pose at exposure time -> classify
  (:mod:`vision.classifier`, with the mission's camera model: the calibrated intrinsics and
  distortion resized to the frame, else the frame's own intrinsics, and the mount) ->
  temporal fusion (:mod:`vision.fusion`) ->
  :class:`rhtl.messages.Observation` with ``t_s`` = the frame's time, the vehicle's cell,
  and every cell of the sensing window (the fused label, ``unknown`` where not seen).
* :class:`VisionProcess` wires it to zenoh on a session opened by ``main()``: poses go
  into a :class:`PoseBuffer` on the zenoh thread; frames go to a one-slot mailbox read by
  one worker thread. A frame that arrives while the previous one still waits replaces it
  (stale frames are dropped, never queued; the count is in :attr:`VisionProcess.stats`).

Poses are normally extrapolated a little to the frame time (no waiting); only when the
captures lag behind the frames by more than ``max_extrapolation_s`` is a frame held
until its capture arrives, or until the next frame arrives (then it goes out without
cells): during a motion-capture dropout an observation is one frame period late.

Everything runs on the mission clock carried by the messages: no wall time is used for
any decision. A frame without a usable pose (no capture yet, a dropout) or one that
cannot be classified gives an observation with ``vehicle_cell`` None and no cells, so the
planner sees that nothing was sensed rather than nothing being sent.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh

from rhtl import keys
from rhtl.camera_model import CameraModel
from rhtl.lockstep import StepTick
from rhtl.messages import CameraFrame, MessageError, MocapPose, Observation, decode_sample
from rhtl.mission import Mission
from rhtl.publisher_lock import PublisherLock, put_with_source
from vision.classifier import CellClassifier, ClassifierParams
from vision.color_table import ColorTable
from vision.fusion import CellFusion
from vision.pose_buffer import PoseBuffer
from vision.projection import VisionError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class VisionSettings:
    vehicle: str = keys.DEFAULT_VEHICLE
    classifier: ClassifierParams = field(default_factory=ClassifierParams)
    fusion_window: int = 3
    fusion_max_age_s: float = 0.5
    max_extrapolation_s: float = 0.05
    max_pose_gap_s: float = 0.1
    lockstep: bool = False  # each frame waits for the poses its step names (rhtl.lockstep)


class VisionPipeline:
    """Frames and poses to observations (pure apart from its fusion state)."""

    def __init__(self, mission: Mission, settings: VisionSettings | None = None) -> None:
        self.mission = mission
        self.settings = settings or VisionSettings()
        self.table = ColorTable.from_mission(mission)
        self.classifier = CellClassifier(
            mission.grid, self.table, self.settings.classifier, mission.camera.mount
        )
        self.intrinsics_mismatches = 0
        self.fusion = CellFusion(
            avoid=frozenset(mission.spec.avoid),
            window=self.settings.fusion_window,
            max_age_s=self.settings.fusion_max_age_s,
        )
        self._frames = 0

    def observe(self, frame: CameraFrame, pose: MocapPose | None) -> Observation:
        t = frame.t_s
        if pose is None:
            return Observation(t_s=t, frame_seq=frame.seq, vehicle_cell=None, cells=())
        raw = self.classifier.classify(
            frame.image_bgr, self._camera(frame), pose.pos_enu_m, pose.quat_enu_flu_wxyz
        )
        self.fusion.update(t, raw)
        self._frames += 1
        if self._frames % 64 == 0:
            self.fusion.forget_older_than(t)
        cell = self.mission.grid.cell_at_enu_m(pose.pos_enu_m[0], pose.pos_enu_m[1])
        cells = (
            self.fusion.fused(t, self.mission.grid.window(cell, self.mission.vehicle.sensing))
            if cell is not None
            else ()
        )
        return Observation(t_s=t, frame_seq=frame.seq, vehicle_cell=cell, cells=cells)

    def _camera(self, frame: CameraFrame) -> CameraModel:
        """The mission's camera for this frame. When the mission is calibrated and the frame
        says otherwise (a camera publisher started with other intrinsics), the calibration
        wins, loudly: its distortion belongs to its own intrinsics."""
        model = self.mission.camera_model_for(frame.intrinsics)
        k, m = frame.intrinsics, model.intrinsics
        if self.mission.camera.model is not None and (
            abs(k.fx - m.fx) > 0.01 * m.fx
            or abs(k.fy - m.fy) > 0.01 * m.fy
            or abs(k.cx - m.cx) > 2.0
            or abs(k.cy - m.cy) > 2.0
        ):
            self.intrinsics_mismatches += 1
            if self.intrinsics_mismatches == 1:
                log.warning(
                    "frames carry intrinsics %s but the mission's camera (%s) resized to %dx%d "
                    "is %s; using the mission's",
                    k,
                    self.mission.camera.model.source,
                    k.width,
                    k.height,
                    m,
                )
        return model


@dataclass
class VisionStats:
    frames_in: int = 0
    frames_handled: int = 0
    frames_dropped_stale: int = 0
    frames_out_of_order: int = 0
    frames_bad: int = 0
    frames_without_pose: int = 0
    frames_held_for_pose: int = 0
    frames_waited_for_pose: int = 0
    poses_in: int = 0
    poses_bad: int = 0
    observations_out: int = 0


class VisionProcess:
    """Subscribes to frames and poses of ``settings.vehicle`` and publishes observations."""

    def __init__(
        self, session: zenoh.Session, mission: Mission, settings: VisionSettings | None = None
    ) -> None:
        self.settings = settings or VisionSettings()
        self.pipeline = VisionPipeline(mission, self.settings)
        self.poses = PoseBuffer(
            max_extrapolation_s=self.settings.max_extrapolation_s,
            max_gap_s=self.settings.max_pose_gap_s,
        )
        self.stats = VisionStats()
        self._session = session
        self._cond = threading.Condition()
        self._pending: bytes | None = None
        self._closed = False
        self._last_frame_t: float | None = None
        v = self.settings.vehicle
        # observations are small and matter to the planner: never dropped by zenoh, not
        # batched (express) for latency
        self._pub = session.declare_publisher(
            keys.vision_observation(v),
            congestion_control=zenoh.CongestionControl.BLOCK,
            express=True,
        )
        # every field the callbacks and the worker touch exists before the first of them
        # can run (a pose that arrived between the subscription and this state once raised
        # AttributeError on zenoh's thread, 1 start in 10)
        # --lockstep: the last pose published up to each frame (from the SITL's steps), and
        # the newest pose in the buffer: a frame waits until that pose is in
        self._frame_pose_seq: dict[int, int] = {}
        self._pose_seq_in = -1
        self._pose_publisher = PublisherLock(f"{keys.mocap_pose(v)} (vision)")
        self._step_source = PublisherLock(f"{keys.lockstep_step(v)} (vision)")
        self._worker = threading.Thread(target=self._run, name="vision-worker", daemon=True)
        self._worker.start()
        self._subs = [
            session.declare_subscriber(keys.mocap_pose(v), self._on_pose),
            session.declare_subscriber(keys.camera_frame(v), self._on_frame),
        ]
        if self.settings.lockstep:
            self._subs.append(session.declare_subscriber(keys.lockstep_step(v), self._on_step))

    # ------------------------------------------------------------------ zenoh callbacks
    def _on_pose(self, sample: zenoh.Sample) -> None:
        try:
            pose = MocapPose.from_bytes(sample.payload.to_bytes())
        except MessageError as exc:
            with self._cond:
                self.stats.poses_bad += 1
                self._cond.notify_all()
            if self.stats.poses_bad == 1:
                log.warning("ignoring bad pose message on %s: %s", sample.key_expr, exc)
            return
        if not self._pose_publisher.admit(sample):  # a second pose publisher: refused
            return
        with self._cond:  # taken and counted at once: a reader never sees one without the other
            if self.poses.add(pose):
                self.stats.poses_in += 1
                self._pose_seq_in = max(self._pose_seq_in, pose.seq)
                self._cond.notify_all()

    def _on_step(self, sample: zenoh.Sample) -> None:
        if not self._step_source.admit(sample):
            return
        step = decode_sample(sample, StepTick.from_bytes, "step tick", log)
        if step is None or step.frame_seq < 0:
            return
        with self._cond:  # the step that published the frame comes first: keep its pose
            self._frame_pose_seq.setdefault(step.frame_seq, step.pose_seq)
            while len(self._frame_pose_seq) > 64:
                self._frame_pose_seq.pop(next(iter(self._frame_pose_seq)))
            self._cond.notify_all()

    def _wait_lockstep_poses(self, frame_seq: int) -> None:
        """--lockstep: until the step of ``frame_seq`` is known and its pose is in (zenoh
        gives no order across keys). The SITL waits for this frame's observation, so nothing
        later can arrive meanwhile; 5 s of wall time at most (then logged)."""
        with self._cond:
            ok = self._cond.wait_for(
                lambda: (
                    self._closed
                    or (
                        (need := self._frame_pose_seq.get(frame_seq)) is not None
                        and self._pose_seq_in >= need
                    )
                ),
                timeout=5.0,
            )
        if not ok:
            log.warning("lockstep: frame %d: its step or pose did not arrive in 5 s", frame_seq)

    def _on_frame(self, sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        with self._cond:
            self.stats.frames_in += 1
            if self._pending is not None:
                self.stats.frames_dropped_stale += 1
            self._pending = data
            self._cond.notify_all()

    # ------------------------------------------------------------------ worker
    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending is not None or self._closed)
                if self._closed:
                    return
                data, self._pending = self._pending, None
            assert data is not None
            try:
                self._handle(data)
            except Exception:  # keep the process alive on a bug in one frame, loudly
                log.exception("vision: frame handling failed")
            with self._cond:
                self.stats.frames_handled += 1
                self._cond.notify_all()

    def _handle(self, data: bytes) -> None:
        try:
            frame = CameraFrame.from_bytes(data)
        except MessageError as exc:
            self.stats.frames_bad += 1
            log.warning("ignoring bad camera frame: %s", exc)
            return
        if self._last_frame_t is not None and frame.t_s <= self._last_frame_t:
            self.stats.frames_out_of_order += 1
            return
        self._last_frame_t = frame.t_s
        if self.settings.lockstep:
            self._wait_lockstep_poses(frame.seq)
        pose = self.poses.pose_at(frame.t_s)
        if pose is None and not self.settings.lockstep:  # lockstep: nothing later will come
            pose = self._wait_for_late_pose(frame.t_s)
        if pose is None:
            self.stats.frames_without_pose += 1
            if (
                self.stats.frames_without_pose in (1, 10, 100)
                or self.stats.frames_without_pose % 1000 == 0
            ):
                latest = self.poses.latest()
                log.warning(
                    "frame at t=%.3f s: no motion-capture pose within %.0f ms (latest pose %s); "
                    "publishing an observation without cells (%d such frames)",
                    frame.t_s,
                    self.settings.max_extrapolation_s * 1e3,
                    f"t={latest.t_s:.3f} s" if latest else "none",
                    self.stats.frames_without_pose,
                )
        try:
            obs = self.pipeline.observe(frame, pose)
        except VisionError as exc:
            self.stats.frames_bad += 1
            log.warning("frame at t=%.3f s not classified: %s", frame.t_s, exc)
            obs = Observation(t_s=frame.t_s, frame_seq=frame.seq, vehicle_cell=None, cells=())
        put_with_source(self._pub, obs.to_bytes(), self.stats.observations_out)
        self.stats.observations_out += 1

    def _wait_for_late_pose(self, t_s: float) -> MocapPose | None:
        """The captures lag behind the frames by more than the extrapolation limit: hold
        the frame until a capture at or after ``t_s`` arrives, or the next frame does
        (then give up on this one). Event-driven: no wall-clock timeout."""
        latest = self.poses.latest()
        if latest is None or latest.t_s >= t_s:
            return None  # no stream at all, or the frame is older than the buffer
        with self._cond:
            self.stats.frames_held_for_pose += 1
            self._cond.notify_all()
            self._cond.wait_for(
                lambda: (
                    self._closed
                    or self._pending is not None
                    or ((p := self.poses.latest()) is not None and p.t_s >= t_s)
                )
            )
        pose = self.poses.pose_at(t_s)
        if pose is not None:
            self.stats.frames_waited_for_pose += 1
        return pose

    def wait_for(self, predicate: Callable[[VisionStats], bool], timeout_wall_s: float) -> bool:
        """Wait (wall time, for tests and tools) until ``predicate(stats)`` holds."""
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self.stats), timeout_wall_s)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._worker.join(timeout=5.0)
        self._pub.undeclare()
