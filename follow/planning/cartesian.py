"""``cartesian``: the thesis' first method — computeCartesianPath to each new goal, executed waypoint by waypoint.

Each new goal plans a straight TCP line from the robot's actual joints (MoveIt plans from the current state) at
``eef_step_m`` with the jump test (``jump_threshold``; the thesis' best j = 1.7). The setpoint is the current
waypoint until the actual joints are within ``waypoint_tolerance_rad`` of it (every joint), then the next one.
"""

from __future__ import annotations

import logging

import numpy as np

from follow.frames import FloatArray
from follow.kinematics import URModel
from follow.planning.path import cartesian_path
from follow.profile import PlannerConfig, RobotConfig, SafetyConfig
from follow.safety import model_with_robot_limits

log = logging.getLogger(__name__)


class CartesianPlanner:
    """Waypoint-by-waypoint execution of computeCartesianPath plans.

    Attributes:
        plans: plans made; truncated: plans cut short by an IK failure or the jump test; rejected_goals: goals
        with no path at all (not finite, or not even one waypoint).
    """

    def __init__(self, config: PlannerConfig, model: URModel, robot: RobotConfig, safety: SafetyConfig) -> None:
        self.config = config
        self.model = model_with_robot_limits(robot, model)
        self.plans = 0
        self.truncated = 0
        self.rejected_goals = 0
        self._path = np.zeros((1, 6))
        self._index = 0
        self._q_actual = np.zeros(6)

    def reset(self, q_rad: FloatArray, t_s: float) -> None:
        """Hold ``q_rad`` until the first goal."""
        q = np.array(q_rad, dtype=np.float64)
        self._path = q[None, :].copy()
        self._index = 0
        self._q_actual = q

    def set_goal(self, T_base_tool_goal: FloatArray | None, t_s: float) -> None:
        """Plan from the last actual joints to the goal; the new path replaces the one being executed."""
        if T_base_tool_goal is None:
            return
        T = np.asarray(T_base_tool_goal, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            self.rejected_goals += 1
            return
        path = cartesian_path(self.model, self._q_actual, T, self.config.eef_step_m, self.config.jump_threshold)
        self.plans += 1
        if path.truncated_by:
            self.truncated += 1
            log.debug("cartesian path truncated (%s) at %.0f %%", path.truncated_by, 100 * path.fraction)
        if len(path.q_rad) < 2:
            self.rejected_goals += 1
            return
        self._path = path.q_rad
        self._index = 1

    def update(self, q_actual_rad: FloatArray, t_s: float) -> FloatArray:
        """The current waypoint; advance when the actual joints reached it."""
        q_act = np.asarray(q_actual_rad, dtype=np.float64)
        if np.all(np.isfinite(q_act)):
            self._q_actual = q_act.copy()
            while (self._index < len(self._path) - 1
                   and float(np.max(np.abs(q_act - self._path[self._index]))) < self.config.waypoint_tolerance_rad):
                self._index += 1
        setpoint: FloatArray = self._path[self._index].copy()
        return setpoint
