"""PointCloud2 → depth: field parsing, intrinsics recovered from an organized cloud, projection, mm exactness."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from follow.frames import CameraInfo, depth_to_points
from follow.importers.pointcloud import (
    CloudError,
    as_millimetres_if_exact,
    cloud_to_depth,
    cloud_xyz,
    fit_intrinsics,
    project_depth_m,
)

INFO = CameraInfo(width=64, height=48, fx=60.5, fy=61.25, cx=31.7, cy=23.2)


def _depth_mm(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.integers(600, 4000, size=(INFO.height, INFO.width)).astype(np.uint16)
    d[5:9, 10:20] = 0  # invalid pixels
    return d


def _cloud_msg(xyz: np.ndarray, *, pad: int = 4, row_pad: int = 0, bigendian: bool = False) -> SimpleNamespace:
    """A PointCloud2-shaped object: x y z float32 + `pad` bytes (an rgb field), rows padded by `row_pad` bytes."""
    h, w, _ = xyz.shape
    step = 12 + pad
    order = ">" if bigendian else "<"
    rec = np.zeros((h, w), dtype=np.dtype({"names": ["x", "y", "z"], "formats": [order + "f4"] * 3,
                                              "offsets": [0, 4, 8], "itemsize": step}))
    for i, n in enumerate("xyz"):
        rec[n] = xyz[..., i]
    rows = np.zeros((h, w * step + row_pad), np.uint8)
    rows[:, : w * step] = rec.view(np.uint8).reshape(h, w * step)
    fields = [SimpleNamespace(name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate("xyz")]
    fields.append(SimpleNamespace(name="rgb", offset=12, datatype=7, count=1))
    return SimpleNamespace(height=h, width=w, fields=fields, is_bigendian=bigendian, point_step=step,
                           row_step=w * step + row_pad, data=rows.reshape(-1), is_dense=False)


def _organized(depth_mm: np.ndarray) -> np.ndarray:
    z = depth_mm.astype(np.float32) * np.float32(0.001)
    z[depth_mm == 0] = np.nan
    return depth_to_points(z, INFO)


@pytest.mark.parametrize(("row_pad", "bigendian"), [(0, False), (8, False), (0, True)])
def test_cloud_fields_are_read_with_offsets_row_padding_and_byte_order(row_pad: int, bigendian: bool) -> None:
    xyz = _organized(_depth_mm())
    got = cloud_xyz(_cloud_msg(xyz, row_pad=row_pad, bigendian=bigendian))
    np.testing.assert_array_equal(np.isnan(got), np.isnan(xyz))
    np.testing.assert_array_equal(got[np.isfinite(got)], xyz[np.isfinite(xyz)])


def test_missing_field_and_short_data_are_clear_errors() -> None:
    msg = _cloud_msg(_organized(_depth_mm()))
    msg.fields = msg.fields[1:]
    with pytest.raises(CloudError, match="no x field"):
        cloud_xyz(msg)
    msg = _cloud_msg(_organized(_depth_mm()))
    msg.data = msg.data[:100]
    with pytest.raises(CloudError, match="does not hold"):
        cloud_xyz(msg)


def test_intrinsics_are_recovered_from_an_organized_cloud() -> None:
    fit = fit_intrinsics(_organized(_depth_mm()))
    assert (fit.fx, fit.fy, fit.cx, fit.cy) == pytest.approx((INFO.fx, INFO.fy, INFO.cx, INFO.cy), abs=1e-3)
    assert fit.residual_px < 1e-3


def test_organized_cloud_round_trips_to_the_same_millimetres() -> None:
    depth = _depth_mm(1)
    depth_m, info = cloud_to_depth(_organized(depth), None, "cam")
    assert (info.width, info.height) == (INFO.width, INFO.height)
    mm = as_millimetres_if_exact(depth_m)
    assert mm is not None
    np.testing.assert_array_equal(mm, depth)


def test_a_cloud_that_is_not_a_pinhole_grid_needs_intrinsics() -> None:
    xyz = _organized(_depth_mm())
    rng = np.random.default_rng(2)
    xyz[..., 0] += rng.normal(0, 0.05, xyz.shape[:2]).astype(np.float32)
    with pytest.raises(CloudError, match="not a pinhole"):
        cloud_to_depth(xyz, None, "cam")


def test_projection_keeps_the_nearest_point_per_pixel() -> None:
    far = np.array([[0.0, 0.0, 2.0]], np.float32)
    near = np.array([[0.0, 0.0, 1.0]], np.float32)
    pts = np.concatenate([far, near, far, [[np.nan, 0, 1]], [[0, 0, -1]]]).astype(np.float32)
    depth = project_depth_m(pts, INFO)
    u, v = round(INFO.cx), round(INFO.cy)
    assert depth[v, u] == pytest.approx(1.0)
    assert np.isfinite(depth).sum() == 1


def test_unorganized_cloud_projects_back_onto_its_image() -> None:
    depth = _depth_mm(3)
    xyz = _organized(depth).reshape(-1, 3)
    depth_m, _ = cloud_to_depth(xyz, INFO, "cam")
    mm = as_millimetres_if_exact(depth_m)
    assert mm is not None
    np.testing.assert_array_equal(mm, depth)


def test_millimetres_only_when_exact() -> None:
    assert as_millimetres_if_exact(np.array([[1.0005, 0.5]], np.float32)) is None
    mm = as_millimetres_if_exact(np.array([[1.25, np.nan, 0.0]], np.float32))
    assert mm is not None and mm.tolist() == [[1250, 0, 0]]
