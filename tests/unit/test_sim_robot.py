"""The simulated UR5 in simulated time: the servoJ plant (default) and the ideal arm (``robot.sim_plant``)."""

from __future__ import annotations

import numpy as np
import pytest

from follow.errors import SafetyError
from follow.profile import RobotConfig
from follow.robots.sim import SimRobot
from follow.servoj import ServoJParams, ServoJPlant

IDEAL = {"sim_plant": "ideal", "sim_latency_s": 0.0}


def test_start_pose_and_clock() -> None:
    r = SimRobot(RobotConfig())
    s = r.state()
    assert s.tcp_m == pytest.approx([-0.367, -0.338, 0.432], abs=0.001)
    r.reset(s.q_rad, 10.0)
    for _ in range(5):
        s = r.wait_cycle()
    assert s.t_s == pytest.approx(10.0 + 5 * 0.002)


def test_reachable_setpoint_is_reached_in_one_period() -> None:
    r = SimRobot(RobotConfig(max_joint_accel_rad_s2=100.0, **IDEAL))
    q = r.state().q_rad
    r.command(q + 1e-5)
    assert r.wait_cycle().q_rad == pytest.approx(q + 1e-5, abs=1e-12)


def test_ideal_arm_is_where_it_was_told_one_period_later() -> None:
    r = SimRobot(RobotConfig(**IDEAL))
    q0 = r.state().q_rad
    for k in range(1, 20):
        q = q0 + 0.01 * k
        r.command(q)
        s = r.wait_cycle()
        assert s.q_rad == pytest.approx(q, abs=1e-15)
        assert s.qd_rad_s == pytest.approx(np.full(6, 0.01 / 0.002), rel=1e-9)


def test_latency_delays_motion() -> None:
    r = SimRobot(RobotConfig(sim_plant="ideal", sim_latency_s=0.02))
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


def _ramp_lag_s(robot: SimRobot, speed_rad_s: float = 0.2, seconds: float = 1.0) -> tuple[float, float]:
    """(lag of joint 1 behind a ramp command in steady state, s; its peak speed, rad/s)."""
    q0 = robot.state().q_rad.copy()
    dt = robot.control_period_s
    cmd, meas = [], []
    for k in range(round(seconds / dt)):
        q = q0.copy()
        q[0] += speed_rad_s * k * dt
        robot.command(q)
        cmd.append(q[0])
        meas.append(robot.wait_cycle().q_rad[0])
    k = len(meas) - 1
    # the command's time at which it had the value the arm has now (commands are sent one period before motion)
    j = float(np.interp(meas[k], cmd, np.arange(len(cmd))))
    return (k + 1 - j) * dt, float(np.max(np.diff(meas)) / dt)


@pytest.mark.parametrize("period_s", [0.002, 0.008])
@pytest.mark.parametrize(("latency_s", "lookahead_s", "gain"), [(0.035, 0.03, 2000.0), (0.07, 0.03, 1000.0),
                                                                (0.15, 0.1, 300.0), (0.2, 0.2, 100.0)])
def test_servoj_arm_lags_a_ramp_by_its_command_to_motion_delay(period_s: float, latency_s: float,
                                                                lookahead_s: float, gain: float) -> None:
    r = SimRobot(RobotConfig(control_period_s=period_s, sim_latency_s=latency_s, servoj_lookahead_s=lookahead_s,
                             servoj_gain=gain))
    lag_s, peak = _ramp_lag_s(r, seconds=2.0)
    # transport rounded to whole periods + the law's lag (the lookahead)
    assert lag_s == pytest.approx(r.command_to_motion_s, abs=1e-3)
    assert abs(r.command_to_motion_s - latency_s) <= period_s + 1e-12
    assert 0.2 * 0.999 <= peak <= 0.2 * 1.25  # it reaches the ramp speed; the underdamped law overshoots it a little


def test_servoj_arm_step_response_overshoots_a_little_and_settles() -> None:
    r = SimRobot(RobotConfig())  # gain 2000, lookahead 0.03: damping ≈ 0.67
    q0 = r.state().q_rad.copy()
    out = []
    for _ in range(400):
        r.command(q0 + 0.01)
        out.append(r.wait_cycle().q_rad - q0)
    x = np.array(out)
    assert 1.02 < x.max() / 0.01 < 1.10  # ≈ 5 % overshoot, as a second-order law with that damping
    assert np.abs(x[-1] - 0.01).max() < 1e-6
    assert np.argmax(x[:, 0] > 0.005) * 0.002 > 0.004  # nothing moves before the transport delay has passed


def test_servoj_arm_respects_speed_and_acceleration_limits_on_a_big_step() -> None:
    params = ServoJParams(period_s=0.002, max_speed_rad_s=np.pi, max_accel_rad_s2=40.0)
    plant = ServoJPlant(params, np.zeros(6))
    qds = [plant.qd_rad_s.copy()]
    for _ in range(1000):
        plant.command(np.array([2.0, -1.0, 0.5, 0.0, 0.0, 3.0]))
        plant.step()
        qds.append(plant.qd_rad_s.copy())
    qd = np.array(qds)
    assert np.abs(qd).max() <= np.pi + 1e-12
    assert np.abs(np.diff(qd, axis=0)).max() / 0.002 <= 40.0 + 1e-9
    assert plant.q_rad == pytest.approx([2.0, -1.0, 0.5, 0.0, 0.0, 3.0], abs=1e-4)


def test_servoj_arm_stops_at_rest_and_resumes() -> None:
    r = SimRobot(RobotConfig())
    q0 = r.state().q_rad
    for _ in range(200):
        r.command(q0 + 1.0)
        r.wait_cycle()
    assert np.abs(r.state().qd_rad_s).max() > 0.5
    r.stop()
    assert np.abs(r.state().qd_rad_s).max() == 0.0
    q_stop = r.state().q_rad
    r.command(q_stop)
    for _ in range(50):
        r.command(q_stop)
        s = r.wait_cycle()
    assert s.q_rad == pytest.approx(q_stop, abs=1e-9)


def test_servoj_latency_shorter_than_its_lookahead_is_refused() -> None:
    from follow.errors import ConfigError
    from follow.profile import profile_from_dict

    with pytest.raises(ConfigError, match=r"robot\.sim_latency_s 0\.01 s is shorter.*servoj_lookahead_s 0\.03"):
        profile_from_dict({"robot": {"sim_latency_s": 0.01}})
    assert profile_from_dict({"robot": {"sim_latency_s": 0.0, "sim_plant": "ideal"}}).robot.sim_latency_s == 0.0
