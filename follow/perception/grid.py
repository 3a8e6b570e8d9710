"""Exact neighbour queries on a hashed uniform grid (numba), for SOR's k nearest and ROR's radius counts.

Points are bucketed into cubes of side ``cell_m`` (sorted by cell, cells found through an open-addressing hash table),
and a query visits cube shells around its cell until the answer is proven: for k-NN, until the k-th best squared
distance is within the distance from the point to the visited block's boundary; for radius counts, the block always
covers the radius. Squared distances are computed in float32 as ``dx² + dy² + dz²``, the same values FLANN (PCL's
kd-tree) computes, so the neighbour distances, and PCL's decisions made on them, are the same.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from follow.frames import Float32Array

MAX_CELLS = 4_000_000
KNN_CELL_FRACTION = 0.9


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
    ncell = dims[0] * dims[1] * dims[2]
    cstart = np.zeros(ncell + 1, np.int32)
    for i in range(n):
        for a in range(3):
            ci[i, a] = min(np.int64(math.floor((pts[i, a] - origin[a]) / cell)), dims[a] - 1)
        keys[i] = ci[i, 0] + dims[0] * (ci[i, 1] + dims[1] * ci[i, 2])
        cstart[keys[i] + 1] += 1
    for c in range(ncell):
        cstart[c + 1] += cstart[c]
    fill = cstart[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        order[fill[keys[i]]] = i
        fill[keys[i]] += 1
    return origin, dims, ci, order, cstart


def fit_cell(points: Float32Array, cell_m: float) -> float:
    """The smallest cell ≥ ``cell_m`` (m) whose grid over ``points`` has at most MAX_CELLS cells."""
    cell = cell_m
    while True:
        _, dims = grid_dims(points, cell)
        if int(dims[0]) * int(dims[1]) * int(dims[2]) <= MAX_CELLS:
            return cell
        cell *= 1.25


@njit(cache=True, nogil=True)
def _knn_one(pts, q, k1, origin, dims, ci, order, cstart, cell, h0, best):  # type: ignore[no-untyped-def]
    """Exact k1-NN of point q by expanding cube shells from half-width 0 (skipping shells < h0 already seen)."""
    n = pts.shape[0]
    kk = min(k1, n)
    maxdim = max(dims[0], max(dims[1], dims[2]))
    px, py, pz = pts[q, 0], pts[q, 1], pts[q, 2]
    c0, c1, c2 = ci[q, 0], ci[q, 1], ci[q, 2]
    best[:] = np.inf
    found = 0
    h = 0
    while True:
        for a in range(c2 - h, c2 + h + 1):
            if a < 0 or a >= dims[2]:
                continue
            for b in range(c1 - h, c1 + h + 1):
                if b < 0 or b >= dims[1]:
                    continue
                edge_ab = abs(a - c2) == h or abs(b - c1) == h
                step = 1 if (edge_ab or h == 0) else 2 * h
                c = c0 - h
                while c <= c0 + h:
                    if 0 <= c < dims[0]:
                        key = c + dims[0] * (b + dims[1] * a)
                        start, cnt = cstart[key], cstart[key + 1] - cstart[key]
                        for t in range(start, start + cnt):
                            j = order[t]
                            dx = pts[j, 0] - px
                            dy = pts[j, 1] - py
                            dz = pts[j, 2] - pz
                            d2 = dx * dx + dy * dy + dz * dz
                            if d2 < best[k1 - 1]:
                                m = k1 - 1
                                while m > 0 and best[m - 1] > d2:
                                    best[m] = best[m - 1]
                                    m -= 1
                                best[m] = d2
                            found += 1
                    c += step
        if h >= maxdim:
            return
        if found >= kk:
            bound = min(px - (origin[0] + (c0 - h) * cell), origin[0] + (c0 + h + 1) * cell - px)
            bound = min(bound, min(py - (origin[1] + (c1 - h) * cell), origin[1] + (c1 + h + 1) * cell - py))
            bound = min(bound, min(pz - (origin[2] + (c2 - h) * cell), origin[2] + (c2 + h + 1) * cell - pz))
            if best[kk - 1] <= bound * bound:
                return
        h += 1


@njit(cache=True, nogil=True)
def knn_sq_dists(pts, cell, k1):  # type: ignore[no-untyped-def]
    """The ``k1`` smallest float32 squared distances from every point to the cloud (itself included), ascending.

    Each query visits the cells of the 7×7×7 block around its own in ascending order of the smallest distance any of
    their points can have, and stops as soon as that distance exceeds its k1-th best (exact); a query the block cannot
    prove falls back to an expanding search.
    """
    n = pts.shape[0]
    origin, dims, ci, order, cstart = build_grid(pts, cell)
    out = np.full((n, k1), np.inf, np.float32)
    kk = min(k1, n)
    hb = 3
    side = 2 * hb + 1
    no = side * side * side
    offs = np.empty((no, 3), np.int64)
    dmin = np.empty(no)
    t = 0
    for a in range(-hb, hb + 1):
        for b in range(-hb, hb + 1):
            for c in range(-hb, hb + 1):
                offs[t, 0], offs[t, 1], offs[t, 2] = c, b, a
                ga, gb, gc = max(abs(a) - 1, 0), max(abs(b) - 1, 0), max(abs(c) - 1, 0)
                dmin[t] = cell * math.sqrt(ga * ga + gb * gb + gc * gc)
                t += 1
    srt = np.argsort(dmin, kind="mergesort")
    offs = offs[srt]
    dmin2 = (dmin[srt] * (1.0 - 1e-9)) ** 2
    for q in range(n):
        best = out[q]
        px, py, pz = pts[q, 0], pts[q, 1], pts[q, 2]
        c0, c1, c2 = ci[q, 0], ci[q, 1], ci[q, 2]
        found = 0
        proven = False
        for t in range(no):
            if found >= kk and dmin2[t] > best[kk - 1]:
                proven = True
                break
            cc = c0 + offs[t, 0]
            cb = c1 + offs[t, 1]
            ca = c2 + offs[t, 2]
            if cc < 0 or cb < 0 or ca < 0 or cc >= dims[0] or cb >= dims[1] or ca >= dims[2]:
                continue
            key = cc + dims[0] * (cb + dims[1] * ca)
            start, cnt = cstart[key], cstart[key + 1] - cstart[key]
            for s_ in range(start, start + cnt):
                j = order[s_]
                dx = pts[j, 0] - px
                dy = pts[j, 1] - py
                dz = pts[j, 2] - pz
                d2 = dx * dx + dy * dy + dz * dz
                found += 1
                if d2 < best[k1 - 1]:
                    m = k1 - 1
                    while m > 0 and best[m - 1] > d2:
                        best[m] = best[m - 1]
                        m -= 1
                    best[m] = d2
        # every cell within hb seen: proven if the k-th best lies inside the block's guaranteed radius
        if not proven and not (found >= kk and best[kk - 1] <= (hb * cell) ** 2):
            _knn_one(pts, q, k1, origin, dims, ci, order, cstart, cell, 0, best)
    return out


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


def knn_cell_m(points: Float32Array, k: int) -> float:
    """A grid cell (m) for k-NN: a fraction of the typical k-th neighbour distance, so that the 7×7×7 block of cells
    around a point usually proves its answer (a speed choice only; results do not depend on it)."""
    if len(points) < 2:
        return 1.0
    r_k = float(kth_radius_sample(np.ascontiguousarray(points, dtype=np.float32), k, 32))
    return fit_cell(points, max(KNN_CELL_FRACTION * r_k, 1e-6))
