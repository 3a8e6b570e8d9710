"""PCL StatisticalOutlierRemoval and RadiusOutlierRemoval with PCL 1.13's exact rules.

SOR: for every finite point search its k+1 nearest neighbours, skip the point itself, mean the k distances; the
threshold is ``mean + mul·std`` over the points that had neighbours (``n − 1`` standard deviation); keep a point when
its mean distance ≤ threshold. Non-finite points get distance 0 and are kept, exactly as PCL 1.13 does.
ROR: keep a point when at least ``min_neighbors`` OTHER points lie within ``radius`` (squared distance ≤ r²);
non-finite points are removed.

Neighbour searches are exact (:mod:`follow.perception.knn`, :mod:`follow.perception.grid`) and squared distances are
float32 ``dx² + dy² + dz²`` as FLANN computes them, so the decisions match PCL's.
"""

from __future__ import annotations

import numpy as np

from follow.frames import Float32Array
from follow.perception import grid, knn
from follow.perception.cloud import BoolArray, as_points, finite_mask

BRUTE_FORCE_MAX_POINTS = 64  # below this the brute force is as fast, and also serves n ≤ k
CELL_SAMPLES = 12  # points whose k-th neighbour distance (in a subsample) sizes the grid (speed only)


def sor_mean_distances(cloud: Float32Array, k: int) -> tuple[Float32Array, BoolArray]:
    """Per-point mean distance (m, float32) to its ``k`` nearest other points, and which points were valid.

    Invalid (non-finite) points get 0, as in PCL. With fewer than ``k + 1`` finite points the mean is over the
    neighbours that exist (PCL reads past its result there).
    """
    if k < 1:
        raise ValueError(f"k must be ≥ 1, got {k}")
    pts = as_points(cloud)
    ok = finite_mask(pts)
    out = np.zeros(len(pts), np.float32)
    every = bool(ok.all())
    good = np.ascontiguousarray(pts if every else pts[ok])
    n = len(good)
    if n == 0:
        return out, ok
    if n < k + 1 or n <= BRUTE_FORCE_MAX_POINTS:
        out[ok] = knn.mean_knn_dists_brute(good, k)
    else:
        # every stride-th point: its (k // stride)-th neighbour lies about as far as the k-th in the whole cloud
        stride = max(1, min(k // 4, n // 256))
        sub = np.ascontiguousarray(good[::stride])
        r_k = float(grid.kth_radius_sample(sub, max(1, k // stride), CELL_SAMPLES))
        means = knn.mean_knn_dists(good, k, knn.knn_cell_m(good, k, r_k))
        if every:
            return means, ok
        out[ok] = means
    return out, ok


def sor_threshold(distances: Float32Array, valid: BoolArray, std_mul: float) -> float:
    """PCL's SOR threshold ``mean + std_mul·std`` (float64); NaN when fewer than two points had neighbours."""
    d = distances.astype(np.float64)
    sq = (distances * distances).astype(np.float64)  # PCL squares the float
    n = float(np.count_nonzero(valid))
    # PCL accumulates in input order (a running double sum, which cumsum is; numpy's sum is pairwise)
    s = float(np.cumsum(d)[-1]) if len(d) else 0.0
    ss = float(np.cumsum(sq)[-1]) if len(sq) else 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = np.float64(s) / np.float64(n)
        var = (np.float64(ss) - np.float64(s) * np.float64(s) / np.float64(n)) / (np.float64(n) - 1.0)
        return float(mean + std_mul * np.sqrt(var))


def statistical_outlier_mask(cloud: Float32Array, k: int, std_mul: float, *, negative: bool = False) -> BoolArray:
    """PCL StatisticalOutlierRemoval (meanK = ``k``, stddev multiplier ``std_mul``): True for kept points.

    ``negative`` returns the outliers instead (PCL ``setNegative``).
    """
    distances, valid = sor_mean_distances(cloud, k)
    thr = sor_threshold(distances, valid, std_mul)
    d = distances.astype(np.float64)
    with np.errstate(invalid="ignore"):
        # comparisons with a NaN threshold are false in C++ too: then every point is kept
        removed = (d <= thr) if negative else (d > thr)
    return np.asarray(~removed)


def statistical_outlier_removal(cloud: Float32Array, k: int, std_mul: float) -> Float32Array:
    """The points PCL's StatisticalOutlierRemoval keeps, in input order, ``(M, 3)`` float32."""
    pts = as_points(cloud)
    return pts[statistical_outlier_mask(pts, k, std_mul)]


def radius_outlier_mask(cloud: Float32Array, radius_m: float, min_neighbors: int) -> BoolArray:
    """PCL RadiusOutlierRemoval: True for finite points with ≥ ``min_neighbors`` others within ``radius_m`` (m).

    A radius of 0 keeps nothing (PCL refuses it and returns an empty cloud).
    """
    pts = as_points(cloud)
    keep = np.zeros(len(pts), bool)
    ok = finite_mask(pts)
    good = pts[ok]
    n = len(good)
    if radius_m <= 0 or n == 0:
        return keep
    if min_neighbors < 1:
        keep[ok] = True
        return keep
    kk = min_neighbors + 1
    if kk > n:
        return keep
    good = np.ascontiguousarray(good)
    counts = grid.radius_counts(good, float(radius_m), kk, grid.fit_cell(good, float(radius_m)))
    keep[np.flatnonzero(ok)] = counts >= kk
    return keep


def radius_outlier_removal(cloud: Float32Array, radius_m: float, min_neighbors: int) -> Float32Array:
    """The points PCL's RadiusOutlierRemoval keeps, in input order, ``(M, 3)`` float32."""
    pts = as_points(cloud)
    return pts[radius_outlier_mask(pts, radius_m, min_neighbors)]


def warm_up() -> None:
    """Compile (or load from numba's cache) the SOR and ROR kernels, outside any timing."""
    pts = np.random.default_rng(0).random((64, 3)).astype(np.float32)
    statistical_outlier_mask(pts, 4, 1.0)
    radius_outlier_mask(pts, 0.3, 2)
