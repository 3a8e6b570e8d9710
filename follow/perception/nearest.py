"""Target choice on an unorganized cloud: the plain nearest point, and the robust nearest point.

Robust nearest: walk the points in ascending distance from the camera; the first one with enough *support* — at least
``required(z)`` other points within ``support_radius_m`` — is the seed. ``required(z)`` is the larger of
``min_support`` and ``min_support_fraction`` × the count an ideal surface facing the camera would give at that depth
(``π r² · density(z)``, density in points per m²), so the rule means the same at 0.5 m and at 2 m, and on voxelized
clouds. The target is then refined from the seed's neighbourhood (see :func:`refine`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from follow.frames import Float32Array, FloatArray
from follow.perception.cloud import as_points
from follow.profile import NearestConfig

DensityFn = Callable[[float], float]


@dataclass(frozen=True)
class NearestResult:
    """A chosen target: ``point_m`` (3,) camera frame or None, ``confidence`` 0..1, ``support`` count, why not."""

    point_m: FloatArray | None
    confidence: float
    support: int = 0
    reason: str = ""


def required_support(z_m: float, cfg: NearestConfig, density_per_m2: float) -> float:
    """Points a candidate at depth ``z_m`` needs within ``support_radius_m`` (not counting itself)."""
    expected = math.pi * cfg.support_radius_m**2 * density_per_m2
    return max(float(cfg.min_support), cfg.min_support_fraction * expected)


def confidence_of(support: float, required: float) -> float:
    """Confidence 0..1: 0.5 at exactly the required support, 1.0 at twice it or more (points, or a fraction of a
    camera-facing disc's surface)."""
    if required <= 0:
        return 1.0
    return float(min(1.0, max(0.0, support / (2.0 * required))))


def refine(seed_m: FloatArray, neighbours_m: FloatArray) -> FloatArray:
    """Refine a seed from the points within ``refine_radius_m`` of it (seed included): their centroid (m)."""
    if len(neighbours_m) == 0:
        return seed_m
    out: FloatArray = np.asarray(neighbours_m, dtype=np.float64).mean(axis=0)
    return out


def robust_nearest(cloud: Float32Array, cfg: NearestConfig, density: DensityFn, *, batch: int = 256) -> NearestResult:
    """The nearest point with enough support, refined; ``point_m`` None when no point qualifies.

    Args:
        cloud: ``(N, 3)`` float32 points (m), finite.
        cfg: the ``nearest`` profile section.
        density: expected points per m² of a camera-facing surface at depth z (m).
        batch: candidates tested per kd-tree build.
    """
    pts = as_points(cloud)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        return NearestResult(None, 0.0, 0, "no valid points")
    p64 = pts.astype(np.float64)
    rng = np.sqrt(np.einsum("ij,ij->i", p64, p64))
    order = np.argsort(rng, kind="stable")
    r_s = cfg.support_radius_m
    start = 0
    best_rejected = 0
    while start < len(order):
        cand = order[start : start + batch]
        # only points nearer than the farthest candidate + r can support a candidate
        near = order[: int(np.searchsorted(rng[order], rng[cand[-1]] + r_s, side="right"))]
        tree = cKDTree(p64[near])
        counts = tree.query_ball_point(p64[cand], r_s, return_length=True) - 1
        for j, i in enumerate(cand):
            need = required_support(float(pts[i, 2]), cfg, density(float(pts[i, 2])))
            if counts[j] >= need:
                conf = confidence_of(int(counts[j]), need)
                if conf < cfg.min_confidence:
                    return NearestResult(None, conf, int(counts[j]), "confidence below min_confidence")
                idx = tree.query_ball_point(p64[i], cfg.refine_radius_m) if cfg.refine_radius_m > 0 else []
                point = refine(p64[i], p64[near][idx]) if len(idx) else p64[i]
                return NearestResult(point, conf, int(counts[j]))
            best_rejected = max(best_rejected, int(counts[j]))
        start += batch
    return NearestResult(None, 0.0, best_rejected, "no point has enough support")
