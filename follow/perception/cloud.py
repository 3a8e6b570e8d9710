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
    return pts[passthrough_mask(pts, 2, min_depth_m, max_depth_m)]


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
