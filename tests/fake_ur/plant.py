"""A kinematic UR5 for the fake controller: joints track servoJ targets as a UR's servoJ does (the project's servoJ
plant law, :mod:`follow.servoj`, after a transport delay) and moveJ targets within speed and accel limits.

Units: rad, rad/s, rad/s², m. The TCP pose is UR's ``p[x, y, z, rx, ry, rz]`` (rotation vector) in the
controller's base frame, from the UR5 DH table (thesis Table B.1).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from follow.servoj import DEFAULT_TRANSPORT_DELAY_S, servoj_advance

FloatArray = NDArray[np.float64]

# UR5 DH parameters: d_i, a_i (m), alpha_i (rad).
UR5_D_M = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
UR5_A_M = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
UR5_ALPHA_RAD = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)


def fk_ur5(q_rad: FloatArray) -> FloatArray:
    """Base → tool flange 4×4 of the UR5 at joints ``q_rad`` (6,)."""
    T = np.eye(4)
    for theta, d, a, alpha in zip(q_rad, UR5_D_M, UR5_A_M, UR5_ALPHA_RAD, strict=True):
        ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
        A = np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0.0, sa, ca, d],
                      [0.0, 0.0, 0.0, 1.0]])
        T = T @ A
    return T


def rotvec_from_matrix(R: FloatArray) -> FloatArray:
    """Rotation vector (axis × angle, rad) of a 3×3 rotation matrix."""
    cos_angle = max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))
    angle = math.acos(cos_angle)
    if angle < 1e-9:
        return np.zeros(3)
    if math.pi - angle < 1e-6:
        axis = np.sqrt(np.maximum((np.diag(R) + 1.0) / 2.0, 0.0))
        i = int(np.argmax(axis))
        for j in range(3):
            if j != i and R[i, j] < 0:
                axis[j] = -axis[j]
        return np.asarray(axis / np.linalg.norm(axis) * angle)
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2.0 * math.sin(angle))
    return np.asarray(axis * angle)


def tcp_pose(q_rad: FloatArray) -> list[float]:
    """UR's pose vector [x, y, z, rx, ry, rz] (m, rad) of the flange at ``q_rad``."""
    T = fk_ur5(q_rad)
    return [*map(float, T[:3, 3]), *map(float, rotvec_from_matrix(T[:3, :3]))]


@dataclass
class Plant:
    """Joint-space kinematics with a tracking controller.

    Modes: ``idle`` (hold), ``servo`` (servoJ: the target reaches the law ``transport_delay_s`` later, then
    ``q̈ = gain·(target − q − lookahead·q̇)`` within the speed and acceleration limits), ``move``
    (go to ``target`` at ``speed``/``accel``), ``stop`` (decelerate at ``accel`` to rest), ``halt`` (a safety stop:
    decelerate at the hard limit).
    """

    q_rad: FloatArray = field(default_factory=lambda: np.radians([30.0, -90.0, 90.0, -90.0, -90.0, 0.0]))
    qd_rad_s: FloatArray = field(default_factory=lambda: np.zeros(6))
    target_rad: FloatArray = field(default_factory=lambda: np.zeros(6))
    mode: str = "idle"
    max_speed_rad_s: float = math.pi
    max_accel_rad_s2: float = 40.0
    speed_rad_s: float = math.pi
    accel_rad_s2: float = 40.0
    lookahead_s: float = 0.1
    gain: float = 300.0
    transport_delay_s: float = DEFAULT_TRANSPORT_DELAY_S
    period_s: float = 0.002
    _transit: deque[FloatArray] = field(default_factory=deque)

    def servo(self, target_rad: FloatArray, lookahead_s: float, gain: float = 300.0) -> None:
        """This period's servoJ target (the control script re-issues the latest one every period)."""
        if self.mode != "servo":  # entering servo: the law holds the arm until the first target came through
            self._transit.clear()
            self.target_rad = self.q_rad.copy()
        self.mode, self.lookahead_s, self.gain = "servo", lookahead_s, gain
        self._transit.append(np.asarray(target_rad, float))
        keep = max(0, math.floor(self.transport_delay_s / self.period_s + 0.5))
        while len(self._transit) > keep:
            self.target_rad = self._transit.popleft()

    def move(self, target_rad: FloatArray, speed_rad_s: float, accel_rad_s2: float) -> None:
        """Start a moveJ to ``target_rad``."""
        self.mode, self.target_rad = "move", np.asarray(target_rad, float)
        self.speed_rad_s = min(max(speed_rad_s, 1e-3), self.max_speed_rad_s)
        self.accel_rad_s2 = min(max(accel_rad_s2, 1e-3), self.max_accel_rad_s2)

    def stop(self, accel_rad_s2: float) -> None:
        """Decelerate to rest at ``accel_rad_s2``."""
        self.mode, self.accel_rad_s2 = "stop", min(max(accel_rad_s2, 1e-3), self.max_accel_rad_s2)

    def halt(self) -> None:
        """A safety stop: decelerate at the hard limit."""
        self.mode, self.accel_rad_s2 = "halt", self.max_accel_rad_s2

    @property
    def at_rest(self) -> bool:
        """True when no joint moves faster than 1e-4 rad/s."""
        return bool(np.all(np.abs(self.qd_rad_s) < 1e-4))

    @property
    def arrived(self) -> bool:
        """True when a moveJ reached its target and stopped."""
        return self.at_rest and bool(np.all(np.abs(self.target_rad - self.q_rad) < 1e-4))

    def step(self, dt_s: float) -> None:
        """Advance ``dt_s`` seconds."""
        if self.mode == "servo":
            n_sub = max(1, math.ceil(dt_s / 0.002 - 1e-9))
            q, qd = self.q_rad.copy(), self.qd_rad_s.copy()
            servoj_advance(q, qd, np.asarray(self.target_rad, float), self.gain, self.lookahead_s, dt_s / n_sub, n_sub,
                           self.max_speed_rad_s, self.max_accel_rad_s2)
            self.q_rad, self.qd_rad_s = q, qd
            return
        if self.mode == "move":
            err = self.target_rad - self.q_rad
            # speed that still allows stopping at the target: v = sqrt(2 a |e|)
            v_stop = np.sqrt(2.0 * self.accel_rad_s2 * np.abs(err))
            qd_want = np.sign(err) * np.minimum(np.minimum(v_stop, self.speed_rad_s), np.abs(err) / dt_s)
            accel = self.accel_rad_s2
        else:
            qd_want = np.zeros(6)
            accel = self.accel_rad_s2 if self.mode in ("stop", "halt") else self.max_accel_rad_s2
        dv = np.clip(qd_want - self.qd_rad_s, -accel * dt_s, accel * dt_s)
        self.qd_rad_s = self.qd_rad_s + dv
        self.q_rad = self.q_rad + self.qd_rad_s * dt_s
        if self.mode == "move" and np.all(np.abs(self.target_rad - self.q_rad) < 1e-5) and self.at_rest:
            self.q_rad = self.target_rad.copy()
            self.qd_rad_s = np.zeros(6)
