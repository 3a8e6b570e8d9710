"""Fingertips in a depth image: the ends of finger-wide structures, found from their 3-D shape.

The nearest supported point of a frame is a fingertip only when the hand points at the camera. An open hand with
its palm towards the camera puts the five fingertips and the palm within ≈ 2 cm of the same range, and once the
person leaves, the nearest point is a head, a shoulder or a chair. A fingertip is recognised instead by what
surrounds it in 3-D, at any range and orientation:

1. **Seeds.** The depth image is sampled on a grid of ``stride`` pixels. A cell on a depth edge (a neighbour cell is
   empty, outside the crop, or more than ``EDGE_JUMP_M`` farther or nearer) is scored by the area of surface within
   ``SEED_RADIUS_M`` of it, as a fraction of what a camera-facing disc of that radius would give at its depth: ≈ 0.1
   for a finger pointing at the camera, ≈ 0.2 at the end of a finger seen from the side, ≈ 0.45 along its side,
   ≥ 0.5 on the edge of anything wide (a head, a chair, a palm). Cells below ``SEED_MIN_FRACTION`` or with fewer
   than two other cells within ``SEED_CLOSE_M`` (speckle, the flying pixels between two surfaces) are no seeds. The
   lowest-scoring cell of each end (cells at least ``separation_m`` apart) is a seed; the nearest seeds are tested.
2. **Shape test** (full resolution, around each seed). The surface in two shells around the seed, ``[SHELL_INNER,
   1] × finger_length_m`` and ``[1, SHELL_OUTER] × finger_length_m``, is split into angular sectors (image plane).
   A fingertip's own finger crosses the inner shell as one arc at most ``finger_width_m`` wide (the outer one may
   also hold a neighbouring finger: twice that), and nothing crosses them on the tip's far side. A seed is rejected
   when its core (``CORE_RADIUS_M``) holds less surface than a fingertip seen end-on (a stray pixel or speckle);
   when an arc is wider (an edge or a corner of something wide); when what crosses the shells lies around it, not
   behind it (the side of a strip); when something nearer than it by ``EDGE_JUMP_M`` lies beside it (a sliver of
   the body seen past the hand); when its shells leave the image (at the border nothing can be told); or when the
   surface runs on past the depth crop's limits (the crop cuts a floor, a wall or a chair into slivers). Nothing in
   the shells around a well-supported core is a finger pointing at the camera. Two seeds whose tips (below) lie
   within ``separation_m`` give one tip.
3. **The tip point** is the centroid of the core's last ``TIP_SLICE_M`` along the finger's axis (from the shell's
   centroid through the seed; the viewing ray for a finger pointing at the camera): the end of the finger, stable
   under the sensor's noise.

Pure: numpy and numba (``cache=True``); :func:`warm_up` compiles the kernels outside any timing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from follow.frames import CameraInfo, FloatArray
from follow.perception.organized import Prepared, Rays, prepare, raw_bounds

#: Two grid cells are on one surface when their depths differ by at most this (m).
EDGE_JUMP_M = 0.03
#: Radius of the seed score's ball (m).
SEED_RADIUS_M = 0.025
#: Seed cells scoring outside these fractions of a camera-facing disc are not considered (below: speckle).
SEED_MIN_FRACTION = 0.08
SEED_MAX_FRACTION = 0.42
#: A seed cell has at least two other cells within this (m): a flying pixel between two surfaces has none.
SEED_CLOSE_M = 0.012
#: Radius of the core whose surface must be a fingertip's (m).
CORE_RADIUS_M = 0.015
#: The tip point averages the last this-much of the core along the finger (m).
TIP_SLICE_M = 0.004
#: Angular sectors of the shell test: at most SECTORS, fewer where a sector of the inner shell would hold fewer than
#: SECTOR_PIXELS pixels of a camera-facing surface, at least MIN_SECTORS.
SECTORS = 48
SECTOR_PIXELS = 6.0
MIN_SECTORS = 12
#: A sector is crossed when it holds this fraction of what a camera-facing surface would put in it.
SECTOR_MIN_FRACTION = 0.2
#: The inner radius of the shell, as a fraction of ``finger_length_m``.
SHELL_INNER = 0.75
#: A finger crosses the inner shell at least this wide (m) unless its core is a fingertip seen end-on (at least
#: this fraction of a camera-facing disc): a narrower crossing around a thinner core is a fragment.
MIN_FINGER_WIDTH_M = 0.008
FRAGMENT_CORE_FRACTION = 0.3
#: The shells' outer radius, as a multiple of ``finger_length_m`` (the outer shell may hold a neighbouring finger).
SHELL_OUTER = 1.4
#: At a tip, what crosses the shells leaves an empty angular gap at least this wide (rad; an end, not a side).
MIN_END_GAP_RAD = math.radians(160.0)

#: Why a seed is not a fingertip (index = the code the kernels return).
REJECTIONS = ("", "too little surface (a stray pixel or speckle)", "too wide (an edge or a surface, not a finger)",
              "not an end (the side of a strip)", "at the image border",
              "occluded (something nearer beside it: an edge seen past the hand)",
              "cut by the depth crop (a surface running on past its limits)")


@njit(cache=True, nogil=True)
def _zc(depth, v, u, unit, lo, hi):  # type: ignore[no-untyped-def]
    d = depth[v, u]
    if (d >= lo) & (d <= hi):
        return np.float32(d) * unit
    return np.float32(0.0)


@njit(cache=True, nogil=True)
def _grid(depth, unit, lo, hi, rx, ry, stride, gx, gy, gz):  # type: ignore[no-untyped-def]
    """Sample the crop every ``stride`` pixels: points (m) of cells (i, j) at pixel (i·stride, j·stride), z = 0
    where the pixel is outside the crop."""
    gh, gw = gz.shape
    for i in range(gh):
        v = i * stride
        for j in range(gw):
            u = j * stride
            z = _zc(depth, v, u, unit, lo, hi)
            gz[i, j] = z
            gx[i, j] = rx[u] * z
            gy[i, j] = ry[v] * z


@njit(cache=True, nogil=True)
def _seed_scores(gx, gy, gz, stride, fx, fy, r_m, jump_m, min_frac, max_frac,  # type: ignore[no-untyped-def]
                 border_m, out_cell, out_frac):
    """Edge cells at least ``border_m`` (at their depth) inside the image whose ball of radius ``r_m`` holds between
    ``min_frac`` and ``max_frac`` of a camera-facing disc's cells; writes their flat cell index and fraction, returns
    how many."""
    gh, gw = gz.shape
    n = 0
    r2 = r_m * r_m
    for i in range(gh):
        for j in range(gw):
            z = gz[i, j]
            if z <= 0.0:
                continue
            margin = int(border_m * max(fx, fy) / (max(z - border_m, 0.05) * stride)) + 1
            if i < margin or j < margin or i >= gh - margin or j >= gw - margin:
                continue
            edge = False
            for di in range(-1, 2):
                for dj in range(-1, 2):
                    ii = i + di
                    jj = j + dj
                    if ii < 0 or jj < 0 or ii >= gh or jj >= gw:
                        continue
                    zz = gz[ii, jj]
                    if zz <= 0.0 or abs(zz - z) > jump_m:
                        edge = True
            if not edge:
                continue
            k = int(r_m * max(fx, fy) / (max(z - r_m, 0.05) * stride)) + 1
            x = gx[i, j]
            y = gy[i, j]
            cnt = 0
            close = 0
            for ii in range(max(i - k, 0), min(i + k + 1, gh)):
                for jj in range(max(j - k, 0), min(j + k + 1, gw)):
                    zz = gz[ii, jj]
                    dz = zz - z
                    if zz <= 0.0 or abs(dz) > r_m:
                        continue
                    dx = gx[ii, jj] - x
                    dy = gy[ii, jj] - y
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 <= r2:
                        cnt += 1
                        close += d2 <= SEED_CLOSE_M * SEED_CLOSE_M
            if close < 3:  # itself and two more: a flying pixel or a lone speck is no seed
                continue
            ideal = math.pi * r2 * fx * fy / (z * z * stride * stride)
            frac = (cnt - 1) / ideal
            if frac >= min_frac and frac <= max_frac and n < len(out_frac):
                out_cell[n] = i * gw + j
                out_frac[n] = frac
                n += 1
    return n


@njit(cache=True, nogil=True)
def _pick_seeds(cells, fracs, n, gx, gy, gz, sep_m, max_out, out):  # type: ignore[no-untyped-def]
    """One cell per end: in ascending score, each cell at least ``sep_m`` (3-D) from every one kept before it; then
    the ``max_out`` nearest of those (by range) are written to ``out``. Returns how many."""
    gw = gz.shape[1]
    order = np.argsort(fracs[:n])
    sep2 = sep_m * sep_m
    kx = np.empty(n)
    ky = np.empty(n)
    kz = np.empty(n)
    kc = np.empty(n, np.int64)
    kr = np.empty(n)
    m = 0
    for idx in order:
        c = cells[idx]
        i = c // gw
        j = c % gw
        x = gx[i, j]
        y = gy[i, j]
        z = gz[i, j]
        ok = True
        for k in range(m):
            dx = x - kx[k]
            dy = y - ky[k]
            dz = z - kz[k]
            if dx * dx + dy * dy + dz * dz < sep2:
                ok = False
                break
        if ok:
            kx[m] = x
            ky[m] = y
            kz[m] = z
            kc[m] = c
            kr[m] = x * x + y * y + z * z
            m += 1
    near = np.argsort(kr[:m])
    n_out = min(m, max_out)
    for k in range(n_out):
        out[k] = kc[near[k]]
    return n_out


@njit(cache=True, nogil=True)
def _runs(occupied):  # type: ignore[no-untyped-def]
    """The widest run of occupied sectors and the widest run of empty ones (circular), in sectors."""
    n = len(occupied)
    widest = 0
    gap = 0
    run_o = 0
    run_e = 0
    # two laps so that runs across the wrap-around are counted whole
    for k in range(2 * n):
        if occupied[k % n]:
            run_o += 1
            run_e = 0
        else:
            run_e += 1
            run_o = 0
        widest = max(widest, min(run_o, n))
        gap = max(gap, min(run_e, n))
    return widest, gap


@njit(cache=True, nogil=True)
def _tip_shape(depth, unit, lo, hi, vlo, vhi, rx, ry, v, u, fx, fy, r_core, r1, r2, r3,  # type: ignore[no-untyped-def]
               width_m, min_core_frac, occlude_m, max_sectors, sector_frac, min_gap, slice_m, out):
    """The shape test around seed pixel (v, u) (see the module); ``r1 < r2 < r3`` bound the inner and outer shells
    (m). Writes ``out = (x, y, z, core_frac, inner_arc_m,
    outer_arc_m, gap_deg)`` and returns the rejection code (0: a fingertip)."""
    h, w = depth.shape
    zc = _zc(depth, v, u, unit, lo, hi)
    out[:] = 0.0
    if zc <= 0.0:
        return 1
    xc = rx[u] * zc
    yc = ry[v] * zc
    zmin = max(zc - r3, 0.05)
    hu = int(r3 * fx * (1.0 + abs(rx[u])) / zmin) + 1
    hv = int(r3 * fy * (1.0 + abs(ry[v])) / zmin) + 1
    if v - hv < 0 or u - hu < 0 or v + hv >= h or u + hu >= w:
        return 4
    step = 1 if max(hu, hv) <= 24 else 2
    rc2 = r_core * r_core
    r12 = r1 * r1
    r22 = r2 * r2
    r32 = r3 * r3
    m_max = (2 * hv // step + 2) * (2 * hu // step + 2)
    cx = np.empty(m_max)
    cy = np.empty(m_max)
    cz = np.empty(m_max)
    n_core = 0
    area_px = fx * fy / (zc * zc * step * step)
    # as many sectors as the inner shell's pixels allow (far away a sector would hold too few to be seen)
    sectors = min(max_sectors, max(MIN_SECTORS, int(math.pi * (r22 - r12) * area_px / SECTOR_PIXELS)))
    inner = np.zeros(sectors, np.int64)
    outer = np.zeros(sectors, np.int64)
    sx = 0.0
    sy = 0.0
    sz = 0.0
    n_inner = 0
    n_near = 0
    n_cut = 0
    for vv in range(v - hv, v + hv + 1, step):
        for uu in range(u - hu, u + hu + 1, step):
            zz = _zc(depth, vv, uu, unit, lo, hi)
            if zz <= 0.0:
                d = depth[vv, uu]
                if (d >= vlo) & (d <= vhi):
                    # a valid pixel outside the crop: does the surface run on past the crop's limits?
                    zo = np.float32(d) * unit
                    dx = rx[uu] * zo - xc
                    dy = ry[vv] * zo - yc
                    dz = zo - zc
                    if dx * dx + dy * dy + dz * dz <= r3 * r3:
                        n_cut += 1
                continue
            dz = zz - zc
            if dz < -occlude_m:
                du = (uu - u) / fx
                dv = (vv - v) / fy
                if (du * du + dv * dv) * zc * zc <= r22:
                    n_near += 1
                continue
            if dz > r3:
                continue
            dx = rx[uu] * zz - xc
            dy = ry[vv] * zz - yc
            d2 = dx * dx + dy * dy + dz * dz
            if d2 <= rc2:
                cx[n_core] = dx
                cy[n_core] = dy
                cz[n_core] = dz
                n_core += 1
            elif d2 >= r12 and d2 <= r32:
                a = math.atan2(float(vv - v), float(uu - u))
                b = min(max(int((a + math.pi) / (2.0 * math.pi) * sectors), 0), sectors - 1)
                if d2 <= r22:
                    inner[b] += 1
                    sx += dx
                    sy += dy
                    sz += dz
                    n_inner += 1
                else:
                    outer[b] += 1
    core_frac = n_core / (math.pi * rc2 * area_px)
    out[3] = core_frac
    if core_frac < min_core_frac:
        return 1
    sector_rad = 2.0 * math.pi / sectors
    need_in = max(sector_frac * math.pi * (r22 - r12) * area_px / sectors, 2.0)
    need_out = max(sector_frac * math.pi * (r32 - r22) * area_px / sectors, 2.0)
    occ_in = np.zeros(sectors, np.bool_)
    occ_out = np.zeros(sectors, np.bool_)
    for b in range(sectors):
        occ_in[b] = inner[b] >= need_in
        occ_out[b] = outer[b] >= need_out or occ_in[b]
    wide_in, _ = _runs(occ_in)
    wide_out, gap = _runs(occ_out)
    out[4] = wide_in * sector_rad * 0.5 * (r1 + r2)
    out[5] = wide_out * sector_rad * 0.5 * (r2 + r3)
    out[6] = gap * 360.0 / sectors
    # a finger stays finger-wide behind its tip (a neighbouring finger may join it farther out); an edge's crossing
    # grows with the radius
    if out[4] > width_m or out[5] > 2.0 * width_m:
        return 2
    # a finger crosses the inner shell whole; a fragment does not (nothing at all crosses around a finger pointing
    # at the camera)
    if out[4] < MIN_FINGER_WIDTH_M and out[4] > 0 and core_frac < FRAGMENT_CORE_FRACTION:
        return 1
    # an end: everything crossing the shells lies on one side of the seed
    if gap * sector_rad < min_gap:
        return 3
    if n_near >= 3:
        return 5
    if n_cut >= 3:
        return 6
    # the finger's axis: from the inner shell's centroid through the seed (the viewing ray when nothing crosses it)
    if n_inner > 0:
        mx = sx / n_inner
        my = sy / n_inner
        mz = sz / n_inner
        off = math.sqrt(mx * mx + my * my + mz * mz)
    else:
        off = 0.0
    if off > 1e-3:
        ax = -mx / off
        ay = -my / off
        az = -mz / off
    else:
        norm = math.sqrt(xc * xc + yc * yc + zc * zc)
        ax = -xc / norm
        ay = -yc / norm
        az = -zc / norm
    s_max = -1.0
    for k in range(n_core):
        s_max = max(s_max, cx[k] * ax + cy[k] * ay + cz[k] * az)
    tx = 0.0
    ty = 0.0
    tz = 0.0
    nt = 0
    for k in range(n_core):
        s = cx[k] * ax + cy[k] * ay + cz[k] * az
        if s >= s_max - slice_m:
            tx += cx[k]
            ty += cy[k]
            tz += cz[k]
            nt += 1
    out[0] = xc + tx / nt
    out[1] = yc + ty / nt
    out[2] = zc + tz / nt
    return 0


@dataclass(frozen=True)
class Fingertips:
    """A frame's fingertips, nearest first, and the seeds that were not.

    Attributes:
        points_m: ``(K, 3)`` tip points, camera optical frame (m).
        range_m: ``(K,)`` their Euclidean ranges (m), ascending.
        core_fraction: ``(K,)`` the surface within ``CORE_RADIUS_M`` of each, as a fraction of a camera-facing disc.
        v, u: ``(K,)`` their seed pixels.
        rejected: ``{reason: count}`` of the seeds that failed the shape test (reasons from :data:`REJECTIONS`).
        seeds: how many seeds were tested.
    """

    points_m: FloatArray
    range_m: FloatArray
    core_fraction: FloatArray
    v: np.ndarray
    u: np.ndarray
    rejected: dict[str, int]
    seeds: int

    def why_none(self) -> str:
        """One line: why the frame has no fingertip (or "" when it has one)."""
        if len(self.range_m):
            return ""
        if not self.seeds:
            return "no hand: nothing finger-like in the crop"
        parts = ", ".join(f"{n} {why}" for why, n in sorted(self.rejected.items(), key=lambda kv: -kv[1]))
        return f"no hand: {self.seeds} candidate(s) rejected ({parts})"


def stride_for(width_px: int) -> int:
    """The seed grid's step (px): ≈ 160 cells across the image, at least 2 pixels."""
    return max(2, round(width_px / 160))


def find_fingertips(prep: Prepared, rays: Rays, *, finger_width_m: float, finger_length_m: float,
                    min_tip_fraction: float, separation_m: float, max_candidates: int,
                    nearest_px: tuple[np.ndarray, np.ndarray] | None = None) -> Fingertips:
    """The fingertips of a prepared frame (see the module), at most ``max_candidates``, nearest first.

    Args:
        prep, rays: the frame's image pass and its camera's rays (:mod:`follow.perception.organized`).
        finger_width_m: the widest a finger may cross the shell (m).
        finger_length_m: the shell's outer radius: how far behind its tip a finger must stay finger-wide (m).
        min_tip_fraction: the least surface the core holds, as a fraction of a camera-facing disc.
        separation_m: seeds (and so tips) are at least this far apart (m, 3-D).
        max_candidates: at most this many fingertips.
        nearest_px: more seeds, tested first: pixel rows and columns of the frame's local nearest supported points
            (:func:`follow.perception.organized.candidates`). A finger pointing at the camera is one, and seen
            end-on from a metre away it spans too few grid cells to be a seed of its own.
    """
    depth = prep.depth
    h, w = depth.shape
    stride = stride_for(w)
    gh, gw = (h + stride - 1) // stride, (w + stride - 1) // stride
    lo, hi = raw_bounds(prep, True)
    vlo, vhi = raw_bounds(prep, False)
    gx = np.empty((gh, gw), np.float32)
    gy = np.empty((gh, gw), np.float32)
    gz = np.empty((gh, gw), np.float32)
    _grid(depth, prep.unit, lo, hi, rays.rx, rays.ry, stride, gx, gy, gz)
    cap = gh * gw
    cells = np.empty(cap, np.int64)
    fracs = np.empty(cap, np.float64)
    n = _seed_scores(gx, gy, gz, stride, rays.fx, rays.fy, SEED_RADIUS_M, EDGE_JUMP_M, SEED_MIN_FRACTION,
                     SEED_MAX_FRACTION, SHELL_OUTER * finger_length_m, cells, fracs)
    max_seeds = 4 * max(1, max_candidates)
    seeds = np.empty(max_seeds, np.int64)
    m = _pick_seeds(cells, fracs, n, gx, gy, gz, separation_m, max_seeds, seeds)
    out = np.empty(7, np.float64)
    pts: list[FloatArray] = []
    cores: list[float] = []
    vs: list[int] = []
    us: list[int] = []
    rejected: dict[str, int] = {}
    extra = list(zip(*(np.asarray(a, np.int64).tolist() for a in nearest_px), strict=True)) if nearest_px else []
    for v, u in extra + [(int(c // gw) * stride, int(c % gw) * stride) for c in seeds[:m]]:
        code = _tip_shape(depth, prep.unit, lo, hi, vlo, vhi, rays.rx, rays.ry, v, u, rays.fx, rays.fy, CORE_RADIUS_M,
                          SHELL_INNER * finger_length_m, finger_length_m, SHELL_OUTER * finger_length_m,
                          finger_width_m, min_tip_fraction, EDGE_JUMP_M, SECTORS, SECTOR_MIN_FRACTION,
                          MIN_END_GAP_RAD, TIP_SLICE_M, out)
        if code:
            rejected[REJECTIONS[code]] = rejected.get(REJECTIONS[code], 0) + 1
            continue
        tip = out[:3].copy()
        if any(float(np.linalg.norm(tip - q)) < separation_m for q in pts):
            continue  # two seeds of one finger end at the same tip
        pts.append(tip)
        cores.append(float(out[3]))
        vs.append(v)
        us.append(u)
    points = np.array(pts, np.float64).reshape(-1, 3)
    rng = np.linalg.norm(points, axis=1)
    order = np.argsort(rng, kind="stable")[: max(1, max_candidates)]
    return Fingertips(points[order], rng[order], np.array(cores, np.float64)[order], np.array(vs, np.int64)[order],
                      np.array(us, np.int64)[order], rejected, int(m) + len(extra))


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels for uint16 and float32 depth, outside any timing."""
    info = CameraInfo(64, 48, 60.0, 60.0, 32.0, 24.0)
    rays = Rays.of(info)
    for depth, unit in ((np.full((48, 64), 1000, np.uint16), 0.001), (np.full((48, 64), 1.0, np.float32), 1.0)):
        depth[20:28, 30:34] = depth.dtype.type(800 if unit < 1 else 0.8)
        prep = prepare(depth, unit, 0.1, 5.0, rays)
        find_fingertips(prep, rays, finger_width_m=0.035, finger_length_m=0.035, min_tip_fraction=0.2,
                        separation_m=0.02, max_candidates=4)
