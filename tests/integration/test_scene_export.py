"""`export_scene` on a real replayed run (and a foreign MCAP), `view_3d` to an .rrd, and the one-line errors."""

from __future__ import annotations

import subprocess
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from follow.errors import RecordingError
from follow.formats import meshes, rosmsg, scene, urdf
from follow.formats.mcap_reader import index_mcap, iter_messages
from follow.formats.mcap_recorder import McapRecorder
from follow.formats.runlog import JOINTS_TOPIC, TCP_TOPIC
from follow.kinematics import UR5, UR10e
from follow.sessions.export import ExportSummary, export_scene
from tests.conftest import REPO, run_cli, run_cli_json, run_follow


@pytest.fixture(scope="module")
def exported(short_recording: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ExportSummary]:
    """A robust replay of the short recording and its export, clouds from the recording."""
    out = tmp_path_factory.mktemp("scene")
    run = out / "run.mcap"
    run_cli("replay", str(short_recording), "--profile", "robust", "-o", str(run))
    summary = export_scene(run, out / "scene.mcap", depth_recording=short_recording)
    return run, summary


def _raw_by_topic(path: Path) -> dict[str, list[tuple[int, int, bytes]]]:
    out: dict[str, list[tuple[int, int, bytes]]] = defaultdict(list)
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out[channel.topic].append((message.log_time, message.publish_time, bytes(message.data)))
    return out


def _stamp(msg: Any) -> tuple[int, int]:
    return int(msg.header.stamp.sec), int(msg.header.stamp.nanosec)


def _tool_in_base(static: list[Any], tfm: Any) -> np.ndarray:
    tree = {}
    for m in [*static, tfm]:
        for ts in m.transforms:
            tree[ts.child_frame_id] = (ts.header.frame_id, scene.transform_matrix(ts))

    def up(frame: str) -> np.ndarray:
        T = np.eye(4)
        while frame in tree:
            parent, step = tree[frame]
            T = step @ T
            frame = parent
        assert frame == urdf.ROOT_LINK
        return T

    return np.linalg.inv(up(scene.BASE_FRAME)) @ up(urdf.TOOL_FRAME)  # type: ignore[no-any-return]


def test_export_copies_every_message_and_the_metadata(exported: tuple[Path, ExportSummary]) -> None:
    run, summary = exported
    before, after = _raw_by_topic(run), _raw_by_topic(summary.output)
    # a run already carries its scene (run.scene): the export writes those topics anew, everything else is copied
    assert set(summary.replaced_topics) == set(before) & set(summary.scene_messages)
    for topic, messages in before.items():
        if topic not in summary.replaced_topics:
            assert after[topic] == messages, topic
    assert set(after) == set(before) | set(summary.scene_messages)
    assert summary.copied_messages == sum(len(v) for t, v in before.items() if t not in summary.replaced_topics)
    meta_in, meta_out = index_mcap(run).metadata, index_mcap(summary.output).metadata
    assert {k: v for k, v in meta_out.items() if k != "follow.scene"} == meta_in
    assert meta_out["follow.scene"]["joint_topic"] == JOINTS_TOPIC
    # every message decodes with rosbags' typestore
    counts = index_mcap(summary.output).counts
    decoded = sum(1 for _ in iter_messages(summary.output))
    assert decoded == sum(counts.values())


def test_exported_scene_composes_to_the_tcp_pose_at_the_joint_state_stamps(exported: tuple[Path, ExportSummary]) -> None:
    _, summary = exported
    assert summary.model == "UR5" and summary.profile_source == "metadata" and summary.camera == "virtual"
    by_topic: dict[str, list[Any]] = defaultdict(list)
    for topic, _, _, msg in iter_messages(summary.output, {TCP_TOPIC, JOINTS_TOPIC, scene.TF_TOPIC,
                                                            scene.TF_STATIC_TOPIC}):
        by_topic[topic].append(msg)
    tcp = {_stamp(m): m.pose.position for m in by_topic[TCP_TOPIC]}
    joints = {_stamp(m) for m in by_topic[JOINTS_TOPIC]}
    tfs = by_topic[scene.TF_TOPIC]
    assert len(tfs) >= 0.9 * 50 * summary.duration_s
    for tfm in tfs:
        (stamp,) = {_stamp(ts) for ts in tfm.transforms}
        assert stamp in joints
        T = _tool_in_base(by_topic[scene.TF_STATIC_TOPIC], tfm)
        p = tcp[stamp]
        assert np.abs(T[:3, 3] - [p.x, p.y, p.z]).max() < 1e-9


def test_a_replay_run_carries_its_scene_and_it_composes_to_the_tcp_pose(exported: tuple[Path, ExportSummary]) -> None:
    run, summary = exported
    index = index_mcap(run)
    for topic in (scene.ROBOT_DESCRIPTION_TOPIC, scene.TF_STATIC_TOPIC, scene.TF_TOPIC, scene.CLOUD_TOPIC,
                  scene.TARGET_MARKER_TOPIC, scene.GOAL_MARKER_TOPIC):
        assert topic in index.topics, topic
    by_topic: dict[str, list[Any]] = defaultdict(list)
    for topic, _, _, msg in iter_messages(run, {TCP_TOPIC, JOINTS_TOPIC, scene.TF_TOPIC, scene.TF_STATIC_TOPIC}):
        by_topic[topic].append(msg)
    tcp = {_stamp(m): m.pose.position for m in by_topic[TCP_TOPIC]}
    joints = {_stamp(m) for m in by_topic[JOINTS_TOPIC]}
    tfs = by_topic[scene.TF_TOPIC]
    duration_s = summary.duration_s
    assert 0.9 * 50 * duration_s <= len(tfs) <= 50 * duration_s + 2  # run.scene_tf_rate_hz = 50
    for tfm in tfs:
        (stamp,) = {_stamp(ts) for ts in tfm.transforms}
        assert stamp in joints
        p = tcp[stamp]
        assert np.abs(_tool_in_base(by_topic[scene.TF_STATIC_TOPIC], tfm)[:3, 3] - [p.x, p.y, p.z]).max() < 1e-9
    # the clouds at run.scene_cloud_rate_hz (1 Hz), every 8th pixel of a 512 × 424 frame at most
    assert duration_s - 1 <= index.counts[scene.CLOUD_TOPIC] <= duration_s + 1
    # written as the run went, /tf_static and /robot_description are latched as rosbag2 records them
    with open(run, "rb") as f:
        channels = {c.topic: c for c in make_reader(f).get_summary().channels.values()}  # type: ignore[union-attr]
    for topic in scene.LATCHED_TOPICS:
        assert channels[topic].metadata == {"offered_qos_profiles": scene.LATCHED_QOS_YAML}, topic
    assert channels[scene.TF_TOPIC].metadata == {}
    # the export of such a run rebuilds the same scene
    exported_tf = [m for _, _, _, m in iter_messages(summary.output, {scene.TF_TOPIC})]
    assert [_stamp(m.transforms[0]) for m in exported_tf] == [_stamp(m.transforms[0]) for m in tfs]


def test_a_run_without_the_scene(short_recording: Path, tmp_path: Path) -> None:
    run = tmp_path / "bare.mcap"
    run_cli("replay", str(short_recording), "--profile", "robust", "--set", "run.scene=false", "-o", str(run))
    assert not {scene.TF_TOPIC, scene.ROBOT_DESCRIPTION_TOPIC, scene.CLOUD_TOPIC} & set(index_mcap(run).topics)


def test_scene_topics_types_qos_and_cloud(exported: tuple[Path, ExportSummary]) -> None:
    _, summary = exported
    index = index_mcap(summary.output)
    expected = {scene.ROBOT_DESCRIPTION_TOPIC: scene.STRING, scene.TF_STATIC_TOPIC: scene.TF_MESSAGE,
                scene.TF_TOPIC: scene.TF_MESSAGE, scene.CLOUD_TOPIC: scene.POINT_CLOUD2,
                scene.TARGET_MARKER_TOPIC: scene.MARKER, scene.GOAL_MARKER_TOPIC: scene.MARKER}
    if meshes.link_meshes(UR5):
        expected[scene.ROBOT_MESHES_TOPIC] = scene.SCENE_UPDATE
    assert {t: index.topics[t] for t in expected} == expected
    assert index.counts[scene.ROBOT_DESCRIPTION_TOPIC] == 1
    assert index.counts.get(scene.ROBOT_MESHES_TOPIC, 0) == (1 if meshes.link_meshes(UR5) else 0)
    with open(summary.output, "rb") as f:
        channels = {c.topic: c for c in make_reader(f).get_summary().channels.values()}  # type: ignore[union-attr]
    for topic in scene.LATCHED_TOPICS:
        assert "durability: 1" in channels[topic].metadata["offered_qos_profiles"]
    # 3 s of depth at 30 Hz (the run goes on 0.5 s past the last frame): every third frame at 10 Hz
    assert summary.clouds_from and index.counts[scene.CLOUD_TOPIC] == 30
    for _, _, _, cloud in iter_messages(summary.output, {scene.CLOUD_TOPIC}):
        pts = scene.cloud_points(cloud)
        assert cloud.header.frame_id == summary.camera_frame
        assert len(pts) > 1000 and np.all(np.isfinite(pts)) and np.all(pts[:, 2] > 0)
        break
    # the bytes the scene adds: /tf at 50 Hz on the 500 Hz run
    per_s = summary.scene_bytes[scene.TF_TOPIC] / summary.duration_s
    assert 0.9 * 50 * 636 < per_s < 1.1 * 50 * 636


def test_an_export_exports_again_to_the_same_scene(exported: tuple[Path, ExportSummary], tmp_path: Path) -> None:
    _, summary = exported
    again = export_scene(summary.output, tmp_path / "again.mcap", depth_recording=summary.clouds_from)
    assert set(again.replaced_topics) == set(summary.scene_messages)
    assert again.scene_messages == summary.scene_messages


def test_copy_depth_puts_the_recordings_frames_beside_the_scene(exported: tuple[Path, ExportSummary],
                                                                short_recording: Path, tmp_path: Path) -> None:
    run, _ = exported
    summary = export_scene(run, tmp_path / "with_depth.mcap", depth_recording=short_recording, copy_depth=True)
    counts = index_mcap(summary.output).counts
    source = index_mcap(short_recording).counts
    assert counts["/kinect2/sd/image_depth_rect"] == source["/kinect2/sd/image_depth_rect"] == 90
    assert counts["/kinect2/sd/camera_info"] == 90
    (_, _, _, copied), = list(iter_messages(summary.output, {"/kinect2/sd/image_depth_rect"}))[:1]
    (_, _, _, original), = list(iter_messages(short_recording, {"/kinect2/sd/image_depth_rect"}))[:1]
    assert _stamp(copied) == _stamp(original) and copied.encoding == original.encoding
    assert np.array_equal(np.asarray(copied.data), np.asarray(original.data))


def test_refusals_are_one_line(short_recording: Path, exported: tuple[Path, ExportSummary], tmp_path: Path) -> None:
    with pytest.raises(RecordingError) as exc:
        export_scene(short_recording, tmp_path / "x.mcap")
    text = exc.value.one_line()
    assert "\n" not in text and "no joint states" in text and "shoulder_pan_joint" in text
    assert not (tmp_path / "x.mcap").exists()
    run, _ = exported
    with pytest.raises(RecordingError, match="overwrite its input"):
        export_scene(run, run, force=True)
    with pytest.raises(RecordingError, match="already exists"):
        export_scene(run, run.with_name("scene.mcap"))


def test_a_foreign_mcap_with_prefixed_shuffled_ur_joints(tmp_path: Path) -> None:
    src = tmp_path / "foreign.mcap"
    names = ["ur_wrist_3_joint", "ur_elbow_joint", "gripper_joint", "ur_shoulder_pan_joint", "ur_wrist_1_joint",
             "ur_shoulder_lift_joint", "ur_wrist_2_joint"]
    ur_index = [names.index("ur_" + n) for n in rosmsg.UR_JOINT_NAMES]
    rng = np.random.default_rng(4)
    qs = []
    with McapRecorder(src) as rec:
        for k in range(200):
            t = 1_700_000_000.0 + k * 0.008  # 125 Hz, epoch stamps
            position = rng.uniform(-3.0, 3.0, len(names))
            qs.append(position[ur_index])
            rec.write("/joint_states", rosmsg.JOINT_STATE, rosmsg.joint_state_msg(t, position, names=tuple(names)), t)
    summary = export_scene(src, tmp_path / "out.mcap", model="UR10e", joint_rate_hz=0)
    assert summary.joint_topic == "/joint_states" and summary.model == "UR10e" and summary.camera == "none"
    static = [m for _, _, _, m in iter_messages(summary.output, {scene.TF_STATIC_TOPIC})]
    tfs = [m for _, _, _, m in iter_messages(summary.output, {scene.TF_TOPIC})]
    assert len(tfs) == 200
    for q, tfm in zip(qs, tfs, strict=True):
        assert np.abs(_tool_in_base(static, tfm) - UR10e.fk(q)).max() < 1e-9


def test_view_3d_writes_an_rrd_with_the_scene(exported: tuple[Path, ExportSummary], short_recording: Path,
                                              tmp_path: Path) -> None:
    pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    from follow.sessions import view3d

    run, _ = exported
    rrd = view3d.view_3d(run, tmp_path / "run.rrd", depth_recording=short_recording)
    assert rrd is not None and rrd.stat().st_size > 100_000
    rows: dict[str, int] = defaultdict(int)
    for chunk in RrdReader(rrd).stream():
        rows[chunk.entity_path] += chunk.num_rows
    for entity in (view3d.ENTITY_CLOUD, view3d.ENTITY_TARGET, view3d.ENTITY_GOAL, view3d.ENTITY_TCP,
                   view3d.ENTITY_TRAIL, *(f"{view3d.ENTITY_JOINTS}/{n}" for n in rosmsg.UR_JOINT_NAMES)):
        assert rows.get("/" + entity, 0) > 1, entity
    link_meshes = meshes.link_meshes(UR5)
    # UR's meshes on the links when example-robot-data is installed, else the URDF's primitives
    assert any(e.startswith(f"/{view3d.ENTITY_ROBOT}/") and "visual" in e for e in rows) == (not link_meshes)
    for mesh in link_meshes:
        for chunk in RrdReader(rrd).stream():
            if chunk.entity_path != f"/{view3d.ENTITY_MESHES}/{mesh.link}":
                continue
            for row in chunk.to_record_batch().to_pylist():
                if row.get("Mesh3D:vertex_positions") is not None:
                    got = np.asarray(row["Mesh3D:vertex_positions"], dtype=np.float64)
                    assert np.abs(got - mesh.vertices_in_link()).max() < 1e-6  # float32 in the .rrd
                    assert np.array_equal(np.asarray(row["Mesh3D:triangle_indices"]), mesh.triangles)
                if row.get("CoordinateFrame:frame") is not None:
                    assert row["CoordinateFrame:frame"] == [mesh.link]
        assert rows[f"/{view3d.ENTITY_MESHES}/{mesh.link}"] >= 1
    assert rows[f"/{view3d.ENTITY_JOINTS}/elbow_joint"] >= 0.9 * 50 * 3.0
    # read back headlessly: each joint transform is the URDF joint's origin turned by the angle logged at its time
    from follow.geometry import quat_to_matrix

    logged = [(round(rosmsg.stamp_of(m) * 1e9), np.asarray(m.position)) for _, _, _, m in iter_messages(run, {JOINTS_TOPIC})]
    t0_ns = logged[0][0]
    angle_at = {t: q for t, q in logged}
    checked = 0
    for i, joint in enumerate(urdf.revolute_joints(UR5)):
        for chunk in RrdReader(rrd).stream():
            if chunk.entity_path != f"/{view3d.ENTITY_JOINTS}/{joint.name}" or chunk.is_static:
                continue
            for row in chunk.to_record_batch().to_pylist():
                q = angle_at[t0_ns + round(row["time"].total_seconds() * 1e9)]
                want = joint.transform(q[i])
                (x, y, z, w), = row["Transform3D:quaternion"]
                assert np.abs(quat_to_matrix(x, y, z, w) - want[:3, :3]).max() < 1e-6  # float32 in the .rrd
                assert np.abs(np.asarray(row["Transform3D:translation"][0]) - want[:3, 3]).max() < 1e-6
                checked += 1
    assert checked >= 6 * 0.9 * 50 * 3.0


def test_view_3d_without_rerun_is_one_line(tmp_path: Path) -> None:
    code = ("import sys; sys.modules['rerun'] = None\n"
            "from follow.errors import FollowError\n"
            "from follow.sessions.view3d import view_3d\n"
            "try:\n    view_3d('missing.mcap', 'out.rrd')\n"
            "except FollowError as exc:\n    print(exc.one_line()); sys.exit(3)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert done.returncode == 3, done.stderr
    lines = done.stdout.strip().splitlines()
    assert len(lines) == 1 and "pip install 'follow[rerun]'" in lines[0] and "rerun-sdk" in lines[0]


# ---------------------------------------------------------------- the commands
def test_follow_export_and_view_3d_commands(exported: tuple[Path, ExportSummary], short_recording: Path,
                                            tmp_path: Path) -> None:
    run = exported[0]
    out = tmp_path / "scene.mcap"
    summary = run_cli_json("export", str(run), "-o", str(out), "--depth-recording", str(short_recording))
    assert summary["scene_messages"]["/tf"] > 0 and summary["scene_messages"]["/robot_description"] == 1
    topics = index_mcap(out).topics
    assert topics["/tf"] == "tf2_msgs/msg/TFMessage" and topics["/robot_description"] == "std_msgs/msg/String"
    assert topics["/follow/tcp_pose"] == rosmsg.POSE_STAMPED  # the run's own topics are still there
    again = run_follow("export", str(run), "-o", str(out))
    assert again.returncode == 1 and "--force" in again.stderr and again.stderr.strip().count("\n") == 0
    no_joints = run_follow("export", str(short_recording), "-o", str(tmp_path / "x.mcap"))
    assert no_joints.returncode == 1 and "joint states" in no_joints.stderr
    assert no_joints.stderr.strip().count("\n") == 0 and "Traceback" not in no_joints.stderr
    rrd = tmp_path / "run.rrd"
    saved = run_cli_json("view", str(run), "--3d", "-o", str(rrd))
    assert saved["rrd"] == str(rrd) and rrd.stat().st_size > 10_000
    usage = run_follow("view", str(run))
    assert usage.returncode == 2 and "-o/--output" in usage.stderr


def test_rosbags_anyreader_reads_every_scene_topic(exported: tuple[Path, ExportSummary]) -> None:
    from rosbags.highlevel import AnyReader

    _, summary = exported
    counts: dict[str, int] = defaultdict(int)
    with AnyReader([summary.output], default_typestore=rosmsg.typestore()) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] += 1
    assert counts == index_mcap(summary.output).counts  # every message of every topic, scene ones included
    assert all(counts[t] > 0 for t in summary.scene_messages)
