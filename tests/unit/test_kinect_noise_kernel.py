"""The Kinect noise model's numba kernels give exactly the bits of the plain whole-array numpy form they replaced
(kept here as the reference): edges and their neighbourhood min/max, the Box–Muller normals, the axial noise, the
range limits — on the synthetic scenes, odd image sizes, non-finite input and depths right at the thresholds."""

from __future__ import annotations

import numpy as np
import pytest

from follow.cameras import kinect_noise as kn
from follow.cameras.scenarios import SCENARIOS, get_scenario
from follow.cameras.scene import rays, render_depth_m
from follow.frames import CameraInfo


def _reference_edges(depth_m: np.ndarray, jump_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lo = depth_m.copy()
    hi = depth_m.copy()
    for dst, src in (((slice(1, None), slice(None)), (slice(None, -1), slice(None))),
                     ((slice(None, -1), slice(None)), (slice(1, None), slice(None))),
                     ((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                     ((slice(None), slice(None, -1)), (slice(None), slice(1, None)))):
        np.minimum(lo[dst], depth_m[src], out=lo[dst])
        np.maximum(hi[dst], depth_m[src], out=hi[dst])
    return ((hi - lo) > jump_m) & (depth_m > 0), lo, hi


def _reference_normal(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    n = int(np.prod(shape))
    half = (n + 1) // 2
    radius = np.sqrt(np.float32(-2.0) * np.log1p(-rng.random(half, dtype=np.float32)))
    angle = np.float32(2.0 * np.pi) * rng.random(half, dtype=np.float32)
    out = np.empty(2 * half, dtype=np.float32)
    np.multiply(radius, np.cos(angle), out=out[:half])
    np.multiply(radius, np.sin(angle), out=out[half:])
    return out[:n].reshape(shape)


def _reference_first_steps(depth_m: np.ndarray, rng: np.random.Generator, scale: float,
                           m: kn.KinectNoise) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    z = np.where(np.isfinite(depth_m), depth_m, np.float32(0.0)).astype(np.float32)
    edge, lo, hi = _reference_edges(z, m.edge_jump_m)
    noise = _reference_normal(rng, z.shape)
    z += (np.float32(m.sigma_base_m * scale) + np.float32(m.sigma_per_m * scale) * z) * noise
    return z, edge, lo, hi


def _kernel_first_steps(depth_m: np.ndarray, rng: np.random.Generator, scale: float,
                        m: kn.KinectNoise) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    z = kn._finite_or_zero(np.ascontiguousarray(depth_m, dtype=np.float32))
    edge, lo, hi = kn._edges(z, np.float32(m.edge_jump_m))
    kn._add_gaussian_noise(z, rng, m.sigma_base_m * scale, m.sigma_per_m * scale)
    return z, edge, lo, hi


def _assert_same(ref: np.ndarray, got: np.ndarray) -> None:
    """The kernel's output is the reference's: masks and min/max bit for bit; noisy depths bit for bit except where
    numpy's float32 log1p / cos / sin themselves differ from the C library's that the kernel calls.

    numpy picks its float32 transcendental functions by CPU at import: on AVX-512 machines its SIMD versions answer
    some inputs one ulp off libm's (elsewhere they agree to the bit), which the noise's scale carries into a few ulp
    of depth on up to a few hundred of 217,088 pixels. A bit-for-bit comparison would test the CPU, not the kernel;
    a few ulp on under 1 % of the pixels still fails any change of the formula, which moves nearly every pixel."""
    assert ref.dtype == got.dtype and ref.shape == got.shape
    if ref.dtype != np.float32:
        assert np.array_equal(ref, got)
        return
    a, b = ref.view(np.int32).astype(np.int64), got.view(np.int32).astype(np.int64)
    same = a == b
    if same.all():
        return
    assert np.array_equal(np.isfinite(ref), np.isfinite(got))
    assert int(np.max(np.abs(a - b))) <= 4, f"{int(np.max(np.abs(a - b)))} ulp apart"
    assert np.count_nonzero(~same) <= max(1, ref.size // 100), f"{np.count_nonzero(~same)} of {ref.size} differ"


def _scene(name: str, t_s: float) -> np.ndarray:
    return render_depth_m(get_scenario(name).tip_m(t_s)[0], CameraInfo.kinect2_sd())


def _threshold_image(shape: tuple[int, int], seed: int) -> np.ndarray:
    """Depths whose neighbour differences sit exactly at, just below and just above the 5 cm edge threshold,
    with zeros, infinities and NaNs."""
    rng = np.random.default_rng(seed)
    base = np.float32(1.0) + rng.integers(0, 4, shape).astype(np.float32) * np.float32(0.05)
    base += rng.choice(np.array([0.0, 1e-7, -1e-7], dtype=np.float32), shape)
    flat = base.reshape(-1)
    flat[rng.integers(0, flat.size, flat.size // 20)] = 0.0
    flat[rng.integers(0, flat.size, flat.size // 50)] = np.inf
    flat[rng.integers(0, flat.size, flat.size // 50)] = np.nan
    return base


CASES = [(name, t) for name in SCENARIOS for t in (0.0, 1.3)] + [("threshold", 0.0)]


@pytest.mark.parametrize(("name", "t_s"), CASES)
@pytest.mark.parametrize("scale", [0.5, 1.0, 3.0])
def test_kernels_give_the_numpy_forms_bits(name: str, t_s: float, scale: float) -> None:
    m = kn.KinectNoise()
    depth = _threshold_image((424, 512), 3) if name == "threshold" else _scene(name, t_s)
    ref = _reference_first_steps(depth, np.random.default_rng(11), scale, m)
    got = _kernel_first_steps(depth, np.random.default_rng(11), scale, m)
    for a, b in zip(ref, got, strict=True):
        _assert_same(a, b)


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (5, 1), (3, 3), (17, 31)])
def test_odd_sizes_and_an_odd_pixel_count(shape: tuple[int, int]) -> None:
    m = kn.KinectNoise()
    depth = _threshold_image(shape, 5)
    ref = _reference_first_steps(depth, np.random.default_rng(2), 1.0, m)
    got = _kernel_first_steps(depth, np.random.default_rng(2), 1.0, m)
    for a, b in zip(ref, got, strict=True):
        _assert_same(a, b)


def test_range_limits_compare_in_float32_like_numpy() -> None:
    m = kn.KinectNoise()
    z = np.array([0.49999997, 0.5, 0.50000006, 4.4999995, 4.5, 4.5000005, 0.0, 2.0], dtype=np.float32)
    ref = z.copy()
    ref[(ref < m.min_range_m) | (ref > m.max_range_m)] = 0.0
    kn._zero_outside(z, np.float32(m.min_range_m), np.float32(m.max_range_m))
    assert np.array_equal(z, ref)


def test_the_whole_model_is_unchanged_on_a_rendered_frame() -> None:
    """apply_kinect_noise end to end against the reference first steps plus the untouched later ones."""
    info = CameraInfo.kinect2_sd()
    tip = get_scenario("thesis-xyz").tip_m(2.0)[0]
    clean = render_depth_m(tip, info)
    sx, sy = rays(info)
    a, stats = kn.apply_kinect_noise(clean, sx, sy, tip, np.random.default_rng(9))
    z, edge, _, _ = _reference_first_steps(clean, np.random.default_rng(9), 1.0, kn.KinectNoise())
    assert stats.flying_px > 0 and stats.dropout_px > 0 and a.dtype == np.float32
    # pixels no later step touched keep the reference's noisy value exactly
    untouched = (a != 0) & ~edge
    assert untouched.sum() > 0.8 * a.size
    assert (a[untouched] == z[untouched]).mean() > 0.999
