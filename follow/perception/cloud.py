"""Point-cloud helpers shared by the backends: finite masks, the depth crop (PCL PassThrough on z), raw nearest.

Clouds are ``(N, 3)`` float32 arrays in the camera optical frame (metres); organized clouds are ``(H, W, 3)``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from follow.frames import Float32Array, FloatArray

BoolArray = NDArray[np.bool_]


def as_points(cloud: Float32Array) -> Float32Array:
    """View an organized ``(H, W, 3)`` or unorganized ``(N, 3)`` cloud as ``(N, 3)`` float32 (row-major order)."""
    arr = np.asarray(cloud)
    if arr.ndim < 2 or arr.shape[-1] != 3:
        raise ValueError(f"a cloud must have shape (N, 3) or (H, W, 3), got {arr.shape}")
    return np.ascontiguousarray(arr.reshape(-1, 3), dtype=np.float32)


@njit(cache=True, nogil=True)
def _finite_rows(points):  # type: ignore[no-untyped-def]
    """One pass over ``(N, 3)`` float32: True where x, y and z are all finite."""
    n = points.shape[0]
    ok = np.empty(n, np.bool_)
    for i in range(n):
        ok[i] = math.isfinite(points[i, 0]) and math.isfinite(points[i, 1]) and math.isfinite(points[i, 2])
    return ok


def finite_mask(points: Float32Array) -> BoolArray:
    """True where all three coordinates are finite (PCL's ``isFinite``)."""
    arr = np.asarray(points)
    if arr.ndim == 2 and arr.shape[1] == 3 and arr.dtype == np.float32:
        return np.asarray(_finite_rows(arr))
    return np.asarray(np.isfinite(arr).all(axis=-1))


@njit(cache=True, nogil=True)
def _rows_where(points, mask):  # type: ignore[no-untyped-def]
    n = 0
    for i in range(mask.shape[0]):
        n += 1 if mask[i] else 0
    out = np.empty((n, 3), np.float32)
    j = 0
    for i in range(mask.shape[0]):
        if mask[i]:
            out[j, 0] = points[i, 0]
            out[j, 1] = points[i, 1]
            out[j, 2] = points[i, 2]
            j += 1
    return out


def take_rows(points: Float32Array, mask: BoolArray) -> Float32Array:
    """The rows of an ``(N, 3)`` float32 cloud where ``mask`` is True, in order, as a new ``(M, 3)`` array (the same as
    ``points[mask]``, which numpy does about 13× slower for this shape)."""
    pts = np.asarray(points)
    keep = np.asarray(mask)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.dtype != np.float32 or keep.shape != (len(pts),):
        return np.ascontiguousarray(pts[keep])
    return np.asarray(_rows_where(pts, keep.astype(np.bool_, copy=False)))


def passthrough_mask(points: Float32Array, axis: int, lo_m: float, hi_m: float, *, negative: bool = False) -> BoolArray:
    """PCL PassThrough: keep finite points with ``lo ≤ p[axis] ≤ hi`` (or, with ``negative``, those outside).

    Non-finite points are always removed, as PCL does.
    """
    ok = finite_mask(points)
    v = points[:, axis]
    with np.errstate(invalid="ignore"):
        inside = (v >= np.float32(lo_m)) & (v <= np.float32(hi_m))
    return np.asarray(ok & (~inside if negative else inside))


def crop_depth(points: Float32Array, min_depth_m: float, max_depth_m: float) -> Float32Array:
    """The depth crop: finite points with ``min ≤ z ≤ max`` (metres along the optical axis), as ``(M, 3)``."""
    pts = as_points(points)
    return take_rows(pts, passthrough_mask(pts, 2, min_depth_m, max_depth_m))


def raw_nearest_index(points: Float32Array) -> int | None:
    """Index of the finite point nearest the camera origin (Euclidean), first on ties; None if there is none."""
    pts = as_points(points)
    if len(pts) == 0:
        return None
    r2 = np.einsum("ij,ij->i", pts.astype(np.float64), pts.astype(np.float64))
    r2[~np.isfinite(r2)] = np.inf
    i = int(np.argmin(r2))
    return None if not np.isfinite(r2[i]) else i


def raw_nearest(points: Float32Array) -> FloatArray | None:
    """The finite point nearest the camera (m, float64 ``(3,)``), or None for an empty/all-invalid cloud."""
    i = raw_nearest_index(points)
    return None if i is None else as_points(points)[i].astype(np.float64)


@njit(cache=True, nogil=True)
def _depth_points(depth, unit, rx, ry, lo, hi, out):  # type: ignore[no-untyped-def]
    """Back-project the valid pixels of ``depth`` in row-major order; keep those with ``lo ≤ z ≤ hi`` in ``out``.

    ``z = float32(d)·unit``, ``x = rx[u]·z``, ``y = ry[v]·z`` in float32, as :func:`follow.frames.depth_to_points`;
    valid = z finite and > 0. Returns (points kept, valid points, nearest valid point's x, y, z; NaN if none), the
    nearest by squared range in float64, first on ties, as :func:`raw_nearest`.
    """
    h, w = depth.shape
    kept = 0
    valid = 0
    best = np.inf
    bx = by = bz = np.float32(np.nan)
    for v in range(h):
        ray_y = ry[v]
        for u in range(w):
            z = np.float32(depth[v, u]) * unit
            if not (math.isfinite(z) and z > 0):
                continue
            x = rx[u] * z
            y = ray_y * z
            valid += 1
            r2 = np.float64(x) * np.float64(x) + np.float64(y) * np.float64(y) + np.float64(z) * np.float64(z)
            if r2 < best:
                best, bx, by, bz = r2, x, y, z
            if lo <= z <= hi:
                out[kept, 0] = x
                out[kept, 1] = y
                out[kept, 2] = z
                kept += 1
    return kept, valid, bx, by, bz


def depth_points(depth: NDArray[np.generic], depth_unit_m: float, rx: Float32Array, ry: Float32Array,
                 min_depth_m: float = -math.inf, max_depth_m: float = math.inf
                 ) -> tuple[Float32Array, int, FloatArray | None]:
    """Depth image → the depth-cropped cloud in one pass, without the organized cloud in between.

    The same points, in the same order, as ``crop_depth(depth_to_points(frame.depth_m(), info))``, and the same
    raw nearest point as ``raw_nearest`` of all valid points (before the crop).

    Args:
        depth: (H, W) raw depth (uint16 counts or float32 metres; other dtypes are converted to float32).
        depth_unit_m: metres per count.
        rx, ry: ray slopes ``(u − cx)/fx`` (W,) and ``(v − cy)/fy`` (H,), float32.
        min_depth_m, max_depth_m: the crop on z (m); the defaults keep every valid point.

    Returns:
        ``(points (M, 3) float32 m, number of valid pixels, raw nearest point (3,) float64 m or None)``.
    """
    d = np.asarray(depth)
    if d.dtype not in (np.uint16, np.float32):
        d = d.astype(np.float32)
    out = np.empty((d.size, 3), np.float32)
    with np.errstate(over="ignore"):
        lo, hi, unit = np.float32(min_depth_m), np.float32(max_depth_m), np.float32(depth_unit_m)
    kept, valid, x, y, z = _depth_points(d, unit, rx, ry, lo, hi, out)
    raw = None if valid == 0 else np.array([x, y, z], dtype=np.float64)
    return out[:kept], int(valid), raw


def warm_up() -> None:
    """Compile (or load from numba's cache) the depth → points kernel for uint16 and float32 depth."""
    rays = np.zeros(2, np.float32)
    for dtype in (np.uint16, np.float32):
        depth_points(np.ones((2, 2), dtype), 0.001, rays, rays, 0.0, 1.0)
