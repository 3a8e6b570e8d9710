"""Hysteresis between fingertips: keep the tip being followed unless another one is nearer for a while.

An open hand shows several fingertips at nearly the same range; the plain "nearest supported point" then hops between
them from frame to frame with the sensor's noise, and every hop is a robot move. :class:`TipTracker` keeps the
candidate that matches the tip it followed last (the nearest candidate within ``gate_radius_m`` of it) and switches to
the nearest candidate only when that one has been nearer to the camera by more than ``switch_margin_m`` for
``switch_frames`` consecutive frames (a genuine switch therefore takes ``switch_frames`` frames). When the followed tip
has no candidate within the gate (it left, or the hand moved more than the gate in one frame) the tracker takes the
nearest at once.

Pure: no clocks, files or threads; state is the last followed point and the challenger's count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from follow.frames import FloatArray
from follow.profile import TrackingConfig

#: What the tracker did in a frame.
ACTIONS = ("none", "acquire", "keep", "hold", "switch", "lost")


@dataclass(frozen=True)
class TrackDecision:
    """One frame's choice among the candidates (nearest first).

    Attributes:
        chosen: index of the followed candidate (−1: no candidates this frame).
        action: ``acquire`` (nothing followed before), ``keep`` (the followed tip is the nearest), ``hold`` (another
            one is nearer, but not by the margin for ``switch_frames`` frames yet), ``switch`` (to the nearest, after
            ``switch_frames`` frames), ``lost`` (the followed tip has no candidate within the gate: the nearest
            is taken), ``none`` (no candidates).
        candidates: how many candidates there were.
        lead_m: how much nearer the nearest candidate is than the followed one (m; 0 when they are the same).
        challenger_frames: consecutive frames the nearest one has been nearer by more than the margin.
        match_m: distance (m) from the last followed point to its match this frame (NaN when none).
    """

    chosen: int
    action: str
    candidates: int
    lead_m: float = 0.0
    challenger_frames: int = 0
    match_m: float = float("nan")


class TipTracker:
    """Follows one candidate across frames with the hysteresis of a :class:`TrackingConfig` (see the module)."""

    def __init__(self, config: TrackingConfig) -> None:
        self.config = config
        self.followed_m: FloatArray | None = None
        self._challenger_m: FloatArray | None = None
        self._count = 0

    def reset(self) -> None:
        """Forget the followed tip (the next frame acquires the nearest)."""
        self.followed_m = None
        self._challenger_m = None
        self._count = 0

    def update(self, points_m: FloatArray, range_m: FloatArray) -> TrackDecision:
        """Choose among this frame's candidates.

        Args:
            points_m: ``(K, 3)`` candidate points, camera frame (m), nearest first.
            range_m: ``(K,)`` their ranges from the camera (m), ascending.
        """
        cfg = self.config
        pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        k = len(pts)
        if k == 0:
            # keep the followed tip: a frame without candidates must not reset the choice
            return TrackDecision(-1, "none", 0, challenger_frames=self._count)
        if self.followed_m is None:
            return self._take(pts, 0, TrackDecision(0, "acquire", k))
        dist = np.linalg.norm(pts - self.followed_m, axis=1)
        j = int(np.argmin(dist))
        match = float(dist[j])
        if match > cfg.gate_radius_m:
            return self._take(pts, 0, TrackDecision(0, "lost", k, match_m=match))
        if j == 0:
            return self._take(pts, 0, TrackDecision(0, "keep", k, match_m=match))
        lead = float(range_m[j] - range_m[0])
        if lead <= cfg.switch_margin_m:
            self._challenger_m, self._count = None, 0
            self.followed_m = pts[j].copy()
            return TrackDecision(j, "hold", k, lead, 0, match)
        same = self._challenger_m is not None and float(np.linalg.norm(pts[0] - self._challenger_m)) <= cfg.gate_radius_m
        self._count = self._count + 1 if same else 1
        self._challenger_m = pts[0].copy()
        if self._count >= cfg.switch_frames:
            frames = self._count
            return self._take(pts, 0, TrackDecision(0, "switch", k, lead, frames, match))
        self.followed_m = pts[j].copy()
        return TrackDecision(j, "hold", k, lead, self._count, match)

    def _take(self, pts: FloatArray, i: int, decision: TrackDecision) -> TrackDecision:
        self.followed_m = pts[i].copy()
        self._challenger_m, self._count = None, 0
        return decision
