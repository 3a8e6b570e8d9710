"""`follow replay` and `follow follow --camera bag:` play ROS 1 / ROS 2 bags directly, as `follow import` reads them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from cli.grammar import parse_camera
from follow.cameras import recorded_type
from follow.cameras.bag import BagCamera
from follow.formats.runlog import GOAL_TOPIC, JOINTS_TOPIC, TARGET_TOPIC, TCP_TOPIC
from tests.conftest import run_cli_json, run_follow
from tests.integration.test_import_bags import ALL, FRAMES, N_FRAMES, T0_S, write_ros1_bag, write_ros2_bag

RUN_TOPICS = {TARGET_TOPIC, GOAL_TOPIC, TCP_TOPIC, JOINTS_TOPIC}


def _run_messages(path: Path) -> list[tuple[str, int, bytes]]:
    """The run's engine outputs (topic, log time ns, CDR bytes), in file order."""
    with path.open("rb") as f:
        return [(channel.topic, message.log_time, bytes(message.data))
                for _, channel, message in make_reader(f).iter_messages(topics=sorted(RUN_TOPICS))]


def _same_runs(a: Path, b: Path) -> None:
    ma, mb = _run_messages(a), _run_messages(b)
    assert len(ma) == len(mb) > N_FRAMES
    assert sum(1 for topic, *_ in ma if topic == TARGET_TOPIC) >= N_FRAMES - 1
    assert ma == mb


def test_a_ros1_bag_replays_as_its_import_does(tmp_path: Path) -> None:
    bag = tmp_path / "kinect2.bag"
    write_ros1_bag(bag, ALL)
    direct = run_cli_json("replay", str(bag), "-o", str(tmp_path / "direct.mcap"), "--profile", "vg_sor")
    run_cli_json("import", str(bag), "-o", str(tmp_path / "rec.mcap"))
    imported = run_cli_json("replay", str(tmp_path / "rec.mcap"), "-o", str(tmp_path / "via_import.mcap"),
                            "--profile", "vg_sor")
    assert direct["frames"] == imported["frames"] == N_FRAMES and direct["dropped_frames"] == 0
    _same_runs(tmp_path / "direct.mcap", tmp_path / "via_import.mcap")


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bag_folders_replay(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / f"bag_{storage}"
    write_ros2_bag(bag, storage)
    assert recorded_type(str(bag)) == "bag"
    summary = run_cli_json("replay", str(bag), "-o", str(tmp_path / "run.mcap"))
    assert summary["frames"] == N_FRAMES and summary["targets"] >= N_FRAMES - 1
    stamps_ns = [t_ns for topic, t_ns, _ in _run_messages(tmp_path / "run.mcap") if topic == TARGET_TOPIC]
    assert stamps_ns[-1] / 1e9 == pytest.approx(T0_S + (N_FRAMES - 1) / 30.0, abs=1e-6)  # the bag's own clock


def test_bag_camera_gives_the_bags_millimetres_and_intrinsics(tmp_path: Path) -> None:
    bag = tmp_path / "points.bag"
    write_ros1_bag(bag, ("/kinect2/sd/points",))  # no camera info: intrinsics fitted to the organized cloud
    camera = BagCamera(bag)
    assert camera.details["intrinsics_from"] == "fitted to the organized cloud" and camera.frame_count == N_FRAMES
    frames = list(camera.frames())
    assert len(frames) == N_FRAMES and camera.dropped_frames == 0
    for got, want in zip(frames, FRAMES, strict=True):
        assert got.depth.dtype == np.uint16 and got.depth_unit_m == 0.001
        np.testing.assert_array_equal(got.depth, want.depth)
    assert camera.info.fx == pytest.approx(FRAMES[0].info.fx, abs=1e-3)


def test_a_bag_without_camera_info_says_to_import_it_with_intrinsics(tmp_path: Path) -> None:
    bag = tmp_path / "noinfo.bag"
    write_ros1_bag(bag, ("/kinect2/sd/image_depth_rect",))
    proc = run_follow("replay", str(bag), "-o", str(tmp_path / "run.mcap"))
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    line = " ".join(proc.stderr.split())
    assert "no CameraInfo" in line and "follow import" in line and "--fx" in line
    assert not (tmp_path / "run.mcap").exists()


def test_other_files_still_go_to_the_mcap_reader(tmp_path: Path) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap at all")
    assert recorded_type(str(bad)) == "mcap"
    proc = run_follow("replay", str(bad), "-o", str(tmp_path / "run.mcap"))
    assert proc.returncode == 1 and "not an MCAP file" in proc.stderr and "Traceback" not in proc.stderr


def test_live_follow_takes_a_bag_camera(tmp_path: Path) -> None:
    """A bag plays into the live loop like its import does: the first frame warms the engine, the rest are followed."""
    bag = tmp_path / "kinect2.bag"
    write_ros1_bag(bag, ALL)
    run_cli_json("import", str(bag), "-o", str(tmp_path / "rec.mcap"))
    assert parse_camera(f"bag:{bag}") == ["camera.type=bag", f"camera.path={bag}"]
    runs = {}
    for name, camera in (("bag", f"bag:{bag}"), ("mcap", f"mcap:{tmp_path / 'rec.mcap'}")):
        runs[name] = run_cli_json("follow", "--camera", camera, "--robot", "sim", "--duration", "5",
                                  "--record", str(tmp_path / f"live_{name}.mcap"), "--no-record-depth")
        assert runs[name]["stopped_by"] == "end of stream"
        # a live camera keeps the stream's clock: a frame perception had no time for is dropped and counted
        assert runs[name]["frames"] + runs[name]["dropped_frames"] == N_FRAMES - 1
    # every frame both runs processed gave the same target, bit for bit, at the same stamp (the bag's clock)
    targets = {name: {t_ns: data for topic, t_ns, data in _run_messages(tmp_path / f"live_{name}.mcap")
                      if topic == TARGET_TOPIC} for name in runs}
    for name in runs:
        assert len(targets[name]) == runs[name]["frames"]
    common = sorted(targets["bag"].keys() & targets["mcap"].keys())
    assert len(common) >= N_FRAMES - 1 - runs["bag"]["dropped_frames"] - runs["mcap"]["dropped_frames"]
    assert [targets["bag"][t] for t in common] == [targets["mcap"][t] for t in common]
    first = min(min(targets["bag"]), min(targets["mcap"]))
    assert first / 1e9 >= T0_S + 1 / 30.0 - 1e-6  # stamped in the bag's clock, after the warm-up frame
