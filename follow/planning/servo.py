"""``servo``: online jerk-limited tracking of the latest goal's IK with ruckig, every control cycle.

The goal's IK (nearest the previous goal's) is the target state; with ``goal_extrapolation_s`` > 0 the target also
moves on with the goal's joint velocity (estimated from the last two goals) for up to that long after the goal, and
that velocity is the target velocity — the arm tracks a moving target instead of stopping at each frame. Ruckig
starts every cycle from its own previous output (position, velocity, acceleration), so the setpoints are smooth
whatever the goals do; limits are the envelope's joint velocity / acceleration limits times the planner's scaling,
and ``max_jerk_rad_s3``.
"""

from __future__ import annotations

import logging
import math

import numba
import numpy as np
from ruckig import InputParameter, OutputParameter, Result, Ruckig, RuckigError, Synchronization

from follow.frames import FloatArray
from follow.kinematics import URModel, _jacobian_kernel
from follow.profile import PlannerConfig, RobotConfig, SafetyConfig
from follow.safety import joint_speed_limits, model_with_robot_limits

log = logging.getLogger(__name__)

_LIMIT_HEADROOM = 0.98  # stay just inside the envelope's limits, so it never has to clamp a servo setpoint
_TCP_HEADROOM = 0.95  # likewise for the TCP speed cap
_MIN_SPEED_FRACTION = 0.02  # per-joint speed limits never drop below this fraction (ruckig needs > 0)
_MAX_GOAL_GAP_S = 0.25  # goals further apart than this give no velocity estimate
_STEPPED = (Result.Working, Result.Finished)


@numba.njit(cache=True)
def _speed_limits(q_target: FloatArray, v_target: FloatArray, q: FloatArray, v_max: FloatArray, dh: FloatArray,
                  max_tcp_speed: float) -> FloatArray:  # pragma: no cover
    """Ruckig's joint speed limits for this cycle (rad/s): moving synchronously from ``q`` toward ``q_target`` at them
    gives at most ``max_tcp_speed`` (m/s, so the envelope need not clamp), never above ``v_max``, never below
    :data:`_MIN_SPEED_FRACTION` of it, and never below the target's own speed ``v_target`` (with 0.1 % to spare).
    ``dh``: rows d, a, alpha of the model (m, m, rad)."""
    n = q.shape[0]
    d = q_target - q
    span = 0.0
    for i in range(n):
        span = max(span, abs(d[i]) / v_max[i])
    limits = v_max.copy()
    if span > 1e-9:
        v_dir = d / span  # the fastest synchronous joint velocity toward the target
        J = _jacobian_kernel(dh[0], dh[1], dh[2], q)
        v_tcp2 = 0.0
        for r in range(3):
            lin = 0.0
            for k in range(n):
                lin += J[r, k] * v_dir[k]
            v_tcp2 += lin * lin
        v_tcp = math.sqrt(v_tcp2)
        scale = min(1.0, max_tcp_speed / v_tcp) if v_tcp > 0.0 else 1.0
        for i in range(n):
            limits[i] = max(abs(v_dir[i]) * scale, _MIN_SPEED_FRACTION * v_max[i])
    for i in range(n):
        limits[i] = max(limits[i], abs(v_target[i]) * 1.001)
    return limits


class ServoPlanner:
    """Ruckig toward the latest goal every cycle.

    Attributes:
        rejected_goals: goals with no IK inside the joint limits (or not finite); ruckig_errors: failed updates
        (the setpoint held); unsynchronised_steps: updates that ruckig could only compute without time
        synchronisation of the joints.
    """

    def __init__(self, config: PlannerConfig, model: URModel, robot: RobotConfig, safety: SafetyConfig) -> None:
        self.config = config
        self.model = model_with_robot_limits(robot, model)
        self.dt_s = robot.control_period_s
        self.v_max_rad_s = (joint_speed_limits(robot, model) * safety.joint_velocity_fraction
                            * config.velocity_scaling * _LIMIT_HEADROOM)
        self.a_max_rad_s2 = (robot.max_joint_accel_rad_s2 * safety.joint_accel_fraction
                             * config.acceleration_scaling * _LIMIT_HEADROOM)
        self.max_tcp_speed_m_s = safety.max_tcp_speed_m_s * _TCP_HEADROOM
        self.rejected_goals = 0
        self.ruckig_errors = 0
        self.unsynchronised_steps = 0
        self._otg = Ruckig(6, self.dt_s)
        self._inp = InputParameter(6)
        self._out = OutputParameter(6)
        self._inp.max_velocity = self.v_max_rad_s.tolist()
        self._inp.max_acceleration = [self.a_max_rad_s2] * 6
        self._inp.max_jerk = [config.max_jerk_rad_s3] * 6
        self._q_goal = np.zeros(6)
        self._v_goal = np.zeros(6)
        self._t_goal_s: float | None = None
        self._q = np.zeros(6)

    def reset(self, q_rad: FloatArray, t_s: float) -> None:
        """Start at rest at ``q_rad``."""
        q = np.array(q_rad, dtype=np.float64)
        self._inp.current_position = q.tolist()
        self._inp.current_velocity = [0.0] * 6
        self._inp.current_acceleration = [0.0] * 6
        self._inp.target_position = q.tolist()
        self._inp.target_velocity = [0.0] * 6
        self._inp.target_acceleration = [0.0] * 6
        self._q_goal = q.copy()
        self._v_goal = np.zeros(6)
        self._t_goal_s = None
        self._q = q

    def set_goal(self, T_base_tool_goal: FloatArray | None, t_s: float) -> None:
        """New target state: the goal's IK (and, with extrapolation, its joint velocity)."""
        if T_base_tool_goal is None:
            return
        T = np.asarray(T_base_tool_goal, dtype=np.float64)
        q = self.model.ik_nearest(T, self._q_goal) if T.shape == (4, 4) else None
        if q is None:
            self.rejected_goals += 1
            return
        v = np.zeros(6)
        if self.config.goal_extrapolation_s > 0.0 and self._t_goal_s is not None:
            gap = t_s - self._t_goal_s
            if 0.0 < gap <= _MAX_GOAL_GAP_S:
                v = (q - self._q_goal) / gap
                peak = float(np.max(np.abs(v) / (0.9 * self.v_max_rad_s)))
                if peak > 1.0:
                    v /= peak
        self._q_goal, self._v_goal, self._t_goal_s = q, v, t_s

    def _target(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        if self._t_goal_s is None or self.config.goal_extrapolation_s <= 0.0:
            return self._q_goal, np.zeros(6)
        age = t_s - self._t_goal_s
        if age >= self.config.goal_extrapolation_s:
            return self._q_goal + self._v_goal * self.config.goal_extrapolation_s, np.zeros(6)
        return self._q_goal + self._v_goal * max(age, 0.0), self._v_goal

    def _step(self) -> Result:
        try:
            result = self._otg.update(self._inp, self._out)
        except RuckigError as exc:  # invalid input (e.g. a limit below a target velocity)
            log.debug("ruckig: %s", exc)
            return Result.ErrorInvalidInput
        if result in _STEPPED and not all(map(math.isfinite, self._out.new_position)):
            # ruckig 0.19 can answer a joint a few ulp from its target, at rest, with a NaN position (the envelope
            # then halted the arm for good; a still, smoothed goal did it): a failed step, so the fallbacks run instead
            return Result.ErrorSynchronizationCalculation
        return result

    def update(self, q_actual_rad: FloatArray, t_s: float) -> FloatArray:
        """One ruckig step toward the target, rad."""
        q_t, v_t = self._target(t_s)
        inp, out = self._inp, self._out
        inp.max_velocity = _speed_limits(q_t, v_t, self._q, self.v_max_rad_s, self.model.dh_table,
                                          self.max_tcp_speed_m_s).tolist()
        inp.target_position = q_t.tolist()
        inp.target_velocity = v_t.tolist()
        result = self._step()
        if result not in _STEPPED and v_t.any():
            inp.target_velocity = [0.0] * 6
            result = self._step()
        if result not in _STEPPED:
            # ruckig 0.19 can fail to time-synchronise a joint whose offset is a few ulp (its "error in step 2"); the
            # same input fails every cycle, so the arm would hold for good: step this cycle unsynchronised instead
            self.unsynchronised_steps += 1
            inp.synchronization = Synchronization.No
            result = self._step()
            inp.synchronization = Synchronization.Time
        if result not in _STEPPED:
            self.ruckig_errors += 1
            log.debug("ruckig update failed (%s) at t=%.3f s; holding", result, t_s)
            return self._q.copy()
        out.pass_to_input(inp)
        self._q = np.array(out.new_position)
        return self._q.copy()
