"""The perception pipeline the engine calls once per frame: crop → voxel → ror → sor → nearest.

``backend: exact`` back-projects the depth image and crops it in one pass (the points, in the order, of PCL's organized
cloud after removeNaN and PassThrough) and runs PCL-exact filters on them; ``backend: fast`` works on the
depth image itself (:mod:`follow.perception.organized`). Every stage is enabled by the profile. A clock is injected
(``timer``, seconds, e.g. ``time.perf_counter``) so this module stays free of clocks; without one ``stage_ms`` is empty.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from follow.frames import CameraInfo, DepthFrame, Float32Array, FloatArray
from follow.perception import fingertips, organized, outliers
from follow.perception.cloud import crop_depth, depth_points, finite_mask, raw_nearest, take_rows
from follow.perception.cloud import warm_up as warm_up_depth_points
from follow.perception.knn import Parallel
from follow.perception.nearest import NearestResult, confidence_of, robust_nearest
from follow.perception.outliers import radius_outlier_mask, statistical_outlier_mask
from follow.perception.tracking import TipTracker, TrackDecision
from follow.perception.voxel import voxel_grid
from follow.profile import PerceptionConfig

Timer = Callable[[], float]


@dataclass
class Detection:
    """What perception found in one frame.

    Attributes:
        point_m: the chosen target (3,), camera optical frame, metres; None = no target.
        confidence: 0..1 (0 when there is no target).
        raw_nearest_m: the plain nearest valid point of the unfiltered frame (m), for ``view`` and diagnostics.
        stage_points: points remaining after each stage (``input`` = pixels of the frame).
        stage_ms: compute time of each stage (ms); empty when no timer was given.
        reason: why there is no target ("" when there is one).
        cloud_m: the filtered cloud (N, 3) float32 (m) when the pipeline was asked to keep it, else None.
        candidates_m: with ``perception.tracking`` on, the frame's fingertip candidates ``(K, 3)`` (m, camera frame,
            nearest first, unrefined pixels), else None.
        tracking: with ``perception.tracking`` on, the tracker's decision (which candidate, and why), else None.
    """

    point_m: FloatArray | None
    confidence: float
    raw_nearest_m: FloatArray | None
    stage_points: dict[str, int] = field(default_factory=dict)
    stage_ms: dict[str, float] = field(default_factory=dict)
    reason: str = ""
    cloud_m: Float32Array | None = None
    candidates_m: FloatArray | None = None
    tracking: TrackDecision | None = None


class _Clock:
    """Per-stage stopwatch over an injected timer (no-op without one)."""

    def __init__(self, timer: Timer | None, out: dict[str, float]) -> None:
        self.timer = timer
        self.out = out
        self.t = timer() if timer is not None else 0.0

    def lap(self, name: str) -> None:
        if self.timer is not None:
            now = self.timer()
            self.out[name] = self.out.get(name, 0.0) + (now - self.t) * 1000.0
            self.t = now


class Pipeline:
    """One camera's perception chain, built once from a profile's ``perception`` section and reused per frame.

    Args:
        config: the perception section.
        info: intrinsics of the frames to come; a frame of another size gives a Detection with no target.
        timer: a clock in seconds (e.g. ``time.perf_counter``) for ``stage_ms``; None disables timing.
        keep_cloud: also return the filtered cloud in ``Detection.cloud_m`` (for ``follow filter``).
        parallel: the caller's threads for the SOR search (``follow.sessions.threads.thread_map`` of
            ``perception.sor.threads``); None searches on the calling thread alone.
    """

    def __init__(self, config: PerceptionConfig, info: CameraInfo, timer: Timer | None = None,
                 keep_cloud: bool = False, parallel: Parallel | None = None) -> None:
        self.config = config
        self.info = info
        self.timer = timer
        self.keep_cloud = keep_cloud
        self.parallel = parallel
        self._rays = organized.Rays.of(info)
        # tracking works on the fast backend's candidates; the cloud chains keep the plain robust nearest point
        tracked = config.backend == "fast" and config.nearest.method == "robust" and not self._needs_cloud()
        self.tracker = TipTracker(config.tracking) if config.tracking.enabled and tracked else None
        if config.backend == "fast":
            organized.warm_up()
            if self.tracker is not None and config.tracking.fingertips:
                fingertips.warm_up()
        if config.sor.enabled or config.ror.enabled:
            outliers.warm_up()
        if config.backend == "exact" or self._needs_cloud():
            warm_up_depth_points()

    # ------------------------------------------------------------------ public
    def reset(self) -> None:
        """Forget state carried across frames (the followed fingertip); the next frame starts afresh."""
        if self.tracker is not None:
            self.tracker.reset()

    def process(self, frame: DepthFrame) -> Detection:
        """Run the chain on one frame. Never raises on bad pixel data (NaN, zeros, saturated): no target instead."""
        shape = np.shape(frame.depth)
        if len(shape) != 2 or (shape[1], shape[0]) != (self.info.width, self.info.height):
            size = "×".join(str(n) for n in reversed(shape)) or "a scalar"
            return Detection(None, 0.0, None, {"input": int(np.size(frame.depth))}, {},
                             f"frame is {size}, camera info says {self.info.width}×{self.info.height}")
        h, w = shape
        if not (math.isfinite(frame.depth_unit_m) and frame.depth_unit_m > 0):
            return Detection(None, 0.0, None, {"input": h * w}, {}, f"invalid depth unit {frame.depth_unit_m}")
        if self.config.backend == "fast" and not self._needs_cloud():
            return self._process_fast(frame)
        return self._process_cloud(frame)

    # ------------------------------------------------------------------ backends
    def _needs_cloud(self) -> bool:
        c = self.config
        return c.voxel.enabled or c.ror.enabled or c.sor.enabled or self.keep_cloud

    def _density(self, leaf_m: float | None) -> Callable[[float], float]:
        return surface_density(self.info.fx, self.info.fy, leaf_m)

    def _process_fast(self, frame: DepthFrame) -> Detection:
        c = self.config
        ms: dict[str, float] = {}
        clock = _Clock(self.timer, ms)
        lo, hi = (c.crop.min_depth_m, c.crop.max_depth_m) if c.crop.enabled else (0.0, math.inf)
        depth = np.asarray(frame.depth)
        if depth.dtype not in (np.uint16, np.float32):
            depth = depth.astype(np.float32)
        prep = organized.prepare(depth, frame.depth_unit_m, lo, hi, self._rays)
        clock.lap("crop")
        points: dict[str, int] = {"input": depth.size}
        if c.crop.enabled:
            points["crop"] = prep.n_crop
        rv, ru = organized.nearest_pixel(prep, self._rays, crop=False)
        raw = organized.pixel_point(prep, self._rays, rv, ru) if rv >= 0 else None
        if c.nearest.method == "raw":
            v, u = organized.nearest_pixel(prep, self._rays, crop=True)
            res = (NearestResult(organized.pixel_point(prep, self._rays, v, u), 1.0, 0) if v >= 0
                   else NearestResult(None, 0.0, 0, "no valid points"))
        elif self.tracker is not None:
            return self._track(prep, raw, points, ms, clock, frame.stamp_s)
        else:
            n = c.nearest
            sr = organized.robust_search(prep, self._rays, n.support_radius_m, n.min_support, n.min_support_fraction,
                                         n.border_margin_px, n.refine_radius_m)
            if sr.point_m is None:
                res = NearestResult(None, 0.0, sr.best_rejected_support,
                                    "no valid points" if prep.n_crop == 0 else "no point has enough support")
            else:
                conf = confidence_of(sr.support, sr.required)
                res = (NearestResult(sr.point_m, conf, sr.support) if conf >= n.min_confidence
                       else NearestResult(None, conf, sr.support, "confidence below min_confidence"))
        clock.lap("nearest")
        return Detection(res.point_m, res.confidence if res.point_m is not None else 0.0, raw, points, ms, res.reason)

    def _track(self, prep: organized.Prepared, raw: FloatArray | None, points: dict[str, int],
               ms: dict[str, float], clock: _Clock, t_s: float) -> Detection:
        """One followed candidate: candidates → tracker → (local nearest candidates) refine the chosen one."""
        assert self.tracker is not None
        n, t = self.config.nearest, self.config.tracking
        why_none = ""
        seeds: tuple[np.ndarray, np.ndarray] | None = None
        if t.fingertips:
            nearest = organized.candidates(prep, self._rays, n.support_radius_m, n.min_support,
                                           n.min_support_fraction, n.border_margin_px, t.window_m, t.separation_m,
                                           t.max_candidates)
            tips = fingertips.find_fingertips(prep, self._rays, finger_width_m=t.finger_width_m,
                                              finger_length_m=t.finger_length_m,
                                              min_tip_fraction=t.min_tip_fraction, separation_m=t.separation_m,
                                              max_candidates=t.max_candidates, nearest_px=(nearest.v, nearest.u))
            keep = tips.range_m <= (tips.range_m[0] + t.window_m if len(tips.range_m) else 0.0)
            pts, rng = tips.points_m[keep], tips.range_m[keep]
            support, required = tips.core_fraction[keep], np.full(len(rng), t.min_tip_fraction)
            why_none = "no valid points" if prep.n_crop == 0 else tips.why_none()
        else:
            cands = organized.candidates(prep, self._rays, n.support_radius_m, n.min_support, n.min_support_fraction,
                                         n.border_margin_px, t.window_m, t.separation_m, t.max_candidates)
            pts, rng, seeds = cands.points_m, cands.range_m, (cands.v, cands.u)
            support, required = cands.support, cands.required
            if not len(rng):
                why_none = "no valid points" if prep.n_crop == 0 else "no point has enough support"
        points["candidates"] = len(rng)
        decision = self.tracker.update(pts, rng, t_s, why_none)
        clock.lap("candidates")
        if decision.chosen < 0:
            return Detection(None, 0.0, raw, points, ms, decision.reason or why_none, None, pts, decision)
        i = decision.chosen
        if seeds is not None:
            point, _, _ = organized.refine_pixel(prep, self._rays, int(seeds[0][i]), int(seeds[1][i]),
                                                 n.refine_radius_m)
        else:
            point = pts[i].copy()
        conf = confidence_of(float(support[i]), float(required[i]))
        clock.lap("nearest")
        if conf < n.min_confidence:
            return Detection(None, 0.0, raw, points, ms, "confidence below min_confidence", None, pts, decision)
        return Detection(point, conf, raw, points, ms, "", None, pts, decision)

    def _process_cloud(self, frame: DepthFrame) -> Detection:
        c = self.config
        ms: dict[str, float] = {}
        clock = _Clock(self.timer, ms)
        lo, hi = (c.crop.min_depth_m, c.crop.max_depth_m) if c.crop.enabled else (-math.inf, math.inf)
        pts, n_valid, raw = depth_points(frame.depth, frame.depth_unit_m, self._rays.rx, self._rays.ry, lo, hi)
        clock.lap("crop" if c.crop.enabled else "cloud")  # back-projection and crop are one pass
        points: dict[str, int] = {"input": int(np.size(frame.depth)), "valid": n_valid}
        if c.crop.enabled:
            points["crop"] = len(pts)
        det = _filter_and_pick(pts, c, self._density(c.voxel.leaf_m if c.voxel.enabled else None), clock, ms,
                               points, raw, self.parallel)
        if not self.keep_cloud:
            det.cloud_m = None
        return det


def surface_density(fx_px: float, fy_px: float, leaf_m: float | None = None) -> Callable[[float], float]:
    """Points per m² a camera-facing surface gives at depth z (m): ``fx·fy / z²`` for a depth camera with focal
    lengths ``fx_px``, ``fy_px`` (pixels), at most ``1 / leaf²`` after a VoxelGrid of side ``leaf_m``."""
    fxfy = fx_px * fy_px

    def density(z_m: float) -> float:
        organized_density = fxfy / max(z_m, 1e-6) ** 2
        return organized_density if leaf_m is None else min(organized_density, 1.0 / leaf_m**2)

    return density


def run_cloud_chain(cloud: Float32Array, config: PerceptionConfig, density: Callable[[float], float] | None = None,
                    timer: Timer | None = None, stage_ms: dict[str, float] | None = None,
                    parallel: Parallel | None = None) -> Detection:
    """The exact backend's chain on a cloud: finite points → crop → VoxelGrid → ROR → SOR → nearest (PCL rules).

    Args:
        cloud: ``(N, 3)`` or organized ``(H, W, 3)`` float32 points (m), camera optical frame; NaN points are dropped
            first (PCL's ``removeNaNFromPointCloud``).
        config: the perception section (``backend`` is ignored: this is the exact chain).
        density: expected points per m² of a camera-facing surface at depth z (m), for the robust nearest point's
            depth-scaled support; None: only ``min_support`` counts.
        timer: a clock in seconds for the per-stage times (ms) added to ``stage_ms``.
        stage_ms: where the times go (a new dict when None).
        parallel: as in :class:`Pipeline`.

    Returns:
        The Detection, with ``cloud_m`` = the filtered cloud and ``stage_points`` = points after each stage
        (``input`` = all points given, ``valid`` = the finite ones, then each enabled stage).
    """
    c = config
    ms: dict[str, float] = {} if stage_ms is None else stage_ms
    clock = _Clock(timer, ms)
    flat = np.asarray(cloud, dtype=np.float32).reshape(-1, 3)
    points: dict[str, int] = {"input": len(flat)}
    pts = flat[finite_mask(flat)]
    points["valid"] = len(pts)
    clock.lap("cloud")
    raw = raw_nearest(pts)
    if c.crop.enabled:
        pts = crop_depth(pts, c.crop.min_depth_m, c.crop.max_depth_m)
        points["crop"] = len(pts)
        clock.lap("crop")
    return _filter_and_pick(pts, c, density, clock, ms, points, raw, parallel)


def _filter_and_pick(pts: Float32Array, c: PerceptionConfig, density: Callable[[float], float] | None,
                     clock: _Clock, ms: dict[str, float], points: dict[str, int], raw: FloatArray | None,
                     parallel: Parallel | None = None) -> Detection:
    """The chain after the crop: VoxelGrid → ROR → SOR → nearest on the cropped points (m), timed on ``clock``."""
    if c.voxel.enabled and len(pts):
        pts = voxel_grid(pts, c.voxel.leaf_m)
    if c.voxel.enabled:
        points["voxel"] = len(pts)
        clock.lap("voxel")
    if c.ror.enabled:
        pts = take_rows(pts, radius_outlier_mask(pts, c.ror.radius_m, c.ror.min_neighbors))
        points["ror"] = len(pts)
        clock.lap("ror")
    if c.sor.enabled:
        if len(pts):
            pts = take_rows(pts, statistical_outlier_mask(pts, c.sor.k, c.sor.std_mul, parallel=parallel))
        points["sor"] = len(pts)
        clock.lap("sor")
    if c.nearest.method == "raw":
        p = raw_nearest(pts)
        res = NearestResult(p, 1.0 if p is not None else 0.0, 0, "" if p is not None else "no valid points")
    else:
        res = robust_nearest(pts, c.nearest, density if density is not None else (lambda z_m: 0.0))
    clock.lap("nearest")
    return Detection(res.point_m, res.confidence if res.point_m is not None else 0.0, raw, points, ms, res.reason, pts)


def make_pipeline(config: PerceptionConfig, info: CameraInfo, timer: Timer | None = None, *,
                  keep_cloud: bool = False, parallel: Parallel | None = None) -> Pipeline:
    """Build the pipeline a profile's perception section describes (see :class:`Pipeline`)."""
    return Pipeline(config, info, timer, keep_cloud, parallel)
