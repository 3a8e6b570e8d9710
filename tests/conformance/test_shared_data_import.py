"""`follow import` on every real file of ../shared/data: imported, or refused with one clear line — never a traceback."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from follow.errors import FollowError
from follow.formats.mcap_reader import open_recording
from follow.formats.pcd import read_pcd
from follow.frames import depth_to_points
from follow.importers import import_source
from tests.conftest import run_cli_json, run_follow, shared_data

SR305 = {"fx": 476.007, "cx": 313.683, "cy": 242.755, "unit_m": 0.000125}
GRABBER = "frame_20121214T142255.814212"


def test_mcap_conformance_files_are_refused_one_line_each_and_fast(tmp_path: Path,
                                                                   caplog: pytest.LogCaptureFixture) -> None:
    files = sorted(shared_data("mcap_conformance").rglob("*.mcap"))
    assert len(files) == 416
    caplog.set_level(logging.ERROR)
    outcomes: dict[str, int] = {}
    t0 = time.perf_counter()
    for path in files:
        t = time.perf_counter()
        try:
            import_source(path, tmp_path / "out.mcap", force=True)
            outcomes["imported"] = outcomes.get("imported", 0) + 1
        except FollowError as exc:  # anything else propagates and fails the test
            line = exc.one_line()
            assert "\n" not in line and str(path) in line
            key = line.split(" — ")[0].replace(str(path), "SRC")
            outcomes[key] = outcomes.get(key, 0) + 1
        assert time.perf_counter() - t < 2.0, path
    assert time.perf_counter() - t0 < 30.0
    # none of them carries ROS 2 depth: each is refused because it has none, naming its topics
    assert outcomes == {"SRC has no depth (no sensor_msgs/msg/Image or PointCloud2 topic)": 416}


@pytest.mark.parametrize(("name", "topics"), [
    ("ROS_example.bag", ["groundtruth (geometry_msgs/msg/PoseStamped)", "ORB-SLAM"]),
    ("nav2_turtlebot.mcap", ["/odom (nav_msgs/msg/Odometry)", "/tf"]),
])
def test_real_bags_without_depth_name_their_topics(tmp_path: Path, name: str, topics: list[str]) -> None:
    src = shared_data("ros", name)
    proc = run_follow("import", str(src), "-o", str(tmp_path / "x.mcap"))
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "has no depth" in lines[0] and "Traceback" not in proc.stderr
    for topic in topics:
        assert topic in lines[0]
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.parametrize("sequence", ["20210326-230536", "20210326-231615"])
def test_sr305_sequences_import_with_their_intrinsics_and_unit(tmp_path: Path, sequence: str) -> None:
    folder = shared_data("sr305_hands", sequence)
    out = tmp_path / "sr305.mcap"
    summary = run_cli_json("import", str(folder), "-o", str(out), "--fx", str(SR305["fx"]), "--cx", str(SR305["cx"]),
                           "--cy", str(SR305["cy"]), "--depth-unit", str(SR305["unit_m"]), "--rate", "30")
    pngs = sorted(folder.glob("*.png"), key=lambda p: int(p.stem))
    assert summary["frames"] == len(pngs) and (summary["width"], summary["height"]) == (640, 480)
    frames = list(open_recording(out).frames())
    assert frames[0].info.fx == pytest.approx(SR305["fx"]) and frames[0].info.cy == pytest.approx(SR305["cy"])
    for png, frame in zip(pngs, frames, strict=True):  # natural order: 30.png before 110.png
        raw = np.asarray(Image.open(png)).astype(np.float64)
        valid = raw > 0
        np.testing.assert_allclose(frame.depth_m()[valid], raw[valid] * SR305["unit_m"], rtol=1e-6)
        assert np.isnan(frame.depth_m()[~valid]).all()
    replay = run_cli_json("replay", str(out), "-o", str(tmp_path / "run.mcap"))
    assert replay["frames"] == len(pngs)


def test_grabber_tiff_with_its_xml_reproduces_pcl_cloud(tmp_path: Path) -> None:
    tiff = shared_data("pcl", f"{GRABBER}_depth.tiff")
    out = tmp_path / "grabber.mcap"
    summary = run_cli_json("import", str(tiff), "-o", str(out))
    assert summary["details"]["intrinsics_from"].endswith(f"{GRABBER}.xml")
    assert summary["details"]["stamps"] == "file names"
    frame = next(open_recording(out).frames())
    assert (frame.info.fx, frame.info.cx, frame.info.cy) == (525.0, 320.0, 240.0)
    assert frame.stamp_s == pytest.approx(1355494975.814212, abs=1e-4)  # 2012-12-14 14:22:55.814212 UTC
    ours = depth_to_points(frame.depth_m(), frame.info)
    pcl = read_pcd(shared_data("pcl", f"{GRABBER}.pcd")).xyz()
    both = np.isfinite(ours).all(-1) & np.isfinite(pcl).all(-1)
    assert both.sum() > 200_000
    assert np.abs(ours[both] - pcl[both]).max() < 1e-6


def test_grabber_pcd_imports_with_fitted_intrinsics(tmp_path: Path) -> None:
    out = tmp_path / "pcd.mcap"
    summary = run_cli_json("import", str(shared_data("pcl", f"{GRABBER}.pcd")), "-o", str(out))
    assert summary["kind"] == "pcd"
    frame = next(open_recording(out).frames())
    assert (frame.info.fx, frame.info.fy, frame.info.cx, frame.info.cy) == pytest.approx((525, 525, 320, 240), abs=1e-3)
    tiff_mm = np.asarray(Image.open(shared_data("pcl", f"{GRABBER}_depth.tiff"))).astype(np.uint16)
    assert frame.depth.dtype == np.uint16
    assert np.mean(frame.depth == tiff_mm) > 0.999


def test_grabber_folder_is_a_three_frame_sequence(tmp_path: Path) -> None:
    summary = run_cli_json("import", str(shared_data("pcl")), "-o", str(tmp_path / "seq.mcap"))
    assert summary["frames"] == 3 and summary["details"]["stamps"] == "file names"
    assert summary["duration_s"] == pytest.approx(56.332395 - 55.814212, abs=1e-4)


def test_other_real_depth_files_import_or_refuse_cleanly(tmp_path: Path) -> None:
    rgbd = shared_data("rgbd")
    cases = {
        rgbd / "open3d_testdata" / "RGBD": 0,  # Redwood PNGs via the depth/ folder
        rgbd / "open3d_testdata" / "RGBD" / "other_formats" / "TUM_depth.png": 0,
        rgbd / "open3d_testdata" / "RGBD" / "other_formats" / "NYU_depth.pgm": 0,
        rgbd / "pyk4a" / "depth_frame0_mm.npy": 0,
        rgbd / "open3d_testdata" / "RGBD" / "other_formats" / "TUM_color.png": 1,
        rgbd / "pyk4a" / "recording.mkv": 1,
        rgbd / "pyk4a" / "calibration.json": 1,
    }
    for src, code in cases.items():
        proc = run_follow("import", str(src), "-o", str(tmp_path / "o.mcap"), "--force", "--fx", "525", "--cx", "320",
                          "--cy", "240")
        assert proc.returncode == code, (src, proc.stderr)
        assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr
        if code:
            assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_sun_rgbd_bit_rotated_depth_imports_as_millimetres(tmp_path: Path) -> None:
    from follow.formats.mcap_reader import open_recording
    from follow.importers.images import read_depth_image, unrotate_sun_depth

    sun = shared_data("rgbd", "open3d_testdata", "RGBD", "other_formats", "SUN_depth.png")
    raw = read_depth_image(sun)
    assert raw.dtype == np.uint16
    mm = unrotate_sun_depth(raw)
    valid = mm[mm > 0]
    assert 500 < float(np.median(valid)) < 6000  # an indoor scene in millimetres
    assert not 500 < float(np.median(raw[raw > 0])) < 6000  # the rotated bits are not millimetres
    out = tmp_path / "sun.mcap"
    proc = run_follow("import", str(sun), "-o", str(out), "--fx", "520", "--cx", "320", "--cy", "240",
                      "--depth-encoding", "sun")
    assert proc.returncode == 0, proc.stderr
    (frame,) = open_recording(out).frames()
    assert np.array_equal(frame.depth, mm)
