"""`follow import` of iai_kinect2 bags (ROS 1 and ROS 2, depth image or PointCloud2) and image sequences → replay."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from follow.cameras.synthetic import render_frame
from follow.formats.mcap_reader import index_mcap, open_recording
from follow.frames import CameraInfo, depth_to_points
from follow.profile import CameraConfig
from tests.conftest import run_cli_json, run_follow

N_FRAMES = 4
T0_S = 1_528_000_000.0  # a 2018 Unix time, like the thesis' bags


def _frames() -> list[Any]:
    cam = CameraConfig(scenario="lissajous", seed=5)
    return [render_frame(cam, k / 30.0) for k in range(N_FRAMES)]


FRAMES = _frames()


def _messages(store: Any, ros1: bool, k: int, with_points: bool) -> dict[str, Any]:
    t = store.types
    frame = FRAMES[k]
    info: CameraInfo = frame.info
    ns = round((T0_S + k / 30.0) * 1e9)
    stamp = t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    hdr = dict(stamp=stamp, frame_id="kinect2_ir_optical_frame")
    header = t["std_msgs/msg/Header"](seq=k, **hdr) if ros1 else t["std_msgs/msg/Header"](**hdr)
    data = frame.depth.astype("<u2").view(np.uint8).reshape(-1)
    out: dict[str, Any] = {"/kinect2/sd/image_depth_rect": t["sensor_msgs/msg/Image"](
        header=header, height=info.height, width=info.width, encoding="16UC1", is_bigendian=0, step=info.width * 2,
        data=data)}
    roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    k9 = info.K.reshape(-1)
    p12 = np.zeros(12)
    p12[[0, 2, 5, 6, 10]] = [info.fx, info.cx, info.fy, info.cy, 1.0]
    names = ("D", "K", "R", "P") if ros1 else ("d", "k", "r", "p")
    arrays = dict(zip(names, (np.zeros(5), k9, np.eye(3).reshape(-1), p12), strict=True))
    out["/kinect2/sd/camera_info"] = t["sensor_msgs/msg/CameraInfo"](
        header=header, height=info.height, width=info.width, distortion_model="plumb_bob", binning_x=0, binning_y=0,
        roi=roi, **arrays)
    if with_points:
        z = frame.depth.astype(np.float32) * np.float32(0.001)
        z[frame.depth == 0] = np.nan
        xyz = depth_to_points(z, info)
        rec = np.zeros(xyz.shape[:2], dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<f4")])
        for i, n in enumerate("xyz"):
            rec[n] = xyz[..., i]
        pf = t["sensor_msgs/msg/PointField"]
        fields = [pf(name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate(("x", "y", "z", "rgb"))]
        out["/kinect2/sd/points"] = t["sensor_msgs/msg/PointCloud2"](
            header=header, height=info.height, width=info.width, fields=fields, is_bigendian=False, point_step=16,
            row_step=16 * info.width, data=rec.view(np.uint8).reshape(-1), is_dense=False)
    return out


def write_ros1_bag(path: Path, topics: tuple[str, ...], with_points: bool = True) -> None:
    """An iai_kinect2-style ROS 1 bag (what the thesis recorded)."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    with Writer(path) as w:
        conns: dict[str, Any] = {}
        for k in range(N_FRAMES):
            for topic, msg in _messages(store, True, k, with_points).items():
                if topic not in topics:
                    continue
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=store)
                w.write(conns[topic], int((T0_S + k / 30.0) * 1e9), store.serialize_ros1(msg, msg.__msgtype__))


def write_ros2_bag(path: Path, storage: str) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=8, storage_plugin=plugin) as w:
        conns: dict[str, Any] = {}
        for k in range(N_FRAMES):
            for topic, msg in _messages(store, False, k, False).items():
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=store)
                w.write(conns[topic], int((T0_S + k / 30.0) * 1e9), store.serialize_cdr(msg, msg.__msgtype__))


ALL = ("/kinect2/sd/image_depth_rect", "/kinect2/sd/camera_info", "/kinect2/sd/points")


def _check_recording(out: Path) -> None:
    """The imported recording holds the original millimetres, intrinsics and stamps, and replays."""
    reader = open_recording(out)
    assert reader.depth_topic == "/kinect2/sd/image_depth_rect"
    frames = list(reader.frames())
    assert len(frames) == N_FRAMES
    for k, frame in enumerate(frames):
        assert frame.depth.dtype == np.uint16
        np.testing.assert_array_equal(frame.depth, FRAMES[k].depth)
        assert frame.stamp_s == pytest.approx(T0_S + k / 30.0, abs=1e-6)
    info = frames[0].info
    ref = FRAMES[0].info
    assert (info.fx, info.fy, info.cx, info.cy) == pytest.approx((ref.fx, ref.fy, ref.cx, ref.cy), abs=1e-3)
    assert info.frame_id == "kinect2_ir_optical_frame"


def test_ros1_bag_depth_image_topic_is_chosen_and_replays(tmp_path: Path) -> None:
    bag = tmp_path / "kinect2.bag"
    write_ros1_bag(bag, ALL)
    out = tmp_path / "imported.mcap"
    summary = run_cli_json("import", str(bag), "-o", str(out))
    assert summary["kind"] == "rosbag1" and summary["frames"] == N_FRAMES
    assert summary["details"]["depth_topic"] == "/kinect2/sd/image_depth_rect"
    assert summary["details"]["info_topic"] == "/kinect2/sd/camera_info"
    _check_recording(out)
    meta = index_mcap(out).metadata["follow"]
    assert meta["importer"] == "rosbag1" and meta["source"] == str(bag)
    replay = run_cli_json("replay", str(out), "-o", str(tmp_path / "run.mcap"))
    assert replay["frames"] == N_FRAMES and replay["targets"] >= N_FRAMES - 1


def test_ros1_points_topic_becomes_the_same_depth(tmp_path: Path) -> None:
    bag = tmp_path / "points.bag"
    write_ros1_bag(bag, ("/kinect2/sd/points",))  # no camera info: intrinsics fitted to the organized cloud
    out = tmp_path / "from_points.mcap"
    summary = run_cli_json("import", str(bag), "-o", str(out))
    assert summary["details"]["depth_topic"] == "/kinect2/sd/points"
    assert summary["details"]["intrinsics_from"] == "fitted to the organized cloud"
    _check_recording(out)


def test_depth_topic_override_picks_the_cloud(tmp_path: Path) -> None:
    bag = tmp_path / "all.bag"
    write_ros1_bag(bag, ALL)
    out = tmp_path / "o.mcap"
    summary = run_cli_json("import", str(bag), "-o", str(out), "--depth-topic", "/kinect2/sd/points")
    assert summary["details"]["depth_topic"] == "/kinect2/sd/points"
    assert summary["details"]["info_topic"] == "/kinect2/sd/camera_info"
    _check_recording(out)
    proc = run_follow("import", str(bag), "-o", str(tmp_path / "x.mcap"), "--depth-topic", "/nope")
    assert proc.returncode == 1 and "/kinect2/sd/points" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bag_folders_import(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / f"bag_{storage}"
    write_ros2_bag(bag, storage)
    out = tmp_path / "o.mcap"
    summary = run_cli_json("import", str(bag), "-o", str(out))
    assert summary["kind"] == "rosbag2" and summary["frames"] == N_FRAMES
    _check_recording(out)


def test_bag_without_camera_info_needs_intrinsics(tmp_path: Path) -> None:
    bag = tmp_path / "noinfo.bag"
    write_ros1_bag(bag, ("/kinect2/sd/image_depth_rect",))
    proc = run_follow("import", str(bag), "-o", str(tmp_path / "x.mcap"))
    assert proc.returncode == 1 and "no CameraInfo" in proc.stderr and "--fx" in proc.stderr
    assert not (tmp_path / "x.mcap").exists()
    ref = FRAMES[0].info
    out = tmp_path / "y.mcap"
    run_cli_json("import", str(bag), "-o", str(out), "--fx", str(ref.fx), "--fy", str(ref.fy), "--cx", str(ref.cx),
                 "--cy", str(ref.cy))
    assert open_recording(out).info.fx == pytest.approx(ref.fx)


def test_tum_sequence_uses_listed_stamps_and_5000_counts_per_metre(tmp_path: Path) -> None:
    (tmp_path / "depth").mkdir()
    lines = ["# depth maps", "# timestamp filename"]
    rng = np.random.default_rng(0)
    images = []
    for k in range(3):
        img = (rng.integers(2500, 20000, size=(48, 64)) * 5).astype(np.uint16)  # whole millimetres at 1/5000 m
        img[0, 0] = 0
        stamp = 1305031102.16 + 0.033 * k
        name = f"depth/{stamp:.6f}.png"
        Image.fromarray(img).save(tmp_path / name)
        lines.append(f"{stamp:.6f} {name}")
        images.append(img)
    (tmp_path / "depth.txt").write_text("\n".join(lines) + "\n")
    out = tmp_path / "tum.mcap"
    summary = run_cli_json("import", str(tmp_path), "-o", str(out), "--fx", "52.5", "--cx", "32", "--cy", "24")
    assert summary["details"]["stamps"] == "list file" and summary["details"]["depth_unit_m"] == "0.0002"
    frames = list(open_recording(out).frames())
    assert [f.stamp_s for f in frames] == pytest.approx([1305031102.16 + 0.033 * k for k in range(3)], abs=1e-6)
    for img, frame in zip(images, frames, strict=True):
        np.testing.assert_allclose(frame.depth_m()[img > 0], img[img > 0] / 5000.0, rtol=1e-6)
        assert np.isnan(frame.depth_m()[0, 0])


def test_sequence_with_other_units_keeps_sub_millimetres_as_metres(tmp_path: Path) -> None:
    img = np.full((10, 12), 8001, np.uint16)  # 1000.125 mm at 0.125 mm per count
    Image.fromarray(img).save(tmp_path / "1.png")
    Image.fromarray(img).save(tmp_path / "2.png")
    out = tmp_path / "o.mcap"
    summary = run_cli_json("import", str(tmp_path), "-o", str(out), "--fx", "10", "--cx", "6", "--cy", "5",
                           "--depth-unit", "0.000125", "--rate", "15")
    assert summary["details"]["stamps"] == "--rate 15 Hz"
    frames = list(open_recording(out).frames())
    assert frames[1].stamp_s == pytest.approx(1 / 15)
    assert frames[0].depth.dtype == np.float32
    np.testing.assert_allclose(frames[0].depth_m(), 1.000125, rtol=1e-6)


def test_sources_without_depth_or_not_importable_are_one_line(tmp_path: Path) -> None:
    bag = tmp_path / "info_only.bag"
    write_ros1_bag(bag, ("/kinect2/sd/camera_info",))
    proc = run_follow("import", str(bag), "-o", str(tmp_path / "x.mcap"))
    assert proc.returncode == 1
    assert "has no depth" in proc.stderr and "/kinect2/sd/camera_info (sensor_msgs/msg/CameraInfo)" in proc.stderr
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 50)
    proc = run_follow("import", str(junk), "-o", str(tmp_path / "y.mcap"))
    assert proc.returncode == 1 and "cannot read" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_import_as_rvl_gives_the_same_frames_as_raw(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    images = []
    for k in range(3):
        img = rng.integers(400, 4500, size=(48, 64)).astype(np.uint16)  # millimetres
        img[5, :7] = 0
        Image.fromarray(img).save(tmp_path / f"{k:03d}.png")
        images.append(img)
    args = ["--fx", "52.5", "--cx", "32", "--cy", "24", "--depth-unit", "0.001"]
    raw, rvl = tmp_path / "raw.mcap", tmp_path / "rvl.mcap"
    run_cli_json("import", str(tmp_path), "-o", str(raw), *args)
    summary = run_cli_json("import", str(tmp_path), "-o", str(rvl), *args, "--depth-format", "rvl")
    assert summary["frames"] == 3
    assert "/kinect2/sd/image_depth_rect/compressedDepth" in index_mcap(rvl).counts
    for img, a, b in zip(images, open_recording(raw).frames(), open_recording(rvl).frames(), strict=True):
        assert b.depth.dtype == np.uint16 and np.array_equal(a.depth, b.depth) and np.array_equal(b.depth, img)


def test_import_as_rvl_refuses_depth_that_is_not_millimetres(tmp_path: Path) -> None:
    img = np.full((48, 64), 8000, np.uint16)  # 1 m at 0.125 mm a count: not whole millimetres everywhere
    img[0, 0] = 8001
    Image.fromarray(img).save(tmp_path / "0.png")
    result = run_follow("import", str(tmp_path), "-o", str(tmp_path / "x.mcap"), "--fx", "50", "--cx", "32",
                        "--cy", "24", "--depth-unit", "0.000125", "--depth-format", "rvl")
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert "rvl stores millimetres only" in result.stderr and "--depth-format raw" in result.stderr
    assert not (tmp_path / "x.mcap").exists()
