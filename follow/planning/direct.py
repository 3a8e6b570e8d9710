"""``direct``: the IK of the goal (the branch nearest the previous setpoint) is the setpoint every cycle."""

from __future__ import annotations

import logging

import numpy as np

from follow.frames import FloatArray
from follow.kinematics import URModel
from follow.profile import PlannerConfig, RobotConfig, SafetyConfig
from follow.safety import model_with_robot_limits

log = logging.getLogger(__name__)


class DirectPlanner:
    """Setpoint = ``ik_nearest(goal, previous setpoint)``; an unreachable or non-finite goal keeps the last good one.

    Attributes:
        rejected_goals: how many goals had no IK solution inside the joint limits (or were not finite).
    """

    def __init__(self, config: PlannerConfig, model: URModel, robot: RobotConfig, safety: SafetyConfig) -> None:
        self.config = config
        self.model = model_with_robot_limits(robot, model)
        self.rejected_goals = 0
        self._q_goal = np.zeros(6)

    def reset(self, q_rad: FloatArray, t_s: float) -> None:
        """Hold ``q_rad`` until the first goal."""
        self._q_goal = np.array(q_rad, dtype=np.float64)

    def set_goal(self, T_base_tool_goal: FloatArray | None, t_s: float) -> None:
        """Solve the goal's IK nearest the current setpoint; keep the last good one when there is none."""
        if T_base_tool_goal is None:
            return
        T = np.asarray(T_base_tool_goal, dtype=np.float64)
        q = self.model.ik_nearest(T, self._q_goal) if T.shape == (4, 4) else None
        if q is None:
            self.rejected_goals += 1
            log.debug("goal at t=%.3f s has no IK solution inside the joint limits; keeping the last one", t_s)
            return
        self._q_goal = q

    def update(self, q_actual_rad: FloatArray, t_s: float) -> FloatArray:
        """The IK of the current (or last good) goal, rad."""
        return self._q_goal.copy()
