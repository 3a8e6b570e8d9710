"""``timeparam``: the thesis' second method — the Cartesian path time-parameterised under joint limits (toppra).

Each new goal: the computeCartesianPath joint path (see :mod:`follow.planning.path`) from where the current
trajectory is now, a cubic spline through it, and toppra's time-optimal parameterisation under the joint velocity
limits (× ``velocity_scaling``, and lowered along the path to keep the TCP under 95 % of the envelope's TCP
speed cap) and acceleration limits (× ``acceleration_scaling`` × ``accel_margin``), starting at
the current path speed and ending at rest (as MoveIt's time parameterisation does). The trajectory is then sampled
every control cycle. toppra constrains the gridpoints only, so the *sampled* trajectory (at the control period) is
checked against the full limit and re-planned with a smaller margin when it exceeds it.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from follow.frames import FloatArray
from follow.kinematics import URModel
from follow.planning.path import cartesian_path
from follow.profile import PlannerConfig, RobotConfig, SafetyConfig
from follow.safety import joint_speed_limits, model_with_robot_limits

log = logging.getLogger(__name__)


def sampled_peak_accel(traj: Any, dt_s: float) -> FloatArray:
    """Peak |joint acceleration| (6,) of ``traj`` sampled every ``dt_s`` (second differences), rad/s²."""
    duration = float(traj.duration)
    n = max(3, int(np.ceil(duration / dt_s)) + 1)
    ts = np.minimum(np.arange(n) * dt_s, duration)
    q = np.asarray(traj(ts))
    acc = np.diff(q, n=2, axis=0) / dt_s**2
    return np.max(np.abs(acc), axis=0)  # type: ignore[no-any-return]


class TimeParamPlanner:
    """Re-plans a time-parameterised Cartesian path at each goal and samples it every control cycle.

    Attributes:
        plans, failures (no parameterisation found), replans_for_accel (sampled trajectory over the limit).
    """

    def __init__(self, config: PlannerConfig, model: URModel, robot: RobotConfig, safety: SafetyConfig) -> None:
        # toppra warns on every start velocity outside its controllable set, which we handle (start from rest)
        logging.getLogger("toppra").setLevel(logging.ERROR)
        self.config = config
        self.model = model_with_robot_limits(robot, model)
        self.dt_s = robot.control_period_s
        self.v_max_rad_s = joint_speed_limits(robot, model) * safety.joint_velocity_fraction * config.velocity_scaling
        self.a_max_rad_s2 = robot.max_joint_accel_rad_s2 * safety.joint_accel_fraction * config.acceleration_scaling
        self.max_tcp_speed_m_s = safety.max_tcp_speed_m_s * 0.95
        self.plans = 0
        self.failures = 0
        self.replans_for_accel = 0
        self._traj: Any = None
        self._t0_s = 0.0
        self._q_hold = np.zeros(6)

    def reset(self, q_rad: FloatArray, t_s: float) -> None:
        """Hold ``q_rad`` until the first goal."""
        self._traj = None
        self._q_hold = np.array(q_rad, dtype=np.float64)
        self._t0_s = t_s

    def _state(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        if self._traj is None:
            return self._q_hold.copy(), np.zeros(6)
        tr = min(max(t_s - self._t0_s, 0.0), float(self._traj.duration))
        q = np.asarray(self._traj(tr), dtype=np.float64)
        v = np.asarray(self._traj(tr, 1), dtype=np.float64) if tr < float(self._traj.duration) else np.zeros(6)
        return q, v

    def _parameterise(self, q_path: FloatArray, v_start: FloatArray) -> Any:
        import toppra
        import toppra.algorithm as algo
        import toppra.constraint as constraint

        steps = np.linalg.norm(np.diff(q_path, axis=0), axis=1)
        keep = np.concatenate([[True], steps > 1e-9])
        q_path = q_path[keep]
        if len(q_path) < 2:
            return None
        if len(q_path) == 2:
            q_path = np.array([q_path[0], 0.5 * (q_path[0] + q_path[1]), q_path[1]])
        ss = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q_path, axis=0), axis=1))])
        path = toppra.SplineInterpolator(ss, q_path)
        tangent = np.asarray(path(0.0, 1))
        sd0 = max(0.0, float(v_start @ tangent) / float(tangent @ tangent))
        cap = self.max_tcp_speed_m_s
        grid = np.linspace(0.0, float(ss[-1]), int(np.clip(8 * (len(q_path) - 1), 16, 200)) + 1)

        def vlim(s_: float) -> FloatArray:
            # joint speed limits at s, lowered so that moving along the path at them keeps the TCP under the cap
            dq = np.asarray(path(s_, 1), dtype=np.float64)
            r = float(np.linalg.norm(self.model.jacobian(np.asarray(path(s_)))[:3] @ dq))
            lim = self.v_max_rad_s.copy() if r <= 0.0 else np.minimum(self.v_max_rad_s, np.abs(dq) * cap / r + 1e-9)
            return np.stack([-lim, lim], axis=1)  # type: ignore[no-any-return]

        margin = self.config.accel_margin
        for _ in range(4):
            a_lim = self.a_max_rad_s2 * margin * np.ones(6)
            cons = [constraint.JointVelocityConstraintVarying(vlim),
                    constraint.JointAccelerationConstraint(
                        np.stack([-a_lim, a_lim], axis=1),
                        discretization_scheme=constraint.DiscretizationType.Interpolation)]
            traj = None
            for sd_start in (sd0, 0.0) if sd0 > 0.0 else (0.0,):
                inst = algo.TOPPRA(cons, path, gridpoints=grid, parametrizer="ParametrizeConstAccel",
                                   solver_wrapper="seidel")
                traj = inst.compute_trajectory(sd_start, 0.0)
                if traj is not None:
                    break
            if traj is None:
                return None
            if np.all(sampled_peak_accel(traj, self.dt_s) <= self.a_max_rad_s2):
                return traj
            self.replans_for_accel += 1
            margin *= 0.8
        return None

    def set_goal(self, T_base_tool_goal: FloatArray | None, t_s: float) -> None:
        """Re-plan from the current trajectory state to the goal."""
        if T_base_tool_goal is None:
            return
        T = np.asarray(T_base_tool_goal, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            self.failures += 1
            return
        q_now, v_now = self._state(t_s)
        path = cartesian_path(self.model, q_now, T, self.config.eef_step_m, self.config.jump_threshold)
        if len(path.q_rad) < 2:
            self.failures += 1
            return
        traj = self._parameterise(path.q_rad, v_now)
        self.plans += 1
        if traj is None:
            self.failures += 1
            log.debug("toppra found no parameterisation for the path to the goal at t=%.3f s", t_s)
            return
        self._traj = traj
        self._t0_s = t_s
        self._q_hold = q_now

    def update(self, q_actual_rad: FloatArray, t_s: float) -> FloatArray:
        """The trajectory sampled at ``t_s`` (its end once finished), rad."""
        return self._state(t_s)[0]
