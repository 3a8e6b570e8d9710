"""The fast backend's kernels: one pass over the organized depth image, then a best-first robust nearest search.

Everything works on the depth image itself (no cloud is built): pixel ``(v, u)`` with depth ``z`` is the point
``(rx[u]·z, ry[v]·z, z)`` with ``rx = (u − cx)/fx`` and ``ry = (v − cy)/fy``. The pass converts the raw depth,
applies the crop, finds the plain nearest pixel, and keeps the minimum range of each ``block × block`` tile; the search
then visits tiles nearest first and tests pixels in ascending range, so only a few hundred pixels are ever tested.
Neighbour counts are exact 3-D ball counts (the window is sized so that no point within the radius is missed).
Compiled with numba (``cache=True``); :func:`warm_up` compiles ahead of any timing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from follow.frames import CameraInfo, Float32Array, FloatArray

BLOCK_PX = 16


@njit(cache=True, nogil=True)
def _prepare(depth, unit, lo_m, hi_m, rx, ry, block, z_out, bmin_out):  # type: ignore[no-untyped-def]
    h, w = depth.shape
    nbx = (w + block - 1) // block
    bmin_out[:] = np.inf
    raw_r2 = np.inf
    raw_i = -1
    n_crop = 0
    nan = np.float32(np.nan)
    for v in range(h):
        ry2 = 1.0 + ry[v] * ry[v]
        brow = (v // block) * nbx
        for u in range(w):
            d = np.float32(depth[v, u]) * unit
            if not (d > 0.0) or d == np.inf:
                z_out[v, u] = nan
                continue
            r2 = d * d * (ry2 + rx[u] * rx[u])
            if r2 < raw_r2:
                raw_r2 = r2
                raw_i = v * w + u
            if d < lo_m or d > hi_m:
                z_out[v, u] = nan
                continue
            z_out[v, u] = d
            n_crop += 1
            b = brow + u // block
            if r2 < bmin_out[b]:
                bmin_out[b] = r2
    return n_crop, raw_i


@njit(cache=True, nogil=True)
def _window(zc, rxc, ryc, r, fx, fy, h, w, v, u):  # type: ignore[no-untyped-def]
    # every point within r of the centre has depth ≥ zc − r; its pixel offset is bounded by r(1 + |ray|)/(zc − r)·f
    zmin = max(zc - r, 1e-3)
    hu = int(r * fx * (1.0 + abs(rxc)) / zmin) + 2
    hv = int(r * fy * (1.0 + abs(ryc)) / zmin) + 2
    return max(v - hv, 0), min(v + hv + 1, h), max(u - hu, 0), min(u + hu + 1, w)


@njit(cache=True, nogil=True)
def ball_count(z, rx, ry, v, u, r, fx, fy):  # type: ignore[no-untyped-def]
    """Valid pixels other than (v, u) whose 3-D points lie within ``r`` (m) of pixel (v, u)'s point."""
    h, w = z.shape
    zc = z[v, u]
    xc = rx[u] * zc
    yc = ry[v] * zc
    v0, v1, u0, u1 = _window(zc, rx[u], ry[v], r, fx, fy, h, w, v, u)
    r2 = r * r
    n = 0
    for vv in range(v0, v1):
        for uu in range(u0, u1):
            zz = z[vv, uu]
            dz = zz - zc
            if not (abs(dz) <= r):  # also rejects NaN
                continue
            dx = rx[uu] * zz - xc
            dy = ry[vv] * zz - yc
            if dx * dx + dy * dy + dz * dz <= r2:
                n += 1
    return n - 1


@njit(cache=True, nogil=True)
def _ball_mean(z, rx, ry, v, u, r, fx, fy):  # type: ignore[no-untyped-def]
    h, w = z.shape
    zc = z[v, u]
    xc = rx[u] * zc
    yc = ry[v] * zc
    v0, v1, u0, u1 = _window(zc, rx[u], ry[v], r, fx, fy, h, w, v, u)
    r2 = r * r
    sx = 0.0
    sy = 0.0
    sz = 0.0
    n = 0
    for vv in range(v0, v1):
        for uu in range(u0, u1):
            zz = z[vv, uu]
            dz = zz - zc
            if not (abs(dz) <= r):
                continue
            x = rx[uu] * zz
            y = ry[vv] * zz
            dx = x - xc
            dy = y - yc
            if dx * dx + dy * dy + dz * dz <= r2:
                sx += x
                sy += y
                sz += zz
                n += 1
    if n == 0:
        return xc, yc, zc, 0
    return sx / n, sy / n, sz / n, n


@njit(cache=True, nogil=True)
def _search(z, rx, ry, bmin, block, fx, fy, r_s, min_support, frac, margin, r_ref):  # type: ignore[no-untyped-def]
    h, w = z.shape
    nbx = (w + block - 1) // block
    order = np.argsort(bmin)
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
        if not (bmin[bi] < best_r2):
            break
        bv0 = (bi // nbx) * block
        bu0 = (bi % nbx) * block
        m = 0
        for v in range(bv0, min(bv0 + block, h)):
            ry2 = 1.0 + ry[v] * ry[v]
            for u in range(bu0, min(bu0 + block, w)):
                zz = z[v, u]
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
            if v < margin or u < margin or v >= h - margin or u >= w - margin:
                continue
            tested += 1
            zc = z[v, u]
            need = max(float(min_support), frac * ideal / (zc * zc))
            s = ball_count(z, rx, ry, v, u, r_s, fx, fy)
            if s >= need:
                best_r2 = cand_r2[j]
                best_v = v
                best_u = u
                best_s = s
                best_need = need
                break
            worst_s = max(worst_s, s)
    px = py = pz = np.nan
    n_ref = 0
    if best_v >= 0:
        px, py, pz, n_ref = _ball_mean(z, rx, ry, best_v, best_u, r_ref, fx, fy)
    return best_v, best_u, best_s, best_need, worst_s, tested, px, py, pz, n_ref


@dataclass(frozen=True)
class Rays:
    """Per-column and per-row ray slopes of a camera (float32), and its focal lengths (px)."""

    rx: Float32Array
    ry: Float32Array
    fx: float
    fy: float

    @classmethod
    def of(cls, info: CameraInfo) -> Rays:
        """Rays of ``info``: ``rx[u] = (u − cx)/fx``, ``ry[v] = (v − cy)/fy``."""
        rx = ((np.arange(info.width, dtype=np.float64) - info.cx) / info.fx).astype(np.float32)
        ry = ((np.arange(info.height, dtype=np.float64) - info.cy) / info.fy).astype(np.float32)
        return cls(rx, ry, float(info.fx), float(info.fy))


@dataclass
class Prepared:
    """Output of the image pass: cropped depth (m, NaN invalid), tile minima of range², counts, raw nearest pixel."""

    z_m: Float32Array
    block_min_r2: Float32Array
    n_crop: int
    raw_index: int


def prepare(depth: np.ndarray, depth_unit_m: float, lo_m: float, hi_m: float, rays: Rays,
            out: Prepared | None = None) -> Prepared:
    """One pass over the raw depth image (``uint16`` counts or ``float32``): crop to ``[lo_m, hi_m]``, tile minima.

    ``out`` lets the caller reuse buffers between frames of the same size.
    """
    h, w = depth.shape
    nb = ((h + BLOCK_PX - 1) // BLOCK_PX) * ((w + BLOCK_PX - 1) // BLOCK_PX)
    if out is None or out.z_m.shape != (h, w):
        out = Prepared(np.empty((h, w), np.float32), np.empty(nb, np.float32), 0, -1)
    n, raw = _prepare(depth, np.float32(depth_unit_m), np.float32(lo_m), np.float32(hi_m), rays.rx, rays.ry, BLOCK_PX,
                      out.z_m, out.block_min_r2)
    out.n_crop = int(n)
    out.raw_index = int(raw)
    return out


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


def robust_search(prep: Prepared, rays: Rays, support_radius_m: float, min_support: int, min_support_fraction: float,
                  border_margin_px: int, refine_radius_m: float) -> SearchResult:
    """Nearest pixel (ascending Euclidean range) with enough 3-D support, refined as the mean within the radius."""
    v, u, s, need, worst, tested, px, py, pz, n_ref = _search(
        prep.z_m, rays.rx, rays.ry, prep.block_min_r2, BLOCK_PX, rays.fx, rays.fy, support_radius_m, min_support,
        min_support_fraction, border_margin_px, refine_radius_m)
    point = None if v < 0 else np.array([px, py, pz], dtype=np.float64)
    return SearchResult(int(v), int(u), int(s), float(need), int(worst), int(tested), point, int(n_ref))


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel for uint16 and float32 depth, outside any timing."""
    info = CameraInfo(32, 24, 30.0, 30.0, 16.0, 12.0)
    rays = Rays.of(info)
    for depth, unit in ((np.full((24, 32), 1000, np.uint16), 0.001), (np.full((24, 32), 1.0, np.float32), 1.0)):
        prep = prepare(depth, unit, 0.1, 5.0, rays)
        robust_search(prep, rays, 0.05, 3, 0.1, 1, 0.02)
        ball_count(prep.z_m, rays.rx, rays.ry, 5, 5, 0.05, rays.fx, rays.fy)
