"""Follow one fingertip across frames, or nothing: acquisition, a predicted gate, hysteresis, coasting.

An open hand shows several fingertips at nearly the same range; the plain "nearest candidate" then hops between them
from frame to frame with the sensor's noise, and every hop is a robot move. A fast wave moves a fingertip 60–100 mm
between frames at 30 Hz, farther than the gap between two fingertips, so the followed tip's match is looked for where
it is *predicted* to be: its last position carried on by its (low-passed) velocity. A hand's own acceleration
(≲ 20 m/s²) puts it up to ≈ 22–35 mm off that prediction at the turns of a fast wave, along the wave; a tip beside
it (30–45 mm across the wave) stays farther. (An acceleration term halves the error on clean data but, estimated
from noisy tips, makes neighbouring candidates swap: measured in ``tests/unit/test_tip_tracking.py``.)

:class:`TipTracker` (rules of a :class:`TrackingConfig`):

- **acquire**: with nothing followed, the nearest candidate becomes a tentative tip; it is followed (a target) once
  it has been matched in every frame for ``acquire_s`` (``acquiring`` until then: no target). A tentative tip that is
  not matched is forgotten.
- **keep / hold / switch**: the followed tip's match is the candidate nearest to its prediction within
  ``gate_radius_m``. It is kept unless the nearest candidate is nearer to the camera by more than
  ``switch_margin_m`` for ``switch_frames`` consecutive frames (``hold`` while that lasts; ``switch`` when it has).
- **coast / lost**: a followed tip with no match is coasted for ``lost_s`` (no target this frame, the arm holds),
  then dropped (``lost``); the next frame starts a new acquisition.

Pure: no clocks, files or threads; time comes with each frame (its stamp, s).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from follow.frames import FloatArray
from follow.profile import TrackingConfig

#: What the tracker did in a frame.
ACTIONS = ("none", "acquiring", "acquire", "keep", "hold", "switch", "coast", "lost")
#: Actions that give a target.
TARGET_ACTIONS = frozenset(("acquire", "keep", "hold", "switch"))
#: The velocity estimate's update weight per frame (an α-β tracker's β; 1: the last frame's step alone).
VELOCITY_GAIN = 0.6
#: A frame interval longer than this (s) resets the velocity (the stream paused; extrapolating would mislead).
MAX_PREDICT_GAP_S = 0.25


@dataclass(frozen=True)
class TrackDecision:
    """One frame's choice among the candidates (nearest first).

    Attributes:
        chosen: index of the followed candidate, or −1 when this frame has no target (none, acquiring, coast, lost).
        action: one of :data:`ACTIONS`: ``none`` (no candidates), ``acquiring`` (a new tip, matched for
            ``held_s`` of ``acquire_s``), ``acquire`` (it is followed from this frame), ``keep`` (the followed tip
            is the nearest), ``hold`` (another one is nearer, not by the margin for ``switch_frames`` frames yet),
            ``switch`` (to the nearest, after ``switch_frames`` frames), ``coast`` (the followed tip has no match
            this frame), ``lost`` (no match for ``lost_s``: dropped).
        candidates: how many candidates there were.
        lead_m: how much nearer the nearest candidate is than the followed one (m; 0 when they are the same).
        challenger_frames: consecutive frames the nearest one has been nearer by more than the margin.
        match_m: distance (m) from the followed tip's predicted position to its match (NaN when none).
        held_s: how long the current tip has been matched in every frame (s).
        reason: one line for people: why this frame has the target it has (or none).
    """

    chosen: int
    action: str
    candidates: int
    lead_m: float = 0.0
    challenger_frames: int = 0
    match_m: float = float("nan")
    held_s: float = 0.0
    reason: str = ""

    @property
    def has_target(self) -> bool:
        """Whether this frame gives a target."""
        return self.action in TARGET_ACTIONS


class TipTracker:
    """Follows one candidate across frames with the rules of a :class:`TrackingConfig` (see the module)."""

    def __init__(self, config: TrackingConfig) -> None:
        self.config = config
        self.followed_m: FloatArray | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the followed tip (the next frame starts a new acquisition)."""
        self.followed_m = None
        self._velocity = np.zeros(3)
        self._t_last = 0.0  # when the tip was last matched (s)
        self._t_first = 0.0  # when it was first taken (s)
        self._confirmed = False
        self._challenger_m: FloatArray | None = None
        self._count = 0

    def update(self, points_m: FloatArray, range_m: FloatArray, t_s: float = 0.0, why_none: str = "") -> TrackDecision:
        """Choose among this frame's candidates.

        Args:
            points_m: ``(K, 3)`` candidate points, camera frame (m), nearest first.
            range_m: ``(K,)`` their ranges from the camera (m), ascending.
            t_s: the frame's stamp (s); frames come in increasing time.
            why_none: the detector's reason when there are no candidates (for the decision's ``reason``).
        """
        cfg = self.config
        pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        rng = np.asarray(range_m, dtype=np.float64).reshape(-1)
        k = len(pts)
        if self.followed_m is None:
            return self._begin(pts, t_s, why_none)
        dt = t_s - self._t_last
        if not 0.0 < dt <= MAX_PREDICT_GAP_S:
            self._velocity[:] = 0.0
            dt = max(dt, 0.0)
        predicted = self.followed_m + self._velocity * dt
        if k:
            dist = np.linalg.norm(pts - predicted, axis=1)
            j = int(np.argmin(dist))
            match = float(dist[j])
        else:
            j, match = -1, float("inf")
        if match > cfg.gate_radius_m:
            return self._unmatched(pts, t_s, why_none)
        if not self._confirmed:
            return self._tentative(pts, j, t_s, dt, match)
        self._follow(pts[j], t_s, dt)
        held = t_s - self._t_first
        if j == 0:
            self._challenger_m, self._count = None, 0
            return TrackDecision(0, "keep", k, match_m=match, held_s=held, reason="the followed fingertip")
        lead = float(rng[j] - rng[0])
        if lead <= cfg.switch_margin_m:
            self._challenger_m, self._count = None, 0
            return TrackDecision(j, "hold", k, lead, 0, match, held,
                                 f"the followed fingertip (another is {lead * 1e3:.0f} mm nearer)")
        same = self._challenger_m is not None and float(np.linalg.norm(pts[0] - self._challenger_m)) <= cfg.gate_radius_m
        self._count = self._count + 1 if same else 1
        self._challenger_m = pts[0].copy()
        if self._count >= cfg.switch_frames:
            frames = self._count
            self._take(pts[0], t_s, confirmed=True)
            return TrackDecision(0, "switch", k, lead, frames, match, 0.0,
                                 f"switched to a fingertip {lead * 1e3:.0f} mm nearer for {frames} frames")
        return TrackDecision(j, "hold", k, lead, self._count, match, held,
                             f"the followed fingertip (another is {lead * 1e3:.0f} mm nearer for {self._count} "
                             f"of {cfg.switch_frames} frames)")

    # ------------------------------------------------------------------ steps
    def _begin(self, pts: FloatArray, t_s: float, why_none: str) -> TrackDecision:
        """Nothing followed: the nearest candidate becomes the new tip (``none`` without candidates)."""
        if not len(pts):
            return TrackDecision(-1, "none", 0, reason=why_none or "no fingertip")
        return self._start(pts, 0, t_s, len(pts))

    def _start(self, pts: FloatArray, i: int, t_s: float, k: int) -> TrackDecision:
        """A new tip: followed at once when ``acquire_s`` is 0, tentative otherwise."""
        confirmed = self.config.acquire_s <= 0.0
        self._take(pts[i], t_s, confirmed)
        if confirmed:
            return TrackDecision(i, "acquire", k, reason="a new fingertip")
        return TrackDecision(-1, "acquiring", k, held_s=0.0,
                             reason=f"a new fingertip, seen 0 of {self.config.acquire_s:g} s")

    def _tentative(self, pts: FloatArray, j: int, t_s: float, dt: float, match: float) -> TrackDecision:
        """The tentative tip was matched again: followed once it has been for ``acquire_s``."""
        k = len(pts)
        self._follow(pts[j], t_s, dt)
        held = t_s - self._t_first
        if held >= self.config.acquire_s - 1e-9:
            self._confirmed = True
            return TrackDecision(j, "acquire", k, match_m=match, held_s=held,
                                 reason=f"a fingertip seen for {held:.2f} s")
        return TrackDecision(-1, "acquiring", k, match_m=match, held_s=held,
                             reason=f"a new fingertip, seen {held:.2f} of {self.config.acquire_s:g} s")

    def _unmatched(self, pts: FloatArray, t_s: float, why_none: str) -> TrackDecision:
        """No candidate within the gate of the followed (or tentative) tip."""
        k = len(pts)
        if not self._confirmed:
            # a tentative tip that breaks off is forgotten; the nearest candidate starts again
            self.reset()
            return self._begin(pts, t_s, why_none)
        missing = t_s - self._t_last
        if missing < self.config.lost_s - 1e-9:
            return TrackDecision(-1, "coast", k, held_s=t_s - self._t_first,
                                 reason=f"the followed fingertip is not seen ({missing:.2f} of "
                                        f"{self.config.lost_s:g} s)")
        self.reset()
        lost = f"the followed fingertip was not seen for {missing:.2f} s: dropped"
        if not k:
            return TrackDecision(-1, "lost", 0, reason=lost)
        # the nearest candidate starts at once: followed from this frame when acquire_s is 0, tentative otherwise
        started = self._start(pts, 0, t_s, k)
        return replace(started, action=started.action if started.has_target else "lost",
                       reason=f"{lost}; {started.reason}")

    def _follow(self, p: FloatArray, t_s: float, dt: float) -> None:
        """The followed tip was matched at ``p`` (m) at ``t_s``: update its position and velocity."""
        assert self.followed_m is not None
        if dt > 0.0:
            step = (p - self.followed_m) / dt
            self._velocity += VELOCITY_GAIN * (step - self._velocity)
        self.followed_m = p.copy()
        self._t_last = t_s

    def _take(self, p: FloatArray, t_s: float, confirmed: bool) -> None:
        self.followed_m = p.copy()
        self._velocity = np.zeros(3)
        self._t_last = t_s
        self._t_first = t_s
        self._confirmed = confirmed
        self._challenger_m, self._count = None, 0
