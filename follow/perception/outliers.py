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
from numba import njit

from follow.frames import Float32Array
from follow.perception import grid, knn
from follow.perception.cloud import BoolArray, as_points, finite_mask, take_rows

BRUTE_FORCE_MAX_POINTS = 64  # below this the brute force is as fast, and also serves n ≤ k
CELL_SAMPLES = 12  # points whose k-th neighbour distance (in a subsample) sizes the grid (speed only)


def sor_mean_distances(cloud: Float32Array, k: int,
                       parallel: knn.Parallel | None = None) -> tuple[Float32Array, BoolArray]:
    """Per-point mean distance (m, float32) to its ``k`` nearest other points, and which points were valid.

    Invalid (non-finite) points get 0, as in PCL. With fewer than ``k + 1`` finite points the mean is over the
    neighbours that exist (PCL reads past its result there). ``parallel``: the caller's threads that search at once
    (see :func:`follow.perception.knn.mean_knn_dists`); the same result with any.
    """
    if k < 1:
        raise ValueError(f"k must be ≥ 1, got {k}")
    pts = as_points(cloud)
    ok = finite_mask(pts)
    out = np.zeros(len(pts), np.float32)
    every = bool(ok.all())
    good = pts if every else take_rows(pts, ok)
    n = len(good)
    if n == 0:
        return out, ok
    if n < k + 1 or n <= BRUTE_FORCE_MAX_POINTS:
        out[ok] = knn.mean_knn_dists_brute(good, k)
    else:
        # over every stride-th point: its (k // stride)-th neighbour lies about as far as the k-th in the whole cloud
        r_k = float(knn.kth_radius(good, k, CELL_SAMPLES))
        means = knn.mean_knn_dists(good, k, knn.knn_cell_m(good, k, r_k), parallel)
        if every:
            return means, ok
        out[ok] = means
    return out, ok


@njit(cache=True, nogil=True, error_model="numpy")
def _threshold(distances, n_valid, std_mul):  # type: ignore[no-untyped-def]
    """PCL's ``mean + std_mul·std``: running double sums in input order (PCL squares the float), n − 1 variance."""
    s = 0.0
    ss = 0.0
    for i in range(distances.shape[0]):
        d = distances[i]
        s += np.float64(d)
        ss += np.float64(d * d)
    n = np.float64(n_valid)
    mean = s / n
    var = (ss - s * s / n) / (n - 1.0)
    return mean + std_mul * np.sqrt(var)


@njit(cache=True, nogil=True, error_model="numpy")
def _keep_mask(distances, n_valid, std_mul, negative):  # type: ignore[no-untyped-def]
    """The threshold and the kept points in one call: removed when d > thr (``negative``: d ≤ thr); a NaN threshold
    compares false, so every point is kept."""
    thr = _threshold(distances, n_valid, std_mul)
    keep = np.empty(distances.shape[0], np.bool_)
    for i in range(distances.shape[0]):
        d = np.float64(distances[i])
        keep[i] = not (d <= thr) if negative else not (d > thr)
    return keep


def sor_threshold(distances: Float32Array, valid: BoolArray, std_mul: float) -> float:
    """PCL's SOR threshold ``mean + std_mul·std`` (float64); NaN when fewer than two points had neighbours."""
    d = np.ascontiguousarray(distances, dtype=np.float32)
    return float(_threshold(d, int(np.count_nonzero(valid)), float(std_mul)))


def statistical_outlier_mask(cloud: Float32Array, k: int, std_mul: float, *, negative: bool = False,
                             parallel: knn.Parallel | None = None) -> BoolArray:
    """PCL StatisticalOutlierRemoval (meanK = ``k``, stddev multiplier ``std_mul``): True for kept points.

    ``negative`` returns the outliers instead (PCL ``setNegative``); ``parallel`` as in :func:`sor_mean_distances`.
    """
    distances, valid = sor_mean_distances(cloud, k, parallel)
    # comparisons with a NaN threshold are false in C++ too: then every point is kept
    return np.asarray(_keep_mask(distances, int(np.count_nonzero(valid)), float(std_mul), bool(negative)))


def statistical_outlier_removal(cloud: Float32Array, k: int, std_mul: float) -> Float32Array:
    """The points PCL's StatisticalOutlierRemoval keeps, in input order, ``(M, 3)`` float32."""
    pts = as_points(cloud)
    return take_rows(pts, statistical_outlier_mask(pts, k, std_mul))


def radius_outlier_mask(cloud: Float32Array, radius_m: float, min_neighbors: int) -> BoolArray:
    """PCL RadiusOutlierRemoval: True for finite points with ≥ ``min_neighbors`` others within ``radius_m`` (m).

    A radius of 0 keeps nothing (PCL refuses it and returns an empty cloud).
    """
    pts = as_points(cloud)
    keep = np.zeros(len(pts), bool)
    ok = finite_mask(pts)
    good = take_rows(pts, ok)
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
    return take_rows(pts, radius_outlier_mask(pts, radius_m, min_neighbors))


def warm_up() -> None:
    """Compile (or load from numba's cache) the SOR and ROR kernels, outside any timing."""
    pts = np.random.default_rng(0).random((64, 3)).astype(np.float32)
    statistical_outlier_mask(pts, 4, 1.0)
    radius_outlier_mask(pts, 0.3, 2)
