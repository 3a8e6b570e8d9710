"""The exact backend's fast kernels against brute force: SOR's k-NN mean distances and the radix-sorted VoxelGrid."""

from __future__ import annotations

import numpy as np
import pytest

from follow.perception import knn
from follow.perception.outliers import sor_mean_distances, statistical_outlier_mask
from follow.perception.voxel import FilterLimits, _limits_mask, _voxel_grid_numpy, voxel_grid, voxel_indices


def clouds(seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(80, 2500))
    blob = rng.normal(size=(n, 3)) * 0.05
    blob[: n // 15] = rng.uniform(-1, 1, (n // 15, 3))  # sparse outliers far from the blob
    return [rng.random((n, 3)).astype(np.float32),
            np.c_[rng.random((n, 2)), 0.01 * rng.random(n)].astype(np.float32),  # a thin slab
            (np.round(rng.random((n, 3)) * 12) / 12).astype(np.float32),  # duplicates and ties
            blob.astype(np.float32)]


@pytest.mark.parametrize("seed", range(6))
def test_mean_knn_equals_brute_force_at_any_cell_size(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    for pts in clouds(seed):
        k = int(rng.integers(1, 40))
        ref = knn.mean_knn_dists_brute(pts, k)
        extent = float((pts.max(axis=0) - pts.min(axis=0)).max())
        for cell in (extent * 0.01, extent * 0.07, extent * 0.4, extent * 3.0):
            np.testing.assert_array_equal(knn.mean_knn_dists(pts, k, cell), ref)
        got, valid = sor_mean_distances(pts, k)
        assert valid.all()
        np.testing.assert_array_equal(got, ref)


def test_sparse_points_far_beyond_the_cell_are_exact() -> None:
    # a dense patch and a sparse line: the line's k-th neighbours lie many cells away
    rng = np.random.default_rng(5)
    patch = rng.random((3000, 3)) * [0.3, 0.3, 0.01]
    line = np.c_[np.linspace(0.5, 2.0, 40), np.zeros(40), np.zeros(40)]
    pts = np.vstack([patch, line]).astype(np.float32)
    np.testing.assert_array_equal(knn.mean_knn_dists(pts, 25, 0.02), knn.mean_knn_dists_brute(pts, 25))


def test_brute_force_with_fewer_points_than_k() -> None:
    pts = np.array([[0, 0, 0], [3, 4, 0], [0, 0, 1]], np.float32)
    got, _ = sor_mean_distances(pts, 5)
    # point 0: neighbours at 1 and 5; the sum over those that exist, divided by k = 5
    assert got[0] == pytest.approx((1 + 5) / 5)
    assert statistical_outlier_mask(pts, 5, 1.0).dtype == bool


@pytest.mark.parametrize("seed", range(8))
def test_voxel_grid_radix_path_equals_the_sort_path(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pts = (rng.normal(size=(int(rng.integers(1, 30000)), 3)) * rng.uniform(0.05, 3, 3)).astype(np.float32)
    pts[rng.random(len(pts)) < 0.05] = np.nan
    leaf = float(rng.choice([0.005, 0.01, 0.05, 0.4]))
    limits = FilterLimits(axis=seed % 3, lo_m=-0.4, hi_m=0.6, negative=bool(seed % 2)) if seed % 3 else None
    mask = _limits_mask(pts, limits)
    idx, fits = voxel_indices(pts, leaf, mask)
    if not fits:  # PCL's int32 index would overflow: the input comes back unchanged
        np.testing.assert_array_equal(voxel_grid(pts, leaf, limits=limits), pts)
        return
    np.testing.assert_array_equal(voxel_grid(pts, leaf, limits=limits), _voxel_grid_numpy(pts, mask, idx, 1))
    # PCL's minimum points per voxel drops the sparse voxels only
    dense = voxel_grid(pts, leaf, limits=limits, min_points_per_voxel=3)
    assert len(dense) <= len(voxel_grid(pts, leaf, limits=limits))


def test_non_finite_points_get_zero_and_do_not_change_the_others() -> None:
    rng = np.random.default_rng(11)
    pts = np.c_[rng.random((900, 2)), 0.02 * rng.random(900)].astype(np.float32)
    holed = pts.copy()
    holed[::7, 1] = np.nan
    holed[3::11, 2] = np.inf
    got, valid = sor_mean_distances(holed, 12)
    finite = np.isfinite(holed).all(axis=1)
    np.testing.assert_array_equal(valid, finite)
    assert (got[~finite] == 0).all()
    np.testing.assert_array_equal(got[finite], knn.mean_knn_dists_brute(np.ascontiguousarray(pts[finite]), 12))
