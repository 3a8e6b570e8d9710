"""Intel RealSense through pyrealsense2 (the optional extra ``follow[realsense]``): live z16 depth, or ``.bag`` playback.

``camera.path`` set: play that RealSense ``.bag`` (as fast as read, or at its own pace with ``camera.realtime``);
otherwise stream the device named by ``camera.serial`` (the first one when None) at ``fps_hz`` and
``stream_width_px`` × ``stream_height_px`` (0: the device's default). Depth stays the raw z16 counts with the
device's depth scale as ``depth_unit_m`` (0.001 on D4xx, 0.000125 on SR305), intrinsics from the stream profile.
Gaps in the device's frame numbers are counted in ``dropped_frames``.

The library object is injectable (``lib``), so the frame conversion runs in tests on a fake device.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from follow.errors import DeviceError, RecordingError
from follow.frames import CameraInfo, DepthFrame
from follow.profile import CameraConfig

log = logging.getLogger(__name__)

FRAME_ID = "camera_depth_optical_frame"
INSTALL_HINT = ("pip install 'follow[realsense]' (pyrealsense2 wheels exist for x86-64 Linux and Windows; elsewhere "
                "build librealsense with its Python bindings)")


def import_pyrealsense2() -> Any:
    """The pyrealsense2 module, or a DeviceError saying how to install it."""
    try:
        import pyrealsense2
    except ImportError as exc:
        raise DeviceError(f"the realsense camera needs pyrealsense2, which is not installed ({exc})",
                          INSTALL_HINT) from None
    return pyrealsense2


def camera_info_from_intrinsics(intr: Any, frame_id: str = FRAME_ID) -> CameraInfo:
    """CameraInfo from ``rs.intrinsics`` (width, height, fx, fy, ppx, ppy, coeffs)."""
    coeffs = tuple(float(c) for c in getattr(intr, "coeffs", ()) or ())
    return CameraInfo(width=int(intr.width), height=int(intr.height), fx=float(intr.fx), fy=float(intr.fy),
                      cx=float(intr.ppx), cy=float(intr.ppy), frame_id=frame_id,
                      distortion=coeffs or (0.0, 0.0, 0.0, 0.0, 0.0))


def depth_counts_from_frame(frame: Any, info: CameraInfo) -> NDArray[np.uint16]:
    """A ``rs.depth_frame`` as a (H, W) uint16 copy of its z16 counts."""
    data = np.asanyarray(frame.get_data())
    if data.dtype != np.uint16 or data.shape != (info.height, info.width):
        raise DeviceError(f"the RealSense sent a {data.dtype} {data.shape} depth frame, expected z16 "
                          f"{info.height}×{info.width}", "stream depth in z16 format")
    return np.array(data, dtype=np.uint16, copy=True)


class RealSenseCamera:
    """A live RealSense or a RealSense ``.bag`` (see the module docstring)."""

    def __init__(self, config: CameraConfig, lib: Any | None = None) -> None:
        rs = lib if lib is not None else import_pyrealsense2()
        self._rs = rs
        self._config = config
        self._closed = False
        self._dropped = 0
        self._playback = None
        rs_config = rs.config()
        if config.path:
            bag = Path(config.path)
            if not bag.is_file():
                raise RecordingError(f"RealSense bag {bag} does not exist", "check camera.path")
            rs_config.enable_device_from_file(str(bag), repeat_playback=False)
            self.source = str(bag)
        else:
            ctx = rs.context()
            devices = list(ctx.query_devices())
            if not devices:
                raise DeviceError("no RealSense camera is connected",
                                  "plug it into a USB 3 port; `rs-enumerate-devices` should list it")
            serials = [d.get_info(rs.camera_info.serial_number) for d in devices]
            if config.serial and config.serial not in serials:
                raise DeviceError(f"no RealSense with serial {config.serial}", f"connected: {', '.join(serials)}")
            self.source = config.serial or serials[0]
            rs_config.enable_device(self.source)
            rs_config.enable_stream(rs.stream.depth, config.stream_width_px, config.stream_height_px, rs.format.z16,
                                    round(config.fps_hz))
        self._pipeline = rs.pipeline()
        try:
            profile = self._pipeline.start(rs_config)
        except RuntimeError as exc:
            raise DeviceError(f"the RealSense {self.source} refused to stream depth ({exc})",
                              "check stream_width_px / stream_height_px / fps_hz against `rs-enumerate-devices`") from None
        device = profile.get_device()
        self.depth_scale_m = float(device.first_depth_sensor().get_depth_scale())
        if config.path:
            self._playback = device.as_playback()
            self._playback.set_real_time(bool(config.realtime))
        stream = profile.get_stream(rs.stream.depth).as_video_stream_profile()
        self._info = camera_info_from_intrinsics(stream.get_intrinsics())
        log.info("RealSense %s: %dx%d depth, scale %g m", self.source, self._info.width, self._info.height,
                 self.depth_scale_m)

    @property
    def info(self) -> CameraInfo:
        """Intrinsics of the depth stream."""
        return self._info

    @property
    def dropped_frames(self) -> int:
        """Frames the device numbered but that never reached us."""
        return self._dropped

    def _next(self) -> Any:
        """The next frameset; None at the end of a bag."""
        timeout_ms = round(self._config.timeout_s * 1000)
        if self._playback is not None:
            ok, frames = self._pipeline.try_wait_for_frames(timeout_ms)
            return frames if ok else None
        try:
            return self._pipeline.wait_for_frames(timeout_ms)
        except RuntimeError as exc:
            raise DeviceError(f"the RealSense {self.source} sent no frame for {self._config.timeout_s:g} s ({exc})",
                              "check the USB 3 connection (`rs-enumerate-devices`)") from None

    def frames(self) -> Iterator[DepthFrame]:
        """Depth frames stamped by the device (its timestamps are milliseconds); ends at ``duration_s`` or the bag's end."""
        last_number: int | None = None
        first_stamp: float | None = None
        index = 0
        while not self._closed:
            frames = self._next()
            if frames is None:
                return
            depth = frames.get_depth_frame()
            if not depth:
                continue
            number = int(depth.get_frame_number())
            if last_number is not None:
                if number <= last_number:
                    continue  # a repeated frame (playback loops, re-sent framesets)
                self._dropped += number - last_number - 1
            last_number = number
            stamp = float(depth.get_timestamp()) * 1e-3
            first_stamp = stamp if first_stamp is None else first_stamp
            if self._config.duration_s is not None and stamp - first_stamp >= self._config.duration_s:
                return  # frames stamped before duration_s, like the synthetic camera
            yield DepthFrame(stamp_s=stamp, depth=depth_counts_from_frame(depth, self._info),
                             depth_unit_m=self.depth_scale_m, info=self._info, index=index,
                             meta={"frame_number": float(number)})
            index += 1

    def close(self) -> None:
        """Stop streaming (safe to call twice)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._pipeline.stop()
        except RuntimeError as exc:
            log.warning("stopping the RealSense %s: %s", self.source, exc)


def open_realsense(config: CameraConfig) -> RealSenseCamera:
    """Open the RealSense device (or ``camera.path`` bag) described by ``config``."""
    return RealSenseCamera(config)
