"""UR's link meshes on our links: each vertex sits where ROS-Industrial's own URDF puts it at any joints (both URDFs
read by pinocchio), the flange face is tool0 and the base stands on z = 0, the binary glTF keeps every vertex (in
glTF's y-up axes), the e-Series keep the primitives, and a run's scene embeds them once, latched, one entity a link."""

from __future__ import annotations

import io
from typing import Any

import numpy as np
import pytest

from follow.formats import meshes, rosmsg, scene, urdf
from follow.geometry import quat_to_matrix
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


def test_glb_keeps_every_vertex_in_gltf_axes() -> None:
    import trimesh

    for mesh in meshes.link_meshes(UR5):
        vertices, triangles = meshes.read_glb(mesh.glb)
        assert np.array_equal(triangles, mesh.triangles)
        assert np.abs(vertices - mesh.vertices_m).max() < 1e-7  # float32 positions in glTF
        stored = trimesh.load(io.BytesIO(mesh.glb), file_type="glb", force="mesh", process=False)
        assert np.abs(np.asarray(stored.vertices) - meshes.to_gltf_axes(mesh.vertices_m)).max() < 1e-7
    assert np.allclose(meshes.to_gltf_axes(np.array([[0.0, 0.0, 1.0]])), [[0.0, 1.0, 0.0]])  # z-up → y-up


@pytest.mark.parametrize("model", (UR3e, UR5e, UR10e), ids=lambda m: m.name)
def test_the_e_series_keep_the_primitive_model(model: URModel) -> None:
    assert meshes.link_meshes(model) == ()
    assert "<cylinder" in urdf.urdf_xml(model)
    writer = scene.SceneWriter(_Sink(), model=model)
    writer.start(0.0)
    assert scene.ROBOT_MESHES_TOPIC not in writer.messages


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
