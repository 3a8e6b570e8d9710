"""Planners: computeCartesianPath semantics, toppra's sampled limits, servo tracking, direct IK."""

from __future__ import annotations

import math

import numpy as np
import pytest

from follow.errors import ConfigError
from follow.kinematics import UR5
from follow.planning import Planner, make_planner
from follow.planning.path import cartesian_path, interpolate_poses, jump_index
from follow.planning.timeparam import TimeParamPlanner, sampled_peak_accel
from follow.profile import PlannerConfig, RobotConfig, SafetyConfig
from follow.safety import SafetyEnvelope, joint_speed_limits

ROBOT = RobotConfig()
SAFETY = SafetyConfig()
Q0 = np.radians(ROBOT.q_start_deg)
T0 = UR5.fk(Q0)
DT = ROBOT.control_period_s


def moved(dp: tuple[float, float, float]) -> np.ndarray:
    T = T0.copy()
    T[:3, 3] += dp
    return T


def follow_goal(planner: Planner, goal_at: object, seconds: float, goal_period_s: float = 1 / 30) -> np.ndarray:
    """Closed loop with an ideal plant (actual = last command) behind the envelope; returns the commands."""
    env = SafetyEnvelope(SAFETY, ROBOT, UR5)
    env.reset(Q0, 0.0)
    planner.reset(Q0, 0.0)
    q = Q0.copy()
    cmds = [q]
    t_goal = -math.inf
    last: float | None = None
    for k in range(1, int(seconds / DT)):
        t = k * DT
        if t - t_goal >= goal_period_s - 1e-9:
            planner.set_goal(goal_at(t), t)  # type: ignore[operator]
            t_goal = last = t
        q = env.filter(planner.update(q, t), t, last).q_command_rad
        cmds.append(q)
    return np.array(cmds)


def test_interpolation_respects_eef_step_and_ends_on_the_goal() -> None:
    poses = interpolate_poses(T0, moved((0.1, 0.0, -0.05)), 0.01)
    assert len(poses) == math.ceil(math.hypot(0.1, 0.05) / 0.01)
    steps = np.linalg.norm(np.diff([T0[:3, 3]] + [P[:3, 3] for P in poses], axis=0), axis=1)
    assert np.all(steps <= 0.01 + 1e-12)
    assert np.allclose(poses[-1], moved((0.1, 0.0, -0.05)))


def test_jump_threshold_truncates_at_the_first_large_step() -> None:
    q = np.zeros((6, 6))
    for i in range(1, 6):
        q[i] = q[i - 1] + 0.01
    q[4:] += 0.5  # a jump between states 3 and 4
    assert jump_index(q, 1.7) == 4
    assert jump_index(q, 0.0) is None  # disabled
    assert jump_index(q[:4], 1.7) is None


def test_cartesian_path_is_straight_in_tcp_space() -> None:
    goal = moved((0.12, 0.05, -0.08))
    path = cartesian_path(UR5, Q0, goal, 0.01, 1.7)
    assert path.fraction == 1.0 and not path.truncated_by
    tcp = np.array([UR5.fk(q)[:3, 3] for q in path.q_rad])
    d = goal[:3, 3] - T0[:3, 3]
    off_line = np.linalg.norm(np.cross(tcp - T0[:3, 3], d / np.linalg.norm(d)), axis=1)
    assert off_line.max() < 1e-9
    assert np.allclose(UR5.fk(path.q_rad[-1]), goal, atol=1e-9)


def test_cartesian_path_stops_where_ik_fails() -> None:
    path = cartesian_path(UR5, Q0, moved((-2.0, 0.0, 0.0)), 0.05, 0.0)
    assert path.truncated_by == "ik"
    assert 0.0 < path.fraction < 1.0
    reach = np.linalg.norm(UR5.fk(path.q_rad[-1])[:3, 3] - np.array([0, 0, UR5.d_m[0]]))
    assert reach < 1.0


def test_cartesian_planner_executes_waypoint_by_waypoint() -> None:
    cfg = PlannerConfig(type="cartesian", eef_step_m=0.01, waypoint_tolerance_rad=0.01)
    planner = make_planner(cfg, UR5, ROBOT, SAFETY)
    planner.reset(Q0, 0.0)
    goal = moved((0.1, 0.0, 0.0))
    planner.set_goal(goal, 0.0)
    first = planner.update(Q0, 0.0)
    assert np.linalg.norm(UR5.fk(first)[:3, 3] - T0[:3, 3]) == pytest.approx(0.01, abs=1e-9)
    assert np.allclose(planner.update(Q0, DT), first)  # not reached yet: same waypoint
    second = planner.update(first, 2 * DT)  # reached: next one
    assert np.linalg.norm(UR5.fk(second)[:3, 3] - T0[:3, 3]) == pytest.approx(0.02, abs=1e-9)
    cmds = follow_goal(make_planner(cfg, UR5, ROBOT, SAFETY), lambda t: goal, 2.0)
    assert np.allclose(UR5.fk(cmds[-1])[:3, 3], goal[:3, 3], atol=1e-4)


def test_timeparam_sampled_trajectory_stays_within_the_limits() -> None:
    planner = make_planner(PlannerConfig(type="timeparam"), UR5, ROBOT, SAFETY)
    assert isinstance(planner, TimeParamPlanner)
    planner.reset(Q0, 0.0)
    planner.set_goal(moved((0.2, -0.1, 0.1)), 0.0)
    traj = planner._traj
    assert traj is not None
    a_lim = ROBOT.max_joint_accel_rad_s2 * SAFETY.joint_accel_fraction
    assert np.all(sampled_peak_accel(traj, DT) <= a_lim)
    ts = np.arange(0.0, float(traj.duration), DT)
    q = np.array([planner.update(Q0, t) for t in ts])
    v = np.diff(q, axis=0) / DT
    assert np.all(np.abs(v) <= joint_speed_limits(ROBOT, UR5) * SAFETY.joint_velocity_fraction * 1.001)
    tcp = np.array([UR5.fk(x)[:3, 3] for x in q])
    assert np.max(np.linalg.norm(np.diff(tcp, axis=0), axis=1) / DT) <= SAFETY.max_tcp_speed_m_s
    assert np.allclose(UR5.fk(planner.update(Q0, 100.0))[:3, 3], moved((0.2, -0.1, 0.1))[:3, 3], atol=1e-6)


@pytest.mark.parametrize("planner_type", ["direct", "servo", "timeparam", "cartesian"])
def test_planners_track_a_moving_goal(planner_type: str) -> None:
    cfg = PlannerConfig(type=planner_type, goal_extrapolation_s=0.05, max_jerk_rad_s3=2000.0)  # type: ignore[arg-type]

    def goal_at(t: float) -> np.ndarray:
        return moved((0.08 * math.sin(2 * math.pi * 0.25 * t), 0.05 * math.sin(2 * math.pi * 0.2 * t), 0.0))

    cmds = follow_goal(make_planner(cfg, UR5, ROBOT, SAFETY), goal_at, 4.0)
    ts = np.arange(len(cmds)) * DT
    err = np.array([np.linalg.norm(UR5.fk(q)[:3, 3] - goal_at(t)[:3, 3]) for q, t in zip(cmds, ts, strict=True)])
    assert np.sqrt(np.mean(err[500:] ** 2)) < 0.01


def test_servo_is_jerk_limited_and_reaches_a_still_goal() -> None:
    cfg = PlannerConfig(type="servo", max_jerk_rad_s3=500.0)
    goal = moved((0.05, 0.05, -0.05))
    planner = make_planner(cfg, UR5, ROBOT, SAFETY)
    planner.reset(Q0, 0.0)
    planner.set_goal(goal, 0.0)
    q = np.array([planner.update(Q0, k * DT) for k in range(1, 1500)])
    jerk = np.diff(np.vstack([[Q0, Q0, Q0], q]), n=3, axis=0) / DT**3
    assert np.max(np.abs(jerk)) <= 500.0 * 1.001
    assert np.allclose(UR5.fk(q[-1])[:3, 3], goal[:3, 3], atol=1e-6)


def test_unreachable_goals_keep_the_last_good_one() -> None:
    for kind in ("direct", "servo"):
        planner = make_planner(PlannerConfig(type=kind), UR5, ROBOT, SAFETY)  # type: ignore[arg-type]
        planner.reset(Q0, 0.0)
        good = moved((0.03, 0.0, 0.0))
        planner.set_goal(good, 0.0)
        planner.set_goal(moved((3.0, 0.0, 0.0)), DT)
        planner.set_goal(np.full((4, 4), np.nan), 2 * DT)
        planner.set_goal(None, 3 * DT)
        q = Q0
        for k in range(4, 2000):
            q = planner.update(q, k * DT)
        assert np.allclose(UR5.fk(q)[:3, 3], good[:3, 3], atol=1e-6)
        assert planner.rejected_goals == 2  # type: ignore[attr-defined]


def test_servo_steps_past_a_state_ruckig_cannot_time_synchronise() -> None:
    """A state recorded from this planner (joint 5 at rest, its target 9e-16 rad away) on which ruckig 0.19's time
    synchronisation fails on every call ("error in step 2"): the planner steps it unsynchronised and moves on to the
    goal instead of holding there for good."""
    from follow.planning.servo import ServoPlanner

    planner = make_planner(PlannerConfig(type="servo"), UR5, ROBOT, SAFETY)
    assert isinstance(planner, ServoPlanner)
    q = [0.5557841891937311, -1.6228320242999936, 1.6214160696229858, -1.5694150215344926, -1.5707963267948966,
         0.032185413595432116]
    goal = np.array([0.5560066757967078, -1.623054510343973, 1.6215753817835898, -1.569317198234513,
                     -1.5707963267948957, 0.03240790019840897])
    planner.reset(np.array(q), 0.0)
    planner._inp.current_velocity = [0.028136716492694447, -0.028136669363208085, 0.02267577558123521,
                                     0.006163444540100329, 0.0, 0.028136716492693406]
    planner._inp.current_acceleration = [-2.3722022044720994, 2.3722002177431296, -2.1361229783653783, 0.0, 0.0,
                                         -2.372202204472056]
    planner.set_goal(UR5.fk(goal), 0.0)
    assert np.allclose(planner._q_goal, goal, atol=1e-12)
    planner._q_goal = goal  # the recorded target, to the last bit
    first = planner.update(np.array(q), DT)
    assert planner.unsynchronised_steps == 1 and planner.ruckig_errors == 0
    assert not np.array_equal(first, q)  # it moved
    for k in range(2, 500):
        last = planner.update(first, k * DT)
    assert np.allclose(last, goal, atol=1e-9)
    assert planner.ruckig_errors == 0


def test_make_planner_rejects_unknown_types() -> None:
    bad = PlannerConfig.__new__(PlannerConfig)
    object.__setattr__(bad, "type", "teleport")
    with pytest.raises(ConfigError, match="teleport"):
        make_planner(bad, UR5, ROBOT, SAFETY)
