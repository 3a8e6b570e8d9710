"""The realsense backend on a fake pyrealsense2 (same classes and frame API): live z16 and .bag playback."""

from __future__ import annotations

import importlib.util
import itertools
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from follow.cameras import open_camera
from follow.cameras.realsense import RealSenseCamera, camera_info_from_intrinsics
from follow.errors import DeviceError, RecordingError
from follow.formats.mcap_reader import open_recording
from follow.formats.mcap_recorder import McapRecorder
from follow.profile import CameraConfig

W, H = 640, 480
SR305_SCALE_M = 0.000125


class FakeDepthFrame:
    def __init__(self, number: int, stamp_ms: float) -> None:
        self.number, self.stamp_ms = number, stamp_ms
        self.data = np.full((H, W), 8000 + number, np.uint16)
        self.data[0, 0] = 0

    def __bool__(self) -> bool:
        return True

    def get_data(self) -> memoryview:
        return self.data.data  # a buffer, like rs.BufData

    def get_frame_number(self) -> int:
        return self.number

    def get_timestamp(self) -> float:
        return self.stamp_ms


class FakeFrameset:
    def __init__(self, depth: FakeDepthFrame) -> None:
        self.depth = depth

    def get_depth_frame(self) -> FakeDepthFrame:
        return self.depth


def make_rs(numbers: list[int], n_devices: int = 1, start_error: str | None = None) -> types.ModuleType:
    rs = types.ModuleType("pyrealsense2")
    rs.stream = types.SimpleNamespace(depth="depth")  # type: ignore[attr-defined]
    rs.format = types.SimpleNamespace(z16="z16")  # type: ignore[attr-defined]
    rs.camera_info = types.SimpleNamespace(serial_number="serial_number")  # type: ignore[attr-defined]
    state: dict[str, Any] = {"enabled": [], "stopped": False, "real_time": None}
    intr = types.SimpleNamespace(width=W, height=H, fx=476.007, fy=476.007, ppx=313.683, ppy=242.755,
                                 coeffs=[0.1, 0.0, 0.0, 0.0, 0.0])

    class Config:
        def enable_device_from_file(self, path: str, repeat_playback: bool = True) -> None:
            state["enabled"].append(("file", path, repeat_playback))

        def enable_device(self, serial: str) -> None:
            state["enabled"].append(("device", serial))

        def enable_stream(self, *args: Any) -> None:
            state["enabled"].append(("stream", *args))

    class Device:
        def get_info(self, key: str) -> str:
            return "8242"

        def first_depth_sensor(self) -> Any:
            return types.SimpleNamespace(get_depth_scale=lambda: SR305_SCALE_M)

        def as_playback(self) -> Any:
            return types.SimpleNamespace(set_real_time=lambda flag: state.__setitem__("real_time", flag))

    class Context:
        def query_devices(self) -> list[Device]:
            return [Device() for _ in range(n_devices)]

    class Profile:
        def get_device(self) -> Device:
            return Device()

        def get_stream(self, kind: str) -> Any:
            return types.SimpleNamespace(as_video_stream_profile=lambda: types.SimpleNamespace(
                get_intrinsics=lambda: intr))

    class Pipeline:
        def __init__(self) -> None:
            self.k = 0

        def start(self, config: Config) -> Profile:
            if start_error:
                raise RuntimeError(start_error)
            return Profile()

        def _next(self) -> FakeFrameset | None:
            if self.k >= len(numbers):
                return None
            n = numbers[self.k]
            self.k += 1
            return FakeFrameset(FakeDepthFrame(n, 1000.0 + n * 1000.0 / 30.0))

        def wait_for_frames(self, timeout_ms: int) -> FakeFrameset:
            frames = self._next()
            if frames is None:
                raise RuntimeError(f"Frame didn't arrive within {timeout_ms}")
            return frames

        def try_wait_for_frames(self, timeout_ms: int) -> tuple[bool, FakeFrameset | None]:
            frames = self._next()
            return frames is not None, frames

        def stop(self) -> None:
            state["stopped"] = True

    rs.config, rs.context, rs.pipeline = Config, Context, Pipeline  # type: ignore[attr-defined]
    rs.state = state  # type: ignore[attr-defined]
    return rs


def test_intrinsics_from_the_stream_profile() -> None:
    intr = types.SimpleNamespace(width=W, height=H, fx=1.0, fy=2.0, ppx=3.0, ppy=4.0, coeffs=[0.1, 0.2, 0, 0, 0])
    info = camera_info_from_intrinsics(intr)
    assert (info.width, info.height, info.fx, info.fy, info.cx, info.cy) == (W, H, 1.0, 2.0, 3.0, 4.0)
    assert info.distortion == (0.1, 0.2, 0.0, 0.0, 0.0)


def test_live_frames_keep_counts_with_the_depth_scale_and_count_gaps() -> None:
    rs = make_rs([10, 11, 13, 14, 14])
    cam = RealSenseCamera(CameraConfig(type="realsense", fps_hz=30, stream_width_px=W, stream_height_px=H), lib=rs)
    frames = list(itertools.islice(cam.frames(), 4))
    assert [f.depth[1, 1] for f in frames] == [8010, 8011, 8013, 8014]
    assert frames[0].depth_unit_m == SR305_SCALE_M and frames[0].depth.dtype == np.uint16
    assert frames[0].depth_m()[1, 1] == pytest.approx(8010 * SR305_SCALE_M)
    assert np.isnan(frames[0].depth_m()[0, 0])
    assert frames[1].stamp_s - frames[0].stamp_s == pytest.approx(1 / 30)
    assert cam.dropped_frames == 1
    assert ("stream", "depth", W, H, "z16", 30) in rs.state["enabled"]
    with pytest.raises(DeviceError, match="sent no frame"):
        list(cam.frames())  # the device goes quiet after its last frameset
    cam.close()
    assert rs.state["stopped"]


def test_bag_playback_ends_at_the_end_of_the_file(tmp_path: Path) -> None:
    bag = tmp_path / "d435.bag"
    bag.write_bytes(b"x")
    rs = make_rs(list(range(6)))
    cam = RealSenseCamera(CameraConfig(type="realsense", path=str(bag), realtime=True), lib=rs)
    frames = list(cam.frames())
    assert len(frames) == 6 and rs.state["real_time"] is True
    assert ("file", str(bag), False) in rs.state["enabled"]
    out = tmp_path / "rs.mcap"
    with McapRecorder(out) as rec:
        for f in frames:
            rec.write_depth(f, "/camera/depth/image_rect_raw", "/camera/depth/camera_info")
    back = list(open_recording(out).frames())
    assert len(back) == 6 and back[0].info.fx == pytest.approx(476.007)
    assert back[2].depth_m()[1, 1] == pytest.approx(8002 * SR305_SCALE_M, abs=0.0005)  # stored as whole mm


def test_errors_name_the_problem(tmp_path: Path) -> None:
    with pytest.raises(DeviceError, match="no RealSense camera is connected"):
        RealSenseCamera(CameraConfig(type="realsense"), lib=make_rs([], n_devices=0))
    with pytest.raises(DeviceError, match=r"serial 1.*8242"):
        RealSenseCamera(CameraConfig(type="realsense", serial="1"), lib=make_rs([]))
    with pytest.raises(RecordingError, match="does not exist"):
        RealSenseCamera(CameraConfig(type="realsense", path=str(tmp_path / "none.bag")), lib=make_rs([]))
    with pytest.raises(DeviceError, match="refused to stream depth"):
        RealSenseCamera(CameraConfig(type="realsense"), lib=make_rs([], start_error="Couldn't resolve requests"))


@pytest.mark.skipif(importlib.util.find_spec("pyrealsense2") is not None, reason="pyrealsense2 is installed")
def test_without_the_library_the_error_says_how_to_install() -> None:
    with pytest.raises(DeviceError, match=r"pyrealsense2.*pip install 'follow\[realsense\]'"):
        open_camera(CameraConfig(type="realsense"))
