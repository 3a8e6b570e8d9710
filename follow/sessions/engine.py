"""The engine: camera → perception → mapping → planner → safety → robot, with timing and logging.

`EngineCore` is the step logic shared by every command: ``on_frame`` turns a depth frame into a goal,
``on_cycle`` turns the robot state into one safe command. `replay` drives it deterministically from a recording on
the simulated robot (simulated time follows the recording's clock, so results do not depend on machine speed);
the live loop (`follow follow`) drives the same core from threads.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from follow.errors import FollowError, SafetyError
from follow.formats.runlog import RunLog
from follow.frames import CameraInfo, DepthFrame, FloatArray
from follow.kinematics import URModel, model_by_name
from follow.mapping import GoalUpdate, TargetMapper
from follow.perception import Detection, make_pipeline
from follow.planning import make_planner
from follow.profile import Profile
from follow.robots.base import RobotState
from follow.safety import SafetyDecision, SafetyEnvelope
from follow.sessions.threads import thread_map
from follow.smoothing import Smoother, make_smoother

log = logging.getLogger(__name__)

Timer = Callable[[], float]
Progress = Callable[[int, int], None]


@dataclass
class FrameResult:
    """What one frame produced: the detection, the goal update and the compute time per stage (ms)."""

    stamp_s: float
    detection: Detection
    goal: GoalUpdate
    stage_ms: dict[str, float]


@dataclass
class CycleResult:
    """What one control cycle produced: the safe command and the envelope's decision."""

    t_s: float
    q_command_rad: FloatArray
    decision: SafetyDecision
    compute_ms: float


def _make_smoother(profile: Profile, latency_s: float) -> Smoother | None:
    if profile.mapping.smoothing.type == "none":
        return None
    return make_smoother(profile.mapping.smoothing, latency_s)


class EngineCore:
    """The per-frame and per-cycle logic every command shares.

    Args:
        profile: the resolved profile.
        info: the camera's intrinsics.
        q_start_rad: the robot's joints when the session starts (6,), rad.
        timer: a monotonic clock in seconds for the timings (``time.perf_counter``).
        latency_s: the measured frame-to-command latency the Kalman smoother predicts over (0 in simulated replay,
            where compute takes no simulated time).
    """

    def __init__(self, profile: Profile, info: CameraInfo, q_start_rad: FloatArray, t_start_s: float,
                 timer: Timer = time.perf_counter, latency_s: float = 0.0) -> None:
        self.profile = profile
        self.model: URModel = model_by_name(profile.robot.model)
        self.timer = timer
        self.pipeline = make_pipeline(profile.perception, info, timer,
                                      parallel=thread_map(profile.perception.sor.threads))
        q0 = np.asarray(q_start_rad, dtype=np.float64)
        self.T_start = self.model.fk(q0)
        self.mapper = TargetMapper(profile.mapping, profile.safety, self.T_start, _make_smoother(profile, latency_s))
        self.planner = make_planner(profile.planner, self.model, profile.robot, profile.safety)
        self.envelope = SafetyEnvelope(profile.safety, profile.robot, self.model)
        self.planner.reset(q0, t_start_s)
        self.envelope.reset(q0, t_start_s)
        self.last_target_t_s: float | None = None
        self.arm_delay_s = self.envelope.arm_delay_s  # the delay the last frame was predicted over, s

    def warm_up(self, frame: DepthFrame) -> None:
        """Run the compiled kernels once (perception on ``frame``, IK at the start pose) so no JIT time lands in
        a latency figure; leaves the session state untouched."""
        from follow.kinematics import warm_up

        self.pipeline.process(frame)
        self.pipeline.reset()  # the tip tracker forgets the warm-up frame: the session starts from nothing
        warm_up()
        self.model.ik(self.T_start)

    def on_frame(self, frame: DepthFrame, arm_delay_s: float | None = None) -> FrameResult:
        """Perceive, map and hand the goal to the planner; times every stage (ms).

        ``arm_delay_s``: the arm's command → motion delay the target is predicted over (s); None: this core's own
        envelope's (identified from the cycles it filtered — a replay; a live session passes the loop's)."""
        t0 = self.timer()
        detection = self.pipeline.process(frame)
        t1 = self.timer()
        self.arm_delay_s = self.envelope.arm_delay_s if arm_delay_s is None else float(arm_delay_s)
        self.mapper.set_arm_delay_s(self.arm_delay_s)
        target = detection.point_m
        goal = self.mapper.update(target, frame.stamp_s)
        if target is not None and bool(np.all(np.isfinite(target))):
            self.last_target_t_s = frame.stamp_s
        t2 = self.timer()
        if goal.published and goal.T_base_goal is not None:
            self.planner.set_goal(goal.T_base_goal, frame.stamp_s)
        t3 = self.timer()
        stage_ms = dict(detection.stage_ms)
        stage_ms.update({"perception": (t1 - t0) * 1e3, "mapping": (t2 - t1) * 1e3, "plan": (t3 - t2) * 1e3})
        return FrameResult(frame.stamp_s, detection, goal, stage_ms)

    def on_cycle(self, state: RobotState) -> CycleResult:
        """One control cycle: planner setpoint → safety envelope → the command to send."""
        t0 = self.timer()
        q_set = self.planner.update(state.q_rad, state.t_s)
        decision = self.envelope.filter(q_set, state.t_s, self.last_target_t_s, state.q_rad, state.qd_rad_s)
        return CycleResult(state.t_s, decision.q_command_rad, decision, (self.timer() - t0) * 1e3)


@dataclass
class StageStats:
    """Mean and p99 of a per-frame time (ms)."""

    mean_ms: float
    p99_ms: float
    max_ms: float


@dataclass
class SessionSummary:
    """What a replay or live session did."""

    output: Path
    frames: int = 0
    targets: int = 0
    cycles: int = 0
    duration_s: float = 0.0
    wall_s: float = 0.0
    dropped_frames: int = 0
    stage_stats: dict[str, StageStats] = field(default_factory=dict)
    safety_events: dict[str, int] = field(default_factory=dict)
    stopped_by: str = "end of recording"
    arm_delay_ms: float | None = None
    arm_delay_status: str = ""

    def to_dict(self) -> dict[str, object]:
        """Plain data for ``--json`` and the run's metadata."""
        return {
            "output": str(self.output), "frames": self.frames, "targets": self.targets, "cycles": self.cycles,
            "duration_s": self.duration_s, "wall_s": self.wall_s, "dropped_frames": self.dropped_frames,
            "stage_ms": {k: {"mean": v.mean_ms, "p99": v.p99_ms, "max": v.max_ms} for k, v in self.stage_stats.items()},
            "safety_events": self.safety_events, "stopped_by": self.stopped_by,
            "arm_delay_ms": self.arm_delay_ms, "arm_delay_status": self.arm_delay_status,
        }


def stage_statistics(samples: dict[str, list[float]]) -> dict[str, StageStats]:
    """Mean / p99 / max per stage from per-frame samples (ms)."""
    out = {}
    for name, values in samples.items():
        if values:
            v = np.asarray(values)
            out[name] = StageStats(float(v.mean()), float(np.percentile(v, 99)), float(v.max()))
    return out


class SafetyLog:
    """Logs envelope events to the run without flooding it: one message when an event kind starts or stops."""

    def __init__(self, run: RunLog) -> None:
        self.run = run
        self.active: set[str] = set()
        self.counts: Counter[str] = Counter()

    def record(self, t_s: float, decision: SafetyDecision) -> None:
        """Note this cycle's events: every active kind is counted each cycle; a kind is written when it starts
        (with the envelope's detail) and when it ends (``<kind>_cleared``)."""
        for kind in decision.active:
            self.counts[kind] += 1
        for event in decision.events:
            self.run.safety(t_s, event.kind, event.detail, level=2 if decision.halted else 1)
        for ended in self.active - decision.active:
            self.run.safety(t_s, f"{ended}_cleared", "", level=0)
        self.active = set(decision.active)


def describe_arm_delay(envelope: SafetyEnvelope) -> tuple[float, str]:
    """(the command → motion delay in use at the end, ms; how it was obtained: "fixed by robot.arm_delay_s",
    "identified (correlation 0.98)" or "not identified (<why>): nominal 35 ms used")."""
    delay_ms = envelope.arm_delay_s * 1e3
    if envelope.robot.arm_delay_s is not None:
        return delay_ms, "fixed by robot.arm_delay_s"
    est = envelope.delay_estimator
    if envelope.identified_delay_s is not None:
        return delay_ms, f"identified (correlation {est.correlation:.2f})"
    return delay_ms, f"not identified ({est.status}): nominal {delay_ms:.0f} ms used"


def _pace(rate: float, wall_start: float, sim_elapsed_s: float) -> None:
    if rate > 0:
        delay = wall_start + sim_elapsed_s / rate - time.perf_counter()
        if delay > 0:
            time.sleep(delay)


def replay(profile: Profile, recording: str | Path, output: str | Path, *, force: bool = False,
           depth_topic: str | None = None, progress: Progress | None = None, tail_s: float = 0.5) -> SessionSummary:
    """Send every frame of ``recording`` through the engine onto the simulated robot; write the run to ``output``.

    ``recording``: a ROS 2 MCAP, or a ROS 1 / ROS 2 bag (played as ``follow import`` would convert it).

    Simulated time follows the recording's clock (``profile.run.rate`` 0: as fast as possible; 1.0: real time).
    After the last frame the control loop runs ``tail_s`` more seconds (the envelope's stale-target halt stops it).
    """
    from follow.cameras import recorded_type
    from follow.cameras.bag import BagCamera
    from follow.cameras.mcap import McapCamera
    from follow.robots.sim import SimRobot

    if profile.robot.type != "sim":
        raise FollowError(f"replay on robot.type {profile.robot.type!r} needs the live loop",
                          "use `follow replay --robot rtde://HOST`, which runs the real-time loop")
    camera: McapCamera | BagCamera = (BagCamera(recording, depth_topic) if recorded_type(str(recording)) == "bag"
                                      else McapCamera(str(recording), depth_topic))
    total = camera.frame_count
    robot = SimRobot(profile.robot)
    run = RunLog(output, profile, force=force, camera_frame=camera.info.frame_id, source=str(recording))
    summary = SessionSummary(output=Path(output))
    samples: dict[str, list[float]] = {}
    safety_log = SafetyLog(run)
    wall_start = time.perf_counter()
    core: EngineCore | None = None
    t_first = 0.0
    max_frames = profile.run.max_frames
    try:
        def cycle_once() -> CycleResult:
            assert core is not None
            result = core.on_cycle(robot.state())
            sent = robot.command(result.q_command_rad)
            state = robot.wait_cycle()
            safety_log.record(result.t_s, result.decision)
            run.cycle(state.t_s, state.T_base_tool, state.q_rad, state.qd_rad_s, sent)
            summary.cycles += 1
            return result

        for frame in camera.frames():
            if max_frames is not None and summary.frames >= max_frames:
                break
            if core is None:
                t_first = frame.stamp_s
                robot.reset(np.deg2rad(np.asarray(profile.robot.q_start_deg)), t_first)
                core = EngineCore(profile, camera.info, robot.state().q_rad, t_first)
                core.warm_up(frame)
                start = robot.state()
                run.cycle(start.t_s, start.T_base_tool, start.q_rad, start.qd_rad_s, start.q_rad)
            while robot.state().t_s + robot.control_period_s <= frame.stamp_s + 1e-9:
                cycle_once()
            _pace(profile.run.rate, wall_start, frame.stamp_s - t_first)
            result = core.on_frame(frame)
            first = cycle_once()
            stage_ms = dict(result.stage_ms)
            stage_ms["control"] = first.compute_ms
            stage_ms["total"] = stage_ms["perception"] + stage_ms["mapping"] + stage_ms["plan"] + first.compute_ms
            for k, v in stage_ms.items():
                samples.setdefault(k, []).append(v)
            summary.frames += 1
            if result.detection.point_m is not None:
                summary.targets += 1
            run.frame(frame.stamp_s, result.detection, result.goal, stage_ms, arm_delay_s=core.arm_delay_s, depth=frame)
            if progress is not None:
                progress(summary.frames, total)
        if core is None:
            raise FollowError(f"{recording} holds no readable depth frames", "check the recording with `follow view`")
        t_end = robot.state().t_s + tail_s
        while robot.state().t_s < t_end:
            cycle_once()
        summary.duration_s = robot.state().t_s - t_first
    except KeyboardInterrupt:
        summary.stopped_by = "interrupted (Ctrl-C)"
        raise
    except SafetyError as exc:
        summary.stopped_by = f"safety stop: {exc.one_line()}"
        raise
    finally:
        robot.stop()
        robot.close()
        summary.wall_s = time.perf_counter() - wall_start
        summary.dropped_frames = camera.dropped_frames
        summary.stage_stats = stage_statistics(samples)
        summary.safety_events = dict(safety_log.counts)
        if core is not None:
            summary.arm_delay_ms, summary.arm_delay_status = describe_arm_delay(core.envelope)
        run.close({k: str(v) for k, v in summary.to_dict().items()})
        camera.close()
    return summary
