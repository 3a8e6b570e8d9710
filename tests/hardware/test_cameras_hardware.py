"""Opt-in hardware tests: record 5 s from a real Kinect v2 / RealSense (FOLLOW_HARDWARE=1; skipped otherwise)."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest

from follow.formats.mcap_reader import open_recording
from tests.conftest import run_cli_json

pytestmark = [
    pytest.mark.hardware,
    pytest.mark.skipif(os.environ.get("FOLLOW_HARDWARE") != "1", reason="hardware tests need FOLLOW_HARDWARE=1"),
]


@pytest.mark.parametrize(("camera", "module"), [("kinect2", "pylibfreenect2"), ("realsense", "pyrealsense2")])
def test_record_5_s_from_the_device_and_replay(tmp_path: Path, camera: str, module: str) -> None:
    if importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} is not installed (pip install 'follow[{camera}]')")
    out = tmp_path / f"{camera}.mcap"
    summary = run_cli_json("record", "--camera", camera, "--duration", "5", "-o", str(out))
    assert summary["frames"] >= 5 * 25  # ~30 Hz, a few drops allowed
    assert summary["dropped_frames"] <= 0.1 * summary["frames"]
    reader = open_recording(out)
    assert reader.info.fx > 100 and reader.info.width >= 320
    frame = next(reader.frames())
    valid = frame.depth_m()[np.isfinite(frame.depth_m())]
    assert valid.size > 0.3 * frame.depth.size and 0.2 < float(np.median(valid)) < 8.0
    replay = run_cli_json("replay", str(out), "-o", str(tmp_path / "run.mcap"))
    assert replay["frames"] == summary["frames"]
