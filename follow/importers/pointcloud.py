"""sensor_msgs/PointCloud2 (and organized PCD clouds) → depth images (pure: numpy only).

An *organized* cloud (height > 1) is already an image of points: its depth is the z of each pixel, and its
intrinsics are recovered by a least-squares fit of ``u = fx·x/z + cx``, ``v = fy·y/z + cy`` over the valid points
(exact for a cloud back-projected from a depth image, as iai_kinect2's ``/kinect2/sd/points`` and PCL's grabber are).
An unorganized cloud is projected through given intrinsics, keeping the nearest point per pixel.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from follow.frames import CameraInfo, Float32Array

# sensor_msgs/PointField datatypes
_POINT_FIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
MAX_FIT_RESIDUAL_PX = 0.05


class CloudError(ValueError):
    """The cloud cannot be turned into a depth image (missing fields, inconsistent sizes, not a pinhole grid)."""


@dataclass(frozen=True)
class FittedIntrinsics:
    """Pinhole parameters recovered from an organized cloud, with the fit's RMS residual (pixels)."""

    fx: float
    fy: float
    cx: float
    cy: float
    residual_px: float


def cloud_xyz(msg: Any) -> Float32Array:
    """The x, y, z fields of a PointCloud2 message as float32 metres: ``(H, W, 3)``; NaN kept."""
    fields = {str(f.name): f for f in msg.fields}
    missing = [n for n in ("x", "y", "z") if n not in fields]
    if missing:
        raise CloudError(f"PointCloud2 has no {', '.join(missing)} field (fields: {', '.join(fields) or 'none'})")
    height, width = int(msg.height), int(msg.width)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    raw = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if height <= 0 or width <= 0 or point_step <= 0 or row_step < width * point_step or raw.size < row_step * height:
        raise CloudError(f"PointCloud2 data of {raw.size} bytes does not hold {width}×{height} points "
                         f"(point_step {point_step}, row_step {row_step})")
    order = ">" if msg.is_bigendian else "<"
    formats = []
    for name in ("x", "y", "z"):
        code = _POINT_FIELD_DTYPES.get(int(fields[name].datatype))
        if code is None or int(fields[name].offset) + np.dtype(code).itemsize > point_step:
            raise CloudError(f"PointCloud2 field {name} has datatype {fields[name].datatype} at offset "
                             f"{fields[name].offset}, which does not fit its {point_step}-byte points")
        formats.append(order + code)
    dtype = np.dtype({"names": ["x", "y", "z"], "formats": formats,
                      "offsets": [int(fields[n].offset) for n in ("x", "y", "z")], "itemsize": point_step})
    rows = raw[: row_step * height].reshape(height, row_step)[:, : width * point_step]
    points = np.ascontiguousarray(rows).view(dtype).reshape(height, width)
    return np.stack([points[n].astype(np.float32) for n in ("x", "y", "z")], axis=-1)


def _valid(xyz: Float32Array) -> NDArray[np.bool_]:
    z = xyz[..., 2]
    return np.isfinite(xyz).all(axis=-1) & (z > 0)


def fit_intrinsics(xyz: Float32Array) -> FittedIntrinsics:
    """Least-squares pinhole parameters of an organized ``(H, W, 3)`` cloud (pixels; ROS centre convention)."""
    if xyz.ndim != 3 or xyz.shape[0] < 2:
        raise CloudError("the cloud is not organized (height 1): give intrinsics to project it")
    ok = _valid(xyz)
    if ok.sum() < 10:
        raise CloudError(f"the cloud has only {int(ok.sum())} valid points: too few to recover its intrinsics")
    v, u = np.nonzero(ok)
    p = xyz[ok].astype(np.float64)
    residuals = []
    params = []
    for pix, slope in ((u, p[:, 0] / p[:, 2]), (v, p[:, 1] / p[:, 2])):
        a = np.stack([slope, np.ones_like(slope)], axis=1)
        sol, *_ = np.linalg.lstsq(a, pix.astype(np.float64), rcond=None)
        params.append(sol)
        residuals.append(pix - a @ sol)
    rms = float(np.sqrt(np.mean(np.concatenate(residuals) ** 2)))
    return FittedIntrinsics(fx=float(params[0][0]), fy=float(params[1][0]), cx=float(params[0][1]),
                            cy=float(params[1][1]), residual_px=rms)


def organized_depth_m(xyz: Float32Array) -> Float32Array:
    """Depth (z, metres, float32) of an organized cloud; NaN where a point is invalid."""
    depth = xyz[..., 2].astype(np.float32, copy=True)
    depth[~_valid(xyz)] = np.nan
    return depth


def project_depth_m(xyz: Float32Array, info: CameraInfo) -> Float32Array:
    """Project a cloud (any shape ``(..., 3)``, camera optical frame, m) into a depth image: nearest z per pixel."""
    p = xyz.reshape(-1, 3)
    p = p[_valid(p)].astype(np.float64)
    depth = np.full((info.height, info.width), np.inf)
    if p.size:
        u = np.rint(p[:, 0] / p[:, 2] * info.fx + info.cx).astype(np.int64)
        v = np.rint(p[:, 1] / p[:, 2] * info.fy + info.cy).astype(np.int64)
        inside = (u >= 0) & (u < info.width) & (v >= 0) & (v < info.height)
        np.minimum.at(depth, (v[inside], u[inside]), p[inside, 2])
    depth[~np.isfinite(depth)] = np.nan
    return depth.astype(np.float32)


def cloud_to_depth(xyz: Float32Array, info: CameraInfo | None, frame_id: str) -> tuple[Float32Array, CameraInfo]:
    """Depth image (metres, NaN invalid) and its intrinsics from a cloud.

    With ``info`` the cloud is projected through it; without, it must be organized and a pinhole grid (fit residual
    below ``MAX_FIT_RESIDUAL_PX``), and its own depth and fitted intrinsics are returned.
    """
    if info is not None:
        if xyz.ndim == 3 and xyz.shape[:2] == (info.height, info.width):
            return organized_depth_m(xyz), info
        return project_depth_m(xyz, info), info
    return organized_depth_m(xyz), pinhole_camera_info(xyz, frame_id)


def pinhole_camera_info(xyz: Float32Array, frame_id: str) -> CameraInfo:
    """The intrinsics of an organized cloud made by a pinhole depth camera (:func:`fit_intrinsics`); a CloudError
    when it is not organized or not such an image of its grid (fit residual above ``MAX_FIT_RESIDUAL_PX``)."""
    fit = fit_intrinsics(xyz)
    if fit.residual_px > MAX_FIT_RESIDUAL_PX or not (fit.fx > 0 and fit.fy > 0):
        raise CloudError(f"the organized cloud is not a pinhole image of its grid (fit residual {fit.residual_px:.2f} "
                         "px): give the camera's intrinsics to project it")
    h, w = xyz.shape[:2]
    return CameraInfo(width=w, height=h, fx=fit.fx, fy=fit.fy, cx=fit.cx, cy=fit.cy, frame_id=frame_id)


def as_millimetres_if_exact(depth_m: Float32Array) -> NDArray[np.uint16] | None:
    """The depth as uint16 millimetres (0 invalid) when every valid value is a whole millimetre ≤ 65.535 m."""
    ok = np.isfinite(depth_m) & (depth_m > 0)
    mm = depth_m[ok].astype(np.float64) * 1000.0
    if mm.size and (mm.max() > 65535 or np.max(np.abs(mm - np.rint(mm))) > 0.01):
        return None
    out = np.zeros(depth_m.shape, np.uint16)
    out[ok] = np.rint(mm).astype(np.uint16)
    return out
