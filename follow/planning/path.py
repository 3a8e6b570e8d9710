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
from follow.geometry import matrix_to_quat, quat_to_matrix, slerp
from follow.kinematics import URModel


@dataclass
class CartesianPath:
    """A joint-space path: ``q_rad`` (n, 6) with the start as row 0; ``fraction`` of the line achieved (0–1)."""

    q_rad: FloatArray
    fraction: float
    truncated_by: str = ""


def interpolate_poses(T_start: FloatArray, T_goal: FloatArray, eef_step_m: float) -> list[FloatArray]:
    """Poses from ``T_start`` (excluded) to ``T_goal`` (included), at most ``eef_step_m`` apart in position."""
    dist = float(np.linalg.norm(T_goal[:3, 3] - T_start[:3, 3]))
    n = max(1, math.ceil(dist / eef_step_m - 1e-12))
    qa, qb = matrix_to_quat(T_start[:3, :3]), matrix_to_quat(T_goal[:3, :3])
    same_rot = bool(np.allclose(T_start[:3, :3], T_goal[:3, :3], atol=1e-12))
    out = []
    for k in range(1, n + 1):
        s = k / n
        T = np.eye(4)
        T[:3, 3] = (1 - s) * T_start[:3, 3] + s * T_goal[:3, 3]
        T[:3, :3] = T_goal[:3, :3] if same_rot else quat_to_matrix(*slerp(qa, qb, s))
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
