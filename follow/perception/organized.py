"""The fast backend's kernels: one pass over the raw depth image, then a best-first robust nearest search.

Nothing is converted or copied up front: pixel ``(v, u)`` with raw value ``d`` is the point ``(rx[u]·z, ry[v]·z, z)``
with ``z = d · unit``, ``rx = (u − cx)/fx``, ``ry = (v − cy)/fy``. The crop is done on the raw values (limits converted
once to raw units, so it selects exactly the pixels whose float32 metres lie in the limits, as the exact backend).
The pass keeps, for every ``BLOCK_PX × BLOCK_PX`` tile, the minimum raw depth inside the crop and over all valid
pixels (a vectorisable min-reduction); the searches visit tiles by a lower bound of their range and test pixels in
ascending range, so only a handful of pixels are ever tested. Neighbour counts are exact 3-D ball counts (the window is
sized so that no point within the radius is missed).

Compiled with numba (``cache=True``); :func:`warm_up` compiles or loads the kernels ahead of any timing.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from follow.frames import CameraInfo, Float32Array, FloatArray

BLOCK_PX = 16


@njit(cache=True, nogil=True)
def _tile_minima(depth, lo, hi, big, block, bmin_crop, bmin_all):  # type: ignore[no-untyped-def]
    """Per-tile minimum raw depth inside [lo, hi] and over all valid (0 < d < big) pixels; pixels inside [lo, hi]."""
    h, w = depth.shape
    nbx = (w + block - 1) // block
    bmin_crop[:] = big
    bmin_all[:] = big
    n_crop = 0
    for v in range(h):
        brow = (v // block) * nbx
        for bx in range(nbx):
            u0 = bx * block
            u1 = min(u0 + block, w)
            mc = big
            ma = big
            for u in range(u0, u1):
                d = depth[v, u]
                inside = (d >= lo) & (d <= hi)
                n_crop += 1 if inside else 0
                mc = min(mc, d if inside else big)
                ma = min(ma, d if d > 0 else big)
            b = brow + bx
            bmin_crop[b] = min(bmin_crop[b], mc)
            bmin_all[b] = min(bmin_all[b], ma)
    return n_crop


@njit(cache=True, nogil=True)
def _z(depth, v, u, unit, lo, hi):  # type: ignore[no-untyped-def]
    d = depth[v, u]
    if (d >= lo) & (d <= hi):
        return np.float32(d) * unit
    return np.float32(np.nan)


@njit(cache=True, nogil=True)
def _window(zc, rxc, ryc, r, fx, fy, h, w, v, u):  # type: ignore[no-untyped-def]
    # every point within r of the centre has depth ≥ zc − r; its pixel offset is bounded by r(1 + |ray|)/(zc − r)·f
    zmin = max(zc - r, 1e-3)
    hu = int(r * fx * (1.0 + abs(rxc)) / zmin) + 2
    hv = int(r * fy * (1.0 + abs(ryc)) / zmin) + 2
    return max(v - hv, 0), min(v + hv + 1, h), max(u - hu, 0), min(u + hu + 1, w)


@njit(cache=True, nogil=True)
def _ball_count(depth, unit, lo, hi, rx, ry, v, u, r, fx, fy):  # type: ignore[no-untyped-def]
    h, w = depth.shape
    zc = _z(depth, v, u, unit, lo, hi)
    xc = rx[u] * zc
    yc = ry[v] * zc
    v0, v1, u0, u1 = _window(zc, rx[u], ry[v], r, fx, fy, h, w, v, u)
    r2 = r * r
    n = 0
    for vv in range(v0, v1):
        for uu in range(u0, u1):
            zz = _z(depth, vv, uu, unit, lo, hi)
            dz = zz - zc
            if not (abs(dz) <= r):  # also rejects NaN
                continue
            dx = rx[uu] * zz - xc
            dy = ry[vv] * zz - yc
            if dx * dx + dy * dy + dz * dz <= r2:
                n += 1
    return n - 1


@njit(cache=True, nogil=True)
def _fit_apex(depth, unit, lo, hi, rx, ry, v, u, cx, cy, cz, r, fx, fy, k_lo, k_hi):  # type: ignore[no-untyped-def]
    """Fit ``c = k0 + k1·a + k2·b + k3·(a² + b²)`` to the points within ``r`` of the centre ``(cx, cy, cz)`` (m; its
    pixel is (v, u)), in a frame whose c axis is the centre's viewing ray; return the apex (the surface point nearest
    the camera along that ray) and the count.

    Two passes: the second drops points more than 3 residual σ (at least 1.5 mm) off the first fit. The curvature
    k3 = 1/(2R) is kept within [k_lo, k_hi] (refitting the rest with k3 fixed when it falls outside).
    """
    h, w = depth.shape
    zc = cz
    s = np.array([cx, cy, cz], np.float64)
    n_ray = s / np.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2])
    # e1 ⟂ ray in the x-z plane, e2 = ray × e1
    e1 = np.array([n_ray[2], 0.0, -n_ray[0]])
    e1 /= np.sqrt(e1[0] * e1[0] + e1[2] * e1[2])
    e2 = np.array([n_ray[1] * e1[2] - n_ray[2] * e1[1], n_ray[2] * e1[0] - n_ray[0] * e1[2],
                   n_ray[0] * e1[1] - n_ray[1] * e1[0]])
    v0, v1, u0, u1 = _window(zc, rx[u], ry[v], r, fx, fy, h, w, v, u)
    m = (v1 - v0) * (u1 - u0)
    la = np.empty(m)
    lb = np.empty(m)
    lc = np.empty(m)
    n = 0
    r2 = r * r
    for vv in range(v0, v1):
        for uu in range(u0, u1):
            zz = _z(depth, vv, uu, unit, lo, hi)
            if not (abs(zz - zc) <= r):
                continue
            dx = rx[uu] * zz - s[0]
            dy = ry[vv] * zz - s[1]
            dz = zz - s[2]
            if dx * dx + dy * dy + dz * dz <= r2:
                la[n] = dx * e1[0] + dy * e1[1] + dz * e1[2]
                lb[n] = dx * e2[0] + dy * e2[1] + dz * e2[2]
                lc[n] = dx * n_ray[0] + dy * n_ray[1] + dz * n_ray[2]
                n += 1
    keep = np.ones(n, np.bool_)
    k = np.zeros(4)
    for it in range(2):
        ata = np.zeros((4, 4))
        atb = np.zeros(4)
        cnt = 0
        for i in range(n):
            if not keep[i]:
                continue
            row = np.array([1.0, la[i], lb[i], la[i] * la[i] + lb[i] * lb[i]])
            for p in range(4):
                atb[p] += row[p] * lc[i]
                for q in range(4):
                    ata[p, q] += row[p] * row[q]
            cnt += 1
        if cnt < 6:
            return s[0], s[1], s[2], n, False
        ok = True
        if np.linalg.det(ata) != 0.0:
            k = np.linalg.solve(ata, atb)  # type: ignore[assignment]
        else:
            ok = False
        if not ok or k[3] < k_lo or k[3] > k_hi:
            k3 = min(max(k[3], k_lo), k_hi) if ok else 0.5 * (k_lo + k_hi)
            a3 = ata[:3, :3].copy()
            b3 = atb[:3] - k3 * ata[:3, 3]
            if np.linalg.det(a3) == 0.0:
                return s[0], s[1], s[2], n, False
            k[:3] = np.linalg.solve(a3, b3)
            k[3] = k3
        if it == 0:
            ss = 0.0
            for i in range(n):
                res = lc[i] - (k[0] + k[1] * la[i] + k[2] * lb[i] + k[3] * (la[i] * la[i] + lb[i] * lb[i]))
                ss += res * res
            tol = max(3.0 * np.sqrt(ss / max(cnt - 4, 1)), 0.0015)
            for i in range(n):
                res = lc[i] - (k[0] + k[1] * la[i] + k[2] * lb[i] + k[3] * (la[i] * la[i] + lb[i] * lb[i]))
                keep[i] = abs(res) <= tol
    a0 = -k[1] / (2.0 * k[3])
    b0 = -k[2] / (2.0 * k[3])
    if a0 * a0 + b0 * b0 > r2:  # apex outside the fitted patch: do not extrapolate
        return s[0], s[1], s[2], n, False
    c0 = k[0] + k[1] * a0 + k[2] * b0 + k[3] * (a0 * a0 + b0 * b0)
    p = s + a0 * e1 + b0 * e2 + c0 * n_ray
    return p[0], p[1], p[2], n, True


@njit(cache=True, nogil=True)
def _best_first(bmin, blb, depth, unit, lo, hi, rx, ry, block, test, r_s, fx, fy,  # type: ignore[no-untyped-def]
                min_support, frac, margin):
    """Nearest pixel (Euclidean range) inside [lo, hi] that passes the support test (``test``) — or any, without it."""
    h, w = depth.shape
    nbx = (w + block - 1) // block
    order = np.argsort(blb)
    best_r2 = np.inf
    best_v = -1
    best_u = -1
    best_s = 0
    best_need = 0.0
    worst_s = 0
    tested = 0
    ideal = math.pi * r_s * r_s * fx * fy
    cand_r2 = np.empty(block * block, np.float64)
    cand_i = np.empty(block * block, np.int64)
    for bi in order:
        if not (blb[bi] < best_r2):
            break
        bv0 = (bi // nbx) * block
        bu0 = (bi % nbx) * block
        m = 0
        for v in range(bv0, min(bv0 + block, h)):
            ry2 = 1.0 + ry[v] * ry[v]
            for u in range(bu0, min(bu0 + block, w)):
                zz = _z(depth, v, u, unit, lo, hi)
                if zz > 0.0:
                    r2 = zz * zz * (ry2 + rx[u] * rx[u])
                    if r2 < best_r2:
                        cand_r2[m] = r2
                        cand_i[m] = v * w + u
                        m += 1
        if m == 0:
            continue
        srt = np.argsort(cand_r2[:m])
        for j in srt:
            if not (cand_r2[j] < best_r2):
                break
            v = cand_i[j] // w
            u = cand_i[j] % w
            if not test:
                best_r2 = cand_r2[j]
                best_v = v
                best_u = u
                break
            if v < margin or u < margin or v >= h - margin or u >= w - margin:
                continue
            tested += 1
            zc = np.float32(depth[v, u]) * unit
            need = max(float(min_support), frac * ideal / (zc * zc))
            s = _ball_count(depth, unit, lo, hi, rx, ry, v, u, r_s, fx, fy)
            if s >= need:
                best_r2 = cand_r2[j]
                best_v = v
                best_u = u
                best_s = s
                best_need = need
                break
            worst_s = max(worst_s, s)
    return best_v, best_u, best_s, best_need, worst_s, tested


@njit(cache=True, nogil=True)
def _candidates(blb, depth, unit, lo, hi, rx, ry, block, r_s, fx, fy,  # type: ignore[no-untyped-def]
                min_support, frac, margin, window_m, sep_m, max_out, out):
    """Local nearest supported pixels: per tile, its nearest pixel passing the support test, over the tiles whose
    range bound lies within ``window_m`` of the nearest supported range; then, nearest first, each one kept when no
    kept one lies within ``sep_m`` (3-D) of it. Writes rows ``(v, u, support, need, range_m)`` to ``out``; returns
    how many, and the best rejected support and pixels tested (as :func:`_best_first`).

    The first row is the pixel :func:`_best_first` finds (every tile that could hold a nearer one is searched to the
    end); a tile that cannot hold the nearest stops after 2 failed tests (a speckle tile costs no more).
    """
    h, w = depth.shape
    nbx = (w + block - 1) // block
    order = np.argsort(blb)
    ideal = math.pi * r_s * r_s * fx * fy
    nt = len(blb)
    tv = np.empty(nt, np.int64)
    tu = np.empty(nt, np.int64)
    ts = np.empty(nt, np.int64)
    tneed = np.empty(nt, np.float64)
    tr = np.empty(nt, np.float64)
    m_t = 0
    best_r = np.inf
    worst_s = 0
    tested = 0
    cand_r2 = np.empty(block * block, np.float64)
    cand_i = np.empty(block * block, np.int64)
    for bi in order:
        bound = best_r + window_m
        if not (blb[bi] < bound * bound):
            break
        can_hold_best = blb[bi] < best_r * best_r
        bv0 = (bi // nbx) * block
        bu0 = (bi % nbx) * block
        m = 0
        for v in range(bv0, min(bv0 + block, h)):
            ry2 = 1.0 + ry[v] * ry[v]
            for u in range(bu0, min(bu0 + block, w)):
                zz = _z(depth, v, u, unit, lo, hi)
                if zz > 0.0:
                    cand_r2[m] = zz * zz * (ry2 + rx[u] * rx[u])
                    cand_i[m] = v * w + u
                    m += 1
        if m == 0:
            continue
        fails = 0
        while True:
            # the tile's nearest untested pixel (a selection, not a sort: the first one usually passes)
            j = np.argmin(cand_r2[:m])
            r2j = cand_r2[j]
            cand_r2[j] = np.inf
            if not (r2j < bound * bound):
                break
            if not can_hold_best and fails >= 2:
                break
            v = cand_i[j] // w
            u = cand_i[j] % w
            if v < margin or u < margin or v >= h - margin or u >= w - margin:
                continue
            tested += 1
            zc = np.float32(depth[v, u]) * unit
            need = max(float(min_support), frac * ideal / (zc * zc))
            s = _ball_count(depth, unit, lo, hi, rx, ry, v, u, r_s, fx, fy)
            if s >= need:
                r = np.sqrt(r2j)
                tv[m_t] = v
                tu[m_t] = u
                ts[m_t] = s
                tneed[m_t] = need
                tr[m_t] = r
                m_t += 1
                best_r = min(best_r, r)
                break
            fails += 1
            worst_s = max(worst_s, s)
    n_out = 0
    if m_t == 0:
        return 0, worst_s, tested
    # a tile's pixel is a local nearest point when no nearer tile's pixel lies within sep_m of it (suppressing
    # against every nearer one, kept or not, so a surface sloping away gives one candidate, not one per tile)
    px = np.empty(m_t, np.float64)
    py = np.empty(m_t, np.float64)
    pz = np.empty(m_t, np.float64)
    sep2 = sep_m * sep_m
    seen = 0
    for j in np.argsort(tr[:m_t]):
        if n_out >= max_out or tr[j] > best_r + window_m:
            break
        zc = np.float32(depth[tv[j], tu[j]]) * unit
        x = rx[tu[j]] * zc
        y = ry[tv[j]] * zc
        ok = True
        for k in range(seen):
            dx = x - px[k]
            dy = y - py[k]
            dz = zc - pz[k]
            if dx * dx + dy * dy + dz * dz < sep2:
                ok = False
                break
        px[seen] = x
        py[seen] = y
        pz[seen] = zc
        seen += 1
        if not ok:
            continue
        out[n_out, 0] = tv[j]
        out[n_out, 1] = tu[j]
        out[n_out, 2] = ts[j]
        out[n_out, 3] = tneed[j]
        out[n_out, 4] = tr[j]
        n_out += 1
    return n_out, worst_s, tested


@dataclass(frozen=True)
class Rays:
    """Per-column and per-row ray slopes of a camera (float32), its focal lengths (px), per-tile min |ray|²."""

    rx: Float32Array
    ry: Float32Array
    fx: float
    fy: float
    tile_norm2: FloatArray

    @classmethod
    def of(cls, info: CameraInfo) -> Rays:
        """Rays of ``info``: ``rx[u] = (u − cx)/fx``, ``ry[v] = (v − cy)/fy``."""
        rx = ((np.arange(info.width, dtype=np.float64) - info.cx) / info.fx).astype(np.float32)
        ry = ((np.arange(info.height, dtype=np.float64) - info.cy) / info.fy).astype(np.float32)
        n2 = 1.0 + rx.astype(np.float64)[None, :] ** 2 + ry.astype(np.float64)[:, None] ** 2
        hb, wb = -(-info.height // BLOCK_PX), -(-info.width // BLOCK_PX)
        pad = np.full((hb * BLOCK_PX, wb * BLOCK_PX), np.inf)
        pad[: info.height, : info.width] = n2
        tiles = pad.reshape(hb, BLOCK_PX, wb, BLOCK_PX).min(axis=(1, 3)).reshape(-1)
        return cls(rx, ry, float(info.fx), float(info.fy), tiles * (1.0 - 1e-6))


@functools.lru_cache(maxsize=64)
def raw_limits(dtype: np.dtype[np.generic], unit_m: float, lo_m: float, hi_m: float) -> tuple[float, float]:
    """Crop limits in raw units: exactly the raw values whose float32 metres ``float32(d)·float32(unit)`` are in
    ``[float32(lo_m), float32(hi_m)]`` (and valid: > 0, finite)."""
    unit = np.float32(unit_m)
    lo32, hi32 = np.float32(lo_m), np.float32(min(hi_m, 3.0e38))
    if dtype.kind == "f":
        # d·unit ≥ lo ⇔ d ≥ lo/unit up to one ulp: search the neighbours of the quotient
        def first(limit: np.float32, above: bool) -> float:
            q = np.float32(limit / unit)
            cands = [np.nextafter(q, np.float32(-np.inf)), q, np.nextafter(q, np.float32(np.inf))]
            ok = [c for c in cands if (c * unit >= limit if above else c * unit <= limit)]
            return float(min(ok) if above else max(ok)) if ok else float(q)

        lo_raw = max(first(lo32, True), float(np.nextafter(np.float32(0), np.float32(1))))
        hi_raw = min(first(hi32, False), float(np.finfo(np.float32).max))
        return lo_raw, hi_raw
    top = float(np.iinfo(dtype).max)  # type: ignore[type-var]
    c = np.arange(0, int(top) + 1, dtype=np.float64).astype(np.float32) * unit if top <= 65535 else None
    if c is None:
        raise ValueError(f"unsupported depth type {dtype}")
    c[-1] = np.inf  # the top value means "saturated / no reading"
    inside = np.flatnonzero((c >= lo32) & (c <= hi32) & (c > 0))
    if len(inside) == 0:
        return 1.0, 0.0
    return float(inside[0]), float(inside[-1])


@dataclass
class Prepared:
    """The image pass: the raw depth, crop limits in raw units, per-tile range² lower bounds, pixels in the crop."""

    depth: np.ndarray
    unit: np.float32
    lo_raw: float
    hi_raw: float
    tile_lb_crop: FloatArray
    tile_lb_all: FloatArray
    n_crop: int


def prepare(depth: np.ndarray, depth_unit_m: float, lo_m: float, hi_m: float, rays: Rays) -> Prepared:
    """One pass over the raw depth image (``uint16`` counts or ``float32``): crop count and tile minima."""
    nb = len(rays.tile_norm2)
    lo_raw, hi_raw = raw_limits(depth.dtype, depth_unit_m, lo_m, hi_m)
    lo_c, hi_c = depth.dtype.type(lo_raw), depth.dtype.type(hi_raw)
    bmin_crop = np.empty(nb, depth.dtype)
    bmin_all = np.empty(nb, depth.dtype)
    big = depth.dtype.type(np.inf if depth.dtype.kind == "f" else np.iinfo(depth.dtype).max)  # type: ignore[type-var]
    n = _tile_minima(depth, lo_c, hi_c, big, BLOCK_PX, bmin_crop, bmin_all)
    unit = np.float32(depth_unit_m)

    def lower_bound(bmin: np.ndarray) -> FloatArray:
        z = bmin.astype(np.float32) * unit
        valid = (bmin > 0) & (bmin != (np.inf if depth.dtype.kind == "f" else 65535))
        lb: FloatArray = np.where(valid, z.astype(np.float64) ** 2 * rays.tile_norm2, np.inf)
        return lb

    return Prepared(depth, unit, lo_raw, hi_raw, lower_bound(bmin_crop), lower_bound(bmin_all), int(n))


@dataclass(frozen=True)
class SearchResult:
    """The robust search's answer: the seed pixel (−1 when none), its support, the refined point (m)."""

    v: int
    u: int
    support: int
    required: float
    best_rejected_support: int
    tested: int
    point_m: FloatArray | None
    n_refine: int
    fitted: bool


def raw_bounds(prep: Prepared, crop: bool) -> tuple[object, object]:
    """The crop limits (``crop``) or the valid range of the raw depth values, in the depth image's own type."""
    t = prep.depth.dtype.type
    if crop:
        return t(prep.lo_raw), t(prep.hi_raw)
    if prep.depth.dtype.kind == "f":
        return t(np.nextafter(np.float32(0), np.float32(1))), t(np.finfo(np.float32).max)
    return t(1), t(np.iinfo(prep.depth.dtype).max - 1)  # type: ignore[type-var]


def nearest_pixel(prep: Prepared, rays: Rays, *, crop: bool) -> tuple[int, int]:
    """The plain nearest valid pixel (Euclidean range), inside the crop or over the whole frame; (−1, −1) if none."""
    lo, hi = raw_bounds(prep, crop)
    v, u, *_ = _best_first(prep.tile_lb_crop if crop else prep.tile_lb_all, prep.tile_lb_crop if crop else
                           prep.tile_lb_all, prep.depth, prep.unit, lo, hi, rays.rx, rays.ry, BLOCK_PX, False, 0.0,
                           rays.fx, rays.fy, 0, 0.0, 0)
    return int(v), int(u)


def pixel_point(prep: Prepared, rays: Rays, v: int, u: int) -> FloatArray:
    """The 3-D point (m) of pixel (v, u)."""
    z = float(np.float32(prep.depth[v, u]) * prep.unit)
    return np.array([float(rays.rx[u]) * z, float(rays.ry[v]) * z, z])


def robust_search(prep: Prepared, rays: Rays, support_radius_m: float, min_support: int, min_support_fraction: float,
                  border_margin_px: int, refine_radius_m: float) -> SearchResult:
    """Nearest pixel inside the crop with enough 3-D support, refined by a local apex fit (see :func:`_fit_apex`)."""
    lo, hi = raw_bounds(prep, True)
    v, u, s, need, worst, tested = _best_first(
        prep.tile_lb_crop, prep.tile_lb_crop, prep.depth, prep.unit, lo, hi, rays.rx, rays.ry, BLOCK_PX, True,
        support_radius_m, rays.fx, rays.fy, min_support, min_support_fraction, border_margin_px)
    if v < 0:
        return SearchResult(-1, -1, 0, float(need), int(worst), int(tested), None, 0, False)
    point, n_ref, fitted = refine_pixel(prep, rays, int(v), int(u), refine_radius_m)
    return SearchResult(int(v), int(u), int(s), float(need), int(worst), int(tested), point, int(n_ref), bool(fitted))


@dataclass(frozen=True)
class Candidates:
    """Local nearest supported pixels of a frame, nearest first (see :func:`_candidates`).

    Attributes:
        v, u: pixel rows and columns (int64).
        support: points within the support radius (not counting the pixel's own).
        required: support each one needed at its depth.
        range_m: Euclidean range from the camera (m).
        points_m: ``(K, 3)`` their 3-D points, camera optical frame (m; the pixels, not refined).
        best_rejected_support, tested: as :class:`SearchResult`.
    """

    v: np.ndarray
    u: np.ndarray
    support: np.ndarray
    required: FloatArray
    range_m: FloatArray
    points_m: FloatArray
    best_rejected_support: int
    tested: int


def candidates(prep: Prepared, rays: Rays, support_radius_m: float, min_support: int, min_support_fraction: float,
               border_margin_px: int, window_m: float, separation_m: float, max_candidates: int) -> Candidates:
    """Up to ``max_candidates`` local nearest supported pixels within ``window_m`` (m) of the nearest one's range,
    at least ``separation_m`` (m, 3-D) apart, nearest first; the first is :func:`robust_search`'s seed."""
    lo, hi = raw_bounds(prep, True)
    out = np.zeros((max(1, max_candidates), 5), np.float64)
    n, worst, tested = _candidates(
        prep.tile_lb_crop, prep.depth, prep.unit, lo, hi, rays.rx, rays.ry, BLOCK_PX, support_radius_m, rays.fx,
        rays.fy, min_support, min_support_fraction, border_margin_px, window_m, separation_m, max(1, max_candidates),
        out)
    rows = out[: int(n)]
    v = rows[:, 0].astype(np.int64)
    u = rows[:, 1].astype(np.int64)
    z = prep.depth[v, u].astype(np.float32) * prep.unit
    pts = np.column_stack((rays.rx[u] * z, rays.ry[v] * z, z)).astype(np.float64)
    return Candidates(v, u, rows[:, 2].astype(np.int64), rows[:, 3].copy(), rows[:, 4].copy(), pts, int(worst),
                      int(tested))


def refine_pixel(prep: Prepared, rays: Rays, v: int, u: int, refine_radius_m: float) -> tuple[FloatArray, int, bool]:
    """The target refined from seed pixel (v, u) by the local apex fit (see :func:`_fit_apex`): point (m), points
    fitted, whether the fit held; the pixel's own point when ``refine_radius_m`` is 0."""
    lo, hi = raw_bounds(prep, True)
    if refine_radius_m > 0:
        # curvature 1/(2R) for radii between 4 mm (a fingertip) and 0.5 m (nearly flat); fit around the seed, then
        # once more around the first apex so that the patch is centred on it
        point = pixel_point(prep, rays, int(v), int(u))
        n_ref, fitted = 0, False
        for _ in range(2):
            pv = int(np.clip(round(point[1] / point[2] * rays.fy + (-rays.ry[0] * rays.fy)), 0, prep.depth.shape[0] - 1))
            pu = int(np.clip(round(point[0] / point[2] * rays.fx + (-rays.rx[0] * rays.fx)), 0, prep.depth.shape[1] - 1))
            px, py, pz, n_ref, fitted = _fit_apex(prep.depth, prep.unit, lo, hi, rays.rx, rays.ry, pv, pu,
                                                  point[0], point[1], point[2], refine_radius_m, rays.fx, rays.fy,
                                                  1.0, 125.0)
            if not fitted:
                break
            point = np.array([px, py, pz], dtype=np.float64)
    else:
        point, n_ref, fitted = pixel_point(prep, rays, int(v), int(u)), 1, False
    return point, int(n_ref), bool(fitted)


def ball_count(prep: Prepared, rays: Rays, v: int, u: int, radius_m: float) -> int:
    """Valid pixels in the crop, other than (v, u), whose points lie within ``radius_m`` of pixel (v, u)'s point."""
    lo, hi = raw_bounds(prep, True)
    return int(_ball_count(prep.depth, prep.unit, lo, hi, rays.rx, rays.ry, v, u, radius_m, rays.fx, rays.fy))


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel for uint16 and float32 depth, outside any timing."""
    info = CameraInfo(32, 24, 30.0, 30.0, 16.0, 12.0)
    rays = Rays.of(info)
    for depth, unit in ((np.full((24, 32), 1000, np.uint16), 0.001), (np.full((24, 32), 1.0, np.float32), 1.0)):
        prep = prepare(depth, unit, 0.1, 5.0, rays)
        robust_search(prep, rays, 0.05, 3, 0.1, 1, 0.02)
        candidates(prep, rays, 0.05, 3, 0.1, 1, 0.05, 0.02, 4)
        nearest_pixel(prep, rays, crop=False)
        ball_count(prep, rays, 5, 5, 0.05)
