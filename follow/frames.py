"""Depth frames, camera intrinsics and depth → organized point cloud.

Conventions: the camera frame is the optical frame (x right, y down, z forward), metres.
Depth images keep the sensor's raw integers (``uint16``) with their unit in metres per count, or ``float32``
metres with unit 1.0; invalid pixels are 0 (integers) or 0/NaN (floats).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
Float32Array = NDArray[np.float32]

KINECT2_SD_WIDTH = 512
KINECT2_SD_HEIGHT = 424


@dataclass(frozen=True)
class CameraInfo:
    """Pinhole intrinsics of a depth image (pixels), as in sensor_msgs/CameraInfo without distortion.

    Attributes:
        width, height: image size in pixels.
        fx, fy: focal lengths in pixels.
        cx, cy: principal point in pixels (ROS convention: pixel centres at integers).
        frame_id: the optical frame's name.
        distortion_model, distortion: as published by the driver (depth from iai_kinect2 is rectified).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    frame_id: str = "kinect2_ir_optical_frame"
    distortion_model: str = "plumb_bob"
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @classmethod
    def kinect2_sd(cls) -> CameraInfo:
        """Typical Kinect v2 depth ("sd") intrinsics: 512×424, fx ≈ fy ≈ 365.5 px."""
        return cls(KINECT2_SD_WIDTH, KINECT2_SD_HEIGHT, 365.456, 365.456, 254.878, 205.395)

    @property
    def K(self) -> FloatArray:  # noqa: N802 - the conventional name
        """The 3×3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass
class DepthFrame:
    """One depth image with its time stamp.

    Attributes:
        stamp_s: acquisition time in seconds (the recording's clock).
        depth: (H, W) raw depth, ``uint16`` counts or ``float32`` metres.
        depth_unit_m: metres per count (0.001 for millimetres; 1.0 for float metres).
        info: intrinsics.
        true_tip_m: ground-truth fingertip in the camera frame (m), known only to synthetic cameras.
        index: frame number in its stream.
    """

    stamp_s: float
    depth: NDArray[np.uint16] | Float32Array
    depth_unit_m: float
    info: CameraInfo
    true_tip_m: FloatArray | None = None
    index: int = 0
    meta: dict[str, float] = field(default_factory=dict)

    def depth_m(self) -> Float32Array:
        """Depth in metres as float32, NaN where invalid (0, NaN or non-finite)."""
        d = self.depth.astype(np.float32) * np.float32(self.depth_unit_m)
        d[~np.isfinite(d) | (d <= 0)] = np.nan
        return d


def pixel_rays(info: CameraInfo) -> tuple[Float32Array, Float32Array]:
    """Per-pixel ray slopes ``((u − cx)/fx, (v − cy)/fy)`` as (H, W) float32 arrays."""
    u = (np.arange(info.width, dtype=np.float64) - info.cx) / info.fx
    v = (np.arange(info.height, dtype=np.float64) - info.cy) / info.fy
    xs, ys = np.meshgrid(u, v)
    return xs.astype(np.float32), ys.astype(np.float32)


def depth_to_points(depth_m: Float32Array, info: CameraInfo) -> Float32Array:
    """Back-project a depth image (metres, NaN invalid) into an organized cloud.

    Returns:
        (H, W, 3) float32 points in the camera optical frame (m); NaN where the depth is invalid.
        ``X = (u − cx)·z/fx``, ``Y = (v − cy)·z/fy``, ``Z = z`` — PCL's OpenNI grabber convention.
    """
    if depth_m.shape != (info.height, info.width):
        raise ValueError(f"depth image is {depth_m.shape[1]}×{depth_m.shape[0]}, camera info says {info.width}×{info.height}")
    rx, ry = pixel_rays(info)
    z = depth_m.astype(np.float32, copy=False)
    return np.stack((rx * z, ry * z, z), axis=-1)


def project(points_m: FloatArray, info: CameraInfo) -> FloatArray:
    """Project camera-frame points (N, 3) to pixel coordinates (N, 2) ``(u, v)``."""
    p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    return np.stack((p[:, 0] * info.fx / p[:, 2] + info.cx, p[:, 1] * info.fy / p[:, 2] + info.cy), axis=-1)
