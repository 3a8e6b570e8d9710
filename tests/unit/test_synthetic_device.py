"""The synthetic camera as a live device (a render process of its own): its frames are the rendered stream's, byte for
byte; a slow reader loses frames as a device's host would (counted, never delivered late or twice); stopping it
ends the child; a dead child is one clear error."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from follow.cameras.synthetic import render_frame
from follow.errors import DeviceError
from follow.live.synthetic_device import SyntheticDevice
from follow.profile import CameraConfig


def test_frames_equal_the_rendered_stream_byte_for_byte() -> None:
    config = CameraConfig(type="synthetic", scenario="lissajous", seed=4, duration_s=0.5)
    device = SyntheticDevice(config)
    try:
        frames = list(device.frames(3, threading.Event()))
    finally:
        device.close()
    indices = [f.index for f in frames]
    assert indices == sorted(set(indices)) and indices[0] >= 3 and indices[-1] <= 14  # 15 frames in 0.5 s at 30 fps
    assert len(frames) + device.dropped == 15 - 3
    for frame in frames:
        expect = render_frame(config, frame.index / config.fps_hz)
        assert frame.stamp_s == expect.stamp_s and frame.info == expect.info
        assert frame.depth.dtype == np.uint16 and np.array_equal(frame.depth, expect.depth)
        assert frame.depth_unit_m == expect.depth_unit_m and frame.meta == expect.meta
        assert np.array_equal(frame.true_tip_m, expect.true_tip_m)


def test_a_slow_reader_loses_frames_it_was_too_late_for() -> None:
    config = CameraConfig(type="synthetic", duration_s=1.0)
    device = SyntheticDevice(config)
    got = []
    try:
        for frame in device.frames(1, threading.Event()):
            got.append(frame.index)
            time.sleep(0.12)  # four frame periods per frame: the device runs on without us
    finally:
        device.close()
    assert got == sorted(set(got)) and len(got) < 15
    assert device.dropped >= 29 - len(got) - 2  # the pipe holds at most a frame or two in flight


def test_stop_ends_the_stream_and_close_ends_the_child() -> None:
    device = SyntheticDevice(CameraConfig(type="synthetic", duration_s=30.0))
    stop = threading.Event()
    n = 0
    for _ in device.frames(1, stop):
        n += 1
        if n == 3:
            stop.set()
    device.close()
    assert n == 3 and not device._process.is_alive()
    device.close()  # twice is fine


def test_a_dead_render_process_is_one_clear_error() -> None:
    device = SyntheticDevice(CameraConfig(type="synthetic", duration_s=30.0))
    stream = device.frames(1, threading.Event())
    next(stream)
    device._process.kill()
    with pytest.raises(DeviceError, match="render process ended"):
        for _ in stream:
            pass
    device.close()
