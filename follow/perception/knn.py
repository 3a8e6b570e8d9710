"""PCL's per-point mean distance to the k nearest neighbours (StatisticalOutlierRemoval's statistic), exactly and fast.

Points are counting-sorted into cubes of side ``cell_m`` (each cube's points contiguous, coordinates copied in that
order). The cubes are processed one at a time: the 3×3×3 block around a cube is gathered once and shared by every
point in it. A point's k + 1 nearest (itself included) are proven to lie in the block when at least k + 1 block points
lie within the point's distance to the block's boundary; then they are picked by a threshold (guessed from the
previous point, corrected by counting passes — secant steps, bisection when one overshoots — that vectorize) and the
few extra candidates dropped; many extras (rare) are sorted instead. The points the block cannot prove (sparse parts,
outliers, about 4 %) search a box of cubes around themselves, sized from the count they had and widened until it
proves them, with the same threshold picking.

Squared distances are float32 ``dx² + dy² + dz²``, as FLANN (PCL's kd-tree) computes them. PCL sums the k square roots
in double in ascending order and rounds the mean to float32; any summation order gives the same float32 unless the
double sum lies within rounding of a float32 boundary, which is detected and then summed in PCL's order. The result
is bit-identical to PCL's, whatever ``cell_m`` is (it only changes the speed).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from follow.frames import Float32Array
from follow.perception.grid import counting_sort

# relative margin on the proof radius, far above float32 rounding of squared distances
_PROOF_MARGIN = 1e-5
# the double sum's relative error bound between two summation orders of ≤ 1000 terms, with a wide margin
_SUM_ORDER_TOL = 1e-12
# cube side over the typical k-th neighbour distance: measured fastest (bench/perception.py), exact at any value
CELL_FACTOR = 1.4
# half-width (cubes) of the block shared by a cube's points (2 with half the cube side measured slower)
BLOCK_HALF = 1
# extra candidates beyond the k + 1 accepted before the threshold is tightened
SLACK = 2


@njit(cache=True, nogil=True)
def _sorted_grid(pts, cell):  # type: ignore[no-untyped-def]
    """Counting sort of ``pts`` into cubes of side ``cell``: origin, dims, per-point cube coordinates, ``cstart`` (cube
    c holds sorted positions ``cstart[c]:cstart[c + 1]``), ``order`` (sorted position → point), coordinates in sorted
    order, and each sorted point's cube key."""
    n = pts.shape[0]
    origin = np.empty(3)
    dims = np.empty(3, np.int64)
    for a in range(3):
        lo = pts[0, a]
        hi = pts[0, a]
        for i in range(n):
            lo = min(lo, pts[i, a])
            hi = max(hi, pts[i, a])
        origin[a] = lo
        dims[a] = np.int64(math.floor((hi - lo) / cell)) + 1
    keys = np.empty(n, np.int64)
    for i in range(n):
        c0 = min(np.int64(math.floor((pts[i, 0] - origin[0]) / cell)), dims[0] - 1)
        c1 = min(np.int64(math.floor((pts[i, 1] - origin[1]) / cell)), dims[1] - 1)
        c2 = min(np.int64(math.floor((pts[i, 2] - origin[2]) / cell)), dims[2] - 1)
        keys[i] = c0 + dims[0] * (c1 + dims[1] * c2)
    cstart = np.zeros(dims[0] * dims[1] * dims[2] + 1, np.int64)
    order = counting_sort(keys, cstart)
    xs = np.empty(n, np.float32)
    ys = np.empty(n, np.float32)
    zs = np.empty(n, np.float32)
    skeys = np.empty(n, np.int64)
    for t in range(n):
        j = order[t]
        xs[t] = pts[j, 0]
        ys[t] = pts[j, 1]
        zs[t] = pts[j, 2]
        skeys[t] = keys[j]
    return origin, dims, cstart, order, xs, ys, zs, skeys


@njit(cache=True, nogil=True)
def _block_size(cstart, dims, c0, c1, c2, h):  # type: ignore[no-untyped-def]
    m = 0
    for a in range(max(c2 - h, 0), min(c2 + h + 1, dims[2])):
        for b in range(max(c1 - h, 0), min(c1 + h + 1, dims[1])):
            base = dims[0] * (b + dims[1] * a)
            m += cstart[base + min(c0 + h, dims[0] - 1) + 1] - cstart[base + max(c0 - h, 0)]
    return m


@njit(cache=True, nogil=True)
def _gather(cstart, dims, xs, ys, zs, c0, c1, c2, h, bx, by, bz):  # type: ignore[no-untyped-def]
    """Copy the points of the block of half-width ``h`` cubes around cube (c0, c1, c2) into bx, by, bz."""
    m = 0
    for a in range(max(c2 - h, 0), min(c2 + h + 1, dims[2])):
        for b in range(max(c1 - h, 0), min(c1 + h + 1, dims[1])):
            base = dims[0] * (b + dims[1] * a)
            for j in range(cstart[base + max(c0 - h, 0)], cstart[base + min(c0 + h, dims[0] - 1) + 1]):
                bx[m] = xs[j]
                by[m] = ys[j]
                bz[m] = zs[j]
                m += 1
    return m


@njit(cache=True, nogil=True)
def _proof_sq(px, py, pz, origin, dims, cell, c0, c1, c2, h):  # type: ignore[no-untyped-def]
    """Squared radius (float32, shrunk by a margin) within which every point lies inside the block: the distance from
    the query to the block's nearest face; faces beyond the grid's edge do not count (nothing lies there)."""
    r = 1e30
    if c0 - h > 0:
        r = min(r, px - (origin[0] + (c0 - h) * cell))
    if c0 + h + 1 < dims[0]:
        r = min(r, origin[0] + (c0 + h + 1) * cell - px)
    if c1 - h > 0:
        r = min(r, py - (origin[1] + (c1 - h) * cell))
    if c1 + h + 1 < dims[1]:
        r = min(r, origin[1] + (c1 + h + 1) * cell - py)
    if c2 - h > 0:
        r = min(r, pz - (origin[2] + (c2 - h) * cell))
    if c2 + h + 1 < dims[2]:
        r = min(r, origin[2] + (c2 + h + 1) * cell - pz)
    if r >= 1e30:
        return np.float32(np.inf)
    return np.float32((max(r, 0.0) * (1.0 - _PROOF_MARGIN)) ** 2)


@njit(cache=True, nogil=True)
def _ordered_mean(sorted_d2, k):  # type: ignore[no-untyped-def]
    """PCL's mean: skip the first (the point itself), sum sqrt in double in ascending order, round to float32."""
    acc = 0.0
    for j in range(1, k + 1):
        acc += math.sqrt(np.float64(sorted_d2[j]))
    return np.float32(acc / k)


@njit(cache=True, nogil=True, fastmath={"reassoc"})
def _sqrt_sum(sel, n):  # type: ignore[no-untyped-def]
    """Sum of the square roots (double) of ``sel[:n]`` in any order (reassociated, so vectorized)."""
    acc = 0.0
    for j in range(n):
        acc += math.sqrt(np.float64(sel[j]))
    return acc


@njit(cache=True, nogil=True)
def _mean_of_smallest(sel, c, k1, k):  # type: ignore[no-untyped-def]
    """Mean distance from the k1 = k + 1 smallest of ``sel[:c]`` (squared, self included); also their largest."""
    for e in range(c - k1):  # drop the c − k1 largest (c − k1 is small)
        last = c - 1 - e
        im = 0
        vm = sel[0]
        for j in range(1, last + 1):
            if sel[j] > vm:
                im = j
                vm = sel[j]
        sel[im] = sel[last]
    top = sel[0]
    for j in range(1, k1):
        top = max(top, sel[j])
    acc = _sqrt_sum(sel, k1)
    lo = np.float32(acc * (1.0 - _SUM_ORDER_TOL) / k)
    hi = np.float32(acc * (1.0 + _SUM_ORDER_TOL) / k)
    if lo == hi:
        return lo, top
    return _ordered_mean(np.sort(sel[:k1]), k), top


@njit(cache=True, nogil=True)
def _count_within(d2s, m, tg):  # type: ignore[no-untyped-def]
    c = 0
    for j in range(m):
        c += 1 if d2s[j] <= tg else 0
    return c


@njit(cache=True, nogil=True)
def _select_mean(d2s, m, c, tg, r2, k1, k, sel):  # type: ignore[no-untyped-def]
    """From the m squared distances ``d2s`` of a block whose proof radius² is ``r2``, with ``c`` of them ≤ the guess
    ``tg``: raise the threshold (counting) until k1 lie within it, or give up at r2 (ok False; then ``top`` is the
    count within r2). Then the mean of the k1 smallest and their largest."""
    while c < k1 and tg < r2:
        # on a surface the count grows about linearly with the squared radius
        tg = min(np.float32(tg * max(1.25, (k1 + 2.0) / max(c, 1))), r2)
        c = _count_within(d2s, m, tg)
    if c < k1:
        return False, np.float32(0.0), np.float32(c)
    lo = np.float32(0.0)
    for _ in range(8):  # tighten (secant on the count, bisection when it overshoots) to a few extra candidates
        if c <= k1 + SLACK:
            break
        tight = np.float32(tg * (k1 + 2.0) / c)
        if tight <= lo:
            tight = np.float32(0.5 * (lo + tg))
        ct = _count_within(d2s, m, tight)
        if ct >= k1:
            tg, c = tight, ct
        else:
            lo = tight
    c = 0
    for j in range(m):
        sel[c] = d2s[j]
        c += 1 if d2s[j] <= tg else 0
    if c > k1 + 16:
        s = np.sort(sel[:c])
        return True, _ordered_mean(s, k), s[k1 - 1]
    mean, top = _mean_of_smallest(sel, c, k1, k)
    return True, mean, top


@njit(cache=True, nogil=True)
def _box_fallback(origin, dims, cstart, xs, ys, zs, cell, px, py, pz, k1, k, rad, buf, sel):  # type: ignore[no-untyped-def]
    """The cubes overlapping the box of half-side ``rad`` (m) around the query, widened until k1 points lie within
    its proof radius (the distance to the box's faces inside the grid). ``buf``, ``sel`` are reusable float32
    buffers; returns the mean, the largest of the k1 squared distances and the (grown) buffers."""
    p = (px, py, pz)
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    while True:
        r = 1e30
        for a in range(3):
            top_a = dims[a] - 1
            hi[a] = min(np.int64(math.floor((p[a] + rad - origin[a]) / cell)), top_a)
            lo_a = np.int64(math.floor((p[a] - rad - origin[a]) / cell))
            lo[a] = 0 if lo_a < 0 else (hi[a] if lo_a > hi[a] else lo_a)
            if lo[a] > 0:
                r = min(r, p[a] - (origin[a] + lo[a] * cell))
            if hi[a] + 1 < dims[a]:
                r = min(r, origin[a] + (hi[a] + 1) * cell - p[a])
        r2 = np.float32(np.inf) if r >= 1e30 else np.float32((max(r, 0.0) * (1.0 - _PROOF_MARGIN)) ** 2)
        m = 0
        for a in range(lo[2], hi[2] + 1):
            for b in range(lo[1], hi[1] + 1):
                base = dims[0] * (b + dims[1] * a)
                m += cstart[base + hi[0] + 1] - cstart[base + lo[0]]
        if m > buf.shape[0]:
            buf = np.empty(2 * m, np.float32)
            sel = np.empty(2 * m, np.float32)
        m = 0
        for a in range(lo[2], hi[2] + 1):
            for b in range(lo[1], hi[1] + 1):
                base = dims[0] * (b + dims[1] * a)
                for j in range(cstart[base + lo[0]], cstart[base + hi[0] + 1]):
                    dx = xs[j] - px
                    dy = ys[j] - py
                    dz = zs[j] - pz
                    buf[m] = dx * dx + dy * dy + dz * dz
                    m += 1
        tg = min(np.float32(rad * rad), r2)
        c = _count_within(buf, m, tg)
        ok, mean, top = _select_mean(buf, m, c, tg, r2, k1, k, sel)
        if ok:
            return mean, top, buf, sel
        rad *= 2.0 if top < 1.0 else min(2.0, max(1.2, math.sqrt((k1 + 2.0) / top)))  # the box grows past the grid


@njit(cache=True, nogil=True)
def mean_knn_dists(pts, k, cell):  # type: ignore[no-untyped-def]
    """For every point of ``pts`` (n ≥ k + 1, float32, finite), PCL's mean distance to its k nearest other points."""
    n = pts.shape[0]
    origin, dims, cstart, order, xs, ys, zs, skeys = _sorted_grid(pts, cell)
    k1 = k + 1
    hb = BLOCK_HALF
    out = np.zeros(n, np.float32)
    cap = 64
    bx = np.empty(cap, np.float32)
    by = np.empty(cap, np.float32)
    bz = np.empty(cap, np.float32)
    d2s = np.empty(cap, np.float32)
    sel = np.empty(cap, np.float32)
    fbuf = np.empty(1024, np.float32)
    fsel = np.empty(1024, np.float32)
    guess = np.float32(cell * cell)
    t0 = 0
    while t0 < n:
        key = skeys[t0]
        t1 = cstart[key + 1]
        c0 = key % dims[0]
        c1 = (key // dims[0]) % dims[1]
        c2 = key // (dims[0] * dims[1])
        m = _block_size(cstart, dims, c0, c1, c2, hb)
        if m > cap:
            while m > cap:
                cap *= 2
            bx = np.empty(cap, np.float32)
            by = np.empty(cap, np.float32)
            bz = np.empty(cap, np.float32)
            d2s = np.empty(cap, np.float32)
            sel = np.empty(cap, np.float32)
        _gather(cstart, dims, xs, ys, zs, c0, c1, c2, hb, bx, by, bz)
        for t in range(t0, t1):
            px = xs[t]
            py = ys[t]
            pz = zs[t]
            r2 = _proof_sq(px, py, pz, origin, dims, cell, c0, c1, c2, hb)
            ok = False
            mean = np.float32(0.0)
            top = np.float32(0.0)
            if m >= k1:
                # a threshold a little above the k+1-th distance, from the previous point; counted as computed
                tg = min(guess, r2)
                for j in range(m):
                    dx = bx[j] - px
                    dy = by[j] - py
                    dz = bz[j] - pz
                    d2s[j] = dx * dx + dy * dy + dz * dz
                c = _count_within(d2s, m, tg)
                ok, mean, top = _select_mean(d2s, m, c, tg, r2, k1, k, sel)
            if not ok:
                # fewer than k1 within sqrt(r2) (top holds the count): search a box about sqrt(k1 / count) wider
                grow = 2.0 if m < k1 or top < 1.0 else max(1.2, math.sqrt((k1 + 2.0) / top))
                rad = min(max(math.sqrt(r2) * grow, 0.5 * cell), cell * (max(dims[0], dims[1], dims[2]) + 1.0))
                mean, top, fbuf, fsel = _box_fallback(origin, dims, cstart, xs, ys, zs, cell, px, py, pz, k1, k, rad,
                                                      fbuf, fsel)
            out[order[t]] = mean
            if ok:
                guess = np.float32(max(top, np.float32(1e-12)) * 1.1)
        t0 = t1
    return out


@njit(cache=True, nogil=True)
def mean_knn_dists_brute(pts, k):  # type: ignore[no-untyped-def]
    """The same statistic by brute force (any n ≥ 1): with fewer than k other points, the sum over those that exist,
    still divided by k (PCL reads past its result there; this is what its tests see)."""
    n = pts.shape[0]
    out = np.zeros(n, np.float32)
    d2 = np.empty(n, np.float32)
    for i in range(n):
        for j in range(n):
            dx = pts[j, 0] - pts[i, 0]
            dy = pts[j, 1] - pts[i, 1]
            dz = pts[j, 2] - pts[i, 2]
            d2[j] = dx * dx + dy * dy + dz * dz
        s = np.sort(d2)
        acc = 0.0
        for j in range(1, min(k + 1, n)):
            acc += math.sqrt(np.float64(s[j]))
        out[i] = np.float32(acc / k)
    return out


@njit(cache=True, nogil=True)
def _bounds(pts):  # type: ignore[no-untyped-def]
    """Per-axis minimum and maximum (float64) of ``pts`` (n ≥ 1, 3)."""
    lo = np.empty(3)
    hi = np.empty(3)
    for a in range(3):
        lo[a] = pts[0, a]
        hi[a] = pts[0, a]
    for i in range(pts.shape[0]):
        for a in range(3):
            lo[a] = min(lo[a], pts[i, a])
            hi[a] = max(hi[a], pts[i, a])
    return lo, hi


def knn_cell_m(points: Float32Array, k: int, r_k_m: float) -> float:
    """The cube side (m) for :func:`mean_knn_dists`: CELL_FACTOR × the typical k-th neighbour distance ``r_k_m``, so most
    points are proven by their 3×3×3 block, grown until the grid has at most 4 M cubes."""
    del k
    cell = max(CELL_FACTOR * r_k_m / BLOCK_HALF, 1e-6)
    lo, hi = _bounds(points)
    while float(np.prod(np.floor((hi - lo) / cell) + 1)) > 4_000_000:
        cell *= 1.25
    return cell
