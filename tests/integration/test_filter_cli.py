"""`follow filter` with PCL-style flags: without --profile only the filters named run, on the whole cloud (the
exact backend), as PCL's tools do; with --profile the profile's depth crop stays. Synthetic clouds always, PCL's
own five_people.pcd when ../shared/data is there."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from follow.formats.pcd import read_pcd, write_pcd
from follow.perception.cloud import crop_depth
from follow.perception.outliers import radius_outlier_mask, statistical_outlier_mask
from follow.perception.voxel import voxel_grid
from tests.conftest import run_cli, run_cli_json, run_follow, shared_data

PCL_NOTE = "off (PCL-style flags without --profile)"


@pytest.fixture(scope="module")
def deep_cloud(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    """An unorganized cloud (m) with depths from 0.3 to 3.0 m: a third of it outside the default 0.5–1.85 m crop,
    plus a few NaN points (not 'valid')."""
    rng = np.random.default_rng(4)
    pts = np.column_stack([rng.uniform(-0.5, 0.5, 6000), rng.uniform(-0.4, 0.4, 6000),
                           rng.uniform(0.3, 3.0, 6000)]).astype(np.float32)
    pts[::500] = np.nan
    path = tmp_path_factory.mktemp("deep") / "deep.pcd"
    write_pcd(path, pts)
    return path, pts[np.isfinite(pts).all(axis=1)]


def test_voxel_alone_keeps_points_beyond_the_default_crop(deep_cloud: tuple[Path, np.ndarray], tmp_path: Path) -> None:
    path, valid = deep_cloud
    out = tmp_path / "v.pcd"
    s = run_cli_json("filter", str(path), "--voxel", "0.01", "-o", str(out))
    assert s["pcl_style"] is True and s["backend"] == "exact"
    assert list(s["stage_points"]) == ["input", "valid", "voxel"]  # no crop stage ran
    assert s["settings"]["crop"] == PCL_NOTE and s["settings"]["voxel"] == "leaf 0.01 m"
    expected = voxel_grid(valid, 0.01)
    got = read_pcd(out).xyz()
    np.testing.assert_array_equal(got, expected)
    assert s["points_written"] == s["stage_points"]["voxel"] == len(expected)
    assert float(got[:, 2].max()) > 2.9 and float(got[:, 2].min()) < 0.35  # both sides of 0.5–1.85 m are kept


def test_a_profile_keeps_its_crop(deep_cloud: tuple[Path, np.ndarray], tmp_path: Path) -> None:
    path, valid = deep_cloud
    out = tmp_path / "p.pcd"
    s = run_cli_json("filter", str(path), "--voxel", "0.01", "--profile", "robust", "-o", str(out))
    assert s["pcl_style"] is False
    assert list(s["stage_points"]) == ["input", "valid", "crop", "voxel"]
    assert s["settings"]["crop"] == "0.5–1.85 m"
    np.testing.assert_array_equal(read_pcd(out).xyz(), voxel_grid(crop_depth(valid, 0.5, 1.85), 0.01))


def test_no_flag_no_profile_is_the_default_profile(deep_cloud: tuple[Path, np.ndarray], tmp_path: Path) -> None:
    path, valid = deep_cloud
    s = run_cli_json("filter", str(path), "-o", str(tmp_path / "d.pcd"))
    assert s["pcl_style"] is False and s["profile"] == "robust"
    assert s["points_written"] == s["stage_points"]["crop"] == len(crop_depth(valid, 0.5, 1.85))


@pytest.mark.parametrize("opts", [["--sor", "10,1.0"], ["--ror", "0.05,3"], ["--voxel", "0.02", "--sor", "8,0.5"]])
def test_outlier_flags_alone_run_on_the_whole_cloud(deep_cloud: tuple[Path, np.ndarray], tmp_path: Path,
                                                    opts: list[str]) -> None:
    path, valid = deep_cloud
    out = tmp_path / "o.pcd"
    s = run_cli_json("filter", str(path), *opts, "-o", str(out))
    pts = valid
    if "--voxel" in opts:
        pts = voxel_grid(pts, 0.02)
    if "--ror" in opts:
        pts = pts[radius_outlier_mask(pts, 0.05, 3)]
    if "--sor" in opts:
        k, mul = opts[opts.index("--sor") + 1].split(",")
        pts = pts[statistical_outlier_mask(pts, int(k), float(mul))]
    np.testing.assert_array_equal(read_pcd(out).xyz(), pts)
    assert s["pcl_style"] is True and "crop" not in s["stage_points"]


def test_crop_given_with_pcl_style_flags_runs(deep_cloud: tuple[Path, np.ndarray], tmp_path: Path) -> None:
    path, valid = deep_cloud
    out = tmp_path / "c.pcd"
    s = run_cli_json("filter", str(path), "--crop", "1.0,2.5", "--voxel", "0.01", "-o", str(out))
    assert s["pcl_style"] is True and s["settings"]["crop"].startswith("1–2.5 m")
    np.testing.assert_array_equal(read_pcd(out).xyz(), voxel_grid(crop_depth(valid, 1.0, 2.5), 0.01))


def test_a_depth_image_with_voxel_alone_keeps_the_far_wall(tmp_path: Path) -> None:
    # organized input: a wall at 2.6 m with a box at 1.2 m in front of it
    depth = np.full((48, 64), 2.6, np.float32)
    depth[10:30, 20:40] = 1.2
    img = tmp_path / "wall.npy"
    np.save(img, depth)
    out = tmp_path / "w.pcd"
    s = run_cli_json("filter", str(img), "--fx", "50", "--cx", "32", "--cy", "24", "--voxel", "0.05", "-o", str(out))
    assert s["pcl_style"] is True and s["backend"] == "exact" and "crop" not in s["stage_points"]
    z = read_pcd(out).xyz()[:, 2]
    assert float(z.max()) > 2.5 and float(z.min()) < 1.3
    cropped = run_cli_json("filter", str(img), "--fx", "50", "--cx", "32", "--cy", "24", "--voxel", "0.05",
                           "--profile", "robust", "-o", str(tmp_path / "c.pcd"))
    assert float(read_pcd(tmp_path / "c.pcd").xyz()[:, 2].max()) < 1.85 and cropped["pcl_style"] is False


def test_the_stage_table_says_what_ran(deep_cloud: tuple[Path, np.ndarray], tmp_path: Path) -> None:
    path, _ = deep_cloud
    out = run_cli("filter", str(path), "--voxel", "0.01", "-o", str(tmp_path / "t.pcd")).stdout
    assert "PCL-style flags" in out and "leaf 0.01 m" in out
    crop_row = next(line for line in out.splitlines() if " crop " in line)
    assert "off (PCL-style flags without --profile)" in crop_row
    out = run_cli("filter", str(path), "--voxel", "0.01", "--profile", "vg", "-o", str(tmp_path / "t2.pcd"),
                  "--force").stdout
    assert "through profile vg" in out and "PCL-style" not in out


@pytest.mark.parametrize(("opts", "word"), [(["--voxel", "abc"], "--voxel"), (["--voxel", "-1"], "leaf_m"),
                                            (["--sor", "25"], "--sor"), (["--voxel", "0.01", "--profile", "nope"],
                                                                          "nope")])
def test_bad_flags_exit_1_with_one_line(deep_cloud: tuple[Path, np.ndarray], tmp_path: Path, opts: list[str],
                                        word: str) -> None:
    path, _ = deep_cloud
    proc = run_follow("filter", str(path), *opts, "-o", str(tmp_path / "x.pcd"))
    assert proc.returncode == 1, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and word in lines[0] and "Traceback" not in proc.stderr


def test_five_people_voxel_equals_pcl_voxel_grid(tmp_path: Path) -> None:
    # PCL 1.13: pcl_voxel_grid five_people.pcd out.pcd -leaf 0.01,0.01,0.01 keeps 115,845 points
    cloud = shared_data("pcl", "five_people.pcd")
    s = run_cli_json("filter", str(cloud), "--voxel", "0.01", "-o", str(tmp_path / "fp.pcd"))
    assert s["pcl_style"] is True and s["points_written"] == s["stage_points"]["voxel"] == 115_845
    # with the profile the old behaviour stays: its 0.5–1.85 m crop first
    s = run_cli_json("filter", str(cloud), "--voxel", "0.01", "--profile", "robust", "-o", str(tmp_path / "fp2.pcd"))
    assert s["points_written"] == 4_716
