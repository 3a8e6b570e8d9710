"""The kinect2 backend on a fake pylibfreenect2 (same classes and frame API), and its errors without one."""

from __future__ import annotations

import importlib.util
import io
import itertools
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from follow.cameras import open_camera
from follow.cameras.kinect2 import Kinect2Camera, camera_info_from_ir_params, depth_mm_from_frame
from follow.errors import ConfigError, DeviceError
from follow.formats.mcap_reader import index_mcap, iter_messages, open_recording
from follow.profile import CameraConfig, load_profile
from tests.conftest import run_cli_json

W, H = 512, 424
IR = types.SimpleNamespace(fx=365.1, fy=364.9, cx=257.3, cy=206.6, k1=0.09, k2=-0.27, k3=0.09, p1=0.0, p2=0.0)


class FakeFrame:
    """libfreenect2::Frame: width, height, bytes_per_pixel, timestamp (0.1 ms), sequence, asarray(dtype)."""

    def __init__(self, width: int, height: int, bytes_per_pixel: int) -> None:
        self.width, self.height, self.bytes_per_pixel = width, height, bytes_per_pixel
        self.data = np.zeros(width * height * bytes_per_pixel, np.uint8)
        self.timestamp = 0
        self.sequence = 0

    def asarray(self, dtype: Any = np.float32) -> np.ndarray:
        if np.dtype(dtype) == np.uint8:
            return self.data.reshape(self.height, self.width, self.bytes_per_pixel)
        return self.data.view(np.float32).reshape(self.height, self.width)


def fake_depth_mm(k: int) -> np.ndarray:
    """A float32 millimetre image with the invalid values libfreenect2 produces (0, inf, NaN)."""
    d = np.full((H, W), 1500.0 + 10 * k, np.float32)
    d[:, :100] = 2800.4
    d[10, 10], d[11, 11], d[12, 12] = 0.0, np.inf, np.nan
    return d


class FakeListener:
    def __init__(self, types_: int, sequences: list[int]) -> None:
        self.types = types_
        self.sequences = sequences
        self.k = 0
        self.released = 0

    def hasNewFrame(self) -> bool:  # noqa: N802 - the library's name
        return self.k < len(self.sequences)

    def waitForNewFrame(self) -> dict[str, FakeFrame]:  # noqa: N802
        depth = FakeFrame(W, H, 4)
        depth.data = fake_depth_mm(self.k).view(np.uint8).reshape(-1).copy()
        depth.sequence = self.sequences[self.k]
        depth.timestamp = 1_000_000 + 333 * self.sequences[self.k]  # 0.1 ms units: 30 Hz
        color = FakeFrame(1920, 1080, 4)
        self.k += 1
        return {"depth": depth, "color": color}

    def release(self, frames: dict[str, FakeFrame]) -> None:
        self.released += 1


class FakeRegistration:
    """Registration.apply(color, depth, undistorted, registered): here undistortion is the identity."""

    def __init__(self, ir: Any, color: Any) -> None:
        self.ir, self.color = ir, color

    def apply(self, color: FakeFrame, depth: FakeFrame, undistorted: FakeFrame, registered: FakeFrame) -> None:
        undistorted.data[:] = depth.data
        registered.data[:] = fake_registered_bgrx().reshape(-1)


def fake_registered_bgrx() -> np.ndarray:
    """The registered colour the fake produces: smooth BGRX gradients (blue along u, green along v, red constant)."""
    v, u = np.mgrid[0:H, 0:W]
    return np.stack([u * 255 // (W - 1), v * 255 // (H - 1), np.full_like(u, 200), np.zeros_like(u)],
                    axis=-1).astype(np.uint8)


def make_lib(n_devices: int = 1, sequences: list[int] | None = None, pipelines: tuple[str, ...] = ("Cpu", "OpenGL"),
             ) -> types.ModuleType:
    lib = types.ModuleType("pylibfreenect2")
    state: dict[str, Any] = {"listeners": [], "devices": []}
    seqs = sequences if sequences is not None else list(range(5))

    class Device:
        def __init__(self) -> None:
            self.started = self.stopped = self.closed = False

        def setColorFrameListener(self, listener: FakeListener) -> None:  # noqa: N802
            self.color_listener = listener

        def setIrAndDepthFrameListener(self, listener: FakeListener) -> None:  # noqa: N802
            self.depth_listener = listener

        def start(self) -> None:
            self.started = True

        def stop(self) -> None:
            self.stopped = True

        def close(self) -> None:
            self.closed = True

        def getIrCameraParams(self) -> Any:  # noqa: N802
            return IR

        def getColorCameraParams(self) -> Any:  # noqa: N802
            return types.SimpleNamespace(fx=1081.4, fy=1081.4, cx=959.5, cy=539.5)

    class Freenect2:
        def enumerateDevices(self) -> int:  # noqa: N802
            return n_devices

        def getDeviceSerialNumber(self, i: int) -> bytes:  # noqa: N802
            return f"00{i}123".encode()

        def openDevice(self, serial: str, pipeline: Any = None) -> Device:  # noqa: N802
            dev = Device()
            dev.pipeline = pipeline  # type: ignore[attr-defined]
            state["devices"].append(dev)
            return dev

    def listener_factory(types_: int) -> FakeListener:
        listener = FakeListener(types_, seqs)
        state["listeners"].append(listener)
        return listener

    lib.Freenect2 = Freenect2  # type: ignore[attr-defined]
    lib.SyncMultiFrameListener = listener_factory  # type: ignore[attr-defined]
    lib.FrameType = types.SimpleNamespace(Color=1, Ir=2, Depth=4)  # type: ignore[attr-defined]
    lib.Registration = FakeRegistration  # type: ignore[attr-defined]
    lib.Frame = FakeFrame  # type: ignore[attr-defined]
    for name in pipelines:
        setattr(lib, f"{name}PacketPipeline", type(f"{name}PacketPipeline", (), {}))
    lib.state = state  # type: ignore[attr-defined]
    return lib


def test_depth_conversion_rounds_millimetres_and_zeroes_invalid_pixels() -> None:
    frame = FakeFrame(W, H, 4)
    frame.data = fake_depth_mm(0).view(np.uint8).reshape(-1).copy()
    mm = depth_mm_from_frame(frame)
    assert mm.dtype == np.uint16 and mm.shape == (H, W)
    assert mm[0, 0] == 2800 and mm[0, 200] == 1500
    assert mm[10, 10] == mm[11, 11] == mm[12, 12] == 0


def test_camera_info_uses_the_device_ir_intrinsics() -> None:
    info = camera_info_from_ir_params(IR)
    assert (info.width, info.height, info.fx, info.fy, info.cx, info.cy) == (W, H, 365.1, 364.9, 257.3, 206.6)
    assert info.distortion == (0.0,) * 5  # the depth is undistorted by the registration
    with pytest.raises(DeviceError, match="IR intrinsics"):
        camera_info_from_ir_params(types.SimpleNamespace(fx=0.0, fy=0.0, cx=0.0, cy=0.0))


def test_frames_are_stamped_by_the_device_and_gaps_count_as_dropped() -> None:
    lib = make_lib(sequences=[0, 1, 2, 5, 6])
    cam = Kinect2Camera(CameraConfig(type="kinect2", pipeline="opengl", registered_color=True), lib=lib)
    frames = list(itertools.islice(cam.frames(), 5))  # a live device never ends: take what it sent
    assert np.diff([f.stamp_s for f in frames]) == pytest.approx([0.0333, 0.0333, 0.0999, 0.0333], abs=1e-6)
    assert cam.dropped_frames == 2
    assert frames[3].depth[0, 300] == 1530 and frames[0].info.fx == 365.1
    assert cam.registered_bgrx is not None and cam.registered_bgrx.shape == (H, W, 4)
    assert lib.state["listeners"][0].released == 5  # every frame map given back to the library
    assert type(lib.state["devices"][0].pipeline).__name__ == "OpenGLPacketPipeline"
    cam.close()
    cam.close()
    assert lib.state["devices"][0].stopped and lib.state["devices"][0].closed


def test_duration_ends_the_stream() -> None:
    cam = Kinect2Camera(CameraConfig(type="kinect2", duration_s=0.05), lib=make_lib(sequences=list(range(30))))
    assert len(list(cam.frames())) == 2  # stamped before 50 ms: 0 and 33.3 ms


def test_missing_device_pipeline_and_serial_are_clear_errors() -> None:
    with pytest.raises(DeviceError, match="no Kinect v2 is connected"):
        Kinect2Camera(CameraConfig(type="kinect2"), lib=make_lib(n_devices=0))
    with pytest.raises(ConfigError, match=r"built without it.*cpu, opengl"):
        Kinect2Camera(CameraConfig(type="kinect2", pipeline="opencl"), lib=make_lib())
    with pytest.raises(DeviceError, match=r"serial 999.*000123"):
        Kinect2Camera(CameraConfig(type="kinect2", serial="999"), lib=make_lib())


def test_timeout_when_the_device_sends_nothing() -> None:
    cam = Kinect2Camera(CameraConfig(type="kinect2", timeout_s=0.05), lib=make_lib(sequences=[]))
    with pytest.raises(DeviceError, match=r"sent no frame for 0\.05 s"):
        next(cam.frames())


@pytest.mark.skipif(importlib.util.find_spec("pylibfreenect2") is not None, reason="pylibfreenect2 is installed")
def test_without_the_library_the_error_says_how_to_install() -> None:
    with pytest.raises(DeviceError, match=r"pylibfreenect2.*follow\[kinect2\]") as info:
        open_camera(CameraConfig(type="kinect2"))
    assert "libfreenect2" in info.value.fix


def test_record_then_replay_through_the_same_engine(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """`follow record --camera kinect2` on the fake library writes a recording that `follow replay` reads."""
    monkeypatch.setitem(sys.modules, "pylibfreenect2", make_lib(sequences=list(range(40))))
    out = tmp_path / "k2.mcap"
    summary = run_cli_json("record", "--camera", "kinect2", "--duration", "0.3", "-o", str(out),
                           "--set", "camera.registered_color=true")
    assert summary["frames"] == 10 and summary["dropped_frames"] == 0
    topics = index_mcap(out).topics
    assert topics["/kinect2/sd/image_color_rect"] == "sensor_msgs/msg/Image"
    color = next(m for *_, m in iter_messages(out, {"/kinect2/sd/image_color_rect"}))
    assert (color.encoding, color.width, color.height, color.step) == ("bgra8", W, H, 4 * W)
    assert np.array_equal(np.asarray(color.data).reshape(H, W, 4), fake_registered_bgrx())
    reader = open_recording(out)
    frames = list(reader.frames())
    assert reader.info.fx == pytest.approx(365.1) and frames[2].depth[0, 300] == 1520
    replay = run_cli_json("replay", str(out), "-o", str(tmp_path / "run.mcap"))
    assert replay["frames"] == 10


def test_registered_colour_as_jpeg_is_a_compressed_image_beside_the_depth(monkeypatch: pytest.MonkeyPatch,
                                                                         tmp_path: Path) -> None:
    """`--color jpeg`: image_transport's compressed colour topic, ≈ 25× smaller, decoding to the device's image."""
    monkeypatch.setitem(sys.modules, "pylibfreenect2", make_lib(sequences=list(range(40))))
    raw, jpeg = tmp_path / "raw.mcap", tmp_path / "jpeg.mcap"
    run_cli_json("record", "--camera", "kinect2", "--duration", "0.3", "-o", str(raw), "--color", "raw")
    summary = run_cli_json("record", "--camera", "kinect2", "--duration", "0.3", "-o", str(jpeg), "--color", "jpeg")
    assert summary["frames"] == 10
    topics = index_mcap(jpeg).topics
    assert topics["/kinect2/sd/image_color_rect/compressed"] == "sensor_msgs/msg/CompressedImage"
    assert "/kinect2/sd/image_color_rect" not in topics
    colors = [m for *_, m in iter_messages(jpeg, {"/kinect2/sd/image_color_rect/compressed"})]
    assert len(colors) == 10 and colors[0].format == "bgr8; jpeg compressed bgr8"
    decoded = np.asarray(Image.open(io.BytesIO(bytes(colors[0].data))))  # RGB
    want = fake_registered_bgrx()[:, :, 2::-1].astype(int)
    assert decoded.shape == (H, W, 3) and np.abs(decoded.astype(int) - want).mean() < 2.0
    color_topics = {"/kinect2/sd/image_color_rect", "/kinect2/sd/image_color_rect/compressed"}
    per_frame = [sum(len(bytes(m.data)) for *_, m in iter_messages(p, color_topics)) / 10 for p in (raw, jpeg)]
    assert per_frame[0] == W * H * 4 and per_frame[1] < per_frame[0] / 25
    replay = run_cli_json("replay", str(jpeg), "-o", str(tmp_path / "run.mcap"))
    assert replay["frames"] == 10


def test_colour_format_is_checked_by_the_profile() -> None:
    with pytest.raises(ConfigError, match=r"camera\.color_format"):
        load_profile("robust", ["camera.color_format=png"])
