"""The 3-D scene messages: /tf_static + /tf compose to the logged TCP at the joint states' own stamps, each joint
transform is the URDF origin turned by the logged angle, the direct CDR equals rosbags', the rate limits, the
camera frame (extrinsic, or the relative mapping's virtual camera that puts the target on the goal)."""

from __future__ import annotations

import dataclasses
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from follow.formats import rosmsg, scene, urdf
from follow.formats.mcap_reader import iter_messages
from follow.formats.mcap_recorder import McapRecorder
from follow.formats.runlog import JOINTS_TOPIC, TCP_TOPIC
from follow.kinematics import MODELS, UR5, UR10e, URModel
from follow.mapping import TargetMapper
from follow.profile import Profile

Q_START = np.radians([30.0, -90.0, 90.0, -90.0, -90.0, 0.0])


def _stamp(msg: Any) -> tuple[int, int]:
    return int(msg.header.stamp.sec), int(msg.header.stamp.nanosec)


def _rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    M = Ra.T @ Rb
    return float(math.atan2(np.linalg.norm(M - M.T) / (2.0 * math.sqrt(2.0)), (np.trace(M) - 1.0) / 2.0))


def _joints(t: np.ndarray) -> np.ndarray:
    """A smooth joint trajectory (rad) around the start pose."""
    return Q_START[None, :] + 0.4 * np.sin(np.outer(t, [1.1, 0.7, 1.3, 0.9, 1.7, 2.3]) + np.arange(6))


def _write_run(path: Path, model: URModel, t0_s: float, seconds: float = 1.0, rate_hz: float = 500.0,
               joint_rate_hz: float = 50.0, profile: Profile | None = None,
               targets: np.ndarray | None = None) -> scene.SceneWriter:
    """What RunLog writes each cycle (joint states, TCP pose) plus the scene, as a run with the scene wired in."""
    n = round(seconds * rate_hz)
    t = t0_s + np.arange(n) / rate_hz
    q = _joints(t - t0_s)
    with McapRecorder(path) as rec:
        writer = scene.SceneWriter(rec, profile, model, joint_rate_hz=joint_rate_hz)
        writer.start(float(t[0]))
        for k in range(n):
            rec.write_pose(TCP_TOPIC, float(t[k]), model.fk(q[k]), "base")
            rec.write_joints(JOINTS_TOPIC, float(t[k]), q[k])
            writer.joint_state(float(t[k]), q[k])
            if targets is not None and k % 17 == 0:
                writer.target(float(t[k]), targets[(k // 17) % len(targets)])
    return writer


def _read(path: Path) -> dict[str, list[tuple[float, Any]]]:
    out: dict[str, list[tuple[float, Any]]] = {}
    for topic, _, log_s, msg in iter_messages(path):
        out.setdefault(topic, []).append((log_s, msg))
    return out


def _tree(static: list[Any], dynamic: list[Any]) -> dict[str, tuple[str, np.ndarray]]:
    tree: dict[str, tuple[str, np.ndarray]] = {}
    for tfm in [*static, *dynamic]:
        for ts in tfm.transforms:
            tree[ts.child_frame_id] = (ts.header.frame_id, scene.transform_matrix(ts))
    return tree


def _in_root(tree: dict[str, tuple[str, np.ndarray]], frame: str) -> tuple[str, np.ndarray]:
    T = np.eye(4)
    while frame in tree:
        parent, step = tree[frame]
        T = step @ T
        frame = parent
    return frame, T


def _compose(tree: dict[str, tuple[str, np.ndarray]], parent: str, child: str) -> np.ndarray:
    root_a, A = _in_root(tree, parent)
    root_b, B = _in_root(tree, child)
    assert root_a == root_b, f"{parent} and {child} are in different trees"
    return np.linalg.inv(A) @ B  # type: ignore[no-any-return]


# ---------------------------------------------------------------- CDR
@pytest.mark.parametrize("name", list(MODELS))
def test_direct_tf_cdr_equals_rosbags(name: str) -> None:
    model = MODELS[name]
    rng = np.random.default_rng(2)
    for ns in (0, 1, 999_999_999, 1_700_000_000_123_456_789):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, 6)
        expected = rosmsg.serialize(scene.tf_message(scene.joint_transforms(model, ns, q)), scene.TF_MESSAGE)
        assert scene.joint_tf_cdr(model, ns, q) == expected


@pytest.mark.parametrize("n", [0, 1, 7, 1000])
@pytest.mark.parametrize("frame", ["k", "kinect2_ir_optical_frame", "abc"])
def test_direct_cloud_cdr_equals_rosbags(n: int, frame: str) -> None:
    pts = np.random.default_rng(n).normal(size=(n, 3))
    ns = 1_234_567_890_123
    assert scene.cloud_cdr(ns, frame, pts) == rosmsg.serialize(scene.cloud_msg(ns, frame, pts), scene.POINT_CLOUD2)
    back = scene.cloud_points(rosmsg.deserialize(scene.cloud_cdr(ns, frame, pts), scene.POINT_CLOUD2))
    assert np.array_equal(back, pts.astype(np.float32).astype(np.float64))


@pytest.mark.parametrize("frame,ns_name", [("base", "goal"), ("kinect2_ir_optical_frame", "target"), ("c", "t")])
def test_marker_cdr_from_the_template_equals_rosbags(frame: str, ns_name: str) -> None:
    for ns, p in ((0, [0.0, 0.0, 0.0]), (1_700_000_000_000_000_001, [0.1, -0.25, 1.5]), (5, [-3.0, 2.0, 1e-9])):
        expected = rosmsg.serialize(scene.sphere_marker(ns, frame, ns_name, np.array(p), 0.03, (1.0, 0.5, 0.0, 0.9)),
                                    scene.MARKER)
        assert scene.sphere_marker_cdr(ns, frame, ns_name, np.array(p), 0.03, (1.0, 0.5, 0.0, 0.9)) == expected


# ---------------------------------------------------------------- the acceptance check
@pytest.mark.parametrize("model,t0", [(UR5, 0.0), (UR5, 1_700_000_000.25), (UR10e, 12.5)])
def test_tf_static_and_tf_compose_to_the_tcp_pose_at_the_same_stamps(tmp_path: Path, model: URModel, t0: float) -> None:
    path = tmp_path / "run.mcap"
    _write_run(path, model, t0)
    topics = _read(path)
    tcp = {_stamp(m): m for _, m in topics[TCP_TOPIC]}
    joint_stamps = {_stamp(m) for _, m in topics[JOINTS_TOPIC]}
    static = [m for _, m in topics[scene.TF_STATIC_TOPIC]]
    assert len(topics[scene.TF_TOPIC]) >= 50
    for _, tfm in topics[scene.TF_TOPIC]:
        stamps = {_stamp(ts) for ts in tfm.transforms}
        assert len(stamps) == 1
        stamp = stamps.pop()
        assert stamp in joint_stamps  # stamped exactly as a joint state
        T = _compose(_tree(static, [tfm]), scene.BASE_FRAME, urdf.TOOL_FRAME)
        pose = tcp[stamp].pose
        assert np.abs(T[:3, 3] - [pose.position.x, pose.position.y, pose.position.z]).max() < 1e-9
        o = pose.orientation
        R_logged = scene.transform_matrix(rosmsg.typestore().types["geometry_msgs/msg/Transform"](
            translation=rosmsg.typestore().types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
            rotation=o))[:3, :3]
        assert _rotation_angle(T[:3, :3], R_logged) < 1e-9


def _urdf_origins(text: str) -> dict[str, tuple[str, str, np.ndarray]]:
    """joint name → (parent, child, T_origin), read from the URDF text itself (not from follow.formats.urdf)."""
    out = {}
    for joint in ET.fromstring(text).iter("joint"):
        origin = joint.find("origin")
        assert origin is not None
        xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()]
        rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
        T = np.eye(4)
        T[:3, :3] = urdf.rpy_matrix(*rpy)
        T[:3, 3] = xyz
        parent, child = joint.find("parent"), joint.find("child")
        assert parent is not None and child is not None
        out[str(joint.get("name"))] = (str(parent.get("link")), str(child.get("link")), T)
    return out


def _rz(q: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[math.cos(q), -math.sin(q)], [math.sin(q), math.cos(q)]]
    return T


def test_each_tf_joint_is_the_urdf_origin_turned_by_the_logged_angle(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write_run(path, UR5, 3.0)
    topics = _read(path)
    (_, description), = topics[scene.ROBOT_DESCRIPTION_TOPIC]
    origins = _urdf_origins(description.data)
    by_child = {child: (name, parent, T) for name, (parent, child, T) in origins.items()}
    joints = {_stamp(m): m for _, m in topics[JOINTS_TOPIC]}
    for _, tfm in topics[scene.TF_TOPIC]:
        assert len(tfm.transforms) == 6
        for ts in tfm.transforms:
            name, parent, T_origin = by_child[ts.child_frame_id]
            assert ts.header.frame_id == parent
            js = joints[_stamp(ts)]
            q = float(np.asarray(js.position)[list(js.name).index(name)])
            assert np.abs(scene.transform_matrix(ts) - T_origin @ _rz(q)).max() < 1e-12
    # the fixed joints are on /tf_static, each once
    (_, static), = topics[scene.TF_STATIC_TOPIC]
    fixed = {name for name, (p, c, _) in origins.items() if c in {ts.child_frame_id for ts in static.transforms}}
    assert fixed == {j.name for j in urdf.fixed_joints(UR5)}


def test_one_tree_no_leading_slash_static_before_the_first_stamp(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write_run(path, UR5, 7.0, targets=np.array([[0.05, 0.02, 1.0], [0.1, 0.0, 0.9]]))
    topics = _read(path)
    first_stamp = min(s + ns * 1e-9 for s, ns in (_stamp(m) for _, m in topics[JOINTS_TOPIC]))
    assert topics[scene.TF_STATIC_TOPIC][0][0] <= first_stamp
    assert topics[scene.ROBOT_DESCRIPTION_TOPIC][0][0] <= first_stamp
    parents: dict[str, str] = {}
    for topic in (scene.TF_STATIC_TOPIC, scene.TF_TOPIC):
        for _, tfm in topics[topic]:
            for ts in tfm.transforms:
                assert not ts.header.frame_id.startswith("/") and not ts.child_frame_id.startswith("/")
                assert parents.setdefault(ts.child_frame_id, ts.header.frame_id) == ts.header.frame_id
    roots = {p for p in parents.values() if p not in parents}
    assert roots == {urdf.ROOT_LINK}
    # the second /tf_static (the virtual camera, at the first target) repeats every static transform
    assert len(topics[scene.TF_STATIC_TOPIC]) == 2
    first, second = (m for _, m in topics[scene.TF_STATIC_TOPIC])
    assert {ts.child_frame_id for ts in first.transforms} < {ts.child_frame_id for ts in second.transforms}


# ---------------------------------------------------------------- rates and size
def test_joint_rate_limit_and_the_bytes_per_second_it_adds_on_a_500_hz_run(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    writer = _write_run(path, UR5, 0.0, seconds=2.0, rate_hz=500.0, joint_rate_hz=50.0)
    stamps = [s + ns * 1e-9 for s, ns in (_stamp(m.transforms[0]) for _, m in _read(path)[scene.TF_TOPIC])]
    gaps = np.diff(stamps)
    assert len(stamps) == 100
    assert gaps.min() >= 0.0198 and gaps.max() <= 0.0202
    per_s = writer.bytes_per_s(2.0)[scene.TF_TOPIC]
    assert per_s == pytest.approx(50 * 636, rel=0.02)  # 6 transforms of UR names: 636 B a message
    every = _write_run(tmp_path / "all.mcap", UR5, 0.0, seconds=0.1, joint_rate_hz=0.0)
    assert every.messages[scene.TF_TOPIC] == 50


class _Sink:
    def __init__(self) -> None:
        self.out: list[tuple[str, str, bytes, float]] = []

    def write_cdr(self, topic: str, typename: str, data: bytes, stamp_s: float) -> None:
        self.out.append((topic, typename, data, stamp_s))

    def of(self, topic: str) -> list[Any]:
        return [rosmsg.deserialize(d, t) for top, t, d, _ in self.out if top == topic]


def test_cloud_decimation_rate_and_cap() -> None:
    sink = _Sink()
    writer = scene.SceneWriter(sink, cloud_rate_hz=10.0, cloud_stride=4, cloud_max_points=100_000)
    organised = np.random.default_rng(0).uniform(0.5, 2.0, size=(424, 512, 3)).astype(np.float32)
    organised[::2, ::8] = np.nan
    for k in range(30):  # 30 Hz frames for 1 s
        writer.cloud(k / 30.0, organised)
    clouds = sink.of(scene.CLOUD_TOPIC)
    assert len(clouds) == 10
    kept = organised[::4, ::4].reshape(-1, 3)
    kept = kept[np.all(np.isfinite(kept), axis=1)]
    pts = scene.cloud_points(clouds[0])
    assert np.array_equal(pts, kept.astype(np.float64))
    assert clouds[0].header.frame_id == scene.DEFAULT_CAMERA_FRAME and clouds[0].is_dense
    capped = scene.SceneWriter(_Sink(), cloud_stride=1, cloud_max_points=1000).decimate(organised.reshape(-1, 3))
    assert 500 <= len(capped) <= 1000 and np.all(np.isfinite(capped))
    flat = scene.SceneWriter(_Sink(), cloud_stride=2).decimate(np.ones((100, 3)))
    assert len(flat) == 25


def test_target_none_deletes_the_sphere_and_goal_takes_a_pose() -> None:
    sink = _Sink()
    writer = scene.SceneWriter(sink)
    writer.target(0.0, None)  # nothing shown yet: nothing to delete
    writer.target(0.1, np.array([0.0, 0.1, 1.0]))
    writer.target(0.2, None)
    writer.target(0.3, None)
    T = UR5.fk(Q_START)
    writer.goal(0.3, T)
    targets = sink.of(scene.TARGET_MARKER_TOPIC)
    assert [m.action for m in targets] == [0, 2]
    (goal,) = sink.of(scene.GOAL_MARKER_TOPIC)
    assert goal.header.frame_id == "base" and goal.type == 2
    assert np.allclose([goal.pose.position.x, goal.pose.position.y, goal.pose.position.z], T[:3, 3], atol=0)


# ---------------------------------------------------------------- the camera frame
def test_virtual_camera_puts_each_target_on_its_goal(tmp_path: Path) -> None:
    profile = Profile()
    assert profile.mapping.extrinsic is None and profile.mapping.scale == 1.0
    targets = np.array([[0.02, -0.03, 0.95], [0.12, 0.05, 1.05], [-0.1, 0.08, 0.9]])
    path = tmp_path / "run.mcap"
    _write_run(path, UR5, 0.0, profile=profile, targets=targets)
    topics = _read(path)
    static = [m for _, m in topics[scene.TF_STATIC_TOPIC]]
    tree = _tree(static, [])
    assert tree[scene.DEFAULT_CAMERA_FRAME][0] == scene.VIRTUAL_CAMERA_FRAME
    T_base_cam = _compose(tree, scene.BASE_FRAME, scene.DEFAULT_CAMERA_FRAME)
    T_start = UR5.fk(_joints(np.zeros(1))[0])
    mapper = TargetMapper(profile.mapping, profile.safety, T_start)
    markers = [m for _, m in topics[scene.TARGET_MARKER_TOPIC]]
    assert markers and all(m.header.frame_id == scene.DEFAULT_CAMERA_FRAME for m in markers)
    for m in markers:
        p = np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
        on_base = T_base_cam[:3, :3] @ p + T_base_cam[:3, 3]
        assert np.abs(on_base - mapper.map_point(p)).max() < 1e-9
    first = targets[0]
    assert np.abs(T_base_cam[:3, :3] @ first + T_base_cam[:3, 3] - T_start[:3, 3]).max() < 1e-12


def test_extrinsic_places_the_camera_frame() -> None:
    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]
    T[:3, 3] = [0.4, -0.2, 0.6]
    profile = Profile()
    profile = profile.replace(mapping=dataclasses.replace(profile.mapping, extrinsic=tuple(map(tuple, T.tolist()))))
    sink = _Sink()
    writer = scene.SceneWriter(sink, profile, camera_frame="/cam_optical")
    writer.start(1.0)
    writer.target(1.1, np.array([0.0, 0.0, 1.0]))
    (static,) = sink.of(scene.TF_STATIC_TOPIC)  # no second one: the camera was known at the start
    tree = _tree([static], [])
    assert tree["cam_optical"][0] == scene.BASE_FRAME
    assert np.abs(_compose(tree, scene.BASE_FRAME, "cam_optical") - T).max() < 1e-12
    assert writer.placement is not None and not writer.placement.virtual


def test_a_reflecting_axis_map_has_no_virtual_camera() -> None:
    mapping = dataclasses.replace(Profile().mapping, axis_map=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0)))
    assert scene.virtual_placement(mapping, "cam", np.eye(4), np.zeros(3)) is None
    assert scene.virtual_placement(Profile().mapping, "cam", np.eye(4), np.zeros(3)) is not None


def test_stamps_are_copied_exactly() -> None:
    t = rosmsg.typestore().types["builtin_interfaces/msg/Time"](sec=1_700_000_000, nanosec=123_456_789)
    assert scene.stamp_ns(t) == 1_700_000_000_123_456_789
    assert scene.stamp_ns(1.5) == 1_500_000_000
    sink = _Sink()
    scene.SceneWriter(sink).joint_state(t, Q_START)
    (tfm,) = sink.of(scene.TF_TOPIC)
    assert {_stamp(ts) for ts in tfm.transforms} == {(1_700_000_000, 123_456_789)}


def test_the_foxglove_layout_shows_the_scene_topics() -> None:
    layout = json.loads((Path(__file__).resolve().parents[2] / "docs" / "foxglove-layout.json").read_text())
    panels = layout["configById"]
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert three_d["followTf"] == scene.BASE_FRAME and three_d["scene"]["meshUpAxis"] == "z_up"
    (urdf_layer,) = [v for v in three_d["layers"].values() if v["layerId"] == "foxglove.Urdf"]
    assert urdf_layer["sourceType"] == "topic" and urdf_layer["topic"] == scene.ROBOT_DESCRIPTION_TOPIC
    for topic in (scene.CLOUD_TOPIC, scene.TARGET_MARKER_TOPIC, scene.GOAL_MARKER_TOPIC, scene.ROBOT_MESHES_TOPIC):
        assert three_d["topics"][topic]["visible"]
    plotted = {p["value"].split(".")[0] for k, v in panels.items() if k.startswith("Plot!") for p in v["paths"]}
    assert {TCP_TOPIC, "/follow/target"} <= plotted
    assert any(k.startswith("Image!") for k in panels)

    def leaves(node: object) -> set[str]:
        if isinstance(node, str):
            return {node}
        assert isinstance(node, dict)
        return leaves(node["first"]) | leaves(node["second"])

    assert leaves(layout["layout"]) == set(panels)
