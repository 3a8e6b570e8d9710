"""PCL VoxelGrid with PCL 1.13's exact rules (``pcl::VoxelGrid<PointXYZ>::applyFilter``).

The grid is aligned to the world origin: ``min_b = floor(min_p / leaf)``, ``ijk = floor(p / leaf) − min_b`` computed in
float32 with ``1/leaf`` as PCL does, linear index ``i + j·dx + k·dx·dy``; one centroid per occupied voxel, in ascending
index order. With filter limits, the bounds and the points come from those passing the limits. Centroids are summed
in float64 (PCL sums in float32 in an unspecified order; the difference is below 1e-7 m). The indices are sorted by a
stable radix sort in numba (one or two passes up to 2^24 voxels).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from follow.frames import Float32Array
from follow.perception.cloud import as_points, finite_mask

log = logging.getLogger(__name__)

_INT_MAX = 2**31 - 1
_FLT_MAX = float(np.finfo(np.float32).max)


@dataclass(frozen=True)
class FilterLimits:
    """PCL's ``setFilterFieldName`` / ``setFilterLimits`` / ``setFilterLimitsNegative`` on one axis (0 x, 1 y, 2 z)."""

    axis: int = 2
    lo_m: float = -_FLT_MAX
    hi_m: float = _FLT_MAX
    negative: bool = False


def _limits_mask(points: Float32Array, limits: FilterLimits | None) -> np.ndarray:
    ok = finite_mask(points)
    if limits is None:
        return ok
    v = points[:, limits.axis]
    lo, hi = np.float32(limits.lo_m), np.float32(limits.hi_m)
    with np.errstate(invalid="ignore"):
        inside = (v >= lo) & (v <= hi)
        # PCL negative: drop only the strictly-inside values, keep those on the limits
        strictly = (v > lo) & (v < hi)
    return ok & (~strictly if limits.negative else inside)


def voxel_indices(points: Float32Array, leaf_m: float, mask: np.ndarray) -> tuple[np.ndarray, bool]:
    """PCL's linear voxel index of every masked point (int64), and whether the grid fits PCL's int32 index."""
    pts = points[mask]
    inv = np.float32(1.0) / np.float32(leaf_m)
    min_p = pts.min(axis=0)
    max_p = pts.max(axis=0)
    span = ((max_p - min_p) * inv).astype(np.int64) + 1
    if int(span[0]) * int(span[1]) * int(span[2]) > _INT_MAX:
        return np.empty(0, np.int64), False
    min_b = np.floor(min_p * inv).astype(np.int64)
    max_b = np.floor(max_p * inv).astype(np.int64)
    div_b = max_b - min_b + 1
    ijk = (np.floor(pts * inv) - min_b.astype(np.float32)).astype(np.int64)
    return ijk[:, 0] + ijk[:, 1] * div_b[0] + ijk[:, 2] * (div_b[0] * div_b[1]), True


@njit(cache=True, nogil=True)
def _selected(pts, mask):  # type: ignore[no-untyped-def]
    """Indices of the points with ``mask`` and three finite coordinates, and their float32 bounds."""
    n = pts.shape[0]
    sel = np.empty(n, np.int64)
    lo = np.full(3, np.inf, np.float32)
    hi = np.full(3, -np.inf, np.float32)
    m = 0
    for i in range(n):
        x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
        if mask[i] and math.isfinite(x) and math.isfinite(y) and math.isfinite(z):
            sel[m] = i
            m += 1
            lo[0] = min(lo[0], x)
            lo[1] = min(lo[1], y)
            lo[2] = min(lo[2], z)
            hi[0] = max(hi[0], x)
            hi[1] = max(hi[1], y)
            hi[2] = max(hi[2], z)
    return sel[:m], lo, hi


@njit(cache=True, nogil=True)
def _centroids(all_pts, sel, inv, min_b0, min_b1, min_b2, div0, div01):  # type: ignore[no-untyped-def]
    """PCL's voxel index of every selected point (float32 ``floor(p · inv) − min_b``), a stable LSD radix sort of the
    indices, and the float64 centroid of each run of equal indices, in ascending index order.

    Each point is one int64 ``index << 32 | position`` (the index fits PCL's int32, the position 32 bits), sorted in
    as few passes as the largest index needs (digits of at most 12 bits, so ≤ 2 passes up to 2^24 voxels)."""
    n = sel.shape[0]
    packed = np.empty(n, np.int64)
    top = 0
    for i in range(n):
        p = sel[i]
        i0 = np.int64(np.floor(all_pts[p, 0] * inv)) - min_b0
        i1 = np.int64(np.floor(all_pts[p, 1] * inv)) - min_b1
        i2 = np.int64(np.floor(all_pts[p, 2] * inv)) - min_b2
        key = i0 + i1 * div0 + i2 * div01
        top = max(top, key)
        packed[i] = (key << 32) | i
    bits = 1
    while (top >> bits) > 0:
        bits += 1
    passes = (bits + 11) // 12
    digit = (bits + passes - 1) // passes
    mask = (1 << digit) - 1
    tmp = np.empty(n, np.int64)
    count = np.empty((1 << digit) + 1, np.int64)
    shift = 32
    for _ in range(passes):
        count[:] = 0
        for i in range(n):
            count[((packed[i] >> shift) & mask) + 1] += 1
        for d in range(1 << digit):
            count[d + 1] += count[d]
        for i in range(n):
            v = packed[i]
            d = (v >> shift) & mask
            tmp[count[d]] = v
            count[d] += 1
        packed, tmp = tmp, packed
        shift += digit
    out = np.empty((n, 3), np.float32)
    m = 0
    i = 0
    while i < n:
        key = packed[i] >> 32
        sx = 0.0
        sy = 0.0
        sz = 0.0
        j = i
        while j < n and (packed[j] >> 32) == key:
            q = sel[packed[j] & 0xFFFFFFFF]
            sx += all_pts[q, 0]
            sy += all_pts[q, 1]
            sz += all_pts[q, 2]
            j += 1
        c = j - i
        out[m, 0] = sx / c
        out[m, 1] = sy / c
        out[m, 2] = sz / c
        m += 1
        i = j
    return out[:m], m


def voxel_grid(
    cloud: Float32Array,
    leaf_m: float,
    *,
    limits: FilterLimits | None = None,
    min_points_per_voxel: int = 0,
) -> Float32Array:
    """Down-sample a cloud to one centroid per occupied voxel of side ``leaf_m`` (metres), PCL-exact.

    Args:
        cloud: ``(N, 3)`` or organized ``(H, W, 3)`` float32 points (m); non-finite points are skipped.
        leaf_m: voxel side (m), the same on all three axes.
        limits: optional filter limits (PCL ``setFilterLimits``).
        min_points_per_voxel: voxels with fewer points are dropped (PCL ``setMinimumPointsNumberPerVoxel``).

    Returns:
        ``(M, 3)`` float32 centroids in ascending voxel-index order. When the grid would overflow PCL's int32 index,
        PCL returns the input unchanged (with a warning), and so does this.
    """
    if not leaf_m > 0:
        raise ValueError(f"leaf_m must be > 0, got {leaf_m}")
    pts = as_points(cloud)
    if min_points_per_voxel > 0:
        mask = _limits_mask(pts, limits)
        if not mask.any():
            return np.empty((0, 3), np.float32)
        idx, fits = voxel_indices(pts, leaf_m, mask)
        return _voxel_grid_numpy(pts, mask, idx, min_points_per_voxel) if fits else _overflow(pts, leaf_m)
    chosen = _limits_mask(pts, limits) if limits is not None else np.ones(len(pts), np.bool_)
    sel, min_p, max_p = _selected(pts, chosen)
    if len(sel) == 0:
        return np.empty((0, 3), np.float32)
    inv = np.float32(1.0) / np.float32(leaf_m)
    span = ((max_p - min_p) * inv).astype(np.int64) + 1
    if int(span[0]) * int(span[1]) * int(span[2]) > _INT_MAX:
        return _overflow(pts, leaf_m)
    min_b = np.floor(min_p * inv).astype(np.int64)
    max_b = np.floor(max_p * inv).astype(np.int64)
    div_b = max_b - min_b + 1
    centroids, _ = _centroids(pts, sel, inv, int(min_b[0]), int(min_b[1]), int(min_b[2]), int(div_b[0]),
                              int(div_b[0] * div_b[1]))
    return np.ascontiguousarray(centroids)


def _overflow(pts: Float32Array, leaf_m: float) -> Float32Array:
    log.warning("leaf size %g m is too small for this cloud: the int32 voxel index would overflow; "
                "returning the input unchanged, as PCL does", leaf_m)
    return pts.copy()


def _voxel_grid_numpy(pts: Float32Array, mask: np.ndarray, idx: np.ndarray, min_points: int) -> Float32Array:
    """The same in numpy, with PCL's minimum points per voxel."""
    sel = pts[mask].astype(np.float64)
    order = np.argsort(idx, kind="stable")
    sorted_idx = idx[order]
    starts = np.flatnonzero(np.r_[True, sorted_idx[1:] != sorted_idx[:-1]])
    counts = np.diff(np.r_[starts, len(sorted_idx)])
    sums = np.add.reduceat(sel[order], starts, axis=0)
    centroids = (sums / counts[:, None]).astype(np.float32)
    return np.ascontiguousarray(centroids[counts >= min_points])
