"""The envelope's promise on the arm's *measured* motion: on a simulated UR whose servoJ lags (transport delay,
lookahead/gain law), the arm's TCP speed stays under the cap and its joint speeds under their limits, whatever
the delay, the servo parameters and the goals — teleports included.

The arm is the servoJ plant of :mod:`follow.servoj`; the speeds are measured on the arm's state as a real
controller reports it: the chord of the TCP (FK of the measured joints) between consecutive control periods.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from follow.kinematics import model_by_name
from follow.planning import make_planner
from follow.profile import load_profile
from follow.robots.sim import SimRobot
from follow.safety import SafetyEnvelope

TOLERANCE = 1.02  # measured TCP speed ≤ 1.02 × cap (the bound)


def _run(latency_s: float, lookahead_s: float, gain: float, goals_m: list[tuple[float, float, float]],
         hold_s: float, period_s: float = 0.002, identified: bool = True) -> tuple[float, float, int]:
    """Drive ``goals_m`` (TCP offsets from the start, m, each held ``hold_s``) through the robust profile's servo
    planner and the envelope onto the lagging arm; return (peak measured TCP speed m/s, peak measured joint speed
    as a fraction of its limit, commands sent)."""
    profile = load_profile("robust", [f"robot.sim_latency_s={latency_s}", f"robot.servoj_lookahead_s={lookahead_s}",
                                      f"robot.servoj_gain={gain}", f"robot.control_period_s={period_s}"])
    model = model_by_name(profile.robot.model)
    robot = SimRobot(profile.robot)
    planner = make_planner(profile.planner, model, profile.robot, profile.safety)
    envelope = SafetyEnvelope(profile.safety, profile.robot, model)
    state = robot.state()
    planner.reset(state.q_rad, 0.0)
    envelope.reset(state.q_rad, 0.0)
    if identified:
        envelope.set_command_to_motion_s(robot.command_to_motion_s)
    T0 = state.T_base_tool
    v_max = envelope.v_max_rad_s
    t, peak_tcp, peak_joint, sent = 0.0, 0.0, 0.0, 0
    p_prev = T0[:3, 3].copy()
    for offset in goals_m:
        T = T0.copy()
        T[:3, 3] += offset
        planner.set_goal(T, t)
        for _ in range(round(hold_s / period_s)):
            decision = envelope.filter(planner.update(state.q_rad, t), t, t, state.q_rad, state.qd_rad_s)
            robot.command(decision.q_command_rad)
            sent += 1
            state = robot.wait_cycle()
            t = state.t_s
            p = state.T_base_tool[:3, 3]
            peak_tcp = max(peak_tcp, float(np.linalg.norm(p - p_prev)) / period_s)
            peak_joint = max(peak_joint, float(np.max(np.abs(state.qd_rad_s) / v_max)))
            p_prev = p.copy()
    return peak_tcp, peak_joint, sent


offsets = st.tuples(*(st.floats(-0.15, 0.15) for _ in range(3)))


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(transport_s=st.floats(0.0, 0.1), lookahead_s=st.floats(0.03, 0.2), gain=st.floats(100.0, 2000.0),
       goals=st.lists(offsets, min_size=2, max_size=4), hold_s=st.floats(0.05, 0.6))
def test_measured_tcp_speed_never_exceeds_the_cap(transport_s: float, lookahead_s: float, gain: float,
                                                 goals: list[tuple[float, float, float]], hold_s: float) -> None:
    peak_tcp, peak_joint, _ = _run(lookahead_s + transport_s, lookahead_s, gain, goals, hold_s)
    assert peak_tcp <= TOLERANCE * 0.25, (peak_tcp, transport_s, lookahead_s, gain)
    assert peak_joint <= TOLERANCE, (peak_joint, transport_s, lookahead_s, gain)


def test_teleports_at_35_and_70_ms_stay_under_the_cap_and_arrive() -> None:
    goals = [(0.15, 0.0, 0.0), (-0.15, 0.1, 0.0), (0.0, -0.1, 0.15), (0.0, 0.0, 0.0)]
    for latency_s in (0.035, 0.07):
        peak_tcp, peak_joint, _ = _run(latency_s, 0.03, 2000.0, goals, 1.5)
        assert peak_tcp <= TOLERANCE * 0.25 and peak_joint <= TOLERANCE, (latency_s, peak_tcp, peak_joint)
        assert peak_tcp > 0.15  # and it did not crawl: the teleports are crossed near the cap


def test_an_unidentified_delay_is_still_safe() -> None:
    """Before the delay is identified the guard assumes 5 ms of transport: a 100 ms arm is still kept under the cap."""
    goals = [(0.15, 0.0, 0.0), (-0.15, 0.1, 0.0)]
    peak_tcp, peak_joint, _ = _run(0.13, 0.03, 2000.0, goals, 1.0, identified=False)
    assert peak_tcp <= TOLERANCE * 0.25 and peak_joint <= TOLERANCE, (peak_tcp, peak_joint)


def test_cb3_rate_is_bounded_too() -> None:
    peak_tcp, peak_joint, _ = _run(0.07, 0.03, 2000.0, [(0.15, 0.0, 0.0), (-0.1, 0.1, 0.1)], 1.0, period_s=0.008)
    assert peak_tcp <= TOLERANCE * 0.25 and peak_joint <= TOLERANCE, (peak_tcp, peak_joint)
