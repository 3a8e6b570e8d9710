"""The exact backend's one-pass depth → cropped cloud: the same points, order and raw nearest as the two-step path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from follow.cameras.synthetic import render_frame
from follow.frames import CameraInfo, DepthFrame, depth_to_points, pixel_rays
from follow.perception import make_pipeline
from follow.perception.cloud import crop_depth, depth_points, finite_mask, raw_nearest
from follow.perception.organized import Rays
from follow.perception.pipeline import run_cloud_chain, surface_density
from follow.profile import CameraConfig, load_profile

INFO = CameraInfo(64, 48, 55.0, 57.0, 31.7, 23.2)


def damaged_depth(dtype: type, seed: int) -> tuple[np.ndarray, float]:
    """Depth with holes, negative / non-finite values (float) and a spread of ranges 0.2–3 m."""
    rng = np.random.default_rng(seed)
    z_m = rng.uniform(0.2, 3.0, (INFO.height, INFO.width))
    if dtype is np.uint16:
        d = np.round(z_m * 1000).astype(np.uint16)
        d[rng.random(d.shape) < 0.2] = 0
        return d, 0.001
    d32 = z_m.astype(np.float32)
    for bad in (0.0, -1.0, np.nan, np.inf, -np.inf):
        d32[rng.random(d32.shape) < 0.05] = bad
    return d32, 1.0


def two_step(depth: np.ndarray, unit_m: float, lo: float, hi: float) -> tuple[np.ndarray, int, np.ndarray | None]:
    """The reference: the organized cloud, its finite points, their raw nearest, then the crop."""
    frame = DepthFrame(0.0, depth, unit_m, INFO)
    flat = depth_to_points(frame.depth_m(), INFO).reshape(-1, 3)
    valid = flat[finite_mask(flat)]
    return crop_depth(valid, lo, hi), len(valid), raw_nearest(valid)


@pytest.mark.parametrize("dtype", [np.uint16, np.float32])
@pytest.mark.parametrize("crop", [(0.5, 1.85), (-math.inf, math.inf), (2.9, 0.4)])
def test_one_pass_equals_the_two_step_path_bit_for_bit(dtype: type, crop: tuple[float, float]) -> None:
    rays = Rays.of(INFO)
    for seed in range(5):
        depth, unit = damaged_depth(dtype, seed)
        pts, n_valid, raw = depth_points(depth, unit, rays.rx, rays.ry, *crop)
        ref_pts, ref_valid, ref_raw = two_step(depth, unit, *crop)
        assert n_valid == ref_valid > 0
        assert pts.dtype == np.float32 and pts.shape == ref_pts.shape
        assert np.array_equal(pts, ref_pts)  # same values, same order
        assert raw is not None and ref_raw is not None and np.array_equal(raw, ref_raw)
    assert crop[0] <= crop[1] or len(pts) == 0


def test_rays_are_the_organized_clouds_rays() -> None:
    rays, (rx, ry) = Rays.of(INFO), pixel_rays(INFO)
    assert np.array_equal(rays.rx, rx[0]) and np.array_equal(rays.ry, ry[:, 0])


def test_no_valid_pixel_gives_no_points_and_no_raw_nearest() -> None:
    rays = Rays.of(INFO)
    pts, n_valid, raw = depth_points(np.zeros((INFO.height, INFO.width), np.uint16), 0.001, rays.rx, rays.ry)
    assert pts.shape == (0, 3) and n_valid == 0 and raw is None


def test_other_depth_dtypes_are_read_as_float32() -> None:
    rays = Rays.of(INFO)
    depth, unit = damaged_depth(np.float32, 7)
    ref = depth_points(depth, unit, rays.rx, rays.ry, 0.5, 2.0)
    got = depth_points(depth.astype(np.float64), unit, rays.rx, rays.ry, 0.5, 2.0)
    assert np.array_equal(got[0], ref[0]) and got[1] == ref[1]


@pytest.mark.parametrize("profile", ["vg_sor", "vg_ror_sor"])
def test_pipeline_detection_equals_the_cloud_chain_on_the_organized_cloud(profile: str) -> None:
    """The exact backend on a frame gives what ``run_cloud_chain`` gives on that frame's organized cloud."""
    cfg = load_profile(profile, []).perception
    for t_s in (0.0, 1.3, 4.1):
        frame = render_frame(CameraConfig(seed=5), t_s)
        det = make_pipeline(cfg, frame.info, keep_cloud=True).process(frame)
        density = surface_density(frame.info.fx, frame.info.fy, cfg.voxel.leaf_m)
        ref = run_cloud_chain(depth_to_points(frame.depth_m(), frame.info), cfg, density)
        assert det.stage_points == ref.stage_points
        assert det.point_m is not None and ref.point_m is not None and np.array_equal(det.point_m, ref.point_m)
        assert det.raw_nearest_m is not None and np.array_equal(det.raw_nearest_m, ref.raw_nearest_m)
        assert det.cloud_m is not None and ref.cloud_m is not None and np.array_equal(det.cloud_m, ref.cloud_m)


def test_take_rows_equals_numpy_boolean_indexing() -> None:
    from follow.perception.cloud import take_rows

    rng = np.random.default_rng(4)
    pts = rng.normal(size=(1000, 3)).astype(np.float32)
    pts[::7] = np.nan
    for mask in (rng.random(1000) < 0.3, np.zeros(1000, bool), np.ones(1000, bool)):
        got = take_rows(pts, mask)
        assert got.dtype == np.float32 and got.shape == (int(mask.sum()), 3)
        np.testing.assert_array_equal(got, pts[mask])
        assert not np.shares_memory(got, pts)
    np.testing.assert_array_equal(take_rows(pts[:0], np.zeros(0, bool)), np.zeros((0, 3), np.float32))
    doubles = pts.astype(np.float64)  # other dtypes take numpy's path, with the same result
    np.testing.assert_array_equal(take_rows(doubles, pts[:, 0] > 0), doubles[pts[:, 0] > 0])
