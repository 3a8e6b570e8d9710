"""A Kinect v2-like depth noise model applied to a clean depth image (pure: numpy only).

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

Randomness comes only from the generator passed in, so a frame is reproducible from its seed alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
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


def _edges(depth_m: Float32Array, jump_m: float) -> tuple[NDArray[np.bool_], Float32Array, Float32Array]:
    """Pixels whose 4-neighbourhood (with itself) spans more than ``jump_m``; also that neighbourhood's min and max."""
    lo = depth_m.copy()
    hi = depth_m.copy()
    for dst, src in (((slice(1, None), slice(None)), (slice(None, -1), slice(None))),
                     ((slice(None, -1), slice(None)), (slice(1, None), slice(None))),
                     ((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                     ((slice(None), slice(None, -1)), (slice(None), slice(1, None)))):
        np.minimum(lo[dst], depth_m[src], out=lo[dst])
        np.maximum(hi[dst], depth_m[src], out=hi[dst])
    return (hi - lo) > jump_m, lo, hi


def _standard_normal(rng: np.random.Generator, shape: tuple[int, ...]) -> Float32Array:
    """Standard normal float32 samples by the Box–Muller transform (≈ 3× faster than the ziggurat for float32)."""
    n = int(np.prod(shape))
    half = (n + 1) // 2
    radius = np.sqrt(np.float32(-2.0) * np.log1p(-rng.random(half, dtype=np.float32)))
    angle = np.float32(2.0 * np.pi) * rng.random(half, dtype=np.float32)
    out = np.empty(2 * half, dtype=np.float32)
    np.multiply(radius, np.cos(angle), out=out[:half])
    np.multiply(radius, np.sin(angle), out=out[half:])
    return out[:n].reshape(shape)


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
    z = np.where(np.isfinite(depth_m), depth_m, np.float32(0.0)).astype(np.float32)
    flying = dropped = speckled = 0
    if scale > 0:
        edge, lo, hi = _edges(z, m.edge_jump_m)
        edge &= z > 0
        noise = _standard_normal(rng, z.shape)
        z += (np.float32(m.sigma_base_m * scale) + np.float32(m.sigma_per_m * scale) * z) * noise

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
    z[(z < m.min_range_m) | (z > m.max_range_m)] = 0.0
    return z, NoiseStats(flying, dropped, speckled)
