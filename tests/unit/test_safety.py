"""Safety envelope: every command inside the limits, whatever the setpoints (property-based)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from follow.errors import SafetyError
from follow.kinematics import UR5
from follow.planning import make_planner
from follow.profile import PlannerConfig, RobotConfig, SafetyConfig
from follow.safety import SafetyEnvelope, condition_number, joint_levers_m, joint_speed_limits, tcp_path_deviation_bound_m

ROBOT = RobotConfig()
SAFETY = SafetyConfig()
Q0 = np.radians(ROBOT.q_start_deg)
T0 = UR5.fk(Q0)
DT = ROBOT.control_period_s
V_MAX = joint_speed_limits(ROBOT, UR5) * SAFETY.joint_velocity_fraction
A_MAX = ROBOT.max_joint_accel_rad_s2 * SAFETY.joint_accel_fraction


def envelope() -> SafetyEnvelope:
    env = SafetyEnvelope(SAFETY, ROBOT, UR5)
    env.reset(Q0, 0.0)
    return env


def assert_inside(cmds: np.ndarray) -> None:
    """The envelope's promises on a command stream (start at rest at cmds[0])."""
    assert np.all(np.isfinite(cmds))
    lo, hi = UR5.q_min, UR5.q_max
    assert np.all(cmds >= lo) and np.all(cmds <= hi)
    tcp = np.array([UR5.fk(q)[:3, 3] for q in cmds])
    assert np.all(tcp >= np.array(SAFETY.workspace_min_m) - 1e-9)
    assert np.all(tcp <= np.array(SAFETY.workspace_max_m) + 1e-9)
    v = np.diff(cmds, axis=0) / DT
    assert np.all(np.abs(v) <= V_MAX * (1 + 1e-9) + 1e-12)
    a = np.diff(np.vstack([cmds[:1], cmds]), n=2, axis=0) / DT**2
    assert np.all(np.abs(a) <= A_MAX * (1 + 1e-6) + 1e-9)
    tcp_speed = np.linalg.norm(np.diff(tcp, axis=0), axis=1) / DT
    assert np.all(tcp_speed <= SAFETY.max_tcp_speed_m_s * 1.02)


def run(env: SafetyEnvelope, setpoints: list[np.ndarray], fresh: list[bool] | None = None) -> np.ndarray:
    cmds = [env.q_command_rad]
    last_t: float | None = 0.0
    for k, q in enumerate(setpoints, start=1):
        t = k * DT
        if fresh is None or fresh[k - 1]:
            last_t = t
        cmds.append(env.filter(q, t, last_t).q_command_rad)
    return np.array(cmds)


def test_a_far_jump_is_ramped_within_the_limits_and_reached() -> None:
    env = envelope()
    q_goal = Q0 + np.array([0.3, -0.2, 0.25, 0.1, -0.3, 0.5])
    cmds = run(env, [q_goal] * 2500)
    assert_inside(cmds)
    assert np.max(np.abs(cmds[-1] - q_goal)) < 1e-6
    assert env.counts["tcp_speed_clamped"] > 0


def test_a_setpoint_stream_within_the_limits_passes_unchanged() -> None:
    env = envelope()
    t = np.arange(1, 1500) * DT
    ramp = np.minimum(t, 1.0)
    setpoints = [Q0 + 0.05 * math.sin(2 * math.pi * 0.5 * tk) * r * np.array([1, 0.5, -0.5, 0.2, 0.3, 1]) for tk, r
                 in zip(t, ramp, strict=True)]
    cmds = run(env, setpoints)
    assert np.max(np.abs(cmds[1:] - np.array(setpoints))) < 1e-12
    assert not any(env.counts.values())


def test_nan_setpoint_decelerates_and_never_reaches_the_robot() -> None:
    env = envelope()
    moving = [Q0 + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.5 * k * DT]) for k in range(1, 300)]
    cmds = run(env, moving)
    v_before = (cmds[-1] - cmds[-2]) / DT
    assert v_before[5] > 0.3
    nan_cmds = run(env, [np.full(6, np.nan)] * 200)
    assert_inside(np.vstack([cmds, nan_cmds[1:]]))
    v_end = (nan_cmds[-1] - nan_cmds[-2]) / DT
    assert np.max(np.abs(v_end)) == 0.0
    assert env.counts["nan_setpoint"] == 200


def test_stale_target_brings_the_arm_to_a_smooth_stop() -> None:
    env = envelope()
    q_goal = Q0 + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 5.0])
    fresh = [k < 400 for k in range(800)]
    cmds = run(env, [q_goal] * 800, fresh)
    assert_inside(cmds)
    stale_from = 400 + round(SAFETY.stale_target_s / DT)
    v = np.diff(cmds, axis=0) / DT
    assert abs(v[stale_from - 2, 5]) > 0.5  # still moving just before the halt
    assert np.max(np.abs(v[-1])) == 0.0  # at rest afterwards
    assert abs(cmds[-1, 5] - q_goal[5]) > 0.1  # stopped short of the goal
    d = env.filter(q_goal, 801 * DT, 399 * DT)
    assert d.halted and d.speed_scale == 0.0


def test_joint_limits_are_kept_with_margin() -> None:
    env = envelope()
    q = Q0.copy()
    q[5] = 7.0  # beyond +2π
    cmds = run(env, [q] * 4000)
    assert_inside(cmds)
    assert cmds[-1, 5] == pytest.approx(2 * math.pi - SAFETY.joint_limit_margin_rad, abs=1e-6)
    assert env.counts["joint_position_clamped"] > 0


def test_workspace_box_clamps_the_setpoint_tcp() -> None:
    cfg = SafetyConfig(workspace_min_m=(-0.8, -0.8, 0.40), workspace_max_m=(0.8, 0.8, 1.0))
    env = SafetyEnvelope(cfg, ROBOT, UR5)
    env.reset(Q0, 0.0)
    T = T0.copy()
    T[2, 3] = 0.2  # below the floor of the box
    q_low = UR5.ik_nearest(T, Q0)
    assert q_low is not None
    cmds = run(env, [q_low] * 2000)
    z = np.array([UR5.fk(q)[2, 3] for q in cmds])
    assert z.min() >= 0.40 - 1e-9
    assert z[-1] == pytest.approx(0.40 + cfg.workspace_margin_m, abs=1e-6)
    assert env.counts["workspace"] > 0


@settings(max_examples=60, deadline=None)
@given(q=st.lists(st.floats(-math.pi, math.pi), min_size=6, max_size=6),
       dq=st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6))
def test_the_path_bound_bounds_the_flange_path_along_a_joint_segment(q: list[float], dq: list[float]) -> None:
    qa, dqa = np.array(q), np.array(dq)
    levers = joint_levers_m(UR5)
    J = UR5.jacobian(qa)
    bound_any = tcp_path_deviation_bound_m(levers, dqa)
    bound_here = tcp_path_deviation_bound_m(levers, dqa, J)
    assert bound_here <= bound_any + 1e-15
    lever_sum = sum(abs(x) for x in UR5.a_m) + sum(abs(x) for x in UR5.d_m)
    assert bound_any <= lever_sum * float(np.abs(dqa).sum()) ** 2 + 1e-15  # never looser than the plain lever bound
    p0 = UR5.fk(qa)[:3, 3]
    lin = J[:3] @ dqa
    for s in np.linspace(0.0, 1.0, 21):
        dev = float(np.linalg.norm(UR5.fk(qa + s * dqa)[:3, 3] - p0 - s * lin))
        assert dev <= 0.5 * s * s * bound_here + 1e-12


def test_joint_levers_bound_each_axis_distance_to_the_flange() -> None:
    levers = joint_levers_m(UR5)
    assert levers[5] == 0.0  # the last joint turns the flange about its own origin
    assert levers[0] == pytest.approx(0.425 + 0.39225 + 0.10915 + 0.09465 + 0.0823, abs=1e-4)
    rng = np.random.default_rng(3)
    for q in rng.uniform(-math.pi, math.pi, (200, 6)):
        rho = np.linalg.norm(UR5.jacobian(q)[:3], axis=0)  # |ω_k × r_k|: axis k's distance to the flange
        assert np.all(rho <= levers + 1e-12)


def _box_face_run(halt_after: int | None) -> tuple[SafetyEnvelope, np.ndarray, np.ndarray]:
    """A fast arm (2 rad/s, 8 rad/s²) driven at a goal 30 cm above a box top 5 cm above its start (margin 0)."""
    robot = RobotConfig(max_joint_speed_rad_s=2.0, max_joint_accel_rad_s2=8.0)
    p0 = UR5.fk(Q0)[:3, 3]
    cfg = SafetyConfig(workspace_min_m=tuple(p0 - 0.5), workspace_max_m=tuple(p0 + np.array([0.4, 0.4, 0.05])),
                       workspace_margin_m=0.0, joint_limit_margin_rad=0.0, joint_velocity_fraction=1.0,
                       joint_accel_fraction=1.0, max_tcp_speed_m_s=1.0)
    env = SafetyEnvelope(cfg, robot, UR5)
    env.reset(Q0, 0.0)
    T = T0.copy()
    T[:3, 3] = p0 + np.array([0.25, -0.1, 0.3])
    q_goal = UR5.ik_nearest(T, Q0)
    assert q_goal is not None
    cmds = [Q0]
    dt = robot.control_period_s
    for k in range(1, 1500):
        fresh = k if halt_after is None else min(k, halt_after)
        cmds.append(env.filter(q_goal, k * dt, fresh * dt).q_command_rad)
    c = np.array(cmds)
    a = np.diff(np.vstack([c[:1], c]), n=2, axis=0) / dt**2
    tcp = np.array([UR5.fk(q)[:3, 3] for q in c])
    assert np.all(tcp <= np.array(cfg.workspace_max_m) + 1e-9)
    assert np.all(np.abs(a) <= robot.max_joint_accel_rad_s2 * (1 + 1e-6) + 1e-9)
    return env, c, tcp


def test_a_fast_approach_brakes_before_the_box_face_instead_of_holding() -> None:
    env, _, tcp = _box_face_run(None)
    assert env.counts["workspace_hold"] == 0
    assert env.counts["workspace_brake"] > 0
    assert tcp[-1, 2] == pytest.approx(UR5.fk(Q0)[2, 3] + 0.05, abs=1e-3)  # it got to the face


def test_a_halt_at_speed_stops_inside_the_box_within_the_acceleration_limit() -> None:
    env, cmds, tcp = _box_face_run(60)
    assert env.counts["workspace_hold"] == 0
    assert env.counts["workspace_brake"] > 0
    assert np.all(cmds[-1] == cmds[-2])  # at rest
    assert tcp[:, 2].max() > UR5.fk(Q0)[2, 3] + 0.03  # it was heading for the face


def test_singularity_slows_then_halts_approaching_the_elbow_singularity() -> None:
    env = envelope()
    q_goal = Q0.copy()
    q_goal[2] = 0.0  # elbow fully stretched: singular
    cmds = run(env, [q_goal] * 4000)
    assert_inside(cmds)
    conds = [condition_number(UR5.jacobian(q)) for q in cmds]
    assert max(conds) < SAFETY.singularity_halt_at + 1.0
    assert env.counts["singularity_slow"] > 0
    assert abs(cmds[-1, 2]) > 0.01  # it never got there
    # moving away again is allowed at full speed
    run(env, [Q0] * 10)
    assert env.filter(Q0, 1e6, 1e6).speed_scale == 1.0


def test_reset_refuses_a_start_outside_the_envelope() -> None:
    env = SafetyEnvelope(SAFETY, ROBOT, UR5)
    with pytest.raises(SafetyError, match="joint 2"):
        env.reset(np.array([0.0, 7.0, 0.0, 0.0, 0.0, 0.0]), 0.0)
    with pytest.raises(SafetyError, match="workspace"):
        env.reset(np.zeros(6), 0.0)  # TCP at z = −0.005 m, below the box
    with pytest.raises(SafetyError, match="finite"):
        env.reset(np.full(6, np.nan), 0.0)
    with pytest.raises(SafetyError, match="reset"):
        SafetyEnvelope(SAFETY, ROBOT, UR5).filter(Q0, 0.0, 0.0)


# ---------------------------------------------------------------- adversarial goals through every planner
def _pose(p: tuple[float, float, float]) -> np.ndarray:
    T = T0.copy()
    T[:3, 3] = p
    return T


_singular_q = [np.array([0.5, -1.2, 1.5, -1.0, 0.0, 0.3]),  # wrist (q5 = 0)
               np.array([0.5, -1.0, 0.0, -1.0, -1.5, 0.0])]  # elbow stretched
_goal = st.one_of(
    st.tuples(st.floats(-0.7, 0.7), st.floats(-0.7, 0.7), st.floats(0.0, 0.9)).map(_pose),  # random, near reach
    st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5)).map(_pose),  # far outside reach
    st.just(np.full((4, 4), np.nan)),
    st.sampled_from(_singular_q).map(UR5.fk),
    st.just(None),
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(planner=st.sampled_from(["direct", "servo", "cartesian", "timeparam"]),
       goals=st.lists(_goal, min_size=1, max_size=6),
       period=st.sampled_from([1, 2, 17]),  # new goal every cycle (oscillating at the control rate) … 30 Hz
       stale=st.booleans())
def test_no_command_leaves_the_envelope(planner: str, goals: list[np.ndarray | None], period: int,
                                        stale: bool) -> None:
    cfg = PlannerConfig(type=planner, goal_extrapolation_s=0.05, max_jerk_rad_s3=2000.0)  # type: ignore[arg-type]
    pl = make_planner(cfg, UR5, ROBOT, SAFETY)
    pl.reset(Q0, 0.0)
    env = envelope()
    q = Q0.copy()
    cmds = [q]
    last_t: float | None = 0.0
    n = 240 if planner != "timeparam" else 120
    for k in range(1, n):
        t = k * DT
        if k % period == 0:
            g = goals[(k // period) % len(goals)]
            pl.set_goal(g, t)
            if g is not None and not (stale and k > n // 2):
                last_t = t
        d = env.filter(pl.update(q, t), t, last_t)
        q = d.q_command_rad
        cmds.append(q)
    assert_inside(np.array(cmds))
    assert env.counts["workspace_hold"] == 0
