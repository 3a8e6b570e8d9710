"""How a UR controller's servoJ moves the joints: the plant of the simulated arm, of the fake controller, and the
model the safety envelope predicts the arm with.

UR does not publish servoJ's control law. Its manual says the gain "works the same way as the P-term of a PID
controller" and the lookahead "projects the current position forward in time with the current velocity"; the common
reading of that (UR forum) is, per joint,

    q̈ = gain · (q_target − q − lookahead · q̇)

with ``q_target`` the latest servoJ target as the controller sees it — after a pure transport delay (RTDE, the
controller's own pipeline: 2–3 cycles, 4–6 ms, measured on a UR10e) — and the acceleration and speed bounded by
the joint's limits. On a ramp this law lags by exactly ``lookahead`` (q̈ = 0 ⇒ q_target − q = lookahead · q̇), so the
arm answers a command ``transport + lookahead`` later: 5 ms + 0.03 s = 35 ms with the lookahead of UR's own client
library and ROS drivers (gain 2000, lookahead 0.03 s), the ≈ 34–35 ms measured on a UR10e and a UR5 (field reports;
sources in ``docs/hardware.md``). At gain 2000 / lookahead 0.03 the law is a second-order system with damping ≈ 0.67:
it overshoots a little, as users report of the position interface.

Speed 180 °/s on every joint is UR's published limit; no acceleration limit is published (ur_rtde clamps its
requests at 40 rad/s², which is used here). The plant integrates the law with semi-implicit Euler at most 2 ms a
step (a 125 Hz CB3 period is split into four). Pure: numpy only; time is the caller's (``step`` advances one period).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numba
import numpy as np

from follow.frames import FloatArray
from follow.profile import RobotConfig

PUBLISHED_MAX_JOINT_SPEED_RAD_S = math.pi  # 180 °/s, every joint of the UR5 / UR5e (UR's data sheets)
ASSUMED_MAX_JOINT_ACCEL_RAD_S2 = 40.0  # not published by UR; ur_rtde's clamp on requested accelerations
DEFAULT_TRANSPORT_DELAY_S = 0.005  # RTDE + controller pipeline, 2–3 cycles at 500 Hz (UR client library issue #86)
MAX_SUBSTEP_S = 0.002  # integration step of the law


@numba.njit(cache=True)
def servoj_advance(q: FloatArray, qd: FloatArray, target: FloatArray, gain: float, lookahead_s: float, h_s: float,
                   n_sub: int, vmax: float, amax: float) -> None:  # pragma: no cover
    """Advance joints ``q`` / speeds ``qd`` (in place; rad, rad/s) by ``n_sub`` substeps of ``h_s`` s under the law
    ``q̈ = gain·(target − q − lookahead·q̇)``, acceleration within ±``amax``, speed within ±``vmax`` (semi-implicit
    Euler)."""
    for _ in range(n_sub):
        for j in range(q.shape[0]):
            a = gain * (target[j] - q[j] - lookahead_s * qd[j])
            a = min(max(a, -amax), amax)
            v = min(max(qd[j] + a * h_s, -vmax), vmax)
            qd[j] = v
            q[j] += v * h_s


_compiled = [False]


def warm_up() -> None:
    """Compile (or load from numba's cache) the law's kernel now, so that no JIT time lands in a control cycle or a
    fake controller's tick; every plant and lead guard calls it when built."""
    if not _compiled[0]:
        servoj_advance(np.zeros(6), np.zeros(6), np.zeros(6), 1.0, 0.03, 0.002, 1, 1.0, 1.0)
        _compiled[0] = True


@dataclass(frozen=True)
class ServoJParams:
    """The plant's parameters.

    Attributes:
        period_s: the controller period (s): 0.002 e-Series, 0.008 CB3.
        transport_delay_s: pure delay from a command to the law's input (s), rounded to whole periods.
        lookahead_s: servoJ's lookahead (s), 0.03–0.2 (URScript manual).
        gain: servoJ's gain (1/s² in this law), 100–2000 (URScript manual).
        max_speed_rad_s: joint speed limit (rad/s).
        max_accel_rad_s2: joint acceleration limit (rad/s²).
    """

    period_s: float
    transport_delay_s: float = DEFAULT_TRANSPORT_DELAY_S
    lookahead_s: float = 0.03
    gain: float = 2000.0
    max_speed_rad_s: float = PUBLISHED_MAX_JOINT_SPEED_RAD_S
    max_accel_rad_s2: float = ASSUMED_MAX_JOINT_ACCEL_RAD_S2

    @property
    def delay_cycles(self) -> int:
        """The transport delay in whole controller periods."""
        return max(0, math.floor(self.transport_delay_s / self.period_s + 0.5))

    @property
    def command_to_motion_s(self) -> float:
        """The arm's steady lag behind a ramp of commands, s: transport (in whole periods) + lookahead, + half a period
        less one substep when a period is split (the target holds for the whole period while the joints move)."""
        _, h = self.substeps
        return self.delay_cycles * self.period_s + self.lookahead_s + 0.5 * (self.period_s - h)

    @property
    def substeps(self) -> tuple[int, float]:
        """(substeps per period, substep length s): at most ``MAX_SUBSTEP_S`` each."""
        n = max(1, math.ceil(self.period_s / MAX_SUBSTEP_S - 1e-9))
        return n, self.period_s / n


def servoj_params(config: RobotConfig, transport_delay_s: float | None = None) -> ServoJParams:
    """The servoJ plant of a profile's robot section: its period, lookahead, gain and joint speed limit, UR's
    (unpublished; ur_rtde's clamp) 40 rad/s² — at least the profile's acceleration limit — and a transport delay of
    ``transport_delay_s`` (default: ``sim_latency_s − servoj_lookahead_s``, what the simulated arm uses)."""
    if transport_delay_s is None:
        transport_delay_s = max(0.0, config.sim_latency_s - config.servoj_lookahead_s)
    return ServoJParams(period_s=float(config.control_period_s), transport_delay_s=transport_delay_s,
                        lookahead_s=config.servoj_lookahead_s, gain=config.servoj_gain,
                        max_speed_rad_s=config.max_joint_speed_rad_s,
                        max_accel_rad_s2=max(ASSUMED_MAX_JOINT_ACCEL_RAD_S2, config.max_joint_accel_rad_s2))


class ServoJPlant:
    """Six joints under servoJ (see the module docstring).

    ``command(q)`` queues a target; ``step()`` advances one controller period: the target that has come through the
    transport delay becomes the law's target and the joints move under it. ``stop(a)`` decelerates to rest at
    ``a`` rad/s² (stopJ); a later ``command`` resumes servoing.
    """

    def __init__(self, params: ServoJParams, q_rad: FloatArray) -> None:
        warm_up()
        self.params = params
        self._n_sub, self._h = params.substeps
        self.reset(q_rad)

    def reset(self, q_rad: FloatArray) -> None:
        """At rest at ``q_rad`` (6,), rad; the transport queue filled with that target."""
        self.q_rad = np.asarray(q_rad, dtype=np.float64).copy()
        self.qd_rad_s = np.zeros(6)
        self.target_rad = self.q_rad.copy()
        self._queue: deque[FloatArray] = deque([self.q_rad.copy()] * self.params.delay_cycles)
        self._stop_accel: float | None = None

    def command(self, q_rad: FloatArray) -> None:
        """A servoJ target (6,), rad, for the next period (it reaches the law after the transport delay)."""
        self._stop_accel = None
        self._queue.append(np.asarray(q_rad, dtype=np.float64).copy())

    def stop(self, accel_rad_s2: float) -> None:
        """Decelerate every joint to rest at ``accel_rad_s2`` (rad/s²), pending targets dropped."""
        self._stop_accel = min(max(float(accel_rad_s2), 1e-3), self.params.max_accel_rad_s2)
        self._queue = deque([self.q_rad.copy()] * self.params.delay_cycles)

    @property
    def at_rest(self) -> bool:
        """True when no joint moves faster than 1e-4 rad/s."""
        return bool(np.all(np.abs(self.qd_rad_s) < 1e-4))

    def step(self) -> None:
        """Advance one controller period."""
        p = self.params
        if self._stop_accel is not None:
            self._brake(self._stop_accel)
            return
        while len(self._queue) > p.delay_cycles:
            self.target_rad = self._queue.popleft()
        q, qd = self.q_rad.copy(), self.qd_rad_s.copy()
        servoj_advance(q, qd, self.target_rad, p.gain, p.lookahead_s, self._h, self._n_sub, p.max_speed_rad_s,
                       p.max_accel_rad_s2)
        self.q_rad, self.qd_rad_s = q, qd

    def _brake(self, accel: float) -> None:
        """One period of a stop at ``accel``: each joint's speed toward 0 by at most accel·h per substep."""
        h = self._h
        q, qd = self.q_rad, self.qd_rad_s
        for _ in range(self._n_sub):
            qd = np.sign(qd) * np.maximum(np.abs(qd) - accel * h, 0.0)
            q = q + qd * h
        self.q_rad, self.qd_rad_s = q, qd
        self.target_rad = q.copy()
