"""`follow follow`: the live loop — camera → perception → mapping in this process, planner → envelope → robot in
the real-time control loop (:class:`follow.live.control.ControlLoop`, its own process by default).

Three activities run concurrently so that perception never delays control:

* a capture thread reads ``camera.frames()`` (a recording is paced at its own stamps; the synthetic camera renders
  each frame when it is due, skipping those it is too late for, as a device would) into a one-frame "latest" slot —
  a frame the engine had no time for is overwritten; both losses are counted in ``dropped_frames``;
* the main thread runs :meth:`follow.sessions.engine.EngineCore.on_frame` (the same perception and mapping code as
  ``follow replay``) on each new frame and publishes the goal into the control loop's goal slot; it also drains the
  loop's log ring into the run MCAP (:class:`follow.formats.runlog.RunLog`, the topics of a replay) and builds the status
  snapshot the CLI renders;
* the control loop runs at the robot's rate (500 Hz e-Series, 125 Hz CB3, as the controller reports; the profile's
  period on the simulator, paced in wall time) with the profile's planner and envelope built inside it.

Clocks: the control loop stamps its rows with host ``time.monotonic()``; the run is stamped in the camera's clock (the
recording's clock, as a replay), through the offset ``stamp − host time`` of the first frame.

Every ending — Ctrl-C, the duration, the end of the stream, target loss, a robot fault or safety stop in the loop, an
exception here — requests the stop in ``finally``: the loop sends servoStop/stopJ (``robot.stop()``) within one control
period and disconnects, and the run MCAP is finished so it is readable. A fault of the loop is then raised as its
FollowError class; Ctrl-C returns the summary with ``interrupted`` set (the CLI exits 130).

The parts: :mod:`follow.live.loop` (what runs inside the loop's process), :mod:`follow.live.capture` (the capture
thread and its slot), this module (the session: engine thread, run file, status, summary, the ending).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import signal
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

import numpy as np

from follow.cameras import recorded_type
from follow.errors import ConfigError, DeviceError, FollowError
from follow.frames import DepthFrame, FloatArray
from follow.geometry import quat_to_matrix
from follow.live.capture import LatestFrame, capture_frames
from follow.live.control import COL, ControlLoop, LoopLog, LoopResult
from follow.live.loop import loop_spec
from follow.live.realtime import DEFAULT_SWITCH_INTERVAL_S, restore_thread_nice, set_thread_nice
from follow.live.synthetic_device import SyntheticDevice
from follow.profile import CameraConfig, Profile, RobotConfig
from follow.robots.base import SKIP_START_CYCLES
from follow.sessions.engine import EngineCore, FrameResult, SessionSummary, stage_statistics

if TYPE_CHECKING:
    from follow.formats.runlog import RunLog
    from follow.sessions.record import RealtimePacer

log = logging.getLogger(__name__)

LATE_FACTOR = 1.5  # a period longer than this × nominal counts as late


def row_pose(row: FloatArray) -> FloatArray:
    """The TCP pose (4, 4) of one control-loop log row (position m; orientation from the row's x, y, z, w
    quaternion)."""
    T = np.eye(4)
    T[:3, 3] = row[COL["tcp_x_m"]:COL["tcp_x_m"] + 3]
    T[:3, :3] = quat_to_matrix(*(float(v) for v in row[COL["tcp_qx"]:COL["tcp_qx"] + 4]))
    return T


@dataclass
class LiveStatus:
    """What the live panel shows (a snapshot; times in s, positions in m, latencies in ms)."""

    elapsed_s: float = 0.0
    robot: str = ""
    camera: str = ""
    camera_fps_hz: float = 0.0
    frames: int = 0
    targets: int = 0
    dropped_frames: int = 0
    stage_ms: dict[str, float] = field(default_factory=dict)
    target_m: FloatArray | None = None
    goal_m: FloatArray | None = None
    tcp_m: FloatArray | None = None
    control_hz: float = 0.0
    cycles: int = 0
    period_median_ms: float = 0.0
    period_p99_ms: float = 0.0
    late_cycles: int = 0
    safety_mode: int = 1
    runtime_state: int = 2
    halted: bool = False
    safety_last: str = ""
    target_age_s: float | None = None


@dataclass
class LiveSummary(SessionSummary):
    """What a live session did: the replay summary plus the control loop's timing and how it stopped.

    ``safety_events`` counts how often each envelope event kind began (the loop forwards rising edges only);
    ``missed_cycles`` is the robot backend's count of lost periods, ``late_cycles`` the periods longer than 1.5×
    nominal after the first ``SKIP_START_CYCLES``; ``stop_latency_ms`` runs from the fault the loop caught, or
    from the engine's stop request, to the stop command. ``loop_cpu_share`` is the cores the control loop kept busy
    on average (its whole process, robot client threads included, in process mode; the loop thread in thread
    mode); ``engine_cpu_share`` the same for this process (capture, perception, run logging; and the loop thread in
    thread mode); ``camera_cpu_share`` the synthetic camera's render process (0 for other cameras: their drivers'
    cost is not measured). ``engine_priority`` is what the OS granted this process' session threads (``run.engine_nice``).
    """

    robot: str = ""
    camera_fps_hz: float = 0.0
    control_hz: float = 0.0
    missed_cycles: int = 0
    late_cycles: int = 0
    period_median_ms: float = 0.0
    period_p99_ms: float = 0.0
    period_max_ms: float = 0.0
    jitter_p99_ms: float = 0.0
    stop_latency_ms: float | None = None
    loop_cpu_share: float = 0.0
    engine_cpu_share: float = 0.0
    camera_cpu_share: float = 0.0
    engine_priority: str = ""
    interrupted: bool = False
    error: str = ""

    def to_dict(self) -> dict[str, object]:
        """Plain data for ``--json`` and the run's metadata."""
        out = super().to_dict()
        out.update({"robot": self.robot, "camera_fps_hz": self.camera_fps_hz, "control_hz": self.control_hz,
                    "missed_cycles": self.missed_cycles,
                    "late_cycles": self.late_cycles, "period_ms": {"median": self.period_median_ms,
                                                                   "p99": self.period_p99_ms, "max": self.period_max_ms},
                    "jitter_p99_ms": self.jitter_p99_ms, "stop_latency_ms": self.stop_latency_ms,
                    "loop_cpu_share": self.loop_cpu_share, "engine_cpu_share": self.engine_cpu_share,
                    "camera_cpu_share": self.camera_cpu_share, "engine_priority": self.engine_priority,
                    "interrupted": self.interrupted, "error": self.error})
        return out


class _Interrupt:
    """SIGINT → a flag for the engine (the first Ctrl-C requests the controlled stop; more are ignored until the
    robot is stopped). Installed only in the main thread; restores the previous handler on exit."""

    def __init__(self) -> None:
        self.hit = False
        self._previous: Callable[[int, FrameType | None], Any] | int | None = None
        self._installed = False

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        self.hit = True

    def __enter__(self) -> _Interrupt:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
            self._installed = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)


def warm_serialization() -> None:
    """Build the ROS 2 message types and serializers of the run's topics once (the first message of each type
    costs ≈ 0.1 s), so the first frame of a session is not late."""
    from follow.formats import rosmsg

    T = np.eye(4)
    for typename, msg in ((rosmsg.POSE_STAMPED, rosmsg.pose_msg(0.0, T, "base")),
                          (rosmsg.POINT_STAMPED, rosmsg.point_msg(0.0, np.zeros(3), "camera")),
                          (rosmsg.JOINT_STATE, rosmsg.joint_state_msg(0.0, np.zeros(6), np.zeros(6))),
                          (rosmsg.DIAGNOSTIC_STATUS, rosmsg.diagnostic_msg("timing", "", {"a": "1"}))):
        rosmsg.msgdef(typename)
        rosmsg.serialize(msg, typename)


def camera_description(camera: CameraConfig) -> str:
    """``synthetic:thesis-xyz``, ``mcap:PATH``, ``kinect2``, …"""
    if camera.type == "synthetic":
        return f"synthetic:{camera.scenario}"
    if camera.type in ("mcap", "bag"):
        return f"{camera.type}:{camera.path}"
    return camera.type + (f":{camera.serial}" if camera.serial else "")


def robot_description(robot: RobotConfig) -> str:
    """``sim`` or ``rtde://HOST``."""
    if robot.type == "sim":
        return "sim"
    host = robot.host or ""
    return host if host.startswith("rtde://") else f"rtde://{host}"


class _Session:
    """One live session's state (see :func:`run_live`)."""

    def __init__(self, profile: Profile, output: Path | None, *, force: bool, duration_s: float | None,
                 tail_s: float, status: Callable[[LiveStatus], None] | None, status_interval_s: float,
                 loop_mode: str, move_to_start: bool = False, record_depth: bool = True) -> None:
        self.profile = profile
        self.move_to_start = move_to_start
        self.record_depth = record_depth
        self.output = output
        self.force = force
        self.duration_s = duration_s
        self.tail_s = tail_s
        self.status_cb = status
        self.status_interval_s = status_interval_s
        self.loop_mode = loop_mode
        self.summary = LiveSummary(output=output or Path(""), robot=robot_description(profile.robot))
        self.samples: dict[str, list[float]] = {}
        self.periods: list[FloatArray] = []
        self.safety_counts: Counter[str] = Counter()
        self.status = LiveStatus(robot=self.summary.robot, camera=camera_description(profile.camera))
        self.frame_times: deque[float] = deque(maxlen=64)
        self.run: RunLog | None = None
        self.offset_s: float | None = None  # camera clock − host monotonic
        self.prev_row: FloatArray | None = None
        self.rows_seen = 0
        self.first_row_t_s: float | None = None
        self.last_row_t_s = 0.0
        self.last_target_host_s = 0.0
        self.pacer: SyntheticDevice | RealtimePacer | None = None
        self.start_q_rad = np.zeros(6)  # the joints the control loop started from (its LoopReady), rad
        self.cpu_start: tuple[float, float] | None = None  # (process CPU s, host monotonic s) when the loop started
        self.arm_delay_s = math.nan  # the loop envelope's command → motion delay (s), from the newest row
        self.arm_delay_identified = False
        self.late_cycles = 0  # periods longer than LATE_FACTOR × nominal so far
        self.nominal_period_s = 0.0
        self.camera_dropped = 0
        self.pre_row: FloatArray | None = None
        self.first_capture_s = 0.0
        self.last_capture_s = 0.0

    # ------------------------------------------------------------------ logging
    def _stamp(self, t_host_s: float) -> float:
        return t_host_s + (self.offset_s or 0.0)

    def log_rows(self, loop_log: LoopLog) -> None:
        rows = loop_log.rows
        if loop_log.dropped:
            log.warning("the run lost %d control-loop rows (the ring overflowed)", loop_log.dropped)
        if rows.shape[0] == 0:
            return
        first = self.rows_seen
        if first == 0:
            self.first_row_t_s = float(rows[0, COL["t_s"]])
        self.rows_seen += rows.shape[0]
        skip = max(0, SKIP_START_CYCLES - first)
        if skip < rows.shape[0]:
            self.periods.append(rows[skip:, COL["period_s"]].copy())
        st = self.status
        last = rows[-1]
        self.last_row_t_s = float(last[COL["t_s"]])
        st.tcp_m = last[COL["tcp_x_m"]:COL["tcp_x_m"] + 3].copy()
        st.safety_mode, st.runtime_state = int(last[COL["safety_mode"]]), int(last[COL["runtime_state"]])
        st.halted = bool(last[COL["halted"]])
        st.cycles = self.rows_seen
        self.arm_delay_s = float(last[COL["arm_delay_s"]])
        self.arm_delay_identified = bool(last[COL["arm_delay_identified"]])
        if skip < rows.shape[0] and self.nominal_period_s:
            self.late_cycles += int(np.sum(rows[skip:, COL["period_s"]] > LATE_FACTOR * self.nominal_period_s))
        if self.run is None:
            return
        if self.offset_s is None:  # before the first frame: no clock yet; the last row becomes the start state
            self.pre_row = last.copy()
            return
        rows = rows[rows[:, COL["t_s"]] >= self.first_capture_s]  # earlier ones are summed up by the start state
        picked = rows if self.profile.run.log_every_cycle else rows[-1:]
        if picked.shape[0] == 0:
            return
        q0, qc, tq = COL["q_actual_rad_0"], COL["q_command_rad_0"], COL["tcp_qx"]
        q = picked[:, q0:q0 + 6]
        # each row's joint velocity from the row before it (the controller's clock); 0 for the first row of the run
        before = np.vstack((picked[:1] if self.prev_row is None else self.prev_row[None, :], picked[:-1]))
        dt = picked[:, COL["robot_t_s"]] - before[:, COL["robot_t_s"]]
        moving = dt > 0
        if self.prev_row is None:
            moving[0] = False
        qd = np.zeros_like(q)
        qd[moving] = (q[moving] - before[moving, q0:q0 + 6]) / dt[moving, None]
        quat = picked[:, tq:tq + 4].copy()
        quat[quat[:, 3] < 0] *= -1.0  # the same rotation with w ≥ 0, as the run's other poses
        self.run.cycles(picked[:, COL["t_s"]] + (self.offset_s or 0.0), picked[:, COL["tcp_x_m"]:COL["tcp_x_m"] + 3],
                        quat, q, qd, picked[:, qc:qc + 6])
        self.prev_row = picked[-1].copy()

    def log_events(self, loop: ControlLoop) -> None:
        # the envelope reports a kind on the cycle it begins and the loop forwards those: count and log each one
        for event in loop.events():
            for kind, detail in zip(event.kinds, event.details or [""] * len(event.kinds), strict=False):
                self.safety_counts[kind] += 1
                if self.run is not None:
                    self.run.safety(self._stamp(event.t_s), kind, detail, level=2 if "halt" in kind else 1)
            self.status.safety_last = ", ".join(event.kinds)

    def log_frame(self, frame: DepthFrame, result: FrameResult, stage_ms: dict[str, float]) -> None:
        """Count the frame's stage times (ms) and write its outputs into the run (as a replay does)."""
        for k, v in stage_ms.items():
            self.samples.setdefault(k, []).append(v)
        if self.run is None:
            return
        self.run.frame(frame.stamp_s, result.detection, result.goal, stage_ms,
                       arm_delay_s=self.arm_delay_s if math.isfinite(self.arm_delay_s) else None, depth=frame)

    # ------------------------------------------------------------------ status
    def push_status(self, loop: ControlLoop, slot: LatestFrame, t0: float, period_s: float) -> None:
        st = self.status
        now = time.monotonic()
        st.elapsed_s = now - t0
        st.frames, st.targets = self.summary.frames, self.summary.targets
        st.dropped_frames = slot.overwritten + (self.pacer.dropped if self.pacer is not None else 0)
        if len(self.frame_times) >= 2:
            span = self.frame_times[-1] - self.frame_times[0]
            st.camera_fps_hz = (len(self.frame_times) - 1) / span if span > 0 else 0.0
        st.control_hz = 1.0 / period_s
        if self.periods:
            recent = np.concatenate(self.periods[-8:])[-2000:]
            if recent.size:
                st.period_median_ms = float(np.median(recent) * 1e3)
                st.period_p99_ms = float(np.percentile(recent, 99) * 1e3)
            st.late_cycles = self.late_cycles
        st.target_age_s = now - self.last_target_host_s if self.last_target_host_s else None
        if self.status_cb is not None:
            self.status_cb(st)

    # ------------------------------------------------------------------ the session
    def keep_frame(self, frame: DepthFrame) -> None:
        """Write a camera frame into the run (capture thread; the recorder is thread-safe)."""
        if self.run is not None:
            cam = self.profile.camera
            self.run.depth(frame, cam.depth_topic_name, cam.info_topic_name)

    def run_session(self) -> LiveSummary:
        """The session at ``run.engine_nice``: the threads it starts (capture, the recorder's writer) inherit it."""
        previous_nice, self.summary.engine_priority = set_thread_nice(self.profile.run.engine_nice)
        log.info("session threads: %s", self.summary.engine_priority)
        try:
            return self._run_session()
        finally:
            restore_thread_nice(previous_nice)

    def _run_session(self) -> LiveSummary:
        from follow.cameras import open_camera
        from follow.formats.preflight import check_writable

        profile = self.profile
        if self.output is not None:
            check_writable(self.output, self.force)
        camera = open_camera(profile.camera)
        device: SyntheticDevice | None = None
        stop_capture = threading.Event()
        slot = LatestFrame()
        capture: threading.Thread | None = None
        loop: ControlLoop | None = None
        result: LoopResult | None = None
        wall0 = time.perf_counter()
        stop_request_t: float | None = None
        error: BaseException | None = None
        with _Interrupt() as interrupt:
            try:
                # the synthetic camera's live frames come from a render process of its own, as a device's would; it
                # starts now, so that it is warm when the loop is
                if profile.camera.type == "synthetic":
                    device = SyntheticDevice(profile.camera)
                frames = iter(camera.frames())
                first = next(frames, None)
                if first is None:
                    raise DeviceError(f"the {profile.camera.type} camera produced no frames",
                                      "check the camera (or the recording / scenario)")
                # compile perception and kinematics before the robot is driven (no JIT time in a latency figure)
                q_start = np.deg2rad(np.asarray(profile.robot.q_start_deg, dtype=np.float64))
                EngineCore(profile, camera.info, q_start, first.stamp_s).warm_up(first)
                if self.output is not None:
                    from follow.formats.runlog import RunLog

                    warm_serialization()
                    self.run = RunLog(self.output, profile, force=self.force,
                                      camera_frame=camera.info.frame_id,
                                      source=f"live {camera_description(profile.camera)} → {self.summary.robot}",
                                      depth_format=profile.camera.depth_format if self.record_depth else None)
                    if self.record_depth:
                        self.keep_frame(first)
                if device is not None:  # warm before the robot is driven: no start-up in the session's time
                    device.wait_ready()
                spec = loop_spec(profile, self.move_to_start)
                loop = ControlLoop(spec, mode="process" if self.loop_mode == "process" else "thread")
                ready = loop.start()
                period_s = float(ready.control_period_s)
                self.nominal_period_s = period_s
                q0 = np.asarray(ready.q_rad, dtype=np.float64)
                self.start_q_rad = q0
                self.summary.control_hz = 1.0 / period_s
                live_profile = profile.replace(robot=dataclasses.replace(profile.robot, control_period_s=period_s))
                core = EngineCore(live_profile, camera.info, q0, first.stamp_s)
                self.log_rows(loop.drain())
                admission: RealtimePacer | None = None
                if device is not None:  # rendered at the time it is due, as a device would
                    self.pacer = device
                    frames = device.frames(first.index + 1, stop_capture)
                elif profile.camera.type in ("mcap", "bag"):  # recordings play at their own clock
                    from follow.sessions.record import RealtimePacer

                    self.pacer = admission = RealtimePacer(1.0 / profile.camera.fps_hz)
                keep = self.keep_frame if self.run is not None and self.record_depth else None
                capture = threading.Thread(target=capture_frames, args=(frames, slot, stop_capture, admission, keep),
                                           name="follow-capture", daemon=True)
                capture.start()
                t0 = time.monotonic()
                self.cpu_start = (time.process_time(), t0)
                self.last_target_host_s = 0.0
                target_clock_s = t0
                deadline = t0 + self.duration_s if self.duration_s is not None else None
                loss_s = profile.run.target_loss_stop_s
                next_status = t0
                stream_end: float | None = None
                while True:
                    now = time.monotonic()
                    if interrupt.hit:
                        self.summary.stopped_by, self.summary.interrupted = "interrupted (Ctrl-C)", True
                        break
                    if deadline is not None and now >= deadline:
                        self.summary.stopped_by = f"duration {self.duration_s:g} s reached"
                        break
                    result = loop.poll()
                    if result is not None:
                        break
                    if stream_end is not None and now >= stream_end:
                        break
                    if loss_s is not None and stream_end is None and now - target_clock_s > loss_s:
                        self.summary.stopped_by = f"target lost for {loss_s:g} s"
                        break
                    got = slot.take(0.01) if stream_end is None else None
                    if got is None and slot.ended and stream_end is None:
                        if slot.error is not None:
                            raise slot.error
                        self.summary.stopped_by = "end of stream"
                        stream_end = now + self.tail_s
                    if got is None and stream_end is not None:
                        time.sleep(0.01)
                    if got is not None:
                        self._on_frame(core, loop, got.frame, got.t_host_s)
                        if self.last_target_host_s:
                            target_clock_s = max(target_clock_s, self.last_target_host_s)
                    self.log_rows(loop.drain())
                    self.log_events(loop)
                    if now >= next_status:
                        self.push_status(loop, slot, t0, period_s)
                        next_status = now + self.status_interval_s
            except BaseException as exc:
                error = _with_summary(exc, self.summary)
                if isinstance(exc, KeyboardInterrupt):
                    self.summary.stopped_by, self.summary.interrupted = "interrupted (Ctrl-C)", True
                elif isinstance(exc, FollowError):
                    self.summary.stopped_by = f"error: {exc.one_line()}"
                else:
                    self.summary.stopped_by = f"internal error: {type(exc).__name__}: {exc}"
                raise
            finally:
                stop_request_t = time.monotonic()
                stop_capture.set()  # an Event: the robot's stop below is not delayed
                if loop is not None:
                    result = _stop_loop(loop)
                camera.close()
                if device is not None:
                    device.close()
                if loop is not None:
                    self.log_rows(loop.drain())
                    self.log_events(loop)
                if capture is not None:
                    capture.join(2.0)
                with contextlib.suppress(Exception):
                    self.camera_dropped = int(camera.dropped_frames)
                self._finish(result, slot, stop_request_t, wall0, error)
        assert result is not None
        if result.error is not None:
            raise _with_summary(result.error, self.summary)
        return self.summary

    def _on_frame(self, core: EngineCore, loop: ControlLoop, frame: DepthFrame, t_capture_s: float) -> None:
        if self.offset_s is None:
            self.offset_s, self.first_capture_s = frame.stamp_s - t_capture_s, t_capture_s
            if self.run is not None:  # the start state, at the first frame's stamp (as a replay writes it)
                row = self.pre_row
                q = self.start_q_rad if row is None else row[COL["q_actual_rad_0"]:][:6]
                T = core.T_start if row is None else row_pose(row)
                self.run.cycle(frame.stamp_s, T, q, np.zeros(6), q)
                self.prev_row = row
        result = core.on_frame(frame, self.arm_delay_s if math.isfinite(self.arm_delay_s) else None)
        goal = result.goal
        point = result.detection.point_m
        has_target = point is not None and bool(np.all(np.isfinite(point)))  # as EngineCore's fresh target
        if has_target and goal.T_base_goal is not None:
            loop.set_goal(goal.T_base_goal, t_capture_s)
        t_out = time.monotonic()
        self.frame_times.append(t_capture_s)
        self.last_capture_s = t_capture_s
        stage_ms = {k: v for k, v in result.stage_ms.items() if k != "plan"}
        stage_ms["latency"] = (t_out - t_capture_s) * 1e3  # capture → goal in the control loop's slot
        self.summary.frames += 1
        st = self.status
        if has_target:
            self.summary.targets += 1
            self.last_target_host_s = t_capture_s
            st.target_m = np.asarray(result.detection.point_m)
        if goal.T_base_goal is not None:
            st.goal_m = np.asarray(goal.T_base_goal[:3, 3])
        st.stage_ms = stage_ms
        self.log_frame(frame, result, stage_ms)

    def _finish(self, result: LoopResult | None, slot: LatestFrame, stop_request_t: float, wall0: float,
                error: BaseException | None) -> None:
        s = self.summary
        s.wall_s = time.perf_counter() - wall0
        if self.cpu_start is not None:
            cpu0, host0 = self.cpu_start
            s.engine_cpu_share = (time.process_time() - cpu0) / max(1e-9, time.monotonic() - host0)
        if isinstance(self.pacer, SyntheticDevice):
            s.camera_cpu_share = self.pacer.cpu_share
        s.dropped_frames = (slot.overwritten + (self.pacer.dropped if self.pacer is not None else 0)
                            + self.camera_dropped)
        s.stage_stats = stage_statistics(self.samples)
        s.safety_events = dict(self.safety_counts)
        if math.isfinite(self.arm_delay_s):
            s.arm_delay_ms = self.arm_delay_s * 1e3
            s.arm_delay_status = ("fixed by robot.arm_delay_s" if self.profile.robot.arm_delay_s is not None
                                  else "identified" if self.arm_delay_identified
                                  else f"not identified: nominal {s.arm_delay_ms:.0f} ms used")
        if result is not None:
            s.cycles, s.missed_cycles = result.cycles, result.missed_cycles
            s.loop_cpu_share = result.cpu_share
            if result.error is not None:
                s.error = result.error.one_line()
                s.stopped_by = f"robot: {result.error.one_line()}"
            elif result.reason == "halted":
                s.stopped_by = "the safety envelope halted the arm"
            if result.stop_sent_t_s is not None:
                since = result.fault_t_s if result.fault_t_s is not None else stop_request_t
                s.stop_latency_ms = max(0.0, (result.stop_sent_t_s - since) * 1e3)
        if error is not None and not s.error:
            s.error = error.one_line() if isinstance(error, FollowError) else f"{type(error).__name__}: {error}"
        if self.periods and s.control_hz > 0:
            periods = np.concatenate(self.periods)
            if periods.size:
                nominal = 1.0 / s.control_hz
                s.period_median_ms = float(np.median(periods) * 1e3)
                s.period_p99_ms = float(np.percentile(periods, 99) * 1e3)
                s.period_max_ms = float(periods.max() * 1e3)
                s.jitter_p99_ms = float(np.percentile(np.abs(periods - nominal), 99) * 1e3)
                s.late_cycles = int(np.sum(periods > LATE_FACTOR * nominal))
        if s.frames > 1 and self.last_capture_s > self.first_capture_s:
            s.camera_fps_hz = (s.frames - 1) / (self.last_capture_s - self.first_capture_s)
        if self.first_row_t_s is not None:
            s.duration_s = self.last_row_t_s - self.first_row_t_s
        if self.run is not None:
            with contextlib.suppress(FollowError):
                self.run.close({k: str(v) for k, v in s.to_dict().items()})


def _with_summary(error: BaseException, summary: LiveSummary) -> BaseException:
    """``error`` carrying the session's summary as ``error.live_summary`` (filled in when the session ended)."""
    setattr(error, "live_summary", summary)  # noqa: B010 - an attribute the class does not declare
    return error


def summary_of(error: BaseException) -> LiveSummary | None:
    """The summary of the live session that ``error`` ended, or None."""
    found = getattr(error, "live_summary", None)
    return found if isinstance(found, LiveSummary) else None


def _stop_loop(loop: ControlLoop) -> LoopResult:
    """``loop.stop()`` that never raises (it runs in ``finally``): a failure becomes the result's error."""
    try:
        result = loop.stop()
    except Exception as exc:  # a loop that never started cannot be joined
        log.debug("stopping the control loop failed", exc_info=True)
        return LoopResult("error", DeviceError(f"the control loop could not be stopped cleanly ({exc})",
                                               "check the robot: it may still hold its last target"))
    # a loop process that died (a crash in native code) never reports: say so, with its signal
    exitcode = loop.exitcode
    if result.error is not None and result.cycles == 0 and exitcode is not None and exitcode < 0:
        import signal as signals

        try:
            name = signals.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        result.error = DeviceError(f"the control loop process died ({name}) without reporting",
                                   "the robot's watchdog stops its program within 1/robot.rtde_watchdog_hz s; "
                                   "check the robot, then rerun with --debug and report it")
    return result


def run_live(profile: Profile, output: str | Path | None = None, *, force: bool = False,
             duration_s: float | None = None, tail_s: float = 0.0,
             status: Callable[[LiveStatus], None] | None = None, status_interval_s: float = 0.25,
             loop_mode: str = "process", move_to_start: bool = False, record_depth: bool = True) -> LiveSummary:
    """Follow the profile's camera with the profile's robot in real time; write the run to ``output`` (optional).

    Args:
        profile: the resolved profile (``camera.type`` and ``robot.type`` / ``robot.host`` select the devices).
        output: the run MCAP (the topics of ``follow replay``, stamped in the camera's clock); None: no run file.
        force: overwrite ``output``.
        duration_s: end the session after this long (s); None: until the stream ends, Ctrl-C, target loss or a fault.
        tail_s: after the stream ends, keep the loop running this long (s) before the stop (the arm settles).
        status: called with a :class:`LiveStatus` every ``status_interval_s`` (s) from the engine thread.
        loop_mode: ``process`` (default: the loop has its own interpreter) or ``thread``.
        move_to_start: first move the arm to ``robot.q_start_deg`` (a slow moveJ, after checking those joints
            against the envelope), so a session starts where its profile says; otherwise it starts where the arm is.
        record_depth: the run file also keeps every camera frame the engine was given (``camera.depth_format``, on
            ``camera.depth_topic_name``), so ``follow replay`` can rerun the session offline through any profile.

    Returns:
        The :class:`LiveSummary`; ``interrupted`` is set when Ctrl-C ended it.

    Raises:
        FollowError: a robot fault or safety stop (its own class: SafetyError, DeviceError), a camera failure, an
            unwritable output — always after the robot was stopped and the run file finished; the session's
            summary is attached (:func:`summary_of`).
    """
    if profile.robot.type not in ("sim", "rtde"):
        raise ConfigError(f"robot.type {profile.robot.type!r} cannot run live", "use sim or rtde")
    if duration_s is not None and not duration_s > 0:
        raise ConfigError(f"--duration {duration_s!r} must be positive", "give the session length in seconds")
    session = _Session(profile, Path(output) if output is not None else None, force=force, duration_s=duration_s,
                       tail_s=tail_s, status=status, status_interval_s=status_interval_s, loop_mode=loop_mode,
                       move_to_start=move_to_start, record_depth=record_depth)
    import sys

    # the engine thread must get the GIL from the capture thread quickly: a frame's goal, or a stop request,
    # would otherwise wait up to the default 5 ms switch interval
    previous = sys.getswitchinterval()
    sys.setswitchinterval(min(previous, DEFAULT_SWITCH_INTERVAL_S))
    try:
        return session.run_session()
    finally:
        sys.setswitchinterval(previous)


def replay_live(profile: Profile, recording: str | Path, output: str | Path, *, force: bool = False,
                depth_topic: str | None = None, status: Callable[[LiveStatus], None] | None = None,
                move_to_start: bool = False) -> LiveSummary:
    """``follow replay --robot rtde://HOST``: play ``recording`` as a live camera (paced by its stamps) into the
    live loop on the profile's robot; the arm settles 0.5 s after the last frame, then stops. ``move_to_start``:
    first move to ``robot.q_start_deg`` (where the offline replay starts the simulated arm)."""
    if not Path(recording).exists():
        raise ConfigError(f"{recording} does not exist", "give an existing MCAP recording or bag")
    camera = dataclasses.replace(profile.camera, type=recorded_type(str(recording)), path=str(recording),
                                 depth_topic=depth_topic, realtime=True)
    return run_live(profile.replace(camera=camera), output, force=force, tail_s=0.5, status=status,
                    move_to_start=move_to_start)
