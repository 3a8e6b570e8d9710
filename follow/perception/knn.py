"""PCL's per-point mean distance to the k nearest neighbours (StatisticalOutlierRemoval's statistic), exactly and fast.

Points are counting-sorted into cubes of side ``cell_m`` (each cube's points contiguous, coordinates copied in that
order; a table of where each row of cubes starts lets searches skip empty rows). The cubes are processed one at a time:
the 3×3×3 block around a cube is gathered once and shared by every point in it. A point's k + 1 nearest (itself
included) are proven to lie in the block when at least k + 1 block points lie within the point's distance to the block's
boundary; then they are picked by a threshold (guessed from the previous point, corrected by counting passes — secant
steps, bisection when one overshoots — that vectorize), left-packed out of the block (:mod:`follow.perception.simd`),
and their mean taken from the sum of all the candidates' square roots less the few largest. The points the block
cannot prove (sparse parts, outliers, a few per cent) are searched after all the others, in the rows of cubes that
meet a ball around them, widened until it holds k + 1 points; a point found on the way whose own k + 1 nearest are
known bounds the radius (they all lie within the distance to it plus its radius).

Squared distances are float32 ``dx² + dy² + dz²``, as FLANN (PCL's kd-tree) computes them. PCL sums the k square roots
in double in ascending order and rounds the mean to float32; any summation order gives the same float32 unless the
double sum lies within rounding of a float32 boundary, which is detected and then summed in PCL's order. The result
is bit-identical to PCL's, whatever ``cell_m`` is (it only changes the speed).

The kernel's work arrays are kept per thread between calls (sized to the largest cloud seen): a fresh allocation of
them costs page faults that take a noticeable part of the run.
"""

from __future__ import annotations

import contextvars
import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numba import njit

from follow.frames import Float32Array
from follow.perception.simd import pack_le

# relative margin on the proof and search radii, far above float32 rounding of squared distances
_PROOF_MARGIN = 1e-5
# the double sum's error bound between two summation orders of ≤ 1000 terms, relative to the sum, with a wide margin
_SUM_ORDER_TOL = 1e-12
# cube side over the typical k-th neighbour distance: measured fastest (bench/perception.py), exact at any value
CELL_FACTOR = 1.4
# extra candidates beyond the k + 1 accepted before the threshold is tightened
SLACK = 2
# rows of cubes with at most this many points are searched whole (no look-up of the cubes' bounds)
ROW_SCAN = 32
_ONE = np.int32(1)
_ZERO = np.int32(0)
_U1 = np.uint64(1)
_U0 = np.uint64(0)
_IMAX = np.int32(0x7FFFFFFF)


@njit(cache=True, nogil=True)
def _grid_dims(pts, cell):  # type: ignore[no-untyped-def]
    """Origin (float64, the per-axis minimum) and cube counts per axis of the grid of side ``cell`` over ``pts``."""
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
    return origin, dims


@njit(cache=True, nogil=True)
def _sort_into(pts, cell, origin, dims, cstart, rows, order, xs, ys, zs, keys, skeys):  # type: ignore[no-untyped-def]
    """Stable counting sort of ``pts`` into the cubes: cube c holds sorted positions ``cstart[c]:cstart[c + 1]``,
    ``order`` maps a sorted position to its point, xs/ys/zs are the coordinates and ``skeys`` the cube in sorted order;
    row r of cubes (all x for one y, z) starts at ``rows[r]``."""
    n = pts.shape[0]
    d0 = dims[0]
    d1 = dims[1]
    ncell = d0 * d1 * dims[2]
    for c in range(ncell + 2):
        cstart[c] = 0
    for i in range(n):
        c0 = min(np.int64(np.floor((pts[i, 0] - origin[0]) / cell)), d0 - 1)
        c1 = min(np.int64(np.floor((pts[i, 1] - origin[1]) / cell)), d1 - 1)
        c2 = min(np.int64(np.floor((pts[i, 2] - origin[2]) / cell)), dims[2] - 1)
        key = c0 + d0 * (c1 + d1 * c2)
        keys[i] = key
        cstart[key + 2] += 1
    acc = 0
    for c in range(ncell + 2):
        acc += cstart[c]
        cstart[c] = acc
    # cstart[key + 1] is now where cube key starts; placing its points moves it to where cube key + 1 starts
    for i in range(n):
        key = keys[i]
        t = cstart[key + 1]
        cstart[key + 1] = t + 1
        order[t] = i
        xs[t] = pts[i, 0]
        ys[t] = pts[i, 1]
        zs[t] = pts[i, 2]
        skeys[t] = key
    nrow = d1 * dims[2]
    for r in range(nrow):
        rows[r] = cstart[r * d0]
    rows[nrow] = n


@njit(cache=True, nogil=True)
def _gather(cstart, dims, xs, ys, zs, c0, c1, c2, bx, by, bz):  # type: ignore[no-untyped-def]
    """Copy the 3×3×3 cubes around (c0, c1, c2) into bx, by, bz (each row of three cubes is one sorted range); returns
    the count."""
    d0 = dims[0]
    d1 = dims[1]
    x0 = max(c0 - 1, 0)
    x1 = min(c0 + 1, d0 - 1) + 1
    m = _U0
    for a in range(max(c2 - 1, 0), min(c2 + 1, dims[2] - 1) + 1):
        for b in range(max(c1 - 1, 0), min(c1 + 1, d1 - 1) + 1):
            base = d0 * (b + d1 * a)
            for j in range(np.uint64(cstart[base + x0]), np.uint64(cstart[base + x1])):
                bx[m] = xs[j]
                by[m] = ys[j]
                bz[m] = zs[j]
                m += _U1
    return np.int64(m)


@njit(cache=True, nogil=True, inline="always")
def _proof_sq(px, py, pz, origin, dims, cell, c0, c1, c2):  # type: ignore[no-untyped-def]
    """Squared radius (float32, shrunk by a margin) within which every point lies inside the 3×3×3 block: the distance
    from the query to the block's nearest face; faces beyond the grid's edge do not count (nothing lies there)."""
    r = 1e30
    if c0 - 1 > 0:
        r = min(r, px - (origin[0] + (c0 - 1) * cell))
    if c0 + 2 < dims[0]:
        r = min(r, origin[0] + (c0 + 2) * cell - px)
    if c1 - 1 > 0:
        r = min(r, py - (origin[1] + (c1 - 1) * cell))
    if c1 + 2 < dims[1]:
        r = min(r, origin[1] + (c1 + 2) * cell - py)
    if c2 - 1 > 0:
        r = min(r, pz - (origin[2] + (c2 - 1) * cell))
    if c2 + 2 < dims[2]:
        r = min(r, origin[2] + (c2 + 2) * cell - pz)
    if r >= 1e30:
        return np.float32(np.inf)
    r = max(r, 0.0) * (1.0 - _PROOF_MARGIN)
    return np.float32(r * r)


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


@njit(cache=True, nogil=True, inline="always")
def _imax_below(bits, c, b):  # type: ignore[no-untyped-def]
    """The largest of ``bits[:c]`` below ``b`` (−1 if none): squared distances are ≥ +0, so their float32 bit patterns
    order as the values do, and integer maxima vectorize."""
    v = np.int32(-1)
    for j in range(c):
        x = bits[j]
        v = max(v, x if x < b else np.int32(-1))
    return v


@njit(cache=True, nogil=True, inline="always")
def _icount_eq(bits, c, v):  # type: ignore[no-untyped-def]
    n = _ZERO
    for j in range(c):
        n = np.int32(n + (_ONE if bits[j] == v else _ZERO))
    return np.int64(n)


@njit(cache=True, nogil=True, inline="always")
def _mean_sel(sel, c, k1, k, sc):  # type: ignore[no-untyped-def]
    """Mean distance from the k1 = k + 1 smallest of ``sel[:c]`` (c ≥ k1, squared, self included) and the largest of
    them: the sum over all c less the c − k1 largest (found by vectorized maxima); an error bound relative to the
    whole sum decides whether the float32 mean is certain, else it is summed in PCL's order. ``sc``: int32 scratch."""
    bits = sel.view(np.int32)
    sf = sc.view(np.float32)
    acc_all = _sqrt_sum(sel, c)
    topb = _imax_below(bits, c, _IMAX)
    e_left = c - k1
    dropped = 0.0
    while e_left > 0:
        n_at = _icount_eq(bits, c, topb)
        sc[0] = topb
        tv = math.sqrt(np.float64(sf[0]))
        if n_at > e_left:
            dropped += e_left * tv
            e_left = 0
        else:
            dropped += n_at * tv
            e_left -= n_at
            topb = _imax_below(bits, c, topb)
    sc[0] = topb
    top = sf[0]
    acc = acc_all - dropped
    err = _SUM_ORDER_TOL * acc_all
    lo = np.float32((acc - err) / k)
    hi = np.float32((acc + err) / k)
    if lo == hi:
        return lo, top
    return _ordered_mean(np.sort(sel[:c]), k), top


@njit(cache=True, nogil=True, inline="always")
def _count_within(d2s, m, tg):  # type: ignore[no-untyped-def]
    c = _ZERO  # int32 lanes: twice the vector width of int64
    for j in range(m):
        c = np.int32(c + (_ONE if d2s[j] <= tg else _ZERO))
    return np.int64(c)


@njit(cache=True, nogil=True, inline="always")
def _tighten(d2s, m, c, tg, r2, k1):  # type: ignore[no-untyped-def]
    """From the m squared distances ``d2s`` whose proof radius² is ``r2``, with ``c`` of them ≤ the guess ``tg``:
    raise the threshold (counting) until k1 lie within it, or give up at r2 (ok False, with the count within r2);
    then lower it (secant on the count, bisection when it overshoots) to a few extra candidates."""
    while c < k1 and tg < r2:
        # on a surface the count grows about linearly with the squared radius
        tg = min(np.float32(tg * max(1.25, (k1 + 2.0) / max(c, 1))), r2)
        c = _count_within(d2s, m, tg)
    if c < k1:
        return False, tg, c
    lo = np.float32(0.0)
    for _ in range(8):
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
    return True, tg, c


@njit(cache=True, nogil=True, inline="always")
def _finish(sel, c, k1, k, sc):  # type: ignore[no-untyped-def]
    """Mean and largest of the k1 smallest of the c candidates ``sel[:c]``; many extras (rare) are sorted instead."""
    if c > k1 + 16:
        s = np.sort(sel[:c])
        return _ordered_mean(s, k), s[k1 - 1]
    return _mean_sel(sel, c, k1, k, sc)


@njit(cache=True, nogil=True)
def _ball(origin, dims, cell, cstart, rows, xs, ys, zs, px, py, pz, tg, k1, k, buf, sel, sc, ibuf, tops):  # type: ignore[no-untyped-def]
    """Every point within sqrt(tg) of the query, from the rows of cubes that meet that ball; tg grows until k1 lie
    within it: by the count found (a surface: count ∝ radius²), or to the bound a found point with known k1 nearest
    (``tops``, its k1-th squared distance, −1 when unknown) gives. Returns the mean and the k1-th squared distance."""
    ox = origin[0]
    oy = origin[1]
    oz = origin[2]
    d0 = dims[0]
    d1 = dims[1]
    d2 = dims[2]
    inv = 1.0 / cell
    big = 4.0 * cell * (d0 + d1 + d2 + 2.0)  # a ball this wide holds every point
    while True:
        r = math.sqrt(np.float64(tg)) * (1.0 + _PROOF_MARGIN) + 1e-12
        rr = r * r
        l0 = np.int64(max(math.floor((pz - r - oz) * inv), 0))
        l1 = np.int64(min(math.floor((pz + r - oz) * inv), d2 - 1))
        j0 = np.int64(max(math.floor((py - r - oy) * inv), 0))
        j1 = np.int64(min(math.floor((py + r - oy) * inv), d1 - 1))
        c = _U0
        for lz in range(l0, l1 + 1):
            zlo = oz + lz * cell
            bz = max(zlo - pz, pz - (zlo + cell), 0.0)
            rz = rr - bz * bz
            if rz < 0.0:
                continue
            for j in range(j0, j1 + 1):
                rid = j + d1 * lz
                ra = rows[rid]
                rb = rows[rid + 1]
                if ra == rb:
                    continue
                ylo = oy + j * cell
                by = max(ylo - py, py - (ylo + cell), 0.0)
                ry = rz - by * by
                if ry < 0.0:
                    continue
                if rb - ra > ROW_SCAN:
                    rx = math.sqrt(ry)
                    i0 = np.int64(max(math.floor((px - rx - ox) * inv), 0))
                    i1 = np.int64(min(math.floor((px + rx - ox) * inv), d0 - 1))
                    if i1 < i0:
                        continue
                    base = d0 * rid
                    ra = cstart[base + i0]
                    rb = cstart[base + i1 + 1]
                for s in range(np.uint64(ra), np.uint64(rb)):
                    dx = xs[s] - px
                    dy = ys[s] - py
                    dz = zs[s] - pz
                    d = dx * dx + dy * dy + dz * dz
                    buf[c] = d
                    ibuf[c] = s
                    c += _U1 if d <= tg else _U0
        ci = np.int64(c)
        if ci >= k1 or r > big:  # past big every point was counted: fewer than k1 in all (not called so)
            break
        bound = np.inf
        for e in range(ci):
            tp = tops[ibuf[e]]
            if tp >= 0.0 and buf[e] > 0.0:
                bound = min(bound, (math.sqrt(np.float64(buf[e])) + math.sqrt(np.float64(tp))) ** 2)
        if bound < np.inf:
            tg = max(np.float32(bound * (1.0 + 1e-4)), np.float32(tg * 1.05))
        else:
            tg = np.float32(tg * (4.0 if ci < 2 else max(1.25, 1.1 * (k1 + 1.0) / ci)))
    ok, tg, _ = _tighten(buf, ci, ci, tg, tg, k1)
    if not ok:
        return np.float32(0.0), np.float32(0.0)
    return _finish(sel, pack_le(buf, ci, tg, sel), k1, k, sc)


@njit(cache=True, nogil=True, inline="always")
def _block_d2(bx, by, bz, m, px, py, pz, tg, d2s):  # type: ignore[no-untyped-def]
    """Squared distances from the query to the m block points into d2s; how many are ≤ tg."""
    c = _ZERO
    for j in range(m):
        dx = bx[j] - px
        dy = by[j] - py
        dz = bz[j] - pz
        d = dx * dx + dy * dy + dz * dz
        d2s[j] = d
        c = np.int32(c + (_ONE if d <= tg else _ZERO))
    return np.int64(c)


@njit(cache=True, nogil=True)
def _block_means(origin, dims, cell, cstart, order, xs, ys, zs, skeys, t_begin, t_end, k, guess,  # type: ignore[no-untyped-def]
                 out, bx, by, bz, d2s, sel, tops, ptg, sc, pend):
    """The mean distances of the sorted points ``t_begin:t_end`` that their 3×3×3 block proves, into ``out`` (by
    original index), with their k + 1-th squared distance in ``tops`` (−1 for the others, which go to ``pend``, with a
    starting ball radius² in ``ptg``); returns how many went to ``pend``. See the module."""
    k1 = k + 1
    npend = 0
    t0 = t_begin
    while t0 < t_end:
        key = skeys[t0]
        t1 = min(cstart[key + 1], t_end)
        c0 = key % dims[0]
        c1 = (key // dims[0]) % dims[1]
        c2 = key // (dims[0] * dims[1])
        m = _gather(cstart, dims, xs, ys, zs, c0, c1, c2, bx, by, bz)
        for t in range(t0, t1):
            px = xs[t]
            py = ys[t]
            pz = zs[t]
            r2 = _proof_sq(px, py, pz, origin, dims, cell, c0, c1, c2)
            ok = False
            c = 0
            if m >= k1:
                # a threshold a little above the k+1-th distance, from the previous point
                tg = min(guess, r2)
                c = _block_d2(bx, by, bz, m, px, py, pz, tg, d2s)
                ok, tg, c = _tighten(d2s, m, c, tg, r2, k1)
                if ok:
                    # the whole block, left-packed: faster than skipping the cubes beyond the threshold (measured),
                    # whose per-cube ranges cost more than the few distances they save
                    mean, top = _finish(sel, pack_le(d2s, m, tg, sel), k1, k, sc)
                    guess = np.float32(max(top, np.float32(1e-12)) * 1.1)
                    tops[t] = top
                    out[order[t]] = mean
            if not ok:
                # fewer than k1 within sqrt(r2) (c of them): searched after the others, from a ball about
                # sqrt(k1 / c) wider
                cnt = np.float32(c) if m >= k1 else np.float32(0.0)
                pend[npend] = t
                ptg[npend] = np.float32(r2 * (4.0 if cnt < 2.0 else max(1.25, 1.1 * (k1 + 1.0) / cnt)))
                npend += 1
                tops[t] = -1.0
        t0 = t1
    return npend


@njit(cache=True, nogil=True)
def _ball_means(origin, dims, cell, cstart, rows, order, xs, ys, zs, k, out,  # type: ignore[no-untyped-def]
                fbuf, sel, tops, ptg, sc, pend, npend, ibuf):
    """The mean distances of the ``npend`` points in ``pend`` (sorted positions) from growing balls; a point whose
    k + 1 nearest are known by now (``tops`` ≥ 0, from any thread) bounds the radius."""
    k1 = k + 1
    for e in range(npend):
        t = pend[e]
        mean, top = _ball(origin, dims, cell, cstart, rows, xs, ys, zs, xs[t], ys[t], zs[t], ptg[e], k1, k, fbuf, sel,
                          sc, ibuf, tops)
        tops[t] = top
        out[order[t]] = mean


# each thread (and asyncio task) sees its own context, so concurrent filters never share these arrays
_WORK: contextvars.ContextVar[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None] = (
    contextvars.ContextVar("follow_knn_work", default=None))


def _work(n: int, ncell: int, nrow: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """This thread's work arrays, grown to hold ``n`` points, ``ncell`` cubes and ``nrow`` rows."""
    w = _WORK.get()
    if w is None or w[0].shape[1] < n or w[2].shape[0] < ncell + 2 or w[3].shape[0] < nrow + 1:
        old = (0, 0, 0) if w is None else (w[0].shape[1], w[2].shape[0], w[3].shape[0])
        cap, ccap, rcap = max(n, 1024, old[0]), max(ncell + 2, 1024, old[1]), max(nrow + 1, 1024, old[2])
        w = (np.empty((11, cap), np.float32), np.empty((5, cap), np.int64), np.empty(ccap, np.int32),
             np.empty(rcap, np.int64), np.empty(1, np.int32))
        _WORK.set(w)
    return w


# the scratch arrays of the runs other than the first (which uses _work's), per calling thread and task
_RUN_WORK: contextvars.ContextVar[list[tuple[np.ndarray, np.ndarray, np.ndarray]] | None] = (
    contextvars.ContextVar("follow_knn_run_work", default=None))


def _run_work(n: int, count: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``count`` sets of per-run scratch arrays (float32 rows, int64 rows, int32 scratch), each for ``n`` points."""
    sets = _RUN_WORK.get() or []
    if len(sets) < count or (sets and sets[0][0].shape[1] < n):
        cap = max(n, 1024, sets[0][0].shape[1] if sets else 0)
        sets = [(np.empty((11, cap), np.float32), np.empty((5, cap), np.int64), np.empty(1, np.int32))
                for _ in range(max(count, len(sets)))]
        _RUN_WORK.set(sets)
    return sets[:count]


# below this many points a second run costs more than it saves
RUN_MIN_POINTS = 4096


class Parallel(Protocol):
    """Runs zero-argument calls at once, ``threads`` of them, and returns their results in order. The caller supplies
    it (``follow.sessions.threads.thread_map``): the kernels release the GIL, and this module starts no threads."""

    @property
    def threads(self) -> int: ...

    def __call__(self, calls: Sequence[Callable[[], Any]]) -> list[Any]: ...


@dataclass(frozen=True)
class InTurn:
    """A :class:`Parallel` that runs the calls one after another: the same split into ``threads`` runs, on this thread."""

    threads: int = 1

    def __call__(self, calls: Sequence[Callable[[], Any]]) -> list[Any]:
        return [call() for call in calls]


def mean_knn_dists(pts: Float32Array, k: int, cell: float, parallel: Parallel | None = None) -> Float32Array:
    """For every point of ``pts`` (n ≥ k + 1, ``(n, 3)`` C-contiguous float32, finite), PCL's mean distance to its k
    nearest other points, with cubes of side ``cell`` (m; any value gives the same result).

    With ``parallel``, the sorted points are split into ``parallel.threads`` runs searched at once: the blocks first,
    then, once every run's blocks are done, the balls. The result is the same at any number of runs."""
    n = pts.shape[0]
    origin, dims = _grid_dims(pts, cell)
    ncell = int(dims[0]) * int(dims[1]) * int(dims[2])
    nrow = int(dims[1]) * int(dims[2])
    f, i, cstart, rows, sc = _work(n, ncell, nrow)
    xs, ys, zs = f[0, :n], f[1, :n], f[2, :n]
    order, keys, skeys = i[0, :n], i[1, :n], i[2, :n]
    tops = f[9]
    _sort_into(pts, cell, origin, dims, cstart, rows, order, xs, ys, zs, keys, skeys)
    out = np.empty(n, np.float32)
    guess = np.float32(cell * cell)
    runs = 1 if parallel is None else max(1, min(int(parallel.threads), n // RUN_MIN_POINTS))

    sets = [(f, i, sc), *_run_work(n, runs - 1)]

    def blocks(r: int) -> tuple[tuple[np.ndarray, ...], int]:
        own, own_i, own_sc = sets[r]
        scratch = (own[3], own[4], own[5], own[6], own[7], own[8], own[10], own_sc, own_i[3], own_i[4])
        bx, by, bz, d2s, sel, _, ptg, s1, pend, _ = scratch
        npend = _block_means(origin, dims, cell, cstart, order, xs, ys, zs, skeys, n * r // runs,
                             n * (r + 1) // runs, k, guess, out, bx, by, bz, d2s, sel, tops, ptg, s1, pend)
        return scratch, int(npend)

    def balls(scratch: tuple[np.ndarray, ...], npend: int) -> None:
        _, _, _, _, sel, fbuf, ptg, s1, pend, ibuf = scratch
        _ball_means(origin, dims, cell, cstart, rows, order, xs, ys, zs, k, out, fbuf, sel, tops, ptg, s1, pend,
                    npend, ibuf)

    if runs == 1:
        balls(*blocks(0))
        return out
    assert parallel is not None
    done = parallel([functools.partial(blocks, r) for r in range(runs)])
    # the unproven points gather where the cloud is sparse: dealt out again in equal shares
    pend_all = np.concatenate([scratch[8][:npend] for scratch, npend in done])
    ptg_all = np.concatenate([scratch[6][:npend] for scratch, npend in done])
    shares = []
    for r, (scratch, _) in enumerate(done):
        a, b = len(pend_all) * r // runs, len(pend_all) * (r + 1) // runs
        scratch[8][: b - a] = pend_all[a:b]
        scratch[6][: b - a] = ptg_all[a:b]
        shares.append((scratch, b - a))
    parallel([functools.partial(balls, *d) for d in shares])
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
        # in locals, not the arrays: a store per point made this pass ~8× slower
        mn = pts[0, a]
        mx = pts[0, a]
        for i in range(pts.shape[0]):
            mn = min(mn, pts[i, a])
            mx = max(mx, pts[i, a])
        lo[a] = mn
        hi[a] = mx
    return lo, hi


@njit(cache=True, nogil=True)
def kth_radius(pts, k, samples):  # type: ignore[no-untyped-def]
    """Median distance (m) from ``samples`` evenly spaced points of ``pts`` to their k-th nearest other point, over
    every ``stride``-th point with k // stride neighbours, stride = min(k // 4, n // 256) (speed only: it sizes the
    cubes); a small sorted buffer keeps the nearest, so nothing is allocated per sample."""
    n = pts.shape[0]
    stride = max(1, min(k // 4, n // 256))
    kk = max(1, k // stride)
    m = (n + stride - 1) // stride
    kk = min(kk, m - 1)
    s = min(samples, m)
    radii = np.empty(s)
    best = np.empty(kk + 1, np.float32)
    for i in range(s):
        q = ((i * m) // s) * stride
        for e in range(kk + 1):
            best[e] = np.float32(np.inf)
        for jj in range(m):
            j = jj * stride
            dx = pts[j, 0] - pts[q, 0]
            dy = pts[j, 1] - pts[q, 1]
            dz = pts[j, 2] - pts[q, 2]
            d = dx * dx + dy * dy + dz * dz
            if d < best[kk]:
                e = kk
                while e > 0 and best[e - 1] > d:
                    best[e] = best[e - 1]
                    e -= 1
                best[e] = d
        radii[i] = math.sqrt(best[kk])
    return np.median(radii)


def knn_cell_m(points: Float32Array, k: int, r_k_m: float) -> float:
    """The cube side (m) for :func:`mean_knn_dists`: CELL_FACTOR × the typical k-th neighbour distance ``r_k_m``, so most
    points are proven by their 3×3×3 block, grown until the grid has at most 4 M cubes."""
    del k
    cell = max(CELL_FACTOR * r_k_m, 1e-6)
    lo, hi = _bounds(points)
    while float(np.prod(np.floor((hi - lo) / cell) + 1)) > 4_000_000:
        cell *= 1.25
    return cell
