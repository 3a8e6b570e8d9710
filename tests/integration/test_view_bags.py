"""`follow view` and `follow filter` take a ROS 1 or ROS 2 bag wherever `follow replay` does: the input is detected as
the importers detect it, and the frame is the one replay (and import) read."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from follow.formats.pcd import read_pcd
from tests.conftest import run_cli_json, run_follow
from tests.integration.test_import_bags import ALL, N_FRAMES, write_ros1_bag, write_ros2_bag


def _drawn(png: Path) -> None:
    image = np.asarray(Image.open(png).convert("RGB"))
    assert image.shape[0] > 400 and image.shape[1] > 600


@pytest.fixture(scope="module")
def ros1_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    bag = tmp_path_factory.mktemp("bags") / "kinect2.bag"
    write_ros1_bag(bag, ALL)
    return bag


def test_view_of_a_ros1_bag_is_the_view_of_its_import(ros1_bag: Path, tmp_path: Path) -> None:
    png = tmp_path / "bag.png"
    s = run_cli_json("view", str(ros1_bag), "--frame", "2", "-o", str(png))
    assert png.is_file() and s["frame"] == 2 and s["target_px"] is not None
    _drawn(png)
    run_cli_json("import", str(ros1_bag), "-o", str(tmp_path / "rec.mcap"))
    via_import = run_cli_json("view", str(tmp_path / "rec.mcap"), "--frame", "2", "-o", str(tmp_path / "rec.png"))
    for key in ("raw_nearest_px", "raw_nearest_m", "target_px", "target_m", "confidence"):
        assert s[key] == via_import[key], key


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_view_of_a_ros2_bag(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / f"bag_{storage}"
    write_ros2_bag(bag, storage)
    png = tmp_path / "ros2.png"
    s = run_cli_json("view", str(bag), "-o", str(png))
    assert png.is_file() and s["frame"] == 0 and s["target_px"] is not None
    _drawn(png)


def test_filter_of_a_bag_writes_its_cloud(ros1_bag: Path, tmp_path: Path) -> None:
    out = tmp_path / "f.pcd"
    s = run_cli_json("filter", str(ros1_bag), "--frame", "1", "-o", str(out))
    assert s["kind"] == "recording" and s["points_written"] == len(read_pcd(out).xyz()) > 0


def test_a_bag_view_names_its_frames_and_refuses_intrinsics(ros1_bag: Path, tmp_path: Path) -> None:
    proc = run_follow("view", str(ros1_bag), "--frame", str(N_FRAMES), "-o", str(tmp_path / "x.png"))
    assert proc.returncode == 1 and f"{N_FRAMES} depth frames" in proc.stderr and "Traceback" not in proc.stderr
    proc = run_follow("view", str(ros1_bag), "--fx", "300", "-o", str(tmp_path / "y.png"))
    assert proc.returncode == 1 and "not to recordings" in proc.stderr
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "y.png").exists()


def test_a_bag_without_camera_info_says_to_import_it(tmp_path: Path) -> None:
    bag = tmp_path / "noinfo.bag"
    write_ros1_bag(bag, ("/kinect2/sd/image_depth_rect",))
    proc = run_follow("view", str(bag), "-o", str(tmp_path / "v.png"))
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    line = " ".join(proc.stderr.split())
    assert "no CameraInfo" in line and "follow import" in line and "view REC.mcap" in line


def test_filter_of_an_image_folder_reads_frame_n(tmp_path: Path) -> None:
    """A folder of depth images is detected as a sequence (as `follow import` reads it); --frame picks one."""
    folder = tmp_path / "depth"
    folder.mkdir()
    for k in range(3):
        Image.fromarray(np.full((48, 64), 800 + 100 * k, np.uint16)).save(folder / f"{k}.png")
    s = run_cli_json("filter", str(folder), "--frame", "2", "--fx", "50", "--cx", "32", "--cy", "24", "--crop", "off",
                     "--profile", "raw", "-o", str(tmp_path / "f.pcd"))
    assert s["kind"] == "image-sequence" and s["frame"] == 2
    assert s["raw_nearest_m"][2] == pytest.approx(1.0)
    assert run_follow("filter", str(folder), "-o", str(tmp_path / "g.pcd")).returncode == 1  # 64×48: no defaults
