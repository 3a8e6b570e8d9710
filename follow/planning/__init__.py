"""Planners: TCP goals → one joint setpoint per control cycle, behind one interface.

``direct`` (IK of the goal as the setpoint), ``cartesian`` (MoveIt computeCartesianPath semantics, executed
waypoint by waypoint), ``timeparam`` (the same path time-parameterised with toppra) and ``servo`` (jerk-limited
online tracking with ruckig). The engine calls, every ``robot.control_period_s``::

    planner.set_goal(T_base_tool_goal or None, t)   # when a frame was processed (None: no fresh target)
    q_set = planner.update(q_actual, t)
    decision = envelope.filter(q_set, t, last_target_t)

Setpoints are never trusted: the :class:`follow.safety.SafetyEnvelope` filters every one of them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

from follow.errors import ConfigError
from follow.frames import FloatArray
from follow.kinematics import URModel
from follow.profile import PlannerConfig, RobotConfig, SafetyConfig


@runtime_checkable
class Planner(Protocol):
    """Turns TCP goals (controller base frame, m) into joint setpoints (rad), one per control cycle."""

    def reset(self, q_rad: FloatArray, t_s: float) -> None:
        """Start at rest at joints ``q_rad`` (6,), time ``t_s``; forget every goal."""
        ...

    def set_goal(self, T_base_tool_goal: FloatArray | None, t_s: float) -> None:
        """A new goal pose (4, 4) perceived at ``t_s``; None when this frame gave no fresh target."""
        ...

    def update(self, q_actual_rad: FloatArray, t_s: float) -> FloatArray:
        """The joint setpoint (6,), rad, for the control cycle at ``t_s``."""
        ...


def _direct(config: PlannerConfig, model: URModel, robot: RobotConfig, safety: SafetyConfig) -> Planner:
    from follow.planning.direct import DirectPlanner

    return DirectPlanner(config, model, robot, safety)


def _cartesian(config: PlannerConfig, model: URModel, robot: RobotConfig, safety: SafetyConfig) -> Planner:
    from follow.planning.cartesian import CartesianPlanner

    return CartesianPlanner(config, model, robot, safety)


def _timeparam(config: PlannerConfig, model: URModel, robot: RobotConfig, safety: SafetyConfig) -> Planner:
    from follow.planning.timeparam import TimeParamPlanner

    return TimeParamPlanner(config, model, robot, safety)


def _servo(config: PlannerConfig, model: URModel, robot: RobotConfig, safety: SafetyConfig) -> Planner:
    from follow.planning.servo import ServoPlanner

    return ServoPlanner(config, model, robot, safety)


PLANNERS: dict[str, Callable[[PlannerConfig, URModel, RobotConfig, SafetyConfig], Planner]] = {
    "direct": _direct,
    "cartesian": _cartesian,
    "timeparam": _timeparam,
    "servo": _servo,
}


def make_planner(config: PlannerConfig, model: URModel, robot: RobotConfig, safety: SafetyConfig) -> Planner:
    """The planner the profile's ``planner.type`` names, for ``model`` within the robot's and envelope's limits."""
    try:
        factory = PLANNERS[config.type]
    except KeyError:
        raise ConfigError(f"planner.type: unknown planner {config.type!r}",
                          f"use one of {', '.join(PLANNERS)}") from None
    return factory(config, model, robot, safety)
