"""The exact backend against PCL's own published expectations and data (../shared/data/pcl), and against open3d."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from follow.formats.pcd import read_pcd
from follow.frames import CameraInfo, DepthFrame, depth_to_points
from follow.perception.outliers import radius_outlier_mask, statistical_outlier_mask
from follow.perception.voxel import FilterLimits, voxel_grid

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "pcl"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"PCL test data not found at {DATA} (../shared/data)")


@pytest.fixture(scope="module")
def bunny() -> np.ndarray:
    return read_pcd(DATA / "bun0.pcd").xyz()


@needs_data
def test_bunny_is_read_whole(bunny: np.ndarray) -> None:
    assert bunny.shape == (397, 3) and np.isfinite(bunny).all()
    np.testing.assert_allclose(bunny[0], [0.0054216, 0.11349, 0.040749], atol=1e-7)


@needs_data
def test_voxel_grid_matches_pcl_test_filters(bunny: np.ndarray) -> None:
    assert len(voxel_grid(bunny, 0.02)) == 103
    limited = voxel_grid(bunny, 0.02, limits=FilterLimits(axis=2, lo_m=0.05, hi_m=0.1))
    assert len(limited) == 14
    np.testing.assert_allclose(limited[0], [-0.026125, 0.039788, 0.052827], atol=1e-6)
    np.testing.assert_allclose(limited[-1], [-0.073202, 0.1296, 0.051333], atol=1e-6)
    assert len(voxel_grid(bunny, 0.02, limits=FilterLimits(axis=2, lo_m=0.05, hi_m=0.1, negative=True))) == 100


@needs_data
def test_radius_outlier_removal_matches_pcl(bunny: np.ndarray) -> None:
    keep = radius_outlier_mask(bunny, 0.02, 14)
    assert keep.sum() == 307 and (~keep).sum() == 90


@needs_data
def test_statistical_outlier_removal_matches_pcl(bunny: np.ndarray) -> None:
    assert statistical_outlier_mask(bunny, 50, 1.0).sum() == 352


@needs_data
@pytest.mark.parametrize("stamp", ["20121214T142255.814212", "20121214T142256.068683", "20121214T142256.332395"])
def test_grabber_depth_tiff_to_cloud_equals_pcls_pcd(stamp: str) -> None:
    tifffile = pytest.importorskip("tifffile")
    depth = tifffile.imread(DATA / f"frame_{stamp}_depth.tiff")
    info = CameraInfo(640, 480, 525.0, 525.0, 320.0, 240.0)  # the frame's .xml
    cloud = depth_to_points(DepthFrame(0.0, depth, 0.001, info).depth_m(), info)
    ref = read_pcd(DATA / f"frame_{stamp}.pcd").xyz()
    assert ref.shape == cloud.shape == (480, 640, 3)
    np.testing.assert_array_equal(np.isnan(cloud[..., 2]), np.isnan(ref[..., 2]))
    assert float(np.nanmax(np.abs(cloud - ref))) < 1e-6


@needs_data
def test_filters_run_on_a_large_real_organized_cloud_with_nans() -> None:
    cloud = read_pcd(DATA / "milk_cartoon_all_small_clorox.pcd").xyz()
    flat = cloud.reshape(-1, 3)
    finite = np.isfinite(flat).all(axis=1)
    vg = voxel_grid(cloud, 0.01)  # organized input, NaNs skipped
    np.testing.assert_array_equal(vg, voxel_grid(flat[finite], 0.01))
    assert 0 < len(vg) < finite.sum()
    keep = radius_outlier_mask(cloud, 0.02, 5)
    assert not keep[~finite].any()
    # PCL 1.13's SOR keeps non-finite points (their mean distance is set to 0)
    sor = statistical_outlier_mask(cloud, 25, 1.0)
    assert sor[~finite].all()
    np.testing.assert_array_equal(sor[finite], statistical_outlier_mask(flat[finite], 25, 1.0))
