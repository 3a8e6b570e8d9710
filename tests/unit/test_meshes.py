"""UR's link meshes on our links: each vertex sits where ROS-Industrial's own URDF puts it at any joints (both URDFs
read by pinocchio), the flange face is tool0 and the base stands on z = 0; the STL reader and the glTF writer agree
with trimesh's; the e-Series keep the primitives; a run's scene embeds the meshes once, latched, one entity a link,
in the bytes rosbags writes for that SceneUpdate."""

from __future__ import annotations

import io
from typing import Any

import numpy as np
import pytest

from follow.formats import meshes, rosmsg, scene, urdf
from follow.geometry import matrix_to_quat, quat_to_matrix
from follow.kinematics import UR3, UR5, UR10, UR3e, UR5e, UR10e, URModel

pytestmark = pytest.mark.skipif(meshes.ur_description_dir() is None,
                                reason=f"example-robot-data is not installed ({meshes.INSTALL_HINT})")
MESHED = (UR3, UR5, UR10)
RNG = np.random.default_rng(20261217)


def _pin_frames(pin_model: Any, q: np.ndarray, links: list[str]) -> dict[str, np.ndarray]:
    import pinocchio as pin

    data = pin_model.createData()
    pin.framesForwardKinematics(pin_model, data, q)
    return {link: np.array(data.oMf[pin_model.getFrameId(link)].homogeneous) for link in links}


def _placed(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.asarray(points @ T[:3, :3].T + T[:3, 3])


@pytest.mark.parametrize("model", MESHED, ids=lambda m: m.name)
def test_every_vertex_is_where_ros_industrials_urdf_puts_it(model: URModel) -> None:
    import pinocchio as pin

    link_meshes = meshes.link_meshes(model)
    assert [m.link for m in link_meshes] == ["base_link", *urdf.LINK_NAMES]
    path = meshes.ur_description_urdf(model)
    assert path is not None
    ours, theirs = pin.buildModelFromXML(urdf.urdf_xml(model)), pin.buildModelFromUrdf(str(path))
    links = [m.link for m in link_meshes]
    worst = 0.0
    for _ in range(10):
        q = RNG.uniform(-np.pi, np.pi, 6)
        A, B = _pin_frames(ours, q, links), _pin_frames(theirs, q, links)
        for mesh in link_meshes:
            via_ours = _placed(A[mesh.link], mesh.vertices_in_link())
            via_theirs = _placed(B[mesh.link], mesh.vertices_m)  # their meshes have no visual/collision origin
            worst = max(worst, float(np.abs(via_ours - via_theirs).max()))
    assert worst < 1e-9  # ≈ 1e-11: ROS-Industrial writes π/2 as 1.57079632679


@pytest.mark.parametrize("model", MESHED, ids=lambda m: m.name)
def test_the_flange_face_is_tool0_and_the_base_stands_on_the_floor(model: URModel) -> None:
    by_link = {m.link: m for m in meshes.link_meshes(model)}
    base = by_link["base_link"].vertices_in_link()
    assert abs(base[:, 2].min()) < 0.005  # base_link's origin is on the mounting face
    for _ in range(5):
        q = RNG.uniform(-np.pi, np.pi, 6)
        T_base_link = urdf.chain_transform(model, q, "wrist_3_link")
        flange = _placed(T_base_link, by_link["wrist_3_link"].vertices_in_link())
        T_tool = model.fk(q)
        in_tool = _placed(np.linalg.inv(T_tool), flange)
        assert abs(in_tool[:, 2].max()) < 0.002  # the flange's face is tool0's xy plane
        assert np.hypot(in_tool[:, 0], in_tool[:, 1]).max() < 0.05  # around the tool axis


@pytest.mark.parametrize("model", MESHED, ids=lambda m: m.name)
def test_the_stl_reader_gives_trimeshs_triangles(model: URModel) -> None:
    import trimesh

    for mesh in meshes.link_meshes(model):
        theirs = trimesh.load(mesh.source, file_type="stl", force="mesh", process=False)  # every triangle as stored
        ours = mesh.vertices_m[mesh.triangles]  # (m, 3 corners, 3)
        assert np.array_equal(ours, np.asarray(theirs.vertices)[np.asarray(theirs.faces)])
        assert len(mesh.vertices_m) == len(np.unique(mesh.vertices_m, axis=0))  # each corner once


def test_the_glb_reads_back_in_trimesh_in_gltf_axes() -> None:
    import trimesh

    for mesh in meshes.link_meshes(UR5):
        back = trimesh.load(io.BytesIO(mesh.glb), file_type="glb", force="mesh", process=False)
        assert np.array_equal(np.asarray(back.faces), mesh.triangles)
        stored = meshes.to_gltf_axes(mesh.vertices_m).astype(np.float32)
        assert np.array_equal(np.asarray(back.vertices, dtype=np.float32), stored)
    assert np.allclose(meshes.to_gltf_axes(np.array([[0.0, 0.0, 1.0]])), [[0.0, 1.0, 0.0]])  # z-up → y-up


def test_vertex_normals_are_the_area_weighted_face_normals() -> None:
    # an octahedron wound outward: each corner's four faces average to the axis it sits on
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
    tris = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    assert np.allclose(meshes.vertex_normals(v, tris), v)
    import trimesh

    for mesh in meshes.link_meshes(UR5):  # on UR's meshes: on the side trimesh's face normals (winding) point to
        n = meshes.vertex_normals(mesh.vertices_m, mesh.triangles)
        faces = trimesh.Trimesh(mesh.vertices_m, mesh.triangles, process=False).face_normals
        agree = np.einsum("ij,ij->i", n[mesh.triangles].mean(axis=1), faces)
        assert np.allclose(np.linalg.norm(n, axis=1), 1.0) and np.mean(agree > 0) > 0.95


def test_a_file_that_is_not_a_binary_stl_is_refused(tmp_path: Any) -> None:
    bad = tmp_path / "a.stl"
    bad.write_text("solid a\nendsolid a\n")
    with pytest.raises(ValueError, match="not a binary STL"):
        meshes.read_stl(bad)


@pytest.mark.parametrize("model", (UR3e, UR5e, UR10e), ids=lambda m: m.name)
def test_the_e_series_keep_the_primitive_model(model: URModel) -> None:
    assert meshes.link_meshes(model) == ()
    assert "<cylinder" in urdf.urdf_xml(model)
    writer = scene.SceneWriter(_Sink(), model=model)
    writer.start(0.0)
    assert scene.ROBOT_MESHES_TOPIC not in writer.messages


def _reference_update(ns: int, link_meshes: tuple[meshes.LinkMesh, ...]) -> Any:
    """The SceneUpdate the writer's CDR stands for, built field by field with rosbags' message classes."""
    t = rosmsg.typestore().types
    time, duration = t["builtin_interfaces/msg/Time"], t["builtin_interfaces/msg/Duration"]
    entities = []
    for mesh in link_meshes:
        T = mesh.T_link_mesh
        qx, qy, qz, qw = matrix_to_quat(T[:3, :3])
        pose = t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
                                           orientation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))
        model = t["foxglove_msgs/msg/ModelPrimitive"](
            pose=pose, scale=t["geometry_msgs/msg/Vector3"](x=1.0, y=1.0, z=1.0),
            color=t["foxglove_msgs/msg/Color"](r=0.78, g=0.80, b=0.82, a=1.0), override_color=True, url="",
            media_type="model/gltf-binary", data=np.frombuffer(mesh.glb, dtype=np.uint8))
        entities.append(t["foxglove_msgs/msg/SceneEntity"](
            timestamp=time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=mesh.link, id=mesh.link,
            lifetime=duration(sec=0, nanosec=0), frame_locked=True, metadata=[], arrows=[], cubes=[], spheres=[],
            cylinders=[], lines=[], triangles=[], texts=[], models=[model]))
    return t["foxglove_msgs/msg/SceneUpdate"](deletions=[], entities=entities)


class _Sink:
    def __init__(self) -> None:
        self.out: list[tuple[str, str, bytes, float]] = []
        self.metadata: dict[str, dict[str, str]] = {}

    def write_cdr(self, topic: str, typename: str, data: bytes, stamp_s: float) -> None:
        self.out.append((topic, typename, data, stamp_s))

    def set_channel_metadata(self, topic: str, metadata: dict[str, str]) -> None:
        self.metadata[topic] = metadata


def test_the_scene_embeds_the_meshes_once_one_entity_a_link() -> None:
    sink = _Sink()
    writer = scene.SceneWriter(sink, model=UR5)
    writer.warm_up()
    writer.start(12.5)
    writer.joint_state(12.5, np.zeros(6))
    writer.joint_state(13.0, np.zeros(6))
    sent = [(t, d) for topic, t, d, _ in sink.out if topic == scene.ROBOT_MESHES_TOPIC]
    assert len(sent) == 1 and sent[0][0] == "foxglove_msgs/msg/SceneUpdate"
    assert sent[0][1] == rosmsg.serialize(_reference_update(12_500_000_000, meshes.link_meshes(UR5)), sent[0][0])
    assert "durability: 1" in sink.metadata[scene.ROBOT_MESHES_TOPIC]["offered_qos_profiles"]
    update = rosmsg.deserialize(sent[0][1], sent[0][0])
    link_meshes = meshes.link_meshes(UR5)
    assert [e.frame_id for e in update.entities] == [m.link for m in link_meshes] == [e.id for e in update.entities]
    for entity, mesh in zip(update.entities, link_meshes, strict=True):
        assert entity.frame_locked and (entity.lifetime.sec, entity.lifetime.nanosec) == (0, 0)
        assert (entity.timestamp.sec, entity.timestamp.nanosec) == (12, 500_000_000)
        (model,) = entity.models
        assert model.media_type == "model/gltf-binary" and model.url == ""
        assert bytes(model.data) == mesh.glb
        p, o = model.pose.position, model.pose.orientation
        T = np.eye(4)
        T[:3, :3] = quat_to_matrix(o.x, o.y, o.z, o.w)
        T[:3, 3] = (p.x, p.y, p.z)
        assert np.abs(T - mesh.T_link_mesh).max() < 1e-12
    total = writer.bytes[scene.ROBOT_MESHES_TOPIC]
    assert 90_000 < total < 120_000  # the UR5's seven meshes, once a run

    bare = _Sink()
    scene.SceneWriter(bare, model=UR5, robot_meshes=False).start(0.0)
    assert all(topic != scene.ROBOT_MESHES_TOPIC for topic, *_ in bare.out)
