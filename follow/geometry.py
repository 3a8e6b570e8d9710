"""Rotations and rigid poses: the one set of conversions, and the one convention, of the whole code base.

Conventions:

* A rotation matrix ``R`` (3, 3) is proper orthonormal and maps coordinates of the rotated frame into the fixed one
  (``p_base = R_base_tool @ p_tool``); a transform ``T`` (4, 4) is ``[[R, t], [0, 0, 0, 1]]`` with ``t`` in metres.
* A quaternion is a unit quaternion in ROS order **(x, y, z, w)** (geometry_msgs/Quaternion, tf2, Eigen's
  ``coeffs()``, scipy's ``as_quat()``): the vector part first, the scalar last. It is the only order used in follow.
  ``q`` and ``−q`` are the same rotation; the quaternions made here have ``w ≥ 0``.
* A rotation vector ``(rx, ry, rz)`` is the unit axis times the angle, in rad (UR's "axis-angle", scipy's
  ``rotvec``, Rodrigues' parameters); the ones made here have an angle in [0, π].
* A UR pose ``(x, y, z, rx, ry, rz)`` is a position in m and a rotation vector in rad (``actual_TCP_pose``,
  URScript's ``p[…]``).

Every function works in scalar Python arithmetic on purpose: :func:`matrix_to_quat` and :func:`pose_to_matrix` run
in the control loop once per cycle (a few µs each), where a dozen small numpy calls would cost several times as much.
Pure: numpy and the math module only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from follow.frames import FloatArray

Quat = tuple[float, float, float, float]  # (x, y, z, w), unit
RotVec = tuple[float, float, float]  # axis × angle, rad
UrPose = tuple[float, float, float, float, float, float]  # (x, y, z) m, (rx, ry, rz) rad

SLERP_LINEAR_DOT = 0.9995  # above this |q0 · q1| slerp interpolates linearly and renormalizes (sin θ ≈ 0)


def _rows3(R: FloatArray | Sequence[Sequence[float]]) -> list[list[float]]:
    """The 3×3 rotation as nested Python floats (the top-left block of a 4×4 is accepted too)."""
    m = R if isinstance(R, np.ndarray) else np.asarray(R, dtype=np.float64)
    rows: list[list[float]] = m[:3, :3].tolist()
    return rows


def matrix_to_quat(R: FloatArray | Sequence[Sequence[float]]) -> Quat:
    """The unit quaternion (x, y, z, w) of a rotation matrix (3, 3), with ``w ≥ 0``.

    Shepperd's method: the largest of ``w, x, y, z`` is taken from the diagonal (so no small number is divided by)
    and the others from the off-diagonal sums, then the result is normalized. Accurate at every angle, 180° included.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = _rows3(R)
    tr = r00 + r11 + r22
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        x, y, z, w = (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, 0.25 * s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        x, y, z, w = 0.25 * s, (r01 + r10) / s, (r02 + r20) / s, (r21 - r12) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        x, y, z, w = (r01 + r10) / s, 0.25 * s, (r12 + r21) / s, (r02 - r20) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        x, y, z, w = (r02 + r20) / s, (r12 + r21) / s, 0.25 * s, (r10 - r01) / s
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    if w < 0:
        return -x, -y, -z, -w
    return x, y, z, w


def quat_to_matrix(x: float, y: float, z: float, w: float) -> FloatArray:
    """The rotation matrix (3, 3) of a unit quaternion given as its components (x, y, z, w).

    Not renormalized: give a unit quaternion (a message's or :func:`matrix_to_quat`'s).
    """
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _rodrigues(rx: float, ry: float, rz: float) -> tuple[tuple[float, float, float], ...]:
    """The rows of the rotation matrix of the rotation vector (rx, ry, rz) rad (Rodrigues' formula)."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if not angle > 1e-12:
        return (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
    kx, ky, kz = rx / angle, ry / angle, rz / angle
    s, c = math.sin(angle), math.cos(angle)
    v = 1.0 - c
    return ((c + kx * kx * v, kx * ky * v - kz * s, kx * kz * v + ky * s),
            (ky * kx * v + kz * s, c + ky * ky * v, ky * kz * v - kx * s),
            (kz * kx * v - ky * s, kz * ky * v + kx * s, c + kz * kz * v))


def rotvec_to_matrix(rx: float, ry: float, rz: float) -> FloatArray:
    """The rotation matrix (3, 3) of a rotation vector (rx, ry, rz): axis × angle, rad (Rodrigues' formula; a
    vector shorter than 1e-12 rad is the identity)."""
    return np.array(_rodrigues(float(rx), float(ry), float(rz)))


def matrix_to_rotvec(R: FloatArray | Sequence[Sequence[float]]) -> RotVec:
    """The rotation vector (rx, ry, rz) of a rotation matrix (3, 3): axis × angle in rad, the angle in [0, π].

    Through the quaternion (``angle = 2 atan2(|xyz|, w)``), which keeps full precision near 0 and near π. At exactly
    π both ``r`` and ``−r`` are the rotation; the one returned has the sign of :func:`matrix_to_quat`'s vector part.
    """
    x, y, z, w = matrix_to_quat(R)
    n = math.sqrt(x * x + y * y + z * z)
    if n == 0.0:
        return 0.0, 0.0, 0.0
    k = 2.0 * math.atan2(n, w) / n
    return x * k, y * k, z * k


def pose_to_matrix(pose: Sequence[float] | FloatArray) -> FloatArray:
    """A UR pose ``(x, y, z, rx, ry, rz)`` (m, rotation vector in rad) → the transform (4, 4) (Rodrigues, in scalar
    arithmetic: this runs every control cycle)."""
    x, y, z, rx, ry, rz = (float(v) for v in pose[:6])
    R = _rodrigues(rx, ry, rz)
    return np.array([(*R[0], x), (*R[1], y), (*R[2], z), (0.0, 0.0, 0.0, 1.0)])


def matrix_to_pose(T: FloatArray | Sequence[Sequence[float]]) -> UrPose:
    """A transform (4, 4) → the UR pose ``(x, y, z, rx, ry, rz)`` (m, rotation vector in rad, angle in [0, π])."""
    m = T if isinstance(T, np.ndarray) else np.asarray(T, dtype=np.float64)
    rx, ry, rz = matrix_to_rotvec(m)
    return float(m[0, 3]), float(m[1, 3]), float(m[2, 3]), rx, ry, rz


def slerp(q0: Sequence[float], q1: Sequence[float], s: float) -> Quat:
    """Spherical linear interpolation between unit quaternions (x, y, z, w): ``q0`` at ``s = 0``, ``q1`` at 1.

    Takes the shorter arc (``q1`` is negated when ``q0 · q1 < 0``); where the two are within ≈ 1.8° (``q0 · q1 >``
    :data:`SLERP_LINEAR_DOT`) it interpolates linearly and renormalizes. The result's sign is not made ``w ≥ 0``.
    """
    x0, y0, z0, w0 = (float(v) for v in q0)
    x1, y1, z1, w1 = (float(v) for v in q1)
    dot = x0 * x1 + y0 * y1 + z0 * z1 + w0 * w1
    if dot < 0.0:
        x1, y1, z1, w1, dot = -x1, -y1, -z1, -w1, -dot
    if dot > SLERP_LINEAR_DOT:
        x, y, z, w = x0 + s * (x1 - x0), y0 + s * (y1 - y0), z0 + s * (z1 - z0), w0 + s * (w1 - w0)
        n = math.sqrt(x * x + y * y + z * z + w * w)
        return x / n, y / n, z / n, w / n
    th = math.acos(dot)
    a, b, st = math.sin((1 - s) * th), math.sin(s * th), math.sin(th)
    return (a * x0 + b * x1) / st, (a * y0 + b * y1) / st, (a * z0 + b * z1) / st, (a * w0 + b * w1) / st
