"""Straight-line Cartesian paths in joint space, with MoveIt computeCartesianPath's semantics.

The TCP moves on a straight line from the start pose to the goal (orientation by slerp) in steps of at most
``eef_step_m``; each waypoint's IK is the branch nearest the previous waypoint; a waypoint without IK ends the path
there. The jump test (MoveIt's relative joint-space jump threshold): with d_i the joint-space distance (sum of the
absolute joint differences) between consecutive states, start included, and d̄ their mean, the path is truncated
before the first step with d_i > ``jump_threshold`` · d̄; ``jump_threshold`` 0 disables the test.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follow.frames import FloatArray
from follow.kinematics import URModel


@dataclass
class CartesianPath:
    """A joint-space path: ``q_rad`` (n, 6) with the start as row 0; ``fraction`` of the line achieved (0–1)."""

    q_rad: FloatArray
    fraction: float
    truncated_by: str = ""


def _quat_from_matrix(R: FloatArray) -> FloatArray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    v = np.array(q)
    return v / np.linalg.norm(v)  # type: ignore[no-any-return]


def _matrix_from_quat(q: FloatArray) -> FloatArray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _slerp(q0: FloatArray, q1: FloatArray, s: float) -> FloatArray:
    dot = float(np.dot(q0, q1))
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        v = q0 + s * (q1 - q0)
        return v / np.linalg.norm(v)  # type: ignore[no-any-return]
    th = math.acos(dot)
    return (math.sin((1 - s) * th) * q0 + math.sin(s * th) * q1) / math.sin(th)  # type: ignore[no-any-return]


def interpolate_poses(T_start: FloatArray, T_goal: FloatArray, eef_step_m: float) -> list[FloatArray]:
    """Poses from ``T_start`` (excluded) to ``T_goal`` (included), at most ``eef_step_m`` apart in position."""
    dist = float(np.linalg.norm(T_goal[:3, 3] - T_start[:3, 3]))
    n = max(1, math.ceil(dist / eef_step_m - 1e-12))
    qa, qb = _quat_from_matrix(T_start[:3, :3]), _quat_from_matrix(T_goal[:3, :3])
    same_rot = bool(np.allclose(T_start[:3, :3], T_goal[:3, :3], atol=1e-12))
    out = []
    for k in range(1, n + 1):
        s = k / n
        T = np.eye(4)
        T[:3, 3] = (1 - s) * T_start[:3, 3] + s * T_goal[:3, 3]
        T[:3, :3] = T_goal[:3, :3] if same_rot else _matrix_from_quat(_slerp(qa, qb, s))
        out.append(T)
    return out


def jump_index(q_rad: FloatArray, jump_threshold: float) -> int | None:
    """Index of the first state (≥ 1) reached by a step larger than ``jump_threshold`` × the mean step, else None."""
    if jump_threshold <= 0.0 or len(q_rad) < 2:
        return None
    steps = np.sum(np.abs(np.diff(q_rad, axis=0)), axis=1)
    mean = float(np.mean(steps))
    if mean <= 0.0:
        return None
    over = np.flatnonzero(steps > jump_threshold * mean)
    return int(over[0]) + 1 if over.size else None


def cartesian_path(model: URModel, q_start_rad: FloatArray, T_goal: FloatArray, eef_step_m: float,
                   jump_threshold: float) -> CartesianPath:
    """The joint path of a straight TCP line from ``fk(q_start_rad)`` to ``T_goal`` (computeCartesianPath)."""
    q0 = np.asarray(q_start_rad, dtype=np.float64)
    poses = interpolate_poses(model.fk(q0), np.asarray(T_goal, dtype=np.float64), eef_step_m)
    qs = [q0]
    reason = ""
    for T in poses:
        q = model.ik_nearest(T, qs[-1])
        if q is None:
            reason = "ik"
            break
        qs.append(q)
    path = np.array(qs)
    cut = jump_index(path, jump_threshold)
    if cut is not None:
        path = path[:cut]
        reason = "jump_threshold"
    return CartesianPath(path, (len(path) - 1) / len(poses), reason)
