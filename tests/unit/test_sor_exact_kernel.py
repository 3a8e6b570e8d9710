"""The exact SOR kernel (follow.perception.knn) against the previous implementation, kept here as the reference:
bit-identical mean distances on random, degenerate and real-like clouds, at any cube size; the cube-sizing sample
matches the previous one; the per-thread work arrays do not leak between calls or threads."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numba import njit

from follow.cameras.synthetic import render_frame
from follow.frames import depth_to_points
from follow.perception import grid, knn
from follow.perception.cloud import crop_depth
from follow.perception.grid import counting_sort
from follow.perception.outliers import _keep_mask, sor_mean_distances, statistical_outlier_mask
from follow.perception.voxel import voxel_grid
from follow.profile import CameraConfig
from follow.sessions.threads import thread_map

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"

# ---------------------------------------------------------------- the previous kernel (reference, unchanged)
_PROOF_MARGIN = 1e-5
_SUM_ORDER_TOL = 1e-12
BLOCK_HALF = 1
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
def reference_means(pts, k, cell):  # type: ignore[no-untyped-def]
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


# ---------------------------------------------------------------- clouds


def random_clouds(seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(300, 3000))
    blob = rng.normal(size=(n, 3)) * 0.05
    blob[: n // 15] = rng.uniform(-1, 1, (n // 15, 3))  # sparse outliers far from the blob
    two = np.vstack([rng.random((n // 2, 3)) * [1, 1, 0.01], rng.random((n - n // 2, 3)) * [0.2, 0.2, 0.2] + 3.0])
    return [rng.random((n, 3)).astype(np.float32),
            np.c_[rng.random((n, 2)), 0.01 * rng.random(n)].astype(np.float32),  # a thin slab
            (np.round(rng.random((n, 3)) * 12) / 12).astype(np.float32),  # duplicates and ties
            blob.astype(np.float32),
            two.astype(np.float32),  # two clusters far apart
            np.repeat(rng.random((n // 30 + 2, 3)), 30, axis=0)[:n].astype(np.float32)]  # 30-fold duplicates


def kinect_cloud(scenario: str, t_s: float, crop: bool) -> np.ndarray:
    """A synthetic Kinect v2 frame through the exact chain's VoxelGrid (1 cm), as in bench/perception.py."""
    frame = render_frame(CameraConfig(scenario=scenario, seed=3), t_s)  # type: ignore[arg-type]
    pts = depth_to_points(frame.depth_m(), frame.info).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    return voxel_grid(crop_depth(pts, 0.5, 1.85) if crop else pts, 0.01)


def cells(pts: np.ndarray, k: int) -> list[float]:
    """The cube side the SOR picks, and sizes far below and above it."""
    base = knn.knn_cell_m(pts, k, float(knn.kth_radius(pts, k, 12)))
    return [base, base * 0.3, base * 2.5]


def _in_threads(target: Callable[..., None], args: list[tuple[Any, ...]]) -> None:
    """Run ``target`` once per argument tuple, each on its own thread, all at once; wait for them all."""
    workers = [threading.Thread(target=target, args=a) for a in args]
    for th in workers:
        th.start()
    for th in workers:
        th.join()


# ---------------------------------------------------------------- tests


@pytest.mark.parametrize("seed", range(4))
def test_random_clouds_equal_the_previous_kernel(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    for pts in random_clouds(seed):
        for k in (int(rng.integers(1, 12)), 25, int(rng.integers(26, 60))):
            for cell in cells(pts, k):
                np.testing.assert_array_equal(knn.mean_knn_dists(pts, k, cell), reference_means(pts, k, cell))


@pytest.mark.parametrize(("scenario", "t_s", "crop"), [("thesis-xyz", 1.0, True), ("steps", 6.0, True),
                                                      ("lissajous", 3.5, False)])
def test_kinect_frames_equal_the_previous_kernel(scenario: str, t_s: float, crop: bool) -> None:
    pts = kinect_cloud(scenario, t_s, crop)
    assert len(pts) > 20_000
    ref = reference_means(pts, 25, cells(pts, 25)[0])
    got, valid = sor_mean_distances(pts, 25)
    assert valid.all()
    np.testing.assert_array_equal(got, ref)
    for cell in cells(pts, 25)[1:3]:
        np.testing.assert_array_equal(knn.mean_knn_dists(pts, 25, cell), ref)
    for k in (8, 50):
        np.testing.assert_array_equal(knn.mean_knn_dists(pts, k, cells(pts, k)[0]),
                                      reference_means(pts, k, cells(pts, k)[0]))


@pytest.mark.skipif(not (DATA / "pcl").is_dir(), reason="PCL test data not found (../shared/data/pcl)")
def test_real_pcl_cloud_equals_the_previous_kernel() -> None:
    from follow.formats.pcd import read_pcd

    flat = read_pcd(DATA / "pcl" / "milk_cartoon_all_small_clorox.pcd").xyz().reshape(-1, 3)
    pts = np.ascontiguousarray(flat[np.isfinite(flat).all(axis=1)])
    for cloud in (pts, voxel_grid(pts, 0.005)):
        for k in (10, 25):
            cell = cells(cloud, k)[0]
            np.testing.assert_array_equal(knn.mean_knn_dists(cloud, k, cell), reference_means(cloud, k, cell))


def test_cube_sizing_sample_matches_the_previous_one() -> None:
    for pts in [*random_clouds(9)[:4], kinect_cloud("still", 1.0, True)]:
        for k in (5, 25, 50):
            n = len(pts)
            stride = max(1, min(k // 4, n // 256))
            old = grid.kth_radius_sample(np.ascontiguousarray(pts[::stride]), max(1, k // stride), 12)
            assert float(knn.kth_radius(pts, k, 12)) == float(old)


def test_work_arrays_are_reused_safely_across_calls_and_threads() -> None:
    rng = np.random.default_rng(3)
    big = rng.random((20000, 3)).astype(np.float32)
    small = (rng.random((500, 3)) * [1, 1, 0.01]).astype(np.float32)
    ref_big, ref_small = reference_means(big, 25, 0.03), reference_means(small, 7, 0.05)
    for _ in range(2):  # big, then small inside the grown arrays, then big again
        np.testing.assert_array_equal(knn.mean_knn_dists(big, 25, 0.03), ref_big)
        np.testing.assert_array_equal(knn.mean_knn_dists(small, 7, 0.05), ref_small)
    results: list[bool] = []

    def work(pts: np.ndarray, k: int, cell: float, ref: np.ndarray) -> None:
        results.extend(bool(np.array_equal(knn.mean_knn_dists(pts, k, cell), ref)) for _ in range(5))

    _in_threads(work, [(big, 25, 0.03, ref_big), (small, 7, 0.05, ref_small)])
    assert results == [True] * 10


def test_sor_mask_equals_the_previous_chain_on_a_frame() -> None:
    pts = kinect_cloud("lissajous", 6.0, True)
    holed = pts.copy()
    holed[::97] = np.nan
    finite = np.isfinite(holed).all(axis=1)
    ref = np.zeros(len(holed), np.float32)  # PCL 1.13: non-finite points get distance 0 (and are kept)
    ref[finite] = reference_means(np.ascontiguousarray(pts[finite]), 25, 0.03)
    got, valid = sor_mean_distances(holed, 25)
    np.testing.assert_array_equal(valid, finite)
    np.testing.assert_array_equal(got, ref)
    for std_mul in (0.5, 1.0, 3.0):
        expected = _keep_mask(ref, int(finite.sum()), std_mul, False)
        np.testing.assert_array_equal(statistical_outlier_mask(holed, 25, std_mul), expected)


@pytest.mark.parametrize(("scenario", "t_s", "crop"), [("thesis-xyz", 1.0, True), ("lissajous", 3.5, False)])
def test_threads_give_the_same_means(scenario: str, t_s: float, crop: bool) -> None:
    pts = kinect_cloud(scenario, t_s, crop)
    cell = cells(pts, 25)[0]
    ref = reference_means(pts, 25, cell)
    for runs in (2, 3, 7):
        np.testing.assert_array_equal(knn.mean_knn_dists(pts, 25, cell, thread_map(runs)), ref)
        np.testing.assert_array_equal(knn.mean_knn_dists(pts, 25, cell, knn.InTurn(runs)), ref)  # one after another
    # a cell far below the fit sends most points to the ball search, which then reads other runs' results
    small = cell / 3
    np.testing.assert_array_equal(knn.mean_knn_dists(pts, 25, small, thread_map(3)), reference_means(pts, 25, small))
    np.testing.assert_array_equal(statistical_outlier_mask(pts, 25, 1.0, parallel=thread_map(2)),
                                  statistical_outlier_mask(pts, 25, 1.0))


def test_threaded_calls_from_several_threads_do_not_share_scratch() -> None:
    rng = np.random.default_rng(8)
    clouds = [(rng.random((30000, 3)) * [1, 1, 0.05]).astype(np.float32) for _ in range(2)]
    refs = [reference_means(c, 25, 0.04) for c in clouds]
    results: list[bool] = []

    def work(c: np.ndarray, ref: np.ndarray) -> None:
        results.extend(bool(np.array_equal(knn.mean_knn_dists(c, 25, 0.04, thread_map(2)), ref)) for _ in range(4))

    _in_threads(work, list(zip(clouds, refs, strict=True)))
    assert results == [True] * 8


def test_vg_sor_profile_with_two_threads_finds_the_same_target() -> None:
    from follow.profile import load_profile
    from follow.sessions.engine import EngineCore

    frame = render_frame(CameraConfig(scenario="lissajous", seed=3), 3.5)
    one = load_profile("vg_sor")
    two = load_profile("vg_sor", ["perception.sor.threads=2"])
    assert (one.perception.sor.threads, two.perception.sor.threads) == (1, 2)
    q0 = np.radians(one.robot.q_start_deg)
    engines = [EngineCore(p, frame.info, q0, 0.0) for p in (one, two)]
    assert engines[0].pipeline.parallel is None and engines[1].pipeline.parallel is not None
    a, b = (e.pipeline.process(frame) for e in engines)
    assert a.stage_points == b.stage_points and a.stage_points["voxel"] > 20_000
    assert a.point_m is not None and b.point_m is not None
    np.testing.assert_array_equal(a.point_m, b.point_m)
