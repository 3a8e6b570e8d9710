"""The Robot protocol every backend implements, and the state it reports."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from follow.frames import FloatArray

SKIP_START_CYCLES = 5  # the first cycles include arming the watchdog (one command round trip): not counted as missed


@dataclass
class RobotState:
    """What the controller reports each cycle.

    Attributes:
        t_s: controller time in seconds (for ``sim``, the recording's clock).
        q_rad: actual joint positions (6,), rad.
        qd_rad_s: actual joint velocities (6,), rad/s.
        T_base_tool: actual TCP pose (4, 4) in the controller's base frame (m).
        safety_mode: 1 normal, 3 protective stop, … (RTDE's safety_mode).
        runtime_state: 2 playing, 1 stopped, … (RTDE's runtime_state).
    """

    t_s: float
    q_rad: FloatArray
    qd_rad_s: FloatArray
    T_base_tool: FloatArray
    safety_mode: int = 1
    runtime_state: int = 2
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def tcp_m(self) -> FloatArray:
        """TCP position (3,) in the base frame, m."""
        return np.asarray(self.T_base_tool[:3, 3])


@runtime_checkable
class Robot(Protocol):
    """A UR arm driven by joint setpoints at its control rate: what a robot backend implements.

    A backend is a class with the six members below and a factory ``open_<name>(config: RobotConfig) -> Robot``
    registered in :data:`follow.robots.BACKENDS`; the factory connects and checks the arm (raising a
    :class:`follow.errors.DeviceError` or :class:`follow.errors.SafetyError` that names the fix), so :meth:`state`
    is valid at once. Joints are in rad (rad/s), in UR order base → wrist 3; poses in the controller's base frame, m.

    The caller's cycle is ``state()`` → plan → ``command(q)`` → ``wait_cycle()``, once per ``control_period_s``.
    Faults (a protective or emergency stop, a stopped program, a lost link) are raised as a
    :class:`follow.errors.SafetyError` / :class:`follow.errors.DeviceError` from ``command`` or ``wait_cycle`` at
    the first cycle that sees them; the caller then calls ``stop()`` and ``close()``.

    Optional members the live loop uses when a backend has them: ``move_to(q_rad, speed_rad_s, accel_rad_s2) ->
    RobotState`` (a blocking joint move before servoing starts) and ``missed_cycles`` (periods lost to overruns,
    e.g. :class:`follow.pacing.PacedCycles`).
    """

    @property
    def control_period_s(self) -> float:
        """The control period, s (1/500 on a UR e-Series, 1/125 on a CB3; ``robot.control_period_s`` when
        simulated). Constant while the robot is open."""
        ...

    def state(self) -> RobotState:
        """The latest state (as of the last :meth:`wait_cycle`, or the open): no I/O, cheap to call often."""
        ...

    def command(self, q_rad: FloatArray) -> FloatArray:
        """Send one servoJ-style joint setpoint (6,), rad, for the arm to reach by the next period; return the
        joints actually sent (6,), rad. Refuse (raise) a command that is not 6 finite numbers."""
        ...

    def wait_cycle(self) -> RobotState:
        """Advance to the next control cycle and return its state: the simulator steps its clock by one period;
        a real robot blocks until the next period boundary (absolute deadlines, no drift), then reads the
        controller. Raises on a fault the new state shows."""
        ...

    def stop(self) -> None:
        """Decelerate to rest within the acceleration limits (stopJ); never raises — it runs in ``finally``
        blocks — and is safe to call when already stopped."""
        ...

    def close(self) -> None:
        """Release the connection (after :meth:`stop`); safe to call twice."""
        ...
