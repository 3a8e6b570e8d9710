"""`follow replay foreign.mcap` and `follow import foreign.mcap` choose the same depth and CameraInfo topics: one rule
(:func:`follow.formats.mcap_reader.choose_depth_topic`), whichever reader applies it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from follow.errors import FollowError
from follow.formats import rosmsg
from follow.formats.mcap_reader import open_recording
from follow.formats.mcap_recorder import McapRecorder
from follow.frames import CameraInfo, DepthFrame, depth_to_points
from follow.importers import open_source
from tests.conftest import run_cli_json, run_follow

IMAGE, COMPRESSED, INFO, CLOUD = rosmsg.IMAGE, rosmsg.COMPRESSED_IMAGE, rosmsg.CAMERA_INFO, rosmsg.POINT_CLOUD2
CAM = CameraInfo(8, 6, 6.0, 6.0, 3.5, 2.5, frame_id="cam")
FRAME = DepthFrame(0.5, np.full((6, 8), 900, np.uint16), 0.001, CAM)

TOPIC_SETS: dict[str, dict[str, str]] = {
    "raw Image only": {"/camera/depth/image_rect_raw": IMAGE, "/camera/depth/camera_info": INFO},
    "compressedDepth only": {"/camera/depth/image_rect_raw/compressedDepth": COMPRESSED,
                             "/camera/depth/camera_info": INFO},
    "both": {"/camera/depth/image_rect_raw": IMAGE, "/camera/depth/image_rect_raw/compressedDepth": COMPRESSED,
             "/camera/depth/camera_info": INFO},
    "several Images": {"/left/depth/image": IMAGE, "/right/depth/image": IMAGE, "/left/camera_info": INFO,
                       "/right/camera_info": INFO},
    "iai_kinect2 names": {"/kinect2/sd/image_depth": IMAGE, "/kinect2/sd/image_depth_rect": IMAGE,
                          "/kinect2/qhd/image_depth_rect": IMAGE,
                          "/kinect2/sd/image_depth_rect/compressedDepth": COMPRESSED, "/kinect2/sd/points": CLOUD,
                          "/kinect2/qhd/camera_info": INFO, "/kinect2/sd/camera_info": INFO},
    "iai_kinect2 compressedDepth": {"/kinect2/sd/image_depth_rect/compressedDepth": COMPRESSED,
                                    "/kinect2/hd/image_depth_rect/compressedDepth": COMPRESSED,
                                    "/kinect2/sd/points": CLOUD, "/kinect2/sd/camera_info": INFO,
                                    "/kinect2/hd/camera_info": INFO},
    "PointCloud2 only": {"/kinect2/sd/points": CLOUD},
    "one Image not named as depth": {"/image": IMAGE, "/camera_info": INFO},
}


def _cloud_msg() -> object:
    t = rosmsg.typestore().types
    xyz = depth_to_points(FRAME.depth_m(), CAM).astype("<f4")
    fields = [t["sensor_msgs/msg/PointField"](name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate("xyz")]
    return t[CLOUD](header=rosmsg._header(FRAME.stamp_s, "cam"), height=CAM.height, width=CAM.width, fields=fields,
                    is_bigendian=False, point_step=12, row_step=12 * CAM.width,
                    data=np.ascontiguousarray(xyz).view(np.uint8).reshape(-1), is_dense=False)


def write_mcap(path: Path, topics: dict[str, str]) -> None:
    """One message on each topic: a 16UC1 Image, an rvl compressedDepth, a CameraInfo or an organized cloud."""
    with McapRecorder(path) as rec:
        for topic, typename in topics.items():
            if typename == INFO:
                rec.write(topic, INFO, rosmsg.camera_info_msg(CAM, FRAME.stamp_s), FRAME.stamp_s)
        for topic, typename in topics.items():
            if typename == IMAGE:
                rec.write(topic, IMAGE, rosmsg.image_msg(FRAME), FRAME.stamp_s)
            elif typename == COMPRESSED:
                rec.write_cdr(topic, COMPRESSED, rosmsg.compressed_depth_rvl_parts(FRAME), FRAME.stamp_s)
            elif typename == CLOUD:
                rec.write(topic, CLOUD, _cloud_msg(), FRAME.stamp_s)


def replay_choice(path: Path) -> tuple[str, str | None] | str:
    """The (depth, info) topics `follow replay` reads an MCAP through, or the one-line refusal."""
    try:
        reader = open_recording(path)
    except FollowError as exc:
        return exc.one_line()
    return reader.depth_topic, reader.info_topic


def import_choice(path: Path) -> tuple[str, str | None] | str:
    """The (depth, info) topics `follow import` converts, or the one-line refusal."""
    try:
        details = open_source(path).details
    except FollowError as exc:
        return exc.one_line()
    return details["depth_topic"], details["info_topic"] or None


@pytest.mark.parametrize("name", list(TOPIC_SETS))
def test_replay_and_import_choose_the_same_topics(tmp_path: Path, name: str) -> None:
    path = tmp_path / "foreign.mcap"
    write_mcap(path, TOPIC_SETS[name])
    replay, imported = replay_choice(path), import_choice(path)
    if name == "several Images":  # both refuse, naming the candidates and --depth-topic
        assert replay == imported and isinstance(replay, str)
        assert "/left/depth/image, /right/depth/image" in replay and "--depth-topic" in replay
    elif name == "PointCloud2 only":  # the importer converts the cloud that replay names when it refuses it
        assert imported == ("/kinect2/sd/points", None)
        assert isinstance(replay, str) and "PointCloud2 (/kinect2/sd/points)" in replay and "follow import" in replay
    else:
        assert replay == imported and not isinstance(replay, str), (replay, imported)


def test_the_chosen_topics(tmp_path: Path) -> None:
    expected = {
        "raw Image only": ("/camera/depth/image_rect_raw", "/camera/depth/camera_info"),
        "compressedDepth only": ("/camera/depth/image_rect_raw/compressedDepth", "/camera/depth/camera_info"),
        "both": ("/camera/depth/image_rect_raw", "/camera/depth/camera_info"),
        "iai_kinect2 names": ("/kinect2/sd/image_depth_rect", "/kinect2/sd/camera_info"),
        "iai_kinect2 compressedDepth": ("/kinect2/sd/image_depth_rect/compressedDepth", "/kinect2/sd/camera_info"),
        "one Image not named as depth": ("/image", "/camera_info"),
    }
    for name, topics in expected.items():
        path = tmp_path / f"{len(name)}.mcap"
        write_mcap(path, TOPIC_SETS[name])
        assert replay_choice(path) == topics, name


def test_replay_and_import_of_iai_kinect2_topics_give_the_same_frames(tmp_path: Path) -> None:
    """Several depth images (iai_kinect2's sd/qhd): replay no longer refuses what import converts."""
    path = tmp_path / "kinect2.mcap"
    write_mcap(path, TOPIC_SETS["iai_kinect2 names"])
    summary = run_cli_json("import", str(path), "-o", str(tmp_path / "rec.mcap"))
    assert summary["details"]["depth_topic"] == "/kinect2/sd/image_depth_rect" and summary["frames"] == 1
    direct = run_cli_json("replay", str(path), "-o", str(tmp_path / "direct.mcap"))
    imported = run_cli_json("replay", str(tmp_path / "rec.mcap"), "-o", str(tmp_path / "via_import.mcap"))
    assert direct["frames"] == imported["frames"] == 1


def test_replay_of_a_cloud_mcap_says_to_import_it(tmp_path: Path) -> None:
    path = tmp_path / "cloud.mcap"
    write_mcap(path, TOPIC_SETS["PointCloud2 only"])
    proc = run_follow("replay", str(path), "-o", str(tmp_path / "run.mcap"))
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "PointCloud2" in proc.stderr and "follow import" in proc.stderr
    summary = run_cli_json("import", str(path), "-o", str(tmp_path / "rec.mcap"))
    assert summary["frames"] == 1 and summary["details"]["intrinsics_from"] == "fitted to the organized cloud"
