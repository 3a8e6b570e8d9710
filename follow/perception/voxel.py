"""PCL VoxelGrid with PCL 1.13's exact rules (``pcl::VoxelGrid<PointXYZ>::applyFilter``).

The grid is aligned to the world origin: ``min_b = floor(min_p / leaf)``, ``ijk = floor(p / leaf) − min_b`` computed in
float32 with ``1/leaf`` as PCL does, linear index ``i + j·dx + k·dx·dy``; one centroid per occupied voxel, in ascending
index order. With filter limits, the bounds and the points come from those passing the limits. Centroids are summed
in float64 (PCL sums in float32 in an unspecified order; the difference is below 1e-7 m).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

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
    mask = _limits_mask(pts, limits)
    if not mask.any():
        return np.empty((0, 3), np.float32)
    idx, fits = voxel_indices(pts, leaf_m, mask)
    if not fits:
        log.warning("leaf size %g m is too small for this cloud: the int32 voxel index would overflow; "
                    "returning the input unchanged, as PCL does", leaf_m)
        return pts.copy()
    sel = pts[mask].astype(np.float64)
    order = np.argsort(idx, kind="stable")
    sorted_idx = idx[order]
    starts = np.flatnonzero(np.r_[True, sorted_idx[1:] != sorted_idx[:-1]])
    counts = np.diff(np.r_[starts, len(sorted_idx)])
    sums = np.add.reduceat(sel[order], starts, axis=0)
    centroids = (sums / counts[:, None]).astype(np.float32)
    if min_points_per_voxel > 0:
        centroids = centroids[counts >= min_points_per_voxel]
    return np.ascontiguousarray(centroids)
