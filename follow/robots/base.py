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
    """A UR arm driven by joint setpoints at its control rate.

    ``command(q)`` sends one servoJ-style setpoint and returns what was actually sent; ``wait_cycle()`` advances to the
    next control cycle (the simulator advances its clock; a real robot blocks until the period elapsed) and returns
    the new state; ``stop()`` decelerates to rest; ``close()`` disconnects (safe to call twice).
    """

    @property
    def control_period_s(self) -> float: ...

    def state(self) -> RobotState: ...

    def command(self, q_rad: FloatArray) -> FloatArray: ...

    def wait_cycle(self) -> RobotState: ...

    def stop(self) -> None: ...

    def close(self) -> None: ...
