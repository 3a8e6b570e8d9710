"""The Kinect-like noise: its statistics, where it lands, and that a plain nearest point is fooled by it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from follow.cameras.kinect_noise import KinectNoise, apply_kinect_noise
from follow.cameras.scene import rays, render_depth_m
from follow.cameras.synthetic import render_frame
from follow.frames import CameraInfo, depth_to_points
from follow.profile import CameraConfig

INFO = CameraInfo.kinect2_sd()
NOISY = CameraConfig(scenario="still", seed=11)


def _clean_m(t_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    tip = render_frame(dataclasses.replace(NOISY, noise_scale=0.0), t_s).true_tip_m
    assert tip is not None
    return render_depth_m(tip, INFO), tip


def _edge_mask(clean_m: np.ndarray, jump_m: float = 0.05, grow: int = 1) -> np.ndarray:
    p = np.pad(clean_m, grow, mode="edge")
    lo, hi = clean_m.copy(), clean_m.copy()
    for dv in range(-grow, grow + 1):
        for du in range(-grow, grow + 1):
            view = p[grow + dv: grow + dv + clean_m.shape[0], grow + du: grow + du + clean_m.shape[1]]
            lo, hi = np.minimum(lo, view), np.maximum(hi, view)
    return np.asarray((hi - lo) > jump_m)


def test_plain_nearest_pixel_lands_on_speckles_nearer_than_the_tip() -> None:
    fooled = 0
    for k in range(20):
        frame = render_frame(NOISY, k / 30.0)
        assert frame.true_tip_m is not None
        pts = depth_to_points(frame.depth_m(), INFO)
        r = np.linalg.norm(pts, axis=-1)
        r = np.where(np.isnan(r), np.inf, r)
        nearest = pts.reshape(-1, 3)[np.argmin(r)]
        if np.linalg.norm(nearest - frame.true_tip_m) > 0.05:
            fooled += 1
            # ... and the speckle lies inside the thesis crop, nearer than the tip.
            assert 0.5 <= nearest[2] < frame.true_tip_m[2]
            assert np.linalg.norm(nearest) < np.linalg.norm(frame.true_tip_m)
    assert fooled >= 17


def test_speckles_are_isolated_or_small_clusters() -> None:
    frame = render_frame(NOISY, 0.4)
    assert frame.true_tip_m is not None
    z = frame.depth_m()
    near = np.nan_to_num(z, nan=np.inf) < frame.true_tip_m[2] - 0.02
    assert 1 <= near.sum() == frame.meta["speckle_px"]
    from scipy import ndimage

    labels, n = ndimage.label(near)
    sizes = np.bincount(labels.ravel())[1:]
    assert n >= 1 and sizes.max() <= 4


def test_gaussian_sigma_follows_the_kinect_v2_model() -> None:
    clean, _ = _clean_m()
    noisy = render_frame(NOISY, 0.0).depth_m()
    calm = ~_edge_mask(clean, grow=2) & np.isfinite(noisy)
    for lo_m, hi_m in [(1.395, 1.405), (1.595, 1.605), (2.6, 2.9)]:  # monitor, cabinet, wall
        sel = calm & (clean >= lo_m) & (clean < hi_m)
        assert sel.sum() > 2000
        resid_m = (noisy - clean)[sel]
        z_m = float(clean[sel].mean())
        expected_m = np.hypot(float(KinectNoise().sigma_m(z_m)), 0.001 / np.sqrt(12.0))  # plus mm quantisation
        # Outliers (speckles, stray flying pixels) removed at 5 σ; a Gaussian loses ~0.01 % of its spread there.
        robust_sigma_m = float(resid_m[np.abs(resid_m) < 5 * expected_m].std())
        assert robust_sigma_m == pytest.approx(expected_m, rel=0.05)


def test_flying_pixels_lie_between_foreground_and_background_at_edges() -> None:
    clean, _ = _clean_m()
    noisy = render_frame(NOISY, 0.0).depth_m()
    edges = _edge_mask(clean)
    sigma = KinectNoise().sigma_m(clean)
    off = np.isfinite(noisy) & (np.abs(noisy - clean) > 6 * sigma + 0.002)
    speckles = noisy < render_frame(NOISY, 0.0).true_tip_m[2] - 0.02  # type: ignore[index]
    flying = off & ~speckles
    assert flying.sum() > 200
    assert np.all(edges[flying]), "flying pixels only at depth discontinuities"
    # Their values lie within the depth range around them.
    p = np.pad(clean, 1, mode="edge")
    h, w = clean.shape
    views = [p[1 + dv: 1 + dv + h, 1 + du: 1 + du + w] for dv, du in ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1))]
    lo, hi = np.minimum.reduce(views), np.maximum.reduce(views)
    assert np.all((noisy[flying] >= lo[flying] - 0.05) & (noisy[flying] <= hi[flying] + 0.05))


def test_dropouts_random_and_denser_at_edges() -> None:
    clean, _ = _clean_m()
    depth = render_frame(NOISY, 0.0).depth
    invalid = depth == 0
    edges = _edge_mask(clean)
    assert 0.001 < invalid[~edges].mean() < 0.01
    assert invalid[edges].mean() > 10 * invalid[~edges].mean()


def test_noise_scale_zero_is_exactly_the_clean_render() -> None:
    clean, _ = _clean_m(1.0)
    frame = render_frame(dataclasses.replace(NOISY, noise_scale=0.0), 1.0)
    assert np.all(frame.depth > 0)
    np.testing.assert_array_equal(frame.depth, np.rint(clean * 1000.0).astype(np.uint16))


def test_noise_scale_scales_the_effects() -> None:
    weak = render_frame(dataclasses.replace(NOISY, noise_scale=0.3), 0.0).meta
    strong = render_frame(dataclasses.replace(NOISY, noise_scale=2.0), 0.0).meta
    assert strong["flying_px"] > 3 * weak["flying_px"]
    assert strong["dropout_px"] > 3 * weak["dropout_px"]


def test_noise_is_a_pure_function_of_the_generator() -> None:
    clean, tip = _clean_m()
    sx, sy = rays(INFO)
    a, sa = apply_kinect_noise(clean, sx, sy, tip, np.random.default_rng(5))
    b, sb = apply_kinect_noise(clean, sx, sy, tip, np.random.default_rng(5))
    c, _ = apply_kinect_noise(clean, sx, sy, tip, np.random.default_rng(6))
    assert a.tobytes() == b.tobytes() and sa == sb
    assert a.tobytes() != c.tobytes()
    # Out-of-range depths are invalid: a model with a short range drops the wall.
    short, _ = apply_kinect_noise(clean, sx, sy, tip, np.random.default_rng(5), model=KinectNoise(max_range_m=2.0))
    assert short.max() <= 2.0
    assert np.mean(short[clean > 2.1] == 0) > 0.99
