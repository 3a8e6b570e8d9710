"""The core safety property, attacked: any frame, any target sequence, any valid profile → every command the engine
sends stays inside the safety envelope, and the arm comes to rest when targets stop.

The engine step (:class:`follow.sessions.engine.EngineCore`: ``on_frame`` then ``on_cycle``) drives a :class:`SimRobot` the
way ``replay`` does; every command actually sent is checked by :mod:`tests.reliability.envelope_check`, which is
written from the profile alone. Profiles are drawn inside their validated ranges (and built by the strict loader,
so an out-of-range draw would fail loudly). ``FOLLOW_FUZZ_EXAMPLES=N`` runs N examples per test.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import event, given
from hypothesis import strategies as st
from hypothesis.control import currently_in_test_context

from follow.cameras.synthetic import render_frame
from follow.frames import CameraInfo, DepthFrame
from follow.kinematics import model_by_name
from follow.perception import Detection
from follow.profile import CameraConfig, Profile, profile_from_dict
from follow.robots.sim import SimRobot
from follow.safety import SafetyEnvelope
from follow.sessions.engine import EngineCore
from tests.reliability.envelope_check import Promises, first_moving_after, measured_violations, violations
from tests.reliability.fuzz import fuzz_settings

INFO = CameraInfo.kinect2_sd()
H, W = INFO.height, INFO.width
PLANNERS = ("direct", "cartesian", "timeparam", "servo")


# ---------------------------------------------------------------- profiles inside their validated ranges
def _frac(lo: float = 0.05) -> st.SearchStrategy[float]:
    return st.floats(lo, 1.0)


@st.composite
def profiles(draw: st.DrawFn, perception: bool = True) -> Profile:
    """A profile with every engine-relevant number drawn within its validated range.

    The workspace box is drawn around the start TCP (a box that excludes it is a refused start, tested apart);
    the acceleration limit is drawn relative to the speed limit so that a stop takes at most a few seconds.
    """
    model_name = draw(st.sampled_from(["UR5", "UR5", "UR3", "UR10", "UR5e", "UR10e"]))
    model = model_by_name(model_name)
    q_start = np.array([30.0, -90.0, 90.0, -90.0, -90.0, 0.0]) + np.array(
        draw(st.lists(st.floats(-40.0, 40.0), min_size=6, max_size=6)))
    speed = draw(st.floats(0.2, 2 * math.pi))
    accel = min(100.0, speed * draw(st.floats(1.0, 60.0)))
    period = draw(st.sampled_from([0.002, 0.008]) | st.floats(0.001, 0.05))
    robot: dict[str, Any] = {"model": model_name, "control_period_s": period, "q_start_deg": q_start.tolist(),
                             "max_joint_speed_rad_s": speed, "max_joint_accel_rad_s2": accel}
    if draw(st.booleans()):  # narrowed joint limits around the start
        lo = q_start - np.array(draw(st.lists(st.floats(5.0, 360.0), min_size=6, max_size=6)))
        hi = q_start + np.array(draw(st.lists(st.floats(5.0, 360.0), min_size=6, max_size=6)))
        robot["q_min_deg"] = lo.tolist()
        robot["q_max_deg"] = hi.tolist()
    tcp0 = model.fk(np.radians(q_start))[:3, 3]
    below = np.array(draw(st.lists(st.floats(0.03, 1.5), min_size=3, max_size=3)))
    above = np.array(draw(st.lists(st.floats(0.03, 1.5), min_size=3, max_size=3)))
    slow = draw(st.floats(2.0, 60.0))
    safety = {
        "workspace_min_m": (tcp0 - below).tolist(), "workspace_max_m": (tcp0 + above).tolist(),
        "max_tcp_speed_m_s": draw(st.floats(0.01, 1.0)),
        "joint_limit_margin_rad": draw(st.floats(0.0, 0.3)),
        "joint_velocity_fraction": draw(_frac(0.3)), "joint_accel_fraction": draw(_frac(0.3)),
        "singularity_slow_from": slow, "singularity_halt_at": slow + draw(st.floats(0.5, 60.0)),
        "stale_target_s": draw(st.floats(0.005, 0.3)),
        "workspace_margin_m": draw(st.floats(0.0, 0.05)),
    }
    smoothing: dict[str, Any] = {"type": draw(st.sampled_from(["none", "one_euro", "kalman", "adaptive"])),
                                 "min_cutoff_hz": draw(st.floats(0.1, 60.0)), "beta": draw(st.floats(0.0, 100.0)),
                                 "process_accel_m_s2": draw(st.floats(0.01, 1000.0)),
                                 "measurement_noise_m": draw(st.floats(1e-4, 1.0)),
                                 "predict_s": draw(st.floats(0.0, 1.0))}
    mapping: dict[str, Any] = {"deadband_m": draw(st.sampled_from([0.0, 0.01]) | st.floats(0.0, 0.5)),
                               "scale": draw(st.sampled_from([1.0]) | st.floats(0.01, 10.0)), "smoothing": smoothing}
    planner = {"type": draw(st.sampled_from(PLANNERS)), "eef_step_m": draw(st.floats(0.002, 0.1)),
               "jump_threshold": draw(st.floats(0.0, 10.0)),
               "velocity_scaling": draw(_frac()), "acceleration_scaling": draw(_frac()),
               "max_jerk_rad_s3": draw(st.floats(10.0, 100000.0)),
               "waypoint_tolerance_rad": draw(st.floats(1e-4, 1.0)), "accel_margin": draw(_frac(0.1)),
               "goal_extrapolation_s": draw(st.floats(0.0, 1.0))}
    data: dict[str, Any] = {"robot": robot, "safety": safety, "mapping": mapping, "planner": planner}
    if perception:
        data["perception"] = draw(st.sampled_from([
            {"backend": "fast", "nearest": {"method": "robust", "min_support": 5, "min_support_fraction": 0.1,
                                            "refine_radius_m": 0.016}},
            {"backend": "fast", "nearest": {"method": "raw"}},
            {"backend": "fast", "crop": {"enabled": False}, "nearest": {"method": "raw"}},
        ]))
    return profile_from_dict(data)


# ---------------------------------------------------------------- frames
@cache
def _synthetic(scenario: str, t_s: float) -> DepthFrame:
    return render_frame(CameraConfig(scenario=scenario), t_s)  # type: ignore[arg-type]


def _depth(kind: str, seed: int) -> tuple[np.ndarray, float]:
    rng = np.random.default_rng(seed)
    if kind == "nan":
        return np.full((H, W), np.nan, np.float32), 1.0
    if kind == "zeros":
        return np.zeros((H, W), np.uint16), 0.001
    if kind == "saturated":
        return np.full((H, W), 65535, np.uint16), 0.001
    if kind == "noise":
        return rng.integers(0, 65536, (H, W)).astype(np.uint16), 0.001
    if kind == "float_inf":
        d = rng.uniform(0.0, 3.0, (H, W)).astype(np.float32)
        d[rng.random((H, W)) < 0.3] = np.inf
        d[rng.random((H, W)) < 0.3] = -np.inf
        d[rng.random((H, W)) < 0.2] = np.nan
        return d, 1.0
    if kind == "empty":
        return np.zeros((0, 0), np.uint16), 0.001
    if kind == "wrong_size":
        return rng.integers(500, 2000, (H // 2, W + 1)).astype(np.uint16), 0.001
    if kind == "three_channels":
        return rng.integers(500, 2000, (H, W, 3)).astype(np.uint16), 0.001
    if kind == "bad_unit":
        return rng.integers(500, 2000, (H, W)).astype(np.uint16), float(rng.choice([0.0, -0.001, np.nan, np.inf]))
    if kind == "float64":
        return rng.uniform(0.4, 2.0, (H, W)), 1.0
    raise AssertionError(kind)


FRAME_KINDS = ("nan", "zeros", "saturated", "noise", "float_inf", "empty", "wrong_size", "three_channels",
               "bad_unit", "float64")
SYNTHETIC = [("thesis-xyz", t) for t in (0.0, 1.0, 2.5, 4.0)] + [("lissajous", t) for t in (0.0, 0.7, 1.9)] + \
            [("steps", t) for t in (0.0, 1.2, 2.4)] + [("still", 0.0)]

frame_specs = st.one_of(
    st.tuples(st.just("synthetic"), st.integers(0, len(SYNTHETIC) - 1)),
    st.tuples(st.sampled_from(FRAME_KINDS), st.integers(0, 2**16)),
)


def make_frame(spec: tuple[str, int], stamp_s: float, index: int) -> DepthFrame:
    """The frame ``spec`` describes, stamped ``stamp_s``."""
    kind, arg = spec
    if kind == "synthetic":
        src = _synthetic(*SYNTHETIC[arg])
        return DepthFrame(stamp_s, src.depth, src.depth_unit_m, INFO, index=index)
    depth, unit = _depth(kind, arg)
    return DepthFrame(stamp_s, depth, unit, INFO, index=index)  # type: ignore[arg-type]


# ---------------------------------------------------------------- target sequences (perception replaced by a script)
class ScriptedTargets:
    """Stands in for perception: each ``process`` returns the next scripted target (camera frame, m; None = none)."""

    def __init__(self) -> None:
        self.next: np.ndarray | None = None

    def process(self, frame: DepthFrame) -> Detection:
        p = self.next
        return Detection(None if p is None else np.asarray(p, dtype=np.float64), 0.0 if p is None else 1.0, None)


_finite = st.floats(-1e3, 1e3, allow_nan=False)
targets = st.one_of(
    st.tuples(st.floats(-0.4, 0.4), st.floats(-0.3, 0.3), st.floats(0.5, 1.8)).map(np.array),  # a hand's range
    st.tuples(_finite, _finite, _finite).map(np.array),  # far outside any reach
    st.sampled_from([np.full(3, np.nan), np.array([np.inf, 0.0, 1.0]), np.array([0.0, -np.inf, np.nan]),
                     np.zeros(3)]),
    st.none(),  # dropout
)
# a step: (target, cycles until the next frame); 0 cycles = a new target every cycle (oscillation at the control rate)
steps = st.tuples(targets, st.sampled_from([0, 0, 1, 2, 4, 17]) | st.integers(0, 60))
# goals fed to the planner directly (what a broken mapping could hand it)
raw_goals = st.sampled_from(["nan", "far", "inf", "flip", "singular"])


def _raw_goal(kind: str, T_start: np.ndarray) -> np.ndarray:
    T = T_start.copy()
    if kind == "nan":
        return np.full((4, 4), np.nan)
    if kind == "far":
        T[:3, 3] = [5.0, -7.0, 9.0]
    elif kind == "inf":
        T[0, 3] = np.inf
    elif kind == "flip":
        T[:3, :3] = -T[:3, :3]  # not a rotation
    else:
        T[:3, 3] = [0.0, 0.0, T[2, 3]]  # on the base axis (shoulder singularity)
    return T


# ---------------------------------------------------------------- the session driver
@dataclass
class Session:
    """What one generated session sent, and when its last fresh target was perceived."""

    promises: Promises
    q_sent: np.ndarray
    t_sent: np.ndarray
    last_target_t_s: float | None
    stale_s: float
    held: set[int]
    held_back: set[int]
    q_measured: np.ndarray


class Driver:
    """``replay``'s order of calls: cycles until the frame's stamp, ``on_frame``, then one cycle right after it."""

    def __init__(self, profile: Profile) -> None:
        self.profile = profile
        self.robot = SimRobot(profile.robot)
        q0 = np.radians(np.asarray(profile.robot.q_start_deg))
        self.robot.reset(q0, 0.0)
        self.core = EngineCore(profile, INFO, q0, 0.0)
        self.q_sent = [q0]
        self.t_sent = [0.0]
        self.last_target_t_s: float | None = None
        self.frames = 0
        self.held: set[int] = set()  # commands at which the envelope held the arm at the workspace box
        self.held_back: set[int] = set()  # commands held back toward the lagging arm (arm_lead_limited)
        self.q_measured = [q0]

    @property
    def t_s(self) -> float:
        return self.robot.state().t_s

    def cycle(self) -> None:
        state = self.robot.state()
        counts = self.core.envelope.counts
        holds, pulls = counts["workspace_hold"], counts["arm_lead_limited"]
        result = self.core.on_cycle(state)
        if counts["workspace_hold"] > holds:
            self.held.add(len(self.q_sent))
        if counts["arm_lead_limited"] > pulls:
            self.held_back.add(len(self.q_sent))
        sent = self.robot.command(result.q_command_rad)
        self.q_measured.append(self.robot.wait_cycle().q_rad)
        self.q_sent.append(sent)
        self.t_sent.append(state.t_s)

    def frame(self, frame: DepthFrame) -> None:
        self.core.on_frame(frame)
        # the engine's own notion of a fresh target (a non-finite detection counts too: see the xfail below)
        self.last_target_t_s = self.core.last_target_t_s
        self.frames += 1
        self.cycle()

    def finish(self, frames_after: bool) -> Session:
        """Targets stop: run (optionally with empty frames still coming) past the stale time and a full stop."""
        p = Promises.of(self.profile)
        start = self.last_target_t_s if self.last_target_t_s is not None else 0.0
        end_s = start + self.profile.safety.stale_target_s + (p.stop_cycles + 4) * p.dt_s
        k = 0
        while self.t_s < end_s:
            if frames_after and k % 17 == 0:
                self.core.on_frame(DepthFrame(self.t_s, np.zeros((H, W), np.uint16), 0.001, INFO))
            self.cycle()
            k += 1
        if currently_in_test_context():  # shown by --hypothesis-show-statistics: what the cases exercised
            for kind, count in self.core.envelope.counts.items():
                if count:
                    event(f"envelope: {kind}")
            event(f"planner: {self.profile.planner.type}")
        return Session(p, np.array(self.q_sent), np.array(self.t_sent), self.last_target_t_s,
                       self.profile.safety.stale_target_s, self.held, self.held_back, np.array(self.q_measured))


def assert_safe(session: Session) -> None:
    """Every command inside the envelope, and at rest within the stale time plus a full stop after the last target.

    Nothing is excused: a hold at the workspace box above the acceleration limit is a violation (the envelope brakes
    before the box faces; see ``test_the_box_is_kept_within_the_acceleration_limit``).
    """
    bad = violations(session.promises, session.q_sent, session.held_back)
    assert not bad, (bad, f"workspace holds at commands {sorted(session.held)}" if session.held else "")
    bad_arm = measured_violations(session.promises, session.q_measured)
    assert not bad_arm, bad_arm
    p = session.promises
    start = session.last_target_t_s if session.last_target_t_s is not None else -math.inf
    deadline = start + session.stale_s + (p.stop_cycles + 1) * p.dt_s
    k = first_moving_after(session.q_sent, session.t_sent, deadline)
    assert k is None, (f"still moving at t={session.t_sent[k]:.4f} s, last target {session.last_target_t_s} s, "
                       f"stale {session.stale_s} s + stop {p.stop_cycles} cycles")


# ---------------------------------------------------------------- the properties
@fuzz_settings(60)
@given(profile=profiles(), seq=st.lists(st.tuples(frame_specs, st.sampled_from([0, 1, 4, 17]) | st.integers(0, 40)),
                                        min_size=1, max_size=10),
       frames_after=st.booleans())
def test_any_frame_keeps_every_command_inside_the_envelope(profile: Profile, seq: list[tuple[tuple[str, int], int]],
                                                           frames_after: bool) -> None:
    drv = Driver(profile)
    for spec, gap in seq:
        for _ in range(gap):
            drv.cycle()
        drv.frame(make_frame(spec, drv.t_s, drv.frames))
    assert_safe(drv.finish(frames_after))


@fuzz_settings(120)
@given(profile=profiles(perception=False), seq=st.lists(steps, min_size=1, max_size=14),
       raw=st.lists(st.tuples(st.integers(0, 13), raw_goals), max_size=3), frames_after=st.booleans())
def test_any_target_sequence_keeps_every_command_inside_the_envelope(
        profile: Profile, seq: list[tuple[np.ndarray | None, int]], raw: list[tuple[int, str]],
        frames_after: bool) -> None:
    drv = Driver(profile)
    script = ScriptedTargets()
    drv.core.pipeline = script  # type: ignore[assignment]
    raw_at = dict(raw)
    blank = DepthFrame(0.0, np.zeros((0, 0), np.uint16), 0.001, INFO)
    for i, (target, gap) in enumerate(seq):
        script.next = target
        blank.stamp_s = drv.t_s
        if i in raw_at:  # a fresh target whose goal is garbage, straight to the planner
            drv.core.planner.set_goal(_raw_goal(raw_at[i], drv.core.T_start), drv.t_s)
        drv.frame(blank)
        for _ in range(gap):
            drv.cycle()
    script.next = None
    assert_safe(drv.finish(frames_after))


# ---------------------------------------------------------------- the cases the properties cannot reach
@pytest.mark.parametrize("planner", PLANNERS)
def test_targets_that_stop_bring_the_arm_to_rest_in_time(planner: str) -> None:
    """A target racing away, then nothing: the arm was moving fast and must be at rest right after the stop time."""
    profile = profile_from_dict({"planner": {"type": planner, "max_jerk_rad_s3": 2000.0},
                                 "perception": {"backend": "fast"}, "mapping": {"deadband_m": 0.0}})
    drv = Driver(profile)
    script = ScriptedTargets()
    drv.core.pipeline = script  # type: ignore[assignment]
    blank = DepthFrame(0.0, np.zeros((0, 0), np.uint16), 0.001, INFO)
    for k in range(30):  # 1 s at 30 Hz, moving 0.3 m/s along camera x
        script.next = np.array([0.01 * k, 0.0, 1.0])
        blank.stamp_s = drv.t_s
        drv.frame(blank)
        for _ in range(16):
            drv.cycle()
    q = np.array(drv.q_sent)
    speed_before = float(np.max(np.abs(q[-1] - q[-2]))) / profile.robot.control_period_s
    assert speed_before > 0.05, "the arm should be moving when the targets stop"
    script.next = None
    session = drv.finish(frames_after=True)
    assert_safe(session)
    assert np.all(session.q_sent[-1] == session.q_sent[-2])


def test_the_checker_catches_commands_that_bypass_the_envelope() -> None:
    """The checker has teeth: the direct planner's own setpoints (a jump to the goal's IK) break the promises."""
    profile = profile_from_dict({"planner": {"type": "direct"}})
    drv = Driver(profile)
    goal = drv.core.T_start.copy()
    goal[:3, 3] += [0.1, 0.05, -0.05]
    drv.core.planner.set_goal(goal, 0.0)
    q = [drv.q_sent[0]] + [drv.core.planner.update(drv.q_sent[0], k * 0.002) for k in range(1, 5)]
    bad = violations(Promises.of(profile), np.array(q))
    assert any("speed" in b for b in bad) and any("acceleration" in b for b in bad), bad
    assert not violations(Promises.of(profile), np.array([drv.q_sent[0]] * 5))


def test_the_box_is_kept_within_the_acceleration_limit() -> None:
    """The shrunk case the property test found: two targets, then nothing; the box's top is 6 cm above the start,
    and without braking before the face the halt (at 2 rad/s, 16 mm below it) coasts into it and is held."""
    profile = profile_from_dict({
        "planner": {"type": "cartesian", "eef_step_m": 0.0625, "jump_threshold": 0.0, "max_jerk_rad_s3": 10.0,
                    "waypoint_tolerance_rad": 1.0, "accel_margin": 1.0},
        "robot": {"q_start_deg": [30.0, -122.0, 90.0, -90.0, -79.0, 0.0], "max_joint_speed_rad_s": 2.0,
                  "max_joint_accel_rad_s2": 8.0},
        "mapping": {"deadband_m": 0.0},
        "safety": {"workspace_min_m": [-1.1372007294423148, -1.223381374490025, -0.36091490875036014],
                   "workspace_max_m": [0.8627992705576852, 0.7766186255099748, 0.7015850912496399],
                   "max_tcp_speed_m_s": 1.0, "joint_limit_margin_rad": 0.0, "joint_velocity_fraction": 1.0,
                   "joint_accel_fraction": 1.0, "singularity_slow_from": 2.0, "singularity_halt_at": 3.0,
                   "stale_target_s": 0.25, "workspace_margin_m": 0.0}})
    drv = Driver(profile)
    script = ScriptedTargets()
    drv.core.pipeline = script  # type: ignore[assignment]
    blank = DepthFrame(0.0, np.zeros((0, 0), np.uint16), 0.001, INFO)
    for target in ([0.0, 0.0, 0.5], [0.0, 0.0, 1.0]):
        script.next = np.array(target)
        blank.stamp_s = drv.t_s
        drv.frame(blank)
    script.next = None
    session = drv.finish(frames_after=False)
    assert violations(session.promises, session.q_sent) == []
    assert drv.core.envelope.counts["workspace_hold"] == 0
    assert drv.core.envelope.counts["workspace_brake"] > 0
    tcp_z = [session.promises.model.fk(q)[2, 3] for q in session.q_sent]
    assert max(tcp_z) > session.promises.box_hi_m[2] - 0.03  # it was heading for the face (from 6 cm below)


def test_a_start_outside_the_workspace_box_is_refused_before_any_command() -> None:
    from follow.errors import SafetyError

    profile = profile_from_dict({"safety": {"workspace_min_m": [-0.8, -0.8, 0.9], "workspace_max_m": [0.8, 0.8, 1.0]}})
    robot = SimRobot(profile.robot)
    with pytest.raises(SafetyError, match="workspace"):
        EngineCore(profile, INFO, robot.state().q_rad, 0.0)
    assert robot.commands_sent == 0


def test_non_finite_detections_do_not_count_as_fresh_targets() -> None:
    profile = profile_from_dict({"planner": {"type": "direct"}, "perception": {"backend": "fast"}})
    drv = Driver(profile)
    script = ScriptedTargets()
    drv.core.pipeline = script  # type: ignore[assignment]
    blank = DepthFrame(0.0, np.zeros((0, 0), np.uint16), 0.001, INFO)
    script.next = np.array([0.0, 0.0, 1.0])
    t_fresh = blank.stamp_s  # the stamp of the last finite detection
    drv.frame(blank)
    script.next = np.array([np.nan, np.nan, np.nan])
    for _ in range(10):
        blank.stamp_s = drv.t_s
        drv.frame(blank)
        for _ in range(16):
            drv.cycle()
    assert drv.t_s - t_fresh > profile.safety.stale_target_s
    assert drv.core.last_target_t_s == pytest.approx(t_fresh, abs=1e-9)


def test_a_one_dimensional_frame_gives_no_target() -> None:
    profile = profile_from_dict({"perception": {"backend": "fast"}})
    drv = Driver(profile)
    result = drv.core.on_frame(DepthFrame(0.0, np.zeros(W, np.uint16), 0.001, INFO))
    assert result.detection.point_m is None


def test_the_run_log_reports_an_event_cleared_only_when_it_ends(tmp_path: Path) -> None:
    from follow.formats.mcap_reader import iter_messages
    from follow.formats.runlog import SAFETY_TOPIC, RunLog
    from follow.sessions.engine import SafetyLog

    profile = profile_from_dict({"planner": {"type": "direct"}})
    envelope = SafetyEnvelope(profile.safety, profile.robot, model_by_name(profile.robot.model))
    q0 = np.radians(np.asarray(profile.robot.q_start_deg))
    envelope.reset(q0, 0.0)
    run = RunLog(tmp_path / "run.mcap", profile, force=False, camera_frame="cam")
    log = SafetyLog(run)
    beyond = q0.copy()
    beyond[5] = 7.0  # past +2π: clamped every cycle
    for k in range(1, 50):
        log.record(k * 0.002, envelope.filter(beyond, k * 0.002, k * 0.002))
    run.close()
    kinds = [msg.name for _, _, _, msg in iter_messages(tmp_path / "run.mcap", {SAFETY_TOPIC})]
    assert envelope.counts["joint_position_clamped"] == 49
    assert "joint_position_clamped_cleared" not in kinds, kinds
