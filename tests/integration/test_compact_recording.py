"""`follow record --depth-format rvl`: lossless compressedDepth recordings that replay exactly like raw ones, read by
rosbags as standard ROS 2; foreign CompressedImage depth (rvl, png) replayed and imported; corrupt payloads skipped."""

from __future__ import annotations

import io
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from follow.cameras.synthetic import render_frame
from follow.errors import ConfigError
from follow.formats import depth_codecs, rosmsg
from follow.formats.mcap_reader import index_mcap, iter_messages, open_recording
from follow.formats.mcap_recorder import McapRecorder
from follow.frames import DepthFrame
from follow.profile import CameraConfig
from tests.conftest import run_cli, run_cli_json, run_follow

DEPTH = "/kinect2/sd/image_depth_rect"
RVL_TOPIC = DEPTH + "/compressedDepth"
INFO = "/kinect2/sd/camera_info"


@pytest.fixture(scope="module")
def pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The same 2 s synthetic session recorded raw and as rvl."""
    d = tmp_path_factory.mktemp("compact")
    raw, rvl = d / "raw.mcap", d / "rvl.mcap"
    run_cli("record", "--scenario", "lissajous", "--duration", "2", "--seed", "4", "-o", str(raw))
    run_cli("record", "--scenario", "lissajous", "--duration", "2", "--seed", "4", "--depth-format", "rvl",
            "-o", str(rvl))
    return raw, rvl


def test_rvl_recording_holds_compressed_depth_on_the_image_transport_topic(pair: tuple[Path, Path]) -> None:
    raw, rvl = pair
    index = index_mcap(rvl)
    assert index.topics[RVL_TOPIC] == rosmsg.COMPRESSED_IMAGE and DEPTH not in index.topics
    assert index.topics[INFO] == rosmsg.CAMERA_INFO
    assert index.counts[RVL_TOPIC] == index_mcap(raw).counts[DEPTH] == 60
    meta = index.metadata["follow"]
    assert (meta["depth_format"], meta["depth_topic"], meta["chunk_compression"]) == ("rvl", RVL_TOPIC, "zstd 1")
    assert index_mcap(raw).metadata["follow"]["depth_format"] == "raw"
    formats = {msg.format for _, _, _, msg in iter_messages(rvl, {RVL_TOPIC})}
    assert formats == {"16UC1; compressedDepth rvl"}
    assert rvl.stat().st_size < 0.7 * raw.stat().st_size  # ≈ 121 vs 200 KB a frame


def test_rvl_frames_equal_the_raw_frames_bit_for_bit(pair: tuple[Path, Path]) -> None:
    raw, rvl = pair
    a, b = open_recording(raw), open_recording(rvl)
    assert (b.depth_topic, b.info_topic) == (RVL_TOPIC, INFO)
    assert a.info == b.info
    frames_a, frames_b = list(a.frames()), list(b.frames())
    assert len(frames_a) == len(frames_b) == 60 and b.skipped_frames == 0
    for fa, fb in zip(frames_a, frames_b, strict=True):
        assert fa.stamp_s == fb.stamp_s and fa.depth_unit_m == fb.depth_unit_m == 0.001
        assert fb.depth.dtype == np.uint16
        np.testing.assert_array_equal(fa.depth, fb.depth)


def _targets(run: Path) -> list[tuple[float, float, float, float]]:
    return [(t, m.point.x, m.point.y, m.point.z) for _, _, t, m in iter_messages(run, {"/follow/target"})]


def test_replay_of_rvl_gives_the_same_targets_and_goals_as_raw(pair: tuple[Path, Path], tmp_path: Path) -> None:
    raw, rvl = pair
    out_a, out_b = tmp_path / "run_raw.mcap", tmp_path / "run_rvl.mcap"
    sa = run_cli_json("replay", str(raw), "-o", str(out_a))
    sb = run_cli_json("replay", str(rvl), "-o", str(out_b))
    assert sa["frames"] == sb["frames"] == 60 and sa["targets"] == sb["targets"] > 50
    assert sb["dropped_frames"] == 0
    targets = _targets(out_a)
    assert targets and targets == _targets(out_b)
    goals = [(t, m.pose.position.x, m.pose.position.y, m.pose.position.z)
             for _, _, t, m in iter_messages(out_a, {"/follow/tcp_goal"})]
    assert goals == [(t, m.pose.position.x, m.pose.position.y, m.pose.position.z)
                     for _, _, t, m in iter_messages(out_b, {"/follow/tcp_goal"})]
    ev = run_cli_json("evaluate", str(rvl.with_name("rvl.ref.csv")), str(out_b))
    assert ev == run_cli_json("evaluate", str(raw.with_name("raw.ref.csv")), str(out_a))


def test_rosbags_anyreader_reads_the_rvl_recording(pair: tuple[Path, Path]) -> None:
    from rosbags.highlevel import AnyReader

    _, rvl = pair
    frames = list(open_recording(rvl).frames())
    with AnyReader([rvl], default_typestore=rosmsg.typestore()) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert conns[RVL_TOPIC].msgtype == "sensor_msgs/msg/CompressedImage"
        assert conns[INFO].msgtype == "sensor_msgs/msg/CameraInfo"
        n = 0
        for conn, _, raw in reader.messages(connections=[conns[RVL_TOPIC]]):
            msg: Any = reader.deserialize(raw, conn.msgtype)
            assert msg.format == "16UC1; compressedDepth rvl"
            depth, _ = depth_codecs.decode_compressed_depth(msg.format, msg.data, rosmsg.png16_pixels)
            np.testing.assert_array_equal(depth, frames[n].depth)
            n += 1
        assert n == len(frames)


def test_bad_depth_format_is_a_clear_one_line_error(tmp_path: Path) -> None:
    proc = run_follow("record", "--duration", "0.2", "--depth-format", "zip", "-o", str(tmp_path / "x.mcap"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr  # a usage error: click lists the choices
    assert "--depth-format" in proc.stderr and "rvl" in proc.stderr
    with pytest.raises(ConfigError, match="unknown"), McapRecorder(tmp_path / "y.mcap") as rec:
        rec.write_depth(_frames(1)[0], DEPTH, INFO, "zip")


# ---------------------------------------------------------------- foreign CompressedImage depth
def _frames(n: int) -> list[DepthFrame]:
    cam = CameraConfig(scenario="thesis-xyz", seed=2)
    return [render_frame(cam, k / 30.0) for k in range(n)]


def _png(depth: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(depth).save(buf, format="PNG")
    return buf.getvalue()


def _compressed(rec: McapRecorder, topic: str, frame: DepthFrame, fmt: str, data: bytes) -> None:
    parts = rosmsg.compressed_image_cdr_parts(frame.stamp_s, frame.info.frame_id, fmt, data)
    rec.write_cdr(topic, rosmsg.COMPRESSED_IMAGE, parts, frame.stamp_s)


def _info(rec: McapRecorder, frame: DepthFrame, topic: str = INFO) -> None:
    rec.write_cdr(topic, rosmsg.CAMERA_INFO, rosmsg.camera_info_cdr(frame.info, frame.stamp_s), frame.stamp_s)


def test_corrupt_and_truncated_rvl_payloads_are_skipped_and_counted(tmp_path: Path) -> None:
    frames = _frames(6)
    path = tmp_path / "corrupt.mcap"
    good = [depth_codecs.compressed_depth_rvl(f.depth).tobytes() for f in frames]
    bad = [good[1][: len(good[1]) // 3],  # truncated stream
           good[2][:12] + struct.pack("<II", 512, 424) + b"\xff" * 4000,  # garbage codes
           good[3][:10],  # cut inside the config header
           good[4][:12] + struct.pack("<II", 256, 424) + good[4][20:]]  # a size that disagrees with CameraInfo
    with McapRecorder(path) as rec:
        for k, frame in enumerate(frames):
            _info(rec, frame)
            data = good[k] if k in (0, 5) else bad[k - 1]
            _compressed(rec, RVL_TOPIC, frame, depth_codecs.RVL_FORMAT_16UC1, data)
        _info(rec, frames[5])
        _compressed(rec, RVL_TOPIC, frames[5], "bgr8; jpeg compressed bgr8", b"\xff\xd8not a jpeg")
    reader = open_recording(path)
    kept = list(reader.frames())
    assert [f.stamp_s for f in kept] == pytest.approx([frames[0].stamp_s, frames[5].stamp_s], abs=1e-6)
    np.testing.assert_array_equal(kept[1].depth, frames[5].depth)
    assert reader.skipped_frames == 5
    proc = run_follow("replay", str(path), "-o", str(tmp_path / "run.mcap"), "--json")
    assert proc.returncode == 0 and "Traceback" not in proc.stderr
    assert '"dropped_frames": 5' in proc.stdout
    summary = run_cli_json("import", str(path), "-o", str(tmp_path / "imported.mcap"))
    assert summary["frames"] == 2 and summary["skipped"] == 5


def _iai_kinect2_mcap(path: Path, frames: list[DepthFrame], depth_fmt: str, raw_too: bool = False) -> None:
    """What iai_kinect2 + `ros2 bag record` leaves: compressedDepth depth, a jpeg colour topic, camera infos."""
    with McapRecorder(path) as rec:
        for frame in frames:
            _info(rec, frame)
            _info(rec, frame, "/kinect2/hd/camera_info")
            if depth_fmt.endswith("rvl"):
                data = depth_codecs.compressed_depth_rvl(frame.depth).tobytes()
            else:
                data = struct.pack("<iff", 0, 0.0, 0.0) + _png(frame.depth)
            _compressed(rec, RVL_TOPIC, frame, depth_fmt, data)
            _compressed(rec, "/kinect2/sd/image_color_rect/compressed", frame, "bgr8; jpeg compressed bgr8",
                        b"\xff\xd8\xff\xe0 jpeg")
            if raw_too:
                rec.write_cdr(DEPTH, rosmsg.IMAGE, rosmsg.image_cdr_parts(frame), frame.stamp_s)


@pytest.mark.parametrize("fmt", ["16UC1; compressedDepth rvl", "16UC1; compressedDepth png", "16UC1; compressedDepth"])
def test_foreign_compressed_depth_replays_and_imports(tmp_path: Path, fmt: str) -> None:
    frames = _frames(5)
    path = tmp_path / "iai.mcap"
    _iai_kinect2_mcap(path, frames, fmt)
    reader = open_recording(path)
    assert (reader.depth_topic, reader.info_topic) == (RVL_TOPIC, INFO)  # the sd info, not the hd one
    for got, want in zip(reader.frames(), frames, strict=True):
        np.testing.assert_array_equal(got.depth, want.depth)
    replay = run_cli_json("replay", str(path), "-o", str(tmp_path / "run.mcap"))
    assert replay["frames"] == 5 and replay["dropped_frames"] == 0
    out = tmp_path / "imported.mcap"
    summary = run_cli_json("import", str(path), "-o", str(out))
    assert summary["details"]["depth_topic"] == RVL_TOPIC and summary["details"]["info_topic"] == INFO
    assert summary["details"]["depth_type"] == rosmsg.COMPRESSED_IMAGE and summary["frames"] == 5
    for got, want in zip(open_recording(out).frames(), frames, strict=True):
        np.testing.assert_array_equal(got.depth, want.depth)


def test_raw_image_is_preferred_and_depth_topic_can_name_the_compressed_one(tmp_path: Path) -> None:
    frames = _frames(3)
    path = tmp_path / "both.mcap"
    _iai_kinect2_mcap(path, frames, depth_codecs.RVL_FORMAT_16UC1, raw_too=True)
    assert open_recording(path).depth_topic == DEPTH
    forced = open_recording(path, RVL_TOPIC)
    assert (forced.depth_topic, forced.info_topic) == (RVL_TOPIC, INFO)
    assert len(list(forced.frames())) == 3
    replay = run_cli_json("replay", str(path), "-o", str(tmp_path / "run.mcap"), "--depth-topic", RVL_TOPIC)
    assert replay["frames"] == 3
    summary = run_cli_json("import", str(path), "-o", str(tmp_path / "i.mcap"), "--depth-topic", RVL_TOPIC)
    assert summary["details"]["depth_topic"] == RVL_TOPIC and summary["frames"] == 3
    with pytest.raises(ConfigError, match="not an Image"):
        open_recording(path, INFO)


def test_ros1_bag_with_compressed_depth_png_imports(tmp_path: Path) -> None:
    """The thesis' set-up: iai_kinect2 + `rosbag record` of …/image_depth_rect/compressedDepth (ROS 1, png)."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    t = store.types
    frames = _frames(3)
    bag = tmp_path / "kinect2.bag"
    with Writer(bag) as w:
        conns: dict[str, Any] = {}
        for k, frame in enumerate(frames):
            ns = round((1_528_000_000.0 + frame.stamp_s) * 1e9)
            header = t["std_msgs/msg/Header"](seq=k, stamp=t["builtin_interfaces/msg/Time"](
                sec=ns // 10**9, nanosec=ns % 10**9), frame_id="kinect2_ir_optical_frame")
            i = frame.info
            roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
            msgs = {
                INFO: t["sensor_msgs/msg/CameraInfo"](
                    header=header, height=i.height, width=i.width, distortion_model="plumb_bob", D=np.zeros(5),
                    K=i.K.reshape(-1), R=np.eye(3).reshape(-1), P=np.zeros(12), binning_x=0, binning_y=0, roi=roi),
                RVL_TOPIC: t["sensor_msgs/msg/CompressedImage"](
                    header=header, format="16UC1; compressedDepth",
                    data=np.frombuffer(struct.pack("<iff", 0, 0.0, 0.0) + _png(frame.depth), np.uint8)),
            }
            for topic, msg in msgs.items():
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=store)
                w.write(conns[topic], ns, store.serialize_ros1(msg, msg.__msgtype__))
    out = tmp_path / "imported.mcap"
    summary = run_cli_json("import", str(bag), "-o", str(out))
    assert summary["kind"] == "rosbag1" and summary["frames"] == 3
    assert summary["details"]["depth_topic"] == RVL_TOPIC and summary["details"]["info_topic"] == INFO
    for got, want in zip(open_recording(out).frames(), frames, strict=True):
        np.testing.assert_array_equal(got.depth, want.depth)


@pytest.mark.parametrize("depth_format", ["raw", "rvl"])
def test_every_replayed_frame_carries_its_true_fingertip(tmp_path: Path, depth_format: str) -> None:
    from follow.cameras.scenarios import get_scenario
    from follow.formats.mcap_reader import open_recording

    rec = tmp_path / f"{depth_format}.mcap"
    run_cli("record", "--scenario", "lissajous", "--duration", "1", "--depth-format", depth_format, "-o", str(rec))
    frames = list(open_recording(rec).frames())
    assert len(frames) == 30 and [f.index for f in frames] == list(range(30))
    for f in frames:  # the tip is written after its frame: the reader must still pair them
        assert f.true_tip_m is not None
        assert np.allclose(f.true_tip_m, get_scenario("lissajous").tip_m(f.stamp_s)[0], atol=1e-9)
