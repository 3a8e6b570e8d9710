"""A uniform grid of cubes (numba) for ROR's exact radius counts, and a sample of k-th neighbour distances.

Points are counting-sorted into cubes of side ``cell_m`` ≥ the radius, so the 3×3×3 cubes around a point hold every
point within the radius. Squared distances are float32 ``dx² + dy² + dz²``, the values FLANN (PCL's kd-tree)
computes, so PCL's decisions made on them are the same. SOR's k nearest live in :mod:`follow.perception.knn`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from follow.frames import Float32Array

MAX_CELLS = 4_000_000


@njit(cache=True, nogil=True)
def grid_dims(pts, cell):  # type: ignore[no-untyped-def]
    """Origin (m) and cell counts per axis of the grid of side ``cell`` covering ``pts``."""
    n = pts.shape[0]
    origin = np.empty(3)
    top = np.empty(3)
    for a in range(3):
        origin[a] = pts[0, a]
        top[a] = pts[0, a]
        for i in range(n):
            origin[a] = min(origin[a], pts[i, a])
            top[a] = max(top[a], pts[i, a])
    dims = np.empty(3, np.int64)
    for a in range(3):
        dims[a] = np.int64(math.floor((top[a] - origin[a]) / cell)) + 1
    return origin, dims


@njit(cache=True, nogil=True)
def build_grid(pts, cell):  # type: ignore[no-untyped-def]
    """Bucket ``pts`` (n, 3) float32 into cubes of side ``cell`` (counting sort into a dense cell table).

    Returns origin, dims, per-point cell coordinates, the points in cell order, and ``cstart`` (cell c holds
    ``order[cstart[c]:cstart[c + 1]]``). The caller keeps ``dims.prod()`` ≤ MAX_CELLS.
    """
    n = pts.shape[0]
    origin, dims = grid_dims(pts, cell)
    ci = np.empty((n, 3), np.int64)
    keys = np.empty(n, np.int64)
    for i in range(n):
        for a in range(3):
            ci[i, a] = min(np.int64(math.floor((pts[i, a] - origin[a]) / cell)), dims[a] - 1)
        keys[i] = ci[i, 0] + dims[0] * (ci[i, 1] + dims[1] * ci[i, 2])
    cstart = np.zeros(dims[0] * dims[1] * dims[2] + 1, np.int32)
    order = counting_sort(keys, cstart)
    return origin, dims, ci, order, cstart


@njit(cache=True, nogil=True)
def counting_sort(keys, cstart):  # type: ignore[no-untyped-def]
    """Stable counting sort of ``keys`` (n,) int64 in [0, len(cstart) - 1): fills the zeroed ``cstart`` so that key
    c holds sorted positions ``cstart[c]:cstart[c + 1]``, and returns ``order`` (sorted position → index)."""
    n = keys.shape[0]
    for i in range(n):
        cstart[keys[i] + 1] += 1
    for c in range(cstart.shape[0] - 1):
        cstart[c + 1] += cstart[c]
    fill = cstart[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        order[fill[keys[i]]] = i
        fill[keys[i]] += 1
    return order


def fit_cell(points: Float32Array, cell_m: float) -> float:
    """The smallest cell ≥ ``cell_m`` (m) whose grid over ``points`` has at most MAX_CELLS cells."""
    cell = cell_m
    while True:
        _, dims = grid_dims(points, cell)
        if int(dims[0]) * int(dims[1]) * int(dims[2]) <= MAX_CELLS:
            return cell
        cell *= 1.25


@njit(cache=True, nogil=True)
def kth_radius_sample(pts, k, samples):  # type: ignore[no-untyped-def]
    """Median distance (m) to the k-th nearest other point over ``samples`` evenly spaced points (brute force)."""
    n = pts.shape[0]
    s = min(samples, n)
    radii = np.empty(s)
    d2 = np.empty(n, np.float32)
    for i in range(s):
        q = (i * n) // s
        for j in range(n):
            dx = pts[j, 0] - pts[q, 0]
            dy = pts[j, 1] - pts[q, 1]
            dz = pts[j, 2] - pts[q, 2]
            d2[j] = dx * dx + dy * dy + dz * dz
        kk = min(k, n - 1)
        radii[i] = math.sqrt(np.partition(d2, kk)[kk])
    return np.median(radii)


@njit(cache=True, nogil=True)
def radius_counts(pts, r, cap, cell):  # type: ignore[no-untyped-def]
    """Points (itself included) with float32 squared distance ≤ r² from each point, counting at most ``cap``.

    ``cell`` ≥ r (from :func:`fit_cell`), so the 3×3×3 cells around a point hold every point within r.
    """
    n = pts.shape[0]
    _, dims, ci, order, cstart = build_grid(pts, cell)
    r2 = r * r
    out = np.zeros(n, np.int64)
    for q in range(n):
        px, py, pz = pts[q, 0], pts[q, 1], pts[q, 2]
        cnt_q = 0
        for a in range(ci[q, 2] - 1, ci[q, 2] + 2):
            if a < 0 or a >= dims[2] or cnt_q >= cap:
                continue
            for b in range(ci[q, 1] - 1, ci[q, 1] + 2):
                if b < 0 or b >= dims[1] or cnt_q >= cap:
                    continue
                for c in range(ci[q, 0] - 1, ci[q, 0] + 2):
                    if c < 0 or c >= dims[0] or cnt_q >= cap:
                        continue
                    key = c + dims[0] * (b + dims[1] * a)
                    start, cnt = cstart[key], cstart[key + 1] - cstart[key]
                    for t in range(start, start + cnt):
                        j = order[t]
                        dx = pts[j, 0] - px
                        dy = pts[j, 1] - py
                        dz = pts[j, 2] - pz
                        if np.float64(dx * dx + dy * dy + dz * dz) <= r2:
                            cnt_q += 1
                            if cnt_q >= cap:
                                break
        out[q] = cnt_q
    return out
