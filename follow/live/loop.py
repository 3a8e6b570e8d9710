"""The loop-process side of a live session: what :class:`follow.live.control.ControlLoop` builds inside its own
process — the robot (the real-time paced simulator or ur_rtde), the profile's planner and envelope at the robot's
real rate — as picklable factories (:func:`loop_spec`), and the optional move to the start joints.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from typing import TYPE_CHECKING

import numpy as np

from follow.frames import FloatArray
from follow.live.control import LoopSpec
from follow.pacing import PacedCycles, PeriodicPacer
from follow.profile import Profile, RobotConfig
from follow.robots.base import SKIP_START_CYCLES, Robot, RobotState

if TYPE_CHECKING:
    from follow.planning import Planner
    from follow.safety import SafetyEnvelope

log = logging.getLogger(__name__)

PERIOD_KEY = "control_period_s"  # RobotState.extra key: the period the robot really runs at (s)
MOVE_TO_START_SPEED_RAD_S = 0.3  # --move-to-start: a slow joint move (the pendant's moveJ default is 1.05 rad/s)
MOVE_TO_START_ACCEL_RAD_S2 = 0.5


class PacedSimRobot(PacedCycles):
    """The simulated UR (:class:`follow.robots.sim.SimRobot`) paced in wall time: ``wait_cycle`` sleeps to the next
    period boundary (absolute deadlines; an overrun after the first ``SKIP_START_CYCLES`` cycles counts the periods
    lost in ``missed_cycles``) before the plant advances one period, so the simulator runs in real time at
    ``robot.control_period_s``. ``cycles`` / ``missed_cycles``: :class:`follow.pacing.PacedCycles`."""

    def __init__(self, config: RobotConfig) -> None:
        from follow.robots.sim import SimRobot

        self.sim = SimRobot(config)
        self._period_s = float(config.control_period_s)
        self._pacer = PeriodicPacer(self._period_s, skip_first=SKIP_START_CYCLES)  # it raises priority after cycle 1
        self._state = self._mark(self.sim.state())

    def _mark(self, state: RobotState) -> RobotState:
        state.extra[PERIOD_KEY] = self._period_s
        return state

    @property
    def control_period_s(self) -> float:
        """The simulated control period, s."""
        return self._period_s

    def state(self) -> RobotState:
        """The state after the last cycle."""
        return self._state

    def command(self, q_rad: FloatArray) -> FloatArray:
        """One joint setpoint (rad) for the next period; returns what was sent."""
        return self.sim.command(q_rad)

    def wait_cycle(self) -> RobotState:
        """Sleep to the next period boundary, then advance the plant one period."""
        self._pacer.wait()
        self._state = self._mark(self.sim.wait_cycle())
        return self._state

    def move_to(self, q_rad: FloatArray, speed_rad_s: float = 0.3, accel_rad_s2: float = 0.5) -> RobotState:
        """Simulated blocking moveJ: the arm is at ``q_rad`` at rest (at once; speed and acceleration unused)."""
        self.sim.reset(np.asarray(q_rad, dtype=np.float64), self.sim.state().t_s)
        self._pacer.restart()
        self._state = self._mark(self.sim.state())
        return self._state

    def stop(self) -> None:
        """Decelerate to rest (simulated stopJ)."""
        self.sim.stop()

    def close(self) -> None:
        """Release the simulator (idempotent)."""
        self.sim.close()


def route_native_output(log_level: int) -> None:
    """In the control loop's own process: send what native code (ur_rtde's C++ prints) writes to file descriptors
    1 and 2 into logging (logger ``follow.robots.ur_rtde``, INFO), so a fault reads as the engine's one line and
    ``--json`` stdout stays clean; the process' Python logging goes to the original stderr at ``log_level``."""
    import multiprocessing
    import os
    import sys

    if multiprocessing.parent_process() is None:  # thread mode: never take over the main process' terminal
        return
    terminal = os.fdopen(os.dup(2), "w", buffering=1)
    sys.stderr = terminal
    if not logging.getLogger().handlers:
        logging.basicConfig(level=log_level, stream=terminal, format="%(levelname)s %(name)s: %(message)s")
    read_fd, write_fd = os.pipe()
    os.dup2(write_fd, 1)
    os.dup2(write_fd, 2)
    os.close(write_fd)
    native = logging.getLogger("follow.robots.ur_rtde")

    def forward() -> None:
        with os.fdopen(read_fd, "r", errors="replace") as pipe:
            for line in pipe:
                if line.strip():
                    native.info("%s", line.rstrip())

    threading.Thread(target=forward, name="follow-native-output", daemon=True).start()


def open_live_robot(config: RobotConfig, log_level: int = logging.WARNING) -> Robot:
    """The loop's robot factory: the wall-clock paced simulator for ``sim``, the backend for anything else; the
    first state carries the real control period in ``extra["control_period_s"]`` for the planner and envelope.
    ``log_level``: the engine's logging level, for the loop's own process."""
    route_native_output(log_level)
    if config.type == "sim":
        return PacedSimRobot(config)
    from follow.robots import open_robot

    robot = open_robot(config)
    robot.state().extra[PERIOD_KEY] = robot.control_period_s
    return robot


def robot_at_rate(config: RobotConfig, state: RobotState) -> RobotConfig:
    """``config`` with ``control_period_s`` set to the period the opened robot really runs at."""
    period_s = state.extra.get(PERIOD_KEY)
    if period_s is None or period_s == config.control_period_s:
        return config
    return dataclasses.replace(config, control_period_s=float(period_s))


class FreshGoalPlanner:
    """Forwards only changed goals to the planner.

    The engine republishes the current goal with every frame that has a target, so the loop knows the target is fresh
    (the envelope's stale-target halt) even when the mapping's deadband kept the goal still; the planner itself sees a
    goal only when it changed, exactly as in ``follow replay``.
    """

    def __init__(self, planner: Planner) -> None:
        self.planner = planner
        self._last: FloatArray | None = None

    def set_goal(self, T_base_tool_goal: FloatArray | None, t_s: float) -> None:
        """Forward a goal that differs from the previous one."""
        if T_base_tool_goal is not None and self._last is not None and np.array_equal(T_base_tool_goal, self._last):
            return
        if T_base_tool_goal is not None:
            self._last = np.array(T_base_tool_goal, dtype=np.float64)
        self.planner.set_goal(T_base_tool_goal, t_s)

    def update(self, q_actual_rad: FloatArray, t_s: float) -> FloatArray:
        """The planner's setpoint for this cycle (6,), rad."""
        q: FloatArray = self.planner.update(q_actual_rad, t_s)
        return q


def _warm_loop_kernels(profile: Profile, robot: RobotConfig, q0_rad: FloatArray) -> None:
    """Run a throwaway planner and envelope for a few cycles so no JIT compile lands in the first real cycles."""
    from follow.kinematics import model_by_name, warm_up
    from follow.planning import make_planner
    from follow.safety import SafetyEnvelope

    warm_up()
    model = model_by_name(robot.model)
    planner = make_planner(profile.planner, model, robot, profile.safety)
    envelope = SafetyEnvelope(profile.safety, robot, model)
    planner.reset(q0_rad, 0.0)
    envelope.reset(q0_rad, 0.0)
    T = model.fk(q0_rad)
    T[2, 3] += 0.005
    planner.set_goal(T, 0.0)
    for k in range(1, 4):
        t_s = k * robot.control_period_s
        envelope.filter(planner.update(q0_rad, t_s), t_s, 0.0)


def live_planner(profile: Profile, state: RobotState) -> FreshGoalPlanner:
    """The loop's planner factory: the profile's planner at the robot's real rate, started at ``state``."""
    from follow.kinematics import model_by_name
    from follow.planning import make_planner

    robot = robot_at_rate(profile.robot, state)
    q0 = np.asarray(state.q_rad, dtype=np.float64)
    _warm_loop_kernels(profile, robot, q0)
    planner = make_planner(profile.planner, model_by_name(robot.model), robot, profile.safety)
    planner.reset(q0, time.monotonic())
    return FreshGoalPlanner(planner)


def live_envelope(profile: Profile, state: RobotState) -> SafetyEnvelope:
    """The loop's envelope factory: the profile's safety envelope at the robot's real rate, reset at ``state``
    (a :class:`follow.errors.SafetyError` when the arm starts outside the envelope)."""
    from follow.kinematics import model_by_name
    from follow.safety import SafetyEnvelope

    robot = robot_at_rate(profile.robot, state)
    envelope = SafetyEnvelope(profile.safety, robot, model_by_name(robot.model))
    envelope.reset(np.asarray(state.q_rad, dtype=np.float64), time.monotonic())
    return envelope


def start_joints(profile: Profile) -> tuple[float, ...]:
    """``robot.q_start_deg`` in rad, checked against the envelope (a SafetyError names what is outside it)."""
    from follow.kinematics import model_by_name
    from follow.safety import SafetyEnvelope

    q = np.deg2rad(np.asarray(profile.robot.q_start_deg, dtype=np.float64))
    SafetyEnvelope(profile.safety, profile.robot, model_by_name(profile.robot.model)).check_configuration(q)
    return tuple(float(v) for v in q)


def loop_spec(profile: Profile, move_to_start: bool = False) -> LoopSpec:
    """The control loop of a live session (picklable: partials of this module's functions); with ``move_to_start``
    the loop first moves the arm to ``robot.q_start_deg`` (moveJ at ``MOVE_TO_START_SPEED_RAD_S``)."""
    import functools

    level = logging.getLogger().getEffectiveLevel()
    return LoopSpec(robot_factory=functools.partial(open_live_robot, profile.robot, level),
                    planner_factory=functools.partial(live_planner, profile),
                    envelope_factory=functools.partial(live_envelope, profile),
                    start_q_rad=start_joints(profile) if move_to_start else None,
                    move_speed_rad_s=MOVE_TO_START_SPEED_RAD_S, move_accel_rad_s2=MOVE_TO_START_ACCEL_RAD_S2)
