"""A simulated UR arm in simulated time: a servoJ-like controller (default) or an ideal arm.

``robot.sim_plant``:

* ``servoj`` (default): the arm answers as a UR controller's servoJ does — a transport delay, then the
  lookahead/gain tracking law within the joint speed and acceleration limits (:mod:`follow.servoj`).
  ``robot.sim_latency_s`` is the command → motion delay that results (transport + ``servoj_lookahead_s``; 35 ms by
  default, what field reports give for a UR5), and the law uses the profile's ``servoj_lookahead_s`` and
  ``servoj_gain`` — the values the rtde backend sends a real controller.
* ``ideal``: the arm is where it was told to be, one period after it was told (after a pure delay of
  ``sim_latency_s``, 0: at once) — no dynamics, so it moves exactly as the envelope-bounded commands do. A stop
  decelerates within the acceleration limit. The baseline every figure of the realistic arm is shown beside.

Time is simulated: ``wait_cycle`` advances it by one period, so results never depend on the speed of the machine.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from follow.errors import SafetyError
from follow.frames import FloatArray
from follow.kinematics import URModel, model_by_name
from follow.profile import RobotConfig
from follow.robots.base import RobotState
from follow.servoj import ServoJPlant, servoj_params


class SimRobot:
    """UR simulator implementing the Robot protocol (see module docstring)."""

    def __init__(self, config: RobotConfig, model: URModel | None = None) -> None:
        self.config = config
        self.model = model if model is not None else model_by_name(config.model)
        self._dt = float(config.control_period_s)
        self._vmax = float(config.max_joint_speed_rad_s)
        self._amax = float(config.max_joint_accel_rad_s2)
        self._servoj: ServoJPlant | None = None
        if config.sim_plant == "servoj":
            self._servoj = ServoJPlant(servoj_params(config), np.zeros(6))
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
        if self._servoj is not None:
            self._servoj.reset(self._q)
        self._stopping = False
        self._closed = False
        self.commands_sent = 0

    @property
    def control_period_s(self) -> float:
        """Control period in seconds."""
        return self._dt

    @property
    def command_to_motion_s(self) -> float:
        """The simulated arm's command → motion delay on a ramp, s (what an identification should find)."""
        if self._servoj is not None:
            return self._servoj.params.command_to_motion_s
        return self._delay_cycles * self._dt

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
        if self._servoj is not None:
            self._servoj.command(q)
        elif self._delay_cycles:
            self._pending.append(q.copy())
            self._setpoint = self._pending.popleft()
        else:
            self._setpoint = q.copy()
        return q.copy()

    def wait_cycle(self) -> RobotState:
        """Advance the plant by one control period and return the new state."""
        if self._servoj is not None:
            plant = self._servoj
            if self._stopping:
                plant.stop(self._amax)
            plant.step()
            self._q, self._qd = plant.q_rad.copy(), plant.qd_rad_s.copy()
        else:
            self._ideal_step()
        self._cycle += 1
        self._t = self._t0 + self._cycle * self._dt
        return self.state()

    def _ideal_step(self) -> None:
        if self._stopping:  # stopJ: decelerate to rest within the acceleration limit
            a_dt = self._amax * self._dt
            self._qd = np.sign(self._qd) * np.maximum(np.abs(self._qd) - a_dt, 0.0)
            self._q = self._q + self._qd * self._dt
            return
        self._qd = (self._setpoint - self._q) / self._dt
        self._q = self._setpoint.copy()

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
