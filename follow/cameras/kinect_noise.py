"""A Kinect v2-like depth noise model applied to a clean depth image (pure: numpy and numba).

Effects, in the order applied (all strengths multiplied by ``scale``; ``scale`` 0 leaves the image untouched):

1. **Axial Gaussian noise**, σ(z) = ``sigma_base_m`` + ``sigma_per_m`` · z (1.5 mm at 1 m, 2.4 mm at 2.8 m): the
   Kinect v2's time-of-flight axial noise grows only slowly with range (measured at 1–3 mm over 0.7–3 m near the
   image centre by Fankhauser et al., 2015), unlike the structured-light Kinect v1's z².
2. **Flying pixels** at depth discontinuities: a pixel whose 4-neighbourhood spans more than ``edge_jump_m`` becomes,
   with probability ``flying_prob``, a value drawn uniformly between the nearest and the farthest depth around it
   (the time-of-flight mixing of foreground and background).
3. **Dropouts**: edge pixels are invalidated (0) with probability ``edge_dropout_prob``, any pixel with
   ``dropout_prob``; depths outside the sensor range [``min_range_m``, ``max_range_m``] are invalid too.
4. **Speckles nearer than the finger**: ``speckles_per_frame`` isolated pixels and ``clusters_per_frame`` clusters of
   2–4 adjacent pixels (both Poisson counts), anywhere in the image, with depth between ``min_range_m`` and the
   fingertip's depth and Euclidean distance below the fingertip's, so a plain nearest-point search lands on them.

Randomness comes only from the generator passed in, so a frame is reproducible from its seed alone. The per-pixel
work is in numba kernels (≈ 4× less CPU than whole-array numpy: the live synthetic camera renders 30 frames a second
beside the control loop); `tests/unit/test_kinect_noise_kernel.py` checks they give the numpy form's bits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from follow.frames import Float32Array


@dataclass(frozen=True)
class KinectNoise:
    """Strengths of the noise effects at ``scale`` 1 (see the module docstring)."""

    def sigma_m(self, z_m: ArrayLike) -> NDArray[np.float64]:
        """Axial noise σ (m) at depth ``z_m`` (m)."""
        return np.asarray(self.sigma_base_m + self.sigma_per_m * np.asarray(z_m, dtype=np.float64))

    sigma_base_m: float = 0.0010
    sigma_per_m: float = 0.0005
    edge_jump_m: float = 0.05
    flying_prob: float = 0.35
    edge_dropout_prob: float = 0.12
    dropout_prob: float = 0.003
    speckles_per_frame: float = 3.0
    clusters_per_frame: float = 1.5
    speckle_margin_m: float = 0.03
    min_range_m: float = 0.5
    max_range_m: float = 4.5


@dataclass(frozen=True)
class NoiseStats:
    """What one application did: counts of flying, dropped and speckle pixels."""

    flying_px: int
    dropout_px: int
    speckle_px: int


@njit(cache=True, nogil=True)
def _finite_or_zero(depth_m: Float32Array) -> Float32Array:
    """Copy of ``depth_m`` (m) with 0 wherever it is not finite (no surface)."""
    out = np.empty(depth_m.shape, dtype=np.float32)
    h, w = depth_m.shape
    for v in range(h):
        for u in range(w):
            d = depth_m[v, u]
            out[v, u] = d if np.isfinite(d) else np.float32(0.0)
    return out


@njit(cache=True, nogil=True)
def _edges(depth_m: Float32Array, jump_m: np.float32) -> tuple[NDArray[np.bool_], Float32Array, Float32Array]:
    """Valid pixels (depth > 0) whose 4-neighbourhood (with itself) spans more than ``jump_m`` (m, float32, compared
    in float32); also that neighbourhood's min and max (m). Min and max are exact, so this equals the whole-array
    numpy form bit for bit."""
    h, w = depth_m.shape
    lo = np.empty((h, w), dtype=np.float32)
    hi = np.empty((h, w), dtype=np.float32)
    edge = np.empty((h, w), dtype=np.bool_)
    for v in range(h):
        for u in range(w):
            d = depth_m[v, u]
            a = d
            b = d
            if v > 0:
                n = depth_m[v - 1, u]
                a = min(a, n)
                b = max(b, n)
            if v + 1 < h:
                n = depth_m[v + 1, u]
                a = min(a, n)
                b = max(b, n)
            if u > 0:
                n = depth_m[v, u - 1]
                a = min(a, n)
                b = max(b, n)
            if u + 1 < w:
                n = depth_m[v, u + 1]
                a = min(a, n)
                b = max(b, n)
            lo[v, u] = a
            hi[v, u] = b
            edge[v, u] = (b - a) > jump_m and d > np.float32(0.0)
    return edge, lo, hi


@njit(cache=True, nogil=True)
def _box_muller_radius(u: Float32Array) -> Float32Array:
    """Box–Muller radii ``sqrt(−2 ln(1 − u))`` in float32 for uniform ``u`` in [0, 1) (libm's log1pf, as numpy's)."""
    out = np.empty(u.size, dtype=np.float32)
    for i in range(u.size):
        out[i] = np.sqrt(np.float32(-2.0) * np.log1p(-u[i]))
    return out


@njit(cache=True, nogil=True)
def _add_axial_noise(z: Float32Array, radius: Float32Array, cos_a: Float32Array, sin_a: Float32Array,
                     sigma_base_m: np.float32, sigma_per_m: np.float32) -> None:
    """``z += (σ₀ + σ₁ z) · n`` in place (float32, m), with the standard normals ``n`` = radius·cos for the first
    half of the pixels (row-major) and radius·sin for the second half."""
    flat = z.reshape(-1)
    half = radius.size
    for i in range(flat.size):
        normal = radius[i] * cos_a[i] if i < half else radius[i - half] * sin_a[i - half]
        flat[i] = flat[i] + (sigma_base_m + sigma_per_m * flat[i]) * normal


@njit(cache=True, nogil=True)
def _zero_outside(z: Float32Array, min_m: np.float32, max_m: np.float32) -> None:
    """Set to 0 (invalid), in place, every depth (m) below ``min_m`` or above ``max_m`` (float32 comparisons)."""
    flat = z.reshape(-1)
    for i in range(flat.size):
        if flat[i] < min_m or flat[i] > max_m:
            flat[i] = np.float32(0.0)


def _add_gaussian_noise(z: Float32Array, rng: np.random.Generator, sigma_base_m: float, sigma_per_m: float) -> None:
    """Add axial Gaussian noise σ(z) = ``sigma_base_m`` + ``sigma_per_m`` · z (m) to ``z`` in place.

    The standard normals come from the Box–Muller transform of float32 uniforms (≈ 3× faster than numpy's ziggurat
    for float32): the radii are drawn first, then the angles. cos and sin stay numpy's (its SIMD float32 kernels
    round differently from libm's), so the samples are the same bits as the plain numpy form.
    """
    half = (z.size + 1) // 2
    radius = _box_muller_radius(rng.random(half, dtype=np.float32))
    angle = np.float32(2.0 * np.pi) * rng.random(half, dtype=np.float32)
    _add_axial_noise(z, radius, np.cos(angle), np.sin(angle), np.float32(sigma_base_m), np.float32(sigma_per_m))


def _speckles(depth_m: Float32Array, sx: Float32Array, sy: Float32Array, tip: NDArray[np.float64],
              rng: np.random.Generator, n_single: int, n_clusters: int, model: KinectNoise) -> int:
    """Write speckles and small clusters nearer than the tip into ``depth_m``; returns the number of pixels set."""
    h, w = depth_m.shape
    tip_z_m = float(tip[2])
    tip_range_m = float(np.linalg.norm(tip))
    sizes = np.concatenate((np.ones(n_single, dtype=np.int64), rng.integers(2, 5, size=n_clusters)))
    written = 0
    for size in sizes:
        v, u = int(rng.integers(0, h)), int(rng.integers(0, w))
        norm = float(np.sqrt(1.0 + sx[v, u] ** 2 + sy[v, u] ** 2))
        z_lo = model.min_range_m + 0.01
        z_hi = min(tip_z_m, tip_range_m / norm) - model.speckle_margin_m
        if z_hi <= z_lo:
            continue
        z0 = float(rng.uniform(z_lo, z_hi))
        steps = rng.integers(0, 4, size=int(size) - 1)
        jitter = rng.normal(0.0, 0.003, size=int(size))
        pixels = [(v, u)]
        for step in steps:
            dv, du = ((-1, 0), (1, 0), (0, -1), (0, 1))[int(step)]
            v, u = min(max(v + dv, 0), h - 1), min(max(u + du, 0), w - 1)
            pixels.append((v, u))
        for (pv, pu), dz in zip(pixels, jitter, strict=True):
            depth_m[pv, pu] = np.float32(min(max(z0 + float(dz), z_lo), z_hi))
        written += len(set(pixels))
    return written


def apply_kinect_noise(depth_m: Float32Array, sx: Float32Array, sy: Float32Array, tip_m: ArrayLike,
                       rng: np.random.Generator, scale: float = 1.0,
                       model: KinectNoise | None = None) -> tuple[Float32Array, NoiseStats]:
    """Noisy copy of a clean depth image.

    Args:
        depth_m: (H, W) clean depth in metres (+inf or 0 where no surface).
        sx, sy: the pixels' ray slopes ``(u − cx)/fx``, ``(v − cy)/fy`` (see :func:`follow.frames.pixel_rays`).
        tip_m: the true fingertip (optical frame, m); speckles are placed nearer than it.
        rng: the only source of randomness.
        scale: multiplies every strength (0: no noise, only the range limits).
        model: the strengths; :class:`KinectNoise` defaults when None.

    Returns:
        The noisy depth (m, float32, 0 = invalid) and counts of what was done.
    """
    m = model or KinectNoise()
    tip = np.asarray(tip_m, dtype=np.float64).reshape(3)
    z = _finite_or_zero(np.ascontiguousarray(depth_m, dtype=np.float32))
    flying = dropped = speckled = 0
    if scale > 0:
        edge, lo, hi = _edges(z, np.float32(m.edge_jump_m))
        _add_gaussian_noise(z, rng, m.sigma_base_m * scale, m.sigma_per_m * scale)

        edge_idx = np.flatnonzero(edge)
        pick = rng.random(edge_idx.size)
        fly = edge_idx[pick < min(1.0, m.flying_prob * scale)]
        frac = rng.random(fly.size, dtype=np.float32)
        flat, lo_f, hi_f = z.reshape(-1), lo.reshape(-1), hi.reshape(-1)
        flat[fly] = lo_f[fly] + frac * (hi_f[fly] - lo_f[fly])
        flying = int(fly.size)

        drop_edge = edge_idx[rng.random(edge_idx.size) < min(1.0, m.edge_dropout_prob * scale)]
        n_random = int(rng.binomial(flat.size, min(1.0, m.dropout_prob * scale)))
        drop_any = rng.integers(0, flat.size, size=n_random)
        flat[drop_edge] = 0.0
        flat[drop_any] = 0.0
        dropped = int(drop_edge.size + n_random)

        n_single = int(rng.poisson(m.speckles_per_frame * scale))
        n_clusters = int(rng.poisson(m.clusters_per_frame * scale))
        speckled = _speckles(z, sx, sy, tip, rng, n_single, n_clusters, m)
    _zero_outside(z, np.float32(m.min_range_m), np.float32(m.max_range_m))
    return z, NoiseStats(flying, dropped, speckled)
