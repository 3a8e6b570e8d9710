"""Kinect v2 through libfreenect2 (pylibfreenect2, the optional extra ``follow[kinect2]``).

Depth is libfreenect2's float millimetres, undistorted with the device's own IR intrinsics (what iai_kinect2
publishes as ``/kinect2/sd/image_depth_rect``), as uint16 millimetres with a CameraInfo from those intrinsics.
With ``camera.registered_color`` the colour image registered to the depth image (BGRX, 512×424) is kept in
:attr:`Kinect2Camera.registered_bgrx` for the recorder. Frames lost by the device (gaps in its sequence numbers)
are counted in ``dropped_frames``.

The library object is injectable (``lib``), so the frame conversion runs in tests on a fake device.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from follow.errors import ConfigError, DeviceError
from follow.frames import KINECT2_SD_HEIGHT, KINECT2_SD_WIDTH, CameraInfo, DepthFrame
from follow.profile import CameraConfig

log = logging.getLogger(__name__)

DEPTH_UNIT_M = 0.001
TIMESTAMP_UNIT_S = 1e-4  # libfreenect2 frame timestamps count 0.1 ms
FRAME_ID = "kinect2_ir_optical_frame"
PIPELINES = {"cpu": "CpuPacketPipeline", "opengl": "OpenGLPacketPipeline", "opencl": "OpenCLPacketPipeline",
             "cuda": "CudaPacketPipeline"}
INSTALL_HINT = ("build libfreenect2 (github.com/OpenKinect/libfreenect2: cmake -DCMAKE_INSTALL_PREFIX=$HOME/freenect2 "
                ".. && make install), then LIBFREENECT2_INSTALL_PREFIX=$HOME/freenect2 pip install 'follow[kinect2]' "
                "and add $HOME/freenect2/lib to LD_LIBRARY_PATH")


def import_pylibfreenect2() -> Any:
    """The pylibfreenect2 module, or a DeviceError saying how to install it."""
    try:
        import pylibfreenect2
    except ImportError as exc:
        missing = "libfreenect2 (the C++ library)" if "libfreenect2" in str(exc).lower() and getattr(
            exc, "name", None) != "pylibfreenect2" else "pylibfreenect2"
        raise DeviceError(f"the kinect2 camera needs {missing}, which is not installed ({exc})", INSTALL_HINT) from None
    return pylibfreenect2


def camera_info_from_ir_params(params: Any, frame_id: str = FRAME_ID) -> CameraInfo:
    """CameraInfo of the undistorted 512×424 depth image from the device's IR parameters (fx, fy, cx, cy, px)."""
    fx, fy, cx, cy = (float(getattr(params, n)) for n in ("fx", "fy", "cx", "cy"))
    if not (fx > 0 and fy > 0):
        raise DeviceError(f"the Kinect v2 reported IR intrinsics fx={fx}, fy={fy}", "reconnect the device")
    return CameraInfo(width=KINECT2_SD_WIDTH, height=KINECT2_SD_HEIGHT, fx=fx, fy=fy, cx=cx, cy=cy, frame_id=frame_id,
                      distortion=(0.0, 0.0, 0.0, 0.0, 0.0))


def depth_mm_from_frame(frame: Any) -> NDArray[np.uint16]:
    """A libfreenect2 depth frame (float32 mm, 0 / inf / NaN invalid) as uint16 millimetres (0 invalid)."""
    data = np.asarray(frame.asarray(np.float32), dtype=np.float32).reshape(int(frame.height), int(frame.width))
    mm = np.where(np.isfinite(data) & (data > 0), data, 0.0)
    return np.clip(np.rint(mm), 0, 65535).astype(np.uint16)


class Kinect2Camera:
    """A live Kinect v2 (see the module docstring)."""

    def __init__(self, config: CameraConfig, lib: Any | None = None) -> None:
        self._lib = lib if lib is not None else import_pylibfreenect2()
        self._config = config
        self._closed = False
        self._dropped = 0
        self.registered_bgrx: NDArray[np.uint8] | None = None
        lib = self._lib
        self._fn = lib.Freenect2()
        count = int(self._fn.enumerateDevices())
        if count == 0:
            raise DeviceError("no Kinect v2 is connected", "plug it into a USB 3 port with its power supply; `lsusb` "
                              "should list 045e:02c4 or 045e:02d8 (install libfreenect2's udev rules)")
        serials = [self._fn.getDeviceSerialNumber(i) for i in range(count)]
        serials = [s.decode() if isinstance(s, bytes) else str(s) for s in serials]
        serial = config.serial or serials[0]
        if serial not in serials:
            raise DeviceError(f"no Kinect v2 with serial {serial}", f"connected: {', '.join(serials)}")
        self.serial = serial
        self._pipeline = self._make_pipeline(config.pipeline)
        self._device = self._fn.openDevice(serial, pipeline=self._pipeline)
        if self._device is None:
            raise DeviceError(f"the Kinect v2 {serial} could not be opened", "another program may hold it; replug it")
        types = lib.FrameType.Depth | lib.FrameType.Color
        self._listener = lib.SyncMultiFrameListener(types)
        self._device.setColorFrameListener(self._listener)
        self._device.setIrAndDepthFrameListener(self._listener)
        self._device.start()
        self._info = camera_info_from_ir_params(self._device.getIrCameraParams())
        self._registration = lib.Registration(self._device.getIrCameraParams(), self._device.getColorCameraParams())
        self._undistorted = lib.Frame(KINECT2_SD_WIDTH, KINECT2_SD_HEIGHT, 4)
        self._registered = lib.Frame(KINECT2_SD_WIDTH, KINECT2_SD_HEIGHT, 4)
        log.info("Kinect v2 %s open (%s pipeline)", serial, config.pipeline)

    def _make_pipeline(self, name: str) -> Any:
        cls = getattr(self._lib, PIPELINES[name], None)
        if cls is None:
            raise ConfigError(f"camera.pipeline {name!r}: this libfreenect2 was built without it",
                              f"use one of {', '.join(n for n, c in PIPELINES.items() if hasattr(self._lib, c))}")
        try:
            return cls()
        except Exception as exc:
            raise DeviceError(f"the {name} packet pipeline failed to start ({exc})",
                              "try camera.pipeline=cpu (OpenGL needs a display, OpenCL/CUDA a working driver)") from None

    @property
    def info(self) -> CameraInfo:
        """Intrinsics of the undistorted depth image (the device's IR parameters)."""
        return self._info

    @property
    def dropped_frames(self) -> int:
        """Frames the device numbered but that never reached us."""
        return self._dropped

    def _wait(self) -> Any:
        deadline = time.monotonic() + self._config.timeout_s
        while not self._listener.hasNewFrame():
            if self._closed:
                return None
            if time.monotonic() > deadline:
                raise DeviceError(f"the Kinect v2 {self.serial} sent no frame for {self._config.timeout_s:g} s",
                                  "check the USB 3 connection and power; try camera.pipeline=cpu")
            time.sleep(0.002)
        return self._listener.waitForNewFrame()

    def frames(self) -> Iterator[DepthFrame]:
        """Frames stamped on the host clock at the first frame plus the device's own time; ends at ``duration_s``."""
        origin: tuple[float, int] | None = None
        last_seq: int | None = None
        index = 0
        while not self._closed:
            frames = self._wait()
            if frames is None:
                return
            try:
                depth = frames["depth"]
                color = frames["color"]
                self._registration.apply(color, depth, self._undistorted, self._registered)
                seq, ts = int(depth.sequence), int(depth.timestamp)
                if last_seq is not None and seq > last_seq + 1:
                    self._dropped += seq - last_seq - 1
                last_seq = seq
                if origin is None:
                    origin = (time.time(), ts)
                stamp = origin[0] + (ts - origin[1]) * TIMESTAMP_UNIT_S
                mm = depth_mm_from_frame(self._undistorted)
                if self._config.registered_color:
                    bgrx = np.asarray(self._registered.asarray(np.uint8))
                    self.registered_bgrx = bgrx.reshape(KINECT2_SD_HEIGHT, KINECT2_SD_WIDTH, 4).copy()
            finally:
                self._listener.release(frames)
            if self._config.duration_s is not None and stamp - origin[0] >= self._config.duration_s:
                return  # frames stamped before duration_s, like the synthetic camera
            yield DepthFrame(stamp_s=stamp, depth=mm, depth_unit_m=DEPTH_UNIT_M, info=self._info, index=index,
                             meta={"sequence": float(seq)})
            index += 1

    def close(self) -> None:
        """Stop and release the device (safe to call twice)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._device.stop()
            self._device.close()
        except Exception as exc:
            log.warning("closing the Kinect v2 %s: %s", self.serial, exc)


def open_kinect2(config: CameraConfig) -> Kinect2Camera:
    """Open the Kinect v2 named by ``config.serial`` (the first one when None)."""
    return Kinect2Camera(config)
