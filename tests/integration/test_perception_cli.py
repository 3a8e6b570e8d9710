"""`follow filter` and `follow view` through the CLI: synthetic recordings, PCL's own data, and user errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.main import app
from follow.errors import ConfigError, FollowError, RecordingError
from follow.formats.mcap_reader import open_recording
from follow.formats.pcd import read_pcd
from follow.frames import CameraInfo, depth_to_points
from follow.perception.cloud import crop_depth
from follow.perception.outliers import statistical_outlier_mask
from follow.perception.voxel import voxel_grid
from follow.profile import load_profile
from follow.sessions.record import record
from tests.conftest import run_cli, run_cli_json, run_follow, shared_data


@pytest.fixture(scope="module")
def still(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 1 s synthetic recording (30 frames) of the still scenario."""
    out = tmp_path_factory.mktemp("perc") / "still.mcap"
    record(load_profile("robust", ["camera.duration_s=1", "camera.scenario=still"]), out)
    return out


def frame_of(recording: Path, index: int) -> tuple[np.ndarray, CameraInfo]:
    reader = open_recording(recording)
    frame = next(f for f in reader.frames() if f.index == index)
    return depth_to_points(frame.depth_m(), frame.info), frame.info


def invoke_error(*args: str) -> FollowError:
    with pytest.raises(FollowError) as info:
        CliRunner().invoke(app, list(args), catch_exceptions=False)
    return info.value


def test_filter_robust_writes_the_crop_and_finds_the_tip(still: Path, tmp_path: Path) -> None:
    out = tmp_path / "f.pcd"
    s = run_cli_json("filter", str(still), "--frame", "3", "-o", str(out))
    assert s["backend"] == "fast" and s["profile"] == "robust" and s["frame"] == 3
    organized, _ = frame_of(still, 3)
    expected = crop_depth(organized, 0.5, 1.85)
    written = read_pcd(out).xyz()
    np.testing.assert_array_equal(written, expected)
    assert s["points_written"] == len(expected) == s["stage_points"]["crop"]
    assert s["target_error_mm"] is not None and s["target_error_mm"] < 4.0
    assert s["raw_error_mm"] > 30.0  # the plain nearest pixel is a speckle
    assert 0.5 <= s["confidence"] <= 1.0 and s["reason"] == ""


def test_filter_vg_sor_equals_the_exact_stages(still: Path, tmp_path: Path) -> None:
    out = tmp_path / "vs.pcd"
    s = run_cli_json("filter", str(still), "--frame", "5", "--profile", "vg_sor", "-o", str(out))
    assert s["backend"] == "exact"
    assert list(s["stage_points"]) == ["input", "valid", "crop", "voxel", "sor"]
    assert {"crop", "voxel", "sor", "nearest"} <= set(s["stage_ms"])
    organized, _ = frame_of(still, 5)
    vox = voxel_grid(crop_depth(organized, 0.5, 1.85), 0.01)
    expected = vox[statistical_outlier_mask(vox, 25, 1.0)]
    np.testing.assert_array_equal(read_pcd(out).xyz(), expected)
    assert s["stage_points"]["voxel"] == len(vox) and s["stage_points"]["sor"] == len(expected)
    # the thesis chain's target is the nearest remaining point
    nearest = expected[np.argmin(np.linalg.norm(expected.astype(np.float64), axis=1))]
    np.testing.assert_allclose(s["target_m"], nearest, atol=1e-7)


def test_plain_options_override_the_profile(still: Path, tmp_path: Path) -> None:
    out = tmp_path / "p.pcd"
    s = run_cli_json("filter", str(still), "-o", str(out), "--voxel", "0.02", "--ror", "0.05,10", "--crop", "0.6,1.2",
                     "--nearest", "raw", "--format", "ascii")
    assert list(s["stage_points"])[-3:] == ["crop", "voxel", "ror"] and s["backend"] == "exact"
    pts = read_pcd(out)
    assert pts.data_format == "ascii" and len(pts.xyz()) == s["points_written"] > 0
    assert float(pts.xyz()[:, 2].min()) >= 0.6 - 0.02 and float(pts.xyz()[:, 2].max()) <= 1.2 + 0.02


def test_human_output_has_the_stage_table(still: Path, tmp_path: Path) -> None:
    out = run_cli("filter", str(still), "--frame", "2", "--profile", "vg", "-o", str(tmp_path / "h.pcd")).stdout
    for word in ("stage", "crop", "voxel", "total", "raw nearest point", "target:", "error vs ground truth", "wrote"):
        assert word in out


def test_filter_bunny_reproduces_pcl_expectations(tmp_path: Path) -> None:
    bunny = shared_data("pcl", "bun0.pcd")
    common = ["--crop", "off", "--nearest", "raw", "--profile", "raw"]
    for opts, kept in ((["--voxel", "0.02"], 103), (["--ror", "0.02,14"], 307), (["--sor", "50,1.0"], 352)):
        out = tmp_path / "b.pcd"
        s = run_cli_json("filter", str(bunny), "-o", str(out), "--force", *common, *opts)
        assert s["points_written"] == kept == len(read_pcd(out).xyz()), opts


def test_filter_grabber_tiff_gives_pcls_cloud(tmp_path: Path) -> None:
    tiff = shared_data("pcl", "frame_20121214T142255.814212_depth.tiff")
    out = tmp_path / "g.pcd"
    s = run_cli_json("filter", str(tiff), "-o", str(out), "--fx", "525", "--cx", "320", "--cy", "240", "--crop", "off",
                     "--profile", "raw")
    ref = read_pcd(tiff.with_name("frame_20121214T142255.814212.pcd")).xyz().reshape(-1, 3)
    ref = ref[np.isfinite(ref).all(axis=1)]
    got = read_pcd(out).xyz()
    assert s["points_written"] == len(ref) == s["stage_points"]["valid"]
    assert float(np.max(np.abs(got - ref))) < 1e-6


def test_organized_pcd_gets_fitted_intrinsics_and_a_view(tmp_path: Path) -> None:
    pcd = shared_data("pcl", "frame_20121214T142255.814212.pcd")
    s = run_cli_json("view", str(pcd), "-o", str(tmp_path / "v.png"), "--crop", "0.4,3.0")
    assert s["target_px"] is not None and s["raw_nearest_px"] is not None
    from follow.importers.pointcloud import pinhole_camera_info

    info = pinhole_camera_info(read_pcd(pcd).xyz(), "camera_depth_optical")
    assert (info.fx, info.fy, info.cx, info.cy) == pytest.approx((525.0, 525.0, 320.0, 240.0), abs=1e-3)


def test_view_marks_the_target_and_the_raw_pixel(still: Path, tmp_path: Path) -> None:
    from PIL import Image

    png = tmp_path / "frame.png"
    s = run_cli_json("view", str(still), "--frame", "4", "-o", str(png))
    assert s["target_px"] is not None and s["true_tip_px"] is not None
    assert np.hypot(s["target_px"][0] - s["true_tip_px"][0], s["target_px"][1] - s["true_tip_px"][1]) < 3.0
    assert s["target_error_mm"] < 4.0
    image = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert image.shape[0] > 400 and image.shape[1] > 600
    lime = (image[..., 1] > 200) & (image[..., 0] < 80) & (image[..., 2] < 80)
    magenta = (image[..., 0] > 200) & (image[..., 1] < 80) & (image[..., 2] > 200)
    assert lime.sum() > 50 and magenta.sum() > 50  # both markers (and their legend entries) are drawn


def test_view_of_an_sr305_frame(tmp_path: Path) -> None:
    png = shared_data("sr305_hands", "20210326-231615", "100.png")
    s = run_cli_json("view", str(png), "-o", str(tmp_path / "sr.png"), "--fx", "476.007", "--cx", "313.683", "--cy",
                     "242.755", "--depth-unit", "0.000125", "--crop", "0.2,1.5")
    assert s["target_px"] is not None and s["raw_nearest_px"] is not None
    # the plain nearest pixel is a stray 0.42 m reading; the target is on the hand 13 cm behind it
    assert np.linalg.norm(s["raw_nearest_m"]) < 0.45 < np.linalg.norm(s["target_m"]) < 0.6


def test_user_errors_are_follow_errors(still: Path, tmp_path: Path) -> None:
    out = str(tmp_path / "x.pcd")
    assert isinstance(invoke_error("filter", str(tmp_path / "nope.pcd"), "-o", out), RecordingError)
    err = invoke_error("filter", str(still), "-o", out, "--sor", "25")
    assert isinstance(err, ConfigError) and "--sor" in err.one_line()
    err = invoke_error("filter", str(still), "-o", out, "--frame", "999")
    assert isinstance(err, RecordingError) and "no frame 999" in err.one_line()
    err = invoke_error("filter", str(still), "-o", out, "--fx", "500")
    assert isinstance(err, ConfigError) and "recordings" in err.one_line()
    img = tmp_path / "d.png"
    from PIL import Image

    Image.fromarray(np.full((48, 64), 1000, np.uint16)).save(img)
    err = invoke_error("filter", str(img), "-o", out)
    assert isinstance(err, ConfigError) and "--fx" in err.one_line()
    Image.fromarray(np.full((48, 64), 10, np.uint8)).save(tmp_path / "e.png")
    assert "8-bit" in invoke_error("filter", str(tmp_path / "e.png"), "-o", out, "--fx", "50", "--cx", "32", "--cy",
                                   "24").one_line()
    (tmp_path / "exists.pcd").write_text("x")
    assert "--force" in invoke_error("filter", str(still), "-o", str(tmp_path / "exists.pcd")).one_line()
    bad_format = run_cli("filter", str(still), "-o", out, "--format", "xml", expect=2)  # click refuses the choice
    assert "--format" in bad_format.output and "binary_compressed" in bad_format.output


def test_unorganized_view_and_bad_profile_key_exit_1_with_one_line(tmp_path: Path) -> None:
    from follow.formats.pcd import write_pcd

    cloud = tmp_path / "u.pcd"
    write_pcd(cloud, np.random.default_rng(0).random((50, 3)).astype(np.float32))
    proc = run_follow("view", str(cloud), "-o", str(tmp_path / "u.png"))
    assert proc.returncode == 1
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "unorganized" in lines[0] and "Traceback" not in proc.stderr
    proc = run_follow("filter", str(cloud), "-o", str(tmp_path / "o.pcd"), "--set", "perception.sor.kk=3")
    assert proc.returncode == 1 and "perception.sor.kk" in proc.stderr
