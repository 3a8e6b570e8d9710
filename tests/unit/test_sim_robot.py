"""The simulated UR5: tracks setpoints like servoJ, within joint speed and acceleration limits, in simulated time."""

from __future__ import annotations

import numpy as np
import pytest

from follow.errors import SafetyError
from follow.profile import RobotConfig
from follow.robots.sim import SimRobot


def test_start_pose_and_clock() -> None:
    r = SimRobot(RobotConfig())
    s = r.state()
    assert s.tcp_m == pytest.approx([-0.367, -0.338, 0.432], abs=0.001)
    r.reset(s.q_rad, 10.0)
    for _ in range(5):
        s = r.wait_cycle()
    assert s.t_s == pytest.approx(10.0 + 5 * 0.002)


def test_reachable_setpoint_is_reached_in_one_period() -> None:
    r = SimRobot(RobotConfig(max_joint_accel_rad_s2=100.0))
    q = r.state().q_rad
    r.command(q + 1e-5)
    assert r.wait_cycle().q_rad == pytest.approx(q + 1e-5, abs=1e-12)


def test_limits_are_respected_on_a_big_step() -> None:
    cfg = RobotConfig()
    r = SimRobot(cfg)
    q0 = r.state().q_rad
    target = q0 + np.array([1.0, -0.5, 0.3, 0.0, 0.0, 2.0])
    qs, qds = [q0], [np.zeros(6)]
    for _ in range(1500):
        r.command(target)
        s = r.wait_cycle()
        qs.append(s.q_rad)
        qds.append(s.qd_rad_s)
    qd = np.array(qds)
    acc = np.diff(qd, axis=0) / cfg.control_period_s
    assert np.max(np.abs(qd)) <= cfg.max_joint_speed_rad_s + 1e-9
    assert np.max(np.abs(acc)) <= cfg.max_joint_accel_rad_s2 + 1e-6
    assert qs[-1] == pytest.approx(target, abs=1e-6)  # arrives, without overshoot beyond tolerance
    assert np.max(np.array(qs)[:, 5]) <= target[5] + 1e-3


def test_latency_delays_motion() -> None:
    r = SimRobot(RobotConfig(sim_latency_s=0.02))
    q0 = r.state().q_rad
    for _ in range(9):
        r.command(q0 + 0.001)
        assert r.wait_cycle().q_rad == pytest.approx(q0)
    for _ in range(3):
        r.command(q0 + 0.001)
        r.wait_cycle()
    assert not np.allclose(r.state().q_rad, q0)


def test_refuses_nan_and_stops_smoothly() -> None:
    cfg = RobotConfig()
    r = SimRobot(cfg)
    with pytest.raises(SafetyError):
        r.command(np.full(6, np.nan))
    q0 = r.state().q_rad
    for _ in range(300):
        r.command(q0 + 2.0)
        r.wait_cycle()
    assert np.max(np.abs(r.state().qd_rad_s)) > 1.0
    r.stop()
    assert np.max(np.abs(r.state().qd_rad_s)) == 0.0
