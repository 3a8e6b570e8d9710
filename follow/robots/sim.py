"""A simulated UR arm: kinematic plant tracking servoJ setpoints within joint speed and acceleration limits.

Each control period the plant moves every joint toward the latest setpoint as fast as its limits allow without
overshooting (velocity bounded by ``max_joint_speed_rad_s``, by the discrete-time braking speed √(2·a·|error|), and by
error / period so a reachable setpoint is reached in one period, as servoJ with ``time = period`` does); the
change of velocity per period is bounded by ``max_joint_accel_rad_s2``. An optional pure delay (``sim_latency_s``)
models the controller's command-to-motion latency. Time is simulated: ``wait_cycle`` advances it by one period, so
results never depend on the speed of the machine.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from follow.errors import SafetyError
from follow.frames import FloatArray
from follow.kinematics import URModel, model_by_name
from follow.profile import RobotConfig
from follow.robots.base import RobotState


class SimRobot:
    """Kinematic UR simulator implementing the Robot protocol (see module docstring)."""

    def __init__(self, config: RobotConfig, model: URModel | None = None) -> None:
        self.config = config
        self.model = model if model is not None else model_by_name(config.model)
        self._dt = float(config.control_period_s)
        self._vmax = float(config.max_joint_speed_rad_s)
        self._amax = float(config.max_joint_accel_rad_s2)
        self._delay_cycles = round(config.sim_latency_s / self._dt)
        self.reset(np.deg2rad(np.asarray(config.q_start_deg, dtype=np.float64)), 0.0)

    def reset(self, q_rad: FloatArray, t_s: float) -> None:
        """Place the arm at rest at ``q_rad`` at time ``t_s`` (s)."""
        self._t = float(t_s)
        self._cycle = 0
        self._t0 = float(t_s)
        self._q = np.asarray(q_rad, dtype=np.float64).copy()
        self._qd = np.zeros(6)
        self._setpoint = self._q.copy()
        self._pending: deque[FloatArray] = deque([self._q.copy()] * self._delay_cycles)
        self._stopping = False
        self._closed = False
        self.commands_sent = 0

    @property
    def control_period_s(self) -> float:
        """Control period in seconds."""
        return self._dt

    def state(self) -> RobotState:
        """Actual joints, velocities and TCP at the current simulated time."""
        return RobotState(t_s=self._t, q_rad=self._q.copy(), qd_rad_s=self._qd.copy(), T_base_tool=self.model.fk(self._q))

    def command(self, q_rad: FloatArray) -> FloatArray:
        """Take a joint setpoint (rad) for the next period; returns what was sent."""
        if self._closed:
            raise SafetyError("command sent to a closed simulated robot", "this is a bug in the caller")
        q = np.asarray(q_rad, dtype=np.float64)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise SafetyError(f"refused a non-finite or malformed joint setpoint {q!r}",
                              "every command must pass the safety envelope first")
        self._stopping = False
        self.commands_sent += 1
        if self._delay_cycles:
            self._pending.append(q.copy())
            self._setpoint = self._pending.popleft()
        else:
            self._setpoint = q.copy()
        return q.copy()

    def wait_cycle(self) -> RobotState:
        """Advance the plant by one control period and return the new state."""
        target = self._q if self._stopping else self._setpoint
        error = target - self._q
        # the fastest speed from which a discrete-time stop at amax still ends at the setpoint
        a_dt = self._amax * self._dt
        braking = a_dt * (np.sqrt(0.25 + 2.0 * np.abs(error) / (a_dt * self._dt)) - 0.5)
        speed = np.minimum.reduce([np.full(6, self._vmax), braking, np.abs(error) / self._dt])
        v_des = np.sign(error) * speed
        if self._stopping:
            v_des = np.zeros(6)
        dv = np.clip(v_des - self._qd, -self._amax * self._dt, self._amax * self._dt)
        self._qd = np.clip(self._qd + dv, -self._vmax, self._vmax)
        self._q = self._q + self._qd * self._dt
        self._cycle += 1
        self._t = self._t0 + self._cycle * self._dt
        return self.state()

    def stop(self) -> None:
        """Decelerate to rest within the acceleration limit (like stopJ)."""
        self._stopping = True
        self._pending = deque([self._q.copy()] * self._delay_cycles)
        for _ in range(int(np.ceil(self._vmax / (self._amax * self._dt))) + 2):
            if not np.any(self._qd):
                break
            self.wait_cycle()
        self._setpoint = self._q.copy()

    def close(self) -> None:
        """Disconnect (nothing to release); safe to call twice."""
        self._closed = True


def open_sim(config: RobotConfig) -> SimRobot:
    """Factory for ``robot.type: sim``."""
    return SimRobot(config)
