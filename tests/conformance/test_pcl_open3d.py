"""Cross-checks of the exact backend against open3d on synthetic Kinect-like clouds.

open3d's tensor VoxelGrid uses the same origin-aligned grid as PCL (its legacy call does not); open3d's SOR with
``nb_neighbors = k + 1`` equals PCL's meanK = k; its ROR ``nb_points`` equals PCL's min neighbours.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from follow.frames import CameraInfo, depth_to_points
from follow.perception.outliers import radius_outlier_mask, statistical_outlier_mask
from follow.perception.voxel import voxel_grid

o3d = pytest.importorskip("open3d")


def synthetic_cloud(seed: int) -> np.ndarray:
    """A tilted wall and a ball seen by a small depth camera, with depth noise and a few outliers (m)."""
    rng = np.random.default_rng(seed)
    info = CameraInfo(128, 106, 91.0, 91.0, 63.7, 51.3)
    v, u = np.mgrid[0 : info.height, 0 : info.width]
    z = 1.2 + 0.002 * (u - 64) + rng.normal(0, 0.003, u.shape)
    ball = (u - 50) ** 2 + (v - 40) ** 2 < 120
    z[ball] = 0.9 + rng.normal(0, 0.002, ball.sum())
    z[rng.random(u.shape) < 0.01] = rng.uniform(0.5, 1.1, (u.shape))[rng.random(u.shape) < 0.01][:1]
    z[rng.random(u.shape) < 0.05] = np.nan
    pts = depth_to_points(z.astype(np.float32), info).reshape(-1, 3)
    return pts[np.isfinite(pts).all(axis=1)]


def legacy(points: np.ndarray) -> Any:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("leaf_m", [0.01, 0.02])
def test_voxel_grid_equals_open3d_tensor_voxel(seed: int, leaf_m: float) -> None:
    pts = synthetic_cloud(seed)
    ours = voxel_grid(pts, leaf_m)
    theirs = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts)).voxel_down_sample(leaf_m).point.positions.numpy()
    assert len(ours) == len(theirs)
    # order-free comparison: a centroid lies inside its voxel, so sort both by the voxel's integer coordinates
    def by_voxel(a: np.ndarray) -> np.ndarray:
        return a[np.lexsort(np.floor(a / leaf_m).astype(np.int64).T)]

    np.testing.assert_allclose(by_voxel(ours), by_voxel(theirs), atol=2e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(("k", "std_mul"), [(25, 1.0), (10, 0.5), (50, 2.0)])
def test_sor_equals_open3d_with_k_plus_one(seed: int, k: int, std_mul: float) -> None:
    pts = voxel_grid(synthetic_cloud(seed), 0.01)
    _, ind = legacy(pts).remove_statistical_outlier(nb_neighbors=k + 1, std_ratio=std_mul)
    keep = statistical_outlier_mask(pts, k, std_mul)
    assert 0 < keep.sum() < len(pts)
    np.testing.assert_array_equal(np.flatnonzero(keep), np.sort(np.asarray(ind)))


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize(("radius_m", "min_neighbors"), [(0.02, 4), (0.03, 8), (0.05, 14)])
def test_ror_equals_open3d(seed: int, radius_m: float, min_neighbors: int) -> None:
    pts = synthetic_cloud(seed)
    _, ind = legacy(pts).remove_radius_outlier(nb_points=min_neighbors, radius=radius_m)
    keep = radius_outlier_mask(pts, radius_m, min_neighbors)
    assert 0 < keep.sum() < len(pts)
    np.testing.assert_array_equal(np.flatnonzero(keep), np.sort(np.asarray(ind)))
