"""Camera → robot: relative motion of the target, axis map or extrinsic, smoothing, deadband, workspace clamp.

The thesis' set-up (section 4.1.1): Δp_robot = M · Δp_camera with M = [[1,0,0],[0,0,−1],[0,1,0]]; the robot goal is
its start TCP plus the mapped motion of the target since the first frame. The orientation stays the start one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from follow.frames import FloatArray
from follow.profile import MappingConfig, SafetyConfig
from follow.smoothing import Deadband, Smoother


def rotation_of(config: MappingConfig) -> FloatArray:
    """The 3×3 rotation applied to camera-frame motion (the axis map, or the extrinsic's rotation)."""
    if config.extrinsic is not None:
        return np.asarray(config.extrinsic, dtype=np.float64)[:3, :3]
    return np.asarray(config.axis_map, dtype=np.float64)


@dataclass
class GoalUpdate:
    """Result of one mapping step.

    Attributes:
        T_base_goal: the TCP goal (4, 4) in the robot base frame, or None while no target was ever seen.
        position_m: the goal position (3,) before the deadband (for logging), or None.
        published: True when the goal changed this step (it moved past the deadband).
        clamped: True when the workspace box clipped the goal.
    """

    T_base_goal: FloatArray | None
    position_m: FloatArray | None
    published: bool
    clamped: bool


class TargetMapper:
    """Turns camera-frame targets into TCP goals in the robot base frame.

    Args:
        config: the profile's mapping section.
        safety: the workspace box the goal is clamped into (m).
        T_base_tool_start: the robot's TCP at the start (4, 4), base frame; the goal keeps its orientation.
        smoother: optional filter applied to the mapped goal position.
    """

    def __init__(self, config: MappingConfig, safety: SafetyConfig, T_base_tool_start: FloatArray,
                 smoother: Smoother | None = None) -> None:
        self._config = config
        self._R = rotation_of(config)
        self._T_ext = np.asarray(config.extrinsic, dtype=np.float64) if config.extrinsic is not None else None
        self._box_min = np.asarray(safety.workspace_min_m, dtype=np.float64)
        self._box_max = np.asarray(safety.workspace_max_m, dtype=np.float64)
        self._T_start = np.asarray(T_base_tool_start, dtype=np.float64).copy()
        self._smoother = smoother
        self._deadband = Deadband(config.deadband_m)
        self._origin_cam: FloatArray | None = None
        self._published: FloatArray | None = None
        self._base_horizon_s: float | None = None

    def map_point(self, p_cam_m: FloatArray) -> FloatArray:
        """The goal position (3,) for a camera-frame target, before smoothing, deadband and clamp."""
        p = np.asarray(p_cam_m, dtype=np.float64)
        if self._config.mode == "absolute" and self._T_ext is not None:
            return np.asarray(self._T_ext[:3, :3] @ p + self._T_ext[:3, 3])
        if self._origin_cam is None:
            self._origin_cam = p.copy()
        return np.asarray(self._T_start[:3, 3] + self._config.scale * (self._R @ (p - self._origin_cam)))

    def update(self, p_cam_m: FloatArray | None, t_s: float) -> GoalUpdate:
        """Map one target (None: no target this frame; the last goal stays)."""
        if p_cam_m is None or not np.all(np.isfinite(p_cam_m)):
            return GoalUpdate(self._goal(), None, False, False)
        position = self.map_point(p_cam_m)
        if self._smoother is not None:
            position = np.asarray(self._smoother.update(position, t_s), dtype=np.float64)
        clipped = np.clip(position, self._box_min, self._box_max)
        clamped = bool(np.any(clipped != position))
        before = self._published
        self._published = self._deadband.update(clipped, t_s)
        published = before is None or not np.array_equal(before, self._published)
        return GoalUpdate(self._goal(), position, published, clamped)

    def set_arm_delay_s(self, delay_s: float) -> None:
        """Predict the target a further ``delay_s`` s ahead (the arm's command → motion delay), on top of the
        profile's ``mapping.smoothing.predict_s``; only the smoothers with a ``horizon_s`` predict (``kalman`` and
        ``adaptive``; the others cannot)."""
        horizon = getattr(self._smoother, "horizon_s", None)
        if horizon is not None:
            if self._base_horizon_s is None:
                self._base_horizon_s = float(horizon)
            self._smoother.horizon_s = self._base_horizon_s + max(0.0, float(delay_s))  # type: ignore[union-attr]

    def _goal(self) -> FloatArray | None:
        if self._published is None:
            return None
        T = self._T_start.copy()
        T[:3, 3] = self._published
        return T


def reference_positions(tip_cam_m: FloatArray, config: MappingConfig, tcp_start_m: FloatArray) -> FloatArray:
    """The ideal TCP path for a known fingertip path: ``tcp_start + M · (tip(t) − tip(0))``, (N, 3) metres."""
    tips = np.asarray(tip_cam_m, dtype=np.float64).reshape(-1, 3)
    R = rotation_of(config)
    if config.mode == "absolute" and config.extrinsic is not None:
        T = np.asarray(config.extrinsic, dtype=np.float64)
        return np.asarray(tips @ T[:3, :3].T + T[:3, 3])
    return np.asarray(np.asarray(tcp_start_m)[None, :] + config.scale * ((tips - tips[0]) @ R.T))
