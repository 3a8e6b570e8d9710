"""A recording not written by follow (mcap_ros2's writer, other topic names, 32FC1 metres) replays by schema."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap_ros2.writer import Writer

from follow.cameras.synthetic import render_frame
from follow.formats.mcap_reader import iter_messages
from follow.formats.rosmsg import CAMERA_INFO, IMAGE, msgdef
from follow.profile import CameraConfig
from tests.conftest import run_cli_json, run_follow

EPOCH_S = 1_765_000_000.0


def _stamp(t_s: float) -> dict[str, int]:
    ns = round(t_s * 1e9)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def write_foreign(path: Path, n_frames: int, extra_image_topics: tuple[str, ...] = ()) -> None:
    """Depth as 32FC1 metres on /camera/depth/image_rect_raw + camera_info, stamped in Unix time."""
    cam = CameraConfig(scenario="lissajous", seed=3)
    with open(path, "wb") as f:
        w = Writer(f)
        image_schema = w.register_msgdef(IMAGE, msgdef(IMAGE))
        info_schema = w.register_msgdef(CAMERA_INFO, msgdef(CAMERA_INFO))
        for k in range(n_frames):
            t = EPOCH_S + k / 30.0
            frame = render_frame(cam, k / 30.0)
            depth_m = (frame.depth.astype(np.float32) * 0.001).astype("<f4")
            depth_m[frame.depth == 0] = np.nan
            header = {"stamp": _stamp(t), "frame_id": "camera_depth_optical_frame"}
            i = frame.info
            w.write_message("/camera/depth/camera_info", info_schema, {
                "header": header, "height": i.height, "width": i.width, "distortion_model": "plumb_bob",
                "d": [0.0] * 5, "k": [i.fx, 0, i.cx, 0, i.fy, i.cy, 0, 0, 1], "r": [1, 0, 0, 0, 1, 0, 0, 0, 1],
                "p": [i.fx, 0, i.cx, 0, 0, i.fy, i.cy, 0, 0, 0, 1, 0], "binning_x": 0, "binning_y": 0,
                "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}},
                log_time=int(t * 1e9))
            w.write_message("/camera/depth/image_rect_raw", image_schema, {
                "header": header, "height": i.height, "width": i.width, "encoding": "32FC1", "is_bigendian": 0,
                "step": i.width * 4, "data": depth_m.tobytes()}, log_time=int(t * 1e9))
            for topic in extra_image_topics:
                w.write_message(topic, image_schema, {
                    "header": header, "height": i.height, "width": i.width, "encoding": "32FC1", "is_bigendian": 0,
                    "step": i.width * 4, "data": depth_m.tobytes()}, log_time=int(t * 1e9))
        w.finish()


@pytest.fixture(scope="module")
def foreign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("foreign") / "foreign.mcap"
    write_foreign(path, 45)
    return path


def test_foreign_recording_replays_by_schema(foreign: Path, tmp_path: Path) -> None:
    run = tmp_path / "run.mcap"
    summary = run_cli_json("replay", "--profile", "robust", str(foreign), "-o", str(run))
    assert summary["frames"] == 45
    assert summary["targets"] >= 43
    targets = [(t, m) for _, _, t, m in iter_messages(run, {"/follow/target"})]
    assert targets[0][0] == pytest.approx(EPOCH_S, abs=1e-3)  # stamped in the recording's clock
    assert targets[0][1].header.frame_id == "camera_depth_optical_frame"
    z = np.array([m.point.z for _, m in targets])
    assert np.all((z > 0.5) & (z < 1.85))


def test_several_depth_topics_need_depth_topic(tmp_path: Path) -> None:
    path = tmp_path / "two.mcap"
    write_foreign(path, 3, extra_image_topics=("/other/depth/image",))
    proc = run_follow("replay", str(path), "-o", str(tmp_path / "r.mcap"))
    assert proc.returncode == 1
    assert "--depth-topic" in proc.stderr and "/other/depth/image" in proc.stderr
    summary = run_cli_json("replay", str(path), "-o", str(tmp_path / "r2.mcap"), "--depth-topic",
                           "/camera/depth/image_rect_raw")
    assert summary["frames"] == 3


def test_mcap_without_depth_names_its_topics(tmp_path: Path) -> None:
    from follow.formats.mcap_recorder import McapRecorder

    path = tmp_path / "poses.mcap"
    with McapRecorder(path) as rec:
        rec.write_pose("/odom_pose", 0.0, np.eye(4))
    proc = run_follow("replay", str(path), "-o", str(tmp_path / "r.mcap"))
    assert proc.returncode == 1
    assert "has no depth" in proc.stderr and "/odom_pose" in proc.stderr
