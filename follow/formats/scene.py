"""The 3-D scene of a run as ROS 2 messages: robot model, transforms, point cloud and markers.

What a viewer needs to draw the arm following the finger (Foxglove's 3D panel, Rerun's MCAP loader, rviz2 through
``ros2 bag play``), written beside a run's own topics:

==========================  ==============================  ================================================
topic                       type                            what
==========================  ==============================  ================================================
``/robot_description``      std_msgs/msg/String             the URDF (:mod:`follow.formats.urdf`), once
``/tf_static``              tf2_msgs/msg/TFMessage          the URDF's fixed joints and the camera's frame
``/tf``                     tf2_msgs/msg/TFMessage          the six revolute joints at each (rate-limited)
                                                            joint state, stamped exactly as that joint state
``/follow/cloud``           sensor_msgs/msg/PointCloud2     decimated perceived points, camera frame (x, y, z
                                                            float32, m)
``/follow/target_marker``   visualization_msgs/msg/Marker   a sphere on the target (camera frame)
``/follow/goal_marker``     visualization_msgs/msg/Marker   a sphere on the TCP goal (``base``)
``/follow/robot_meshes``    foxglove_msgs/msg/SceneUpdate   UR's link meshes (binary glTF), one entity per
                                                            link, locked to its frame, once
                                                            (:mod:`follow.formats.meshes`; UR3/5/10 with the
                                                            ``follow[meshes]`` extra, else not written)
==========================  ==============================  ================================================

Transforms follow robot_state_publisher's convention: one ``TransformStamped`` per URDF joint, ``frame_id`` the
parent link, ``child_frame_id`` the child link, value ``T_origin · Rz(q)``; frame ids without a leading ``/``.

The camera's frame. With the profile's ``mapping.extrinsic`` (``T_base_camera``) the camera frame hangs off
``base`` by it. Without one (the thesis' relative mapping, ``goal = TCP_start + scale · M · (p − p₀)``) there is
no camera pose to show, so a **virtual** frame :data:`VIRTUAL_CAMERA_FRAME` is placed where the relative mapping
puts the camera: rotation ``M`` (``mapping.axis_map``), translation ``TCP_start − M · p₀`` (``p₀`` the first
target, camera frame), and the camera frame hangs off it by the identity. The first target then sits on the start
TCP and, at ``scale`` 1, every target sits on the goal it maps to (before smoothing, deadband and the workspace
clamp); at another scale the cloud keeps its true size, so only the first target does.
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from follow.formats import foxglove_msgs, meshes, rosmsg, urdf
from follow.frames import Float32Array, FloatArray
from follow.geometry import matrix_to_quat, quat_to_matrix
from follow.kinematics import URModel, model_by_name
from follow.mapping import rotation_of
from follow.profile import MappingConfig, Profile

TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
MARKER = "visualization_msgs/msg/Marker"
STRING = "std_msgs/msg/String"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
SCENE_UPDATE = foxglove_msgs.SCENE_UPDATE

ROBOT_DESCRIPTION_TOPIC = "/robot_description"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
CLOUD_TOPIC = "/follow/cloud"
TARGET_MARKER_TOPIC = "/follow/target_marker"
GOAL_MARKER_TOPIC = "/follow/goal_marker"
ROBOT_MESHES_TOPIC = "/follow/robot_meshes"
SCENE_TOPICS = (ROBOT_DESCRIPTION_TOPIC, TF_STATIC_TOPIC, TF_TOPIC, CLOUD_TOPIC, TARGET_MARKER_TOPIC, GOAL_MARKER_TOPIC,
                ROBOT_MESHES_TOPIC)
# transient-local in ROS 2 (see LATCHED_QOS_YAML)
LATCHED_TOPICS = (ROBOT_DESCRIPTION_TOPIC, TF_STATIC_TOPIC, ROBOT_MESHES_TOPIC)

BASE_FRAME = urdf.BASE_FRAME
VIRTUAL_CAMERA_FRAME = "follow_virtual_camera"
DEFAULT_CAMERA_FRAME = "kinect2_ir_optical_frame"

# The channel metadata rosbag2 writes for a transient-local (latched) publisher; `ros2 bag play` reads it to latch
# /tf_static and /robot_description, so rviz2 started after the play still gets them.
LATCHED_QOS_YAML = """- history: 3
  depth: 0
  reliability: 1
  durability: 1
  deadline:
    sec: 2147483647
    nsec: 4294967295
  lifespan:
    sec: 2147483647
    nsec: 4294967295
  liveliness: 1
  liveliness_lease_duration:
    sec: 2147483647
    nsec: 4294967295
  avoid_ros_namespace_conventions: false
"""

_TARGET_RGBA = (1.0, 0.45, 0.05, 0.9)
_GOAL_RGBA = (0.1, 0.8, 0.3, 0.9)
_MESH_RGBA = (0.78, 0.80, 0.82, 1.0)  # UR's light grey
_PRESENT_MARKER_NS = {TARGET_MARKER_TOPIC: "target", GOAL_MARKER_TOPIC: "goal"}


# ---------------------------------------------------------------- stamps
class RosTime(Protocol):
    """A ROS time (``builtin_interfaces/msg/Time``: ``msg.header.stamp``)."""

    sec: int
    nanosec: int


Stamp = float | RosTime  # seconds of the recording's clock, or a ROS time copied as it is


def stamp_ns(stamp: Stamp) -> int:
    """Integer nanoseconds of a stamp: a ROS time exactly; float seconds rounded as :mod:`follow.formats.rosmsg`
    stamps its headers (``round(s · 1e9)``), so a transform written for ``t_s`` carries the very stamp of the joint
    state written for ``t_s``."""
    if isinstance(stamp, (int, float)):
        return round(float(stamp) * 1e9)
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ros_time(ns: int) -> Any:
    """A ``builtin_interfaces/msg/Time`` of integer nanoseconds (a :data:`Stamp` that is exactly ``ns``)."""
    return rosmsg.typestore().types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(ns: int, frame_id: str) -> Any:
    return rosmsg.typestore().types["std_msgs/msg/Header"](stamp=ros_time(ns), frame_id=frame_id)


# ---------------------------------------------------------------- message builders
def transform_stamped(ns: int, parent: str, child: str, T: FloatArray) -> Any:
    """geometry_msgs/TransformStamped: ``child``'s frame in ``parent``'s (4, 4, m), stamped ``ns`` (int ns)."""
    t = rosmsg.typestore().types
    T = np.asarray(T, dtype=np.float64)
    qx, qy, qz, qw = matrix_to_quat(T[:3, :3])
    transform = t["geometry_msgs/msg/Transform"](
        translation=t["geometry_msgs/msg/Vector3"](x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
        rotation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))
    return t[TRANSFORM_STAMPED](header=_header(ns, parent), child_frame_id=child, transform=transform)


def tf_message(transforms: Sequence[Any]) -> Any:
    """tf2_msgs/TFMessage of TransformStamped messages."""
    return rosmsg.typestore().types[TF_MESSAGE](transforms=list(transforms))


def transform_matrix(msg: Any) -> FloatArray:
    """The 4×4 of a geometry_msgs/TransformStamped (or Transform), m."""
    tr = getattr(msg, "transform", msg)
    T = np.eye(4)
    r = tr.rotation
    T[:3, :3] = quat_to_matrix(r.x, r.y, r.z, r.w)
    T[:3, 3] = [tr.translation.x, tr.translation.y, tr.translation.z]
    return T


def string_msg(text: str) -> Any:
    """std_msgs/String."""
    return rosmsg.typestore().types[STRING](data=text)


def cloud_msg(ns: int, frame_id: str, points_m: FloatArray | Float32Array) -> Any:
    """sensor_msgs/PointCloud2 of (N, 3) points (m): fields x, y, z float32 little endian, unorganised (height 1),
    dense (the caller drops non-finite points)."""
    t = rosmsg.typestore().types
    pts = np.ascontiguousarray(np.asarray(points_m).reshape(-1, 3), dtype="<f4")
    float32 = 7  # sensor_msgs/PointField.FLOAT32
    fields = [t["sensor_msgs/msg/PointField"](name=name, offset=4 * i, datatype=float32, count=1)
              for i, name in enumerate("xyz")]
    n = pts.shape[0]
    return t[POINT_CLOUD2](header=_header(ns, frame_id), height=1, width=n, fields=fields, is_bigendian=False,
                           point_step=12, row_step=12 * n, data=pts.view(np.uint8).reshape(-1), is_dense=True)


def cloud_points(msg: Any) -> FloatArray:
    """(N, 3) float64 points of a PointCloud2 written by :func:`cloud_msg` (x, y, z float32 at offsets 0, 4, 8)."""
    offsets = {f.name: int(f.offset) for f in msg.fields}
    raw = np.asarray(msg.data, dtype=np.uint8)
    step = int(msg.point_step)
    n = int(msg.width) * int(msg.height)
    rows = raw[: n * step].reshape(n, step)
    cols = [rows[:, offsets[a]: offsets[a] + 4].copy().view("<f4").reshape(-1) for a in "xyz"]
    return np.stack(cols, axis=1).astype(np.float64)


def sphere_marker(ns: int, frame_id: str, namespace: str, p_m: FloatArray | None, diameter_m: float,
                  rgba: tuple[float, float, float, float], marker_id: int = 0) -> Any:
    """visualization_msgs/Marker: a SPHERE of ``diameter_m`` at ``p_m`` (3,) in ``frame_id`` (m); ``p_m`` None: a
    DELETE of that marker (the sphere disappears)."""
    t = rosmsg.typestore().types
    marker_type = t[MARKER]
    point = t["geometry_msgs/msg/Point"]
    p = (0.0, 0.0, 0.0) if p_m is None else tuple(float(v) for v in np.asarray(p_m).reshape(3))
    pose = t["geometry_msgs/msg/Pose"](position=point(x=p[0], y=p[1], z=p[2]),
                                       orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
    color = t["std_msgs/msg/ColorRGBA"]
    return marker_type(
        header=_header(ns, frame_id), ns=namespace, id=marker_id,
        type=marker_type.SPHERE, action=marker_type.ADD if p_m is not None else marker_type.DELETE, pose=pose,
        scale=t["geometry_msgs/msg/Vector3"](x=diameter_m, y=diameter_m, z=diameter_m),
        color=color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]),
        lifetime=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=False, points=[], colors=[],
        texture_resource="", texture=t["sensor_msgs/msg/CompressedImage"](header=_header(0, ""), format="",
                                                                         data=np.zeros(0, np.uint8)),
        uv_coordinates=[], text="", mesh_resource="",
        mesh_file=t["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False)


def robot_meshes_cdr(ns: int, link_meshes: Sequence[meshes.LinkMesh],
                     rgba: tuple[float, float, float, float] = _MESH_RGBA) -> bytes:
    """CDR of a foxglove_msgs/SceneUpdate (the bytes rosbags writes for it; written directly, as a run's scene is):
    one entity per link (``id`` and ``frame_id`` the link, ``frame_locked`` so that it moves with ``/tf``, no
    lifetime) holding that link's mesh as an embedded binary glTF ``ModelPrimitive`` at the mesh's pose in the link
    frame, drawn in ``rgba``; stamped ``ns`` (int ns)."""
    sec, nanosec = ns // 1_000_000_000, ns % 1_000_000_000
    out = _Cdr()
    out.pack("I", 0)  # deletions
    out.pack("I", len(link_meshes))
    for mesh in link_meshes:
        out.pack("iI", sec, nanosec)  # timestamp
        out.string(mesh.link)  # frame_id
        out.string(mesh.link)  # id
        out.pack("iI", 0, 0)  # lifetime: forever
        out.pack("B", 1)  # frame_locked
        for _ in range(8):  # metadata, arrows, cubes, spheres, cylinders, lines, triangles, texts: none
            out.pack("I", 0)
        out.pack("I", 1)  # models
        T = mesh.T_link_mesh
        out.pack("7d", *(float(v) for v in T[:3, 3]), *matrix_to_quat(T[:3, :3]))  # pose
        out.pack("3d", 1.0, 1.0, 1.0)  # scale
        out.pack("4d", *rgba)  # color
        out.pack("B", 1)  # override_color
        out.string("")  # url
        out.string(meshes.MESH_MEDIA_TYPE)
        out.pack("I", len(mesh.glb))
        out.buf += mesh.glb
    return bytes(out.buf)


def quat_mul(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """Hamilton product ``a ⊗ b`` of (x, y, z, w) quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


@functools.lru_cache(maxsize=16)
def _revolute(model: URModel) -> tuple[tuple[str, str, tuple[float, float, float], tuple[float, float, float, float]], ...]:
    """(parent, child, origin translation, origin quaternion) of each revolute joint, UR order."""
    return tuple((j.parent, j.child, j.xyz_m, matrix_to_quat(j.origin()[:3, :3])) for j in urdf.revolute_joints(model))


def joint_transform_values(model: URModel, q_rad: FloatArray) -> list[tuple[str, str, tuple[float, ...], tuple[float, ...]]]:
    """``(parent, child, translation (3,) m, quaternion (x, y, z, w))`` of each revolute joint at ``q_rad`` (6,) rad:
    ``T_origin · Rz(q)`` — a turn about the joint's own z leaves the origin's translation as it is and multiplies
    its rotation by ``(0, 0, sin q/2, cos q/2)``."""
    q = np.asarray(q_rad, dtype=np.float64).reshape(6)
    out: list[tuple[str, str, tuple[float, ...], tuple[float, ...]]] = []
    for i, (parent, child, xyz, quat) in enumerate(_revolute(model)):
        half = 0.5 * float(q[i])
        out.append((parent, child, xyz, quat_mul(quat, (0.0, 0.0, math.sin(half), math.cos(half)))))
    return out


def joint_transforms(model: URModel, ns: int, q_rad: FloatArray) -> list[Any]:
    """One TransformStamped message object per revolute joint at joints ``q_rad`` (6,) rad (UR order), stamped ``ns``
    (:func:`joint_tf_cdr` writes the same bytes faster)."""
    t = rosmsg.typestore().types
    out = []
    for parent, child, xyz, quat in joint_transform_values(model, q_rad):
        transform = t["geometry_msgs/msg/Transform"](
            translation=t["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
            rotation=t["geometry_msgs/msg/Quaternion"](x=quat[0], y=quat[1], z=quat[2], w=quat[3]))
        out.append(t[TRANSFORM_STAMPED](header=_header(ns, parent), child_frame_id=child, transform=transform))
    return out


# ---------------------------------------------------------------- CDR written directly (the per-cycle messages)
# ROS 2 CDR little endian: a 4-byte encapsulation header, then the fields, each aligned to its size counted from the
# end of that header; a string is uint32 length (with its NUL), the bytes, NUL. tests/unit/test_scene.py asserts
# these bytes equal rosbags' serialize_cdr of the same message.
class _Cdr:
    """A growing little-endian CDR buffer."""

    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")

    def align(self, n: int) -> None:
        self.buf += b"\x00" * (-(len(self.buf) - 4) % n)

    def pack(self, fmt: str, *values: Any) -> None:
        """Append ``values`` packed as ``fmt`` (one struct code, optionally repeated: "7d", "II"), aligned to it."""
        self.align(struct.calcsize("<" + fmt.lstrip("0123456789")[0]))
        self.buf += struct.pack("<" + fmt, *values)

    def string(self, text: str) -> None:
        raw = text.encode()
        self.pack("I", len(raw) + 1)
        self.buf += raw + b"\x00"


class JointTfPacker:
    """Packs the tf2_msgs/TFMessage of :func:`joint_transforms` straight to CDR with one precompiled struct (the
    frame names, hence the layout, are fixed per model): the same bytes as rosbags writes, in a few µs."""

    def __init__(self, model: URModel) -> None:
        self._joints = _revolute(model)
        fmt = ["<"]
        size = 4  # the encapsulation header
        constants: list[list[Any]] = []

        def add(code: str, n_bytes: int, align: int) -> None:
            nonlocal size
            pad = -(size - 4) % align
            if pad:
                fmt.append(f"{pad}x")
            fmt.append(code)
            size += pad + n_bytes

        fmt.append("4s")
        add("I", 4, 4)
        for parent, child, _, _ in self._joints:
            add("iI", 8, 4)
            names = []
            for text in (parent, child):
                raw = text.encode() + b"\x00"
                add("I", 4, 4)
                add(f"{len(raw)}s", len(raw), 1)
                names += [len(raw), raw]
            add("7d", 56, 8)
            constants.append(names)
        self._struct = struct.Struct("".join(fmt))
        self._names = constants

    def pack(self, ns: int, q_rad: FloatArray | Sequence[float]) -> bytes:
        """CDR of the six joint transforms at joints ``q_rad`` (6,) rad, stamped ``ns`` (int ns)."""
        sec, nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        args: list[Any] = [b"\x00\x01\x00\x00", len(self._joints)]
        for (_, _, xyz, quat), names, q in zip(self._joints, self._names, q_rad, strict=True):
            half = 0.5 * float(q)
            args += [sec, nanosec, *names, *xyz, *quat_mul(quat, (0.0, 0.0, math.sin(half), math.cos(half)))]
        return self._struct.pack(*args)


def joint_tf_cdr(model: URModel, ns: int, q_rad: FloatArray) -> bytes:
    """CDR of the tf2_msgs/TFMessage of :func:`joint_transforms` (the same bytes as rosbags writes)."""
    return JointTfPacker(model).pack(ns, np.asarray(q_rad, dtype=np.float64).reshape(6))


def cloud_cdr(ns: int, frame_id: str, points_m: FloatArray | Float32Array) -> bytes:
    """CDR of :func:`cloud_msg` (the same bytes as rosbags writes), the points copied once."""
    pts = np.ascontiguousarray(np.asarray(points_m).reshape(-1, 3), dtype="<f4")
    n = pts.shape[0]
    out = _Cdr()
    out.pack("iI", ns // 1_000_000_000, ns % 1_000_000_000)
    out.string(frame_id)
    out.pack("II", 1, n)
    out.pack("I", 3)
    for i, name in enumerate("xyz"):
        out.string(name)
        out.pack("I", 4 * i)
        out.pack("B", 7)
        out.pack("I", 1)
    out.pack("B", 0)  # is_bigendian
    out.pack("II", 12, 12 * n)
    out.pack("I", pts.nbytes)
    return b"".join((out.buf, pts.tobytes(), b"\x01"))  # data, is_dense


_SENTINEL = (-1234.5678125, 8765.4321875, -0.0078125)  # a position no marker has: where the template's pose is


@functools.lru_cache(maxsize=8)
def _marker_template(frame_id: str, namespace: str, diameter_m: float,
                     rgba: tuple[float, float, float, float]) -> tuple[bytes, int]:
    """A sphere marker's CDR at stamp 0 and the offset of its position's three doubles."""
    data = rosmsg.serialize(sphere_marker(0, frame_id, namespace, np.array(_SENTINEL), diameter_m, rgba), MARKER)
    offset = data.find(struct.pack("<3d", *_SENTINEL))
    assert offset > 0
    return data, offset


def sphere_marker_cdr(ns: int, frame_id: str, namespace: str, p_m: FloatArray, diameter_m: float,
                      rgba: tuple[float, float, float, float]) -> bytes:
    """CDR of :func:`sphere_marker` (an ADD, id 0) from a cached template: only the stamp and position change."""
    template, offset = _marker_template(frame_id, namespace, float(diameter_m), tuple(float(c) for c in rgba))
    p = np.asarray(p_m, dtype=np.float64).reshape(3)
    return b"".join((template[:4], struct.pack("<iI", ns // 1_000_000_000, ns % 1_000_000_000), template[12:offset],
                     struct.pack("<3d", float(p[0]), float(p[1]), float(p[2])), template[offset + 24:]))


# ---------------------------------------------------------------- the camera's frame
@dataclass(frozen=True)
class CameraPlacement:
    """Where the camera frame sits: the transforms that hang it off ``base``.

    Attributes:
        transforms: ``(parent, child, T_parent_child)`` in order from ``base`` (m).
        virtual: True for the relative mapping's virtual camera (no extrinsic).
    """

    transforms: tuple[tuple[str, str, FloatArray], ...]
    virtual: bool

    def T_base_camera(self) -> FloatArray:  # noqa: N802 - the conventional name
        """The camera frame in ``base`` (4, 4, m)."""
        T = np.eye(4)
        for _, _, step in self.transforms:
            T = T @ step
        return T


def extrinsic_placement(mapping: MappingConfig, camera_frame: str) -> CameraPlacement | None:
    """The camera frame from ``mapping.extrinsic`` (``T_base_camera``); None without an extrinsic."""
    if mapping.extrinsic is None:
        return None
    return CameraPlacement(((BASE_FRAME, camera_frame, np.asarray(mapping.extrinsic, dtype=np.float64)),), False)


def is_rotation(R: FloatArray, tol: float = 1e-6) -> bool:
    """True when ``R`` (3, 3) is a proper rotation (orthonormal, determinant +1)."""
    R = np.asarray(R, dtype=np.float64)
    return bool(np.allclose(R @ R.T, np.eye(3), atol=tol) and abs(np.linalg.det(R) - 1.0) < tol)


def virtual_placement(mapping: MappingConfig, camera_frame: str, T_base_tool_start: FloatArray,
                      first_target_cam_m: FloatArray) -> CameraPlacement | None:
    """The relative mapping's virtual camera: ``base → follow_virtual_camera`` = ``[M | TCP_start − M·p₀]``, then
    the camera frame by the identity. None when the axis map is no rotation (a reflection cannot be a frame)."""
    M = rotation_of(mapping)
    if not is_rotation(M):
        return None
    T = np.eye(4)
    T[:3, :3] = M
    T[:3, 3] = np.asarray(T_base_tool_start, dtype=np.float64)[:3, 3] - M @ np.asarray(first_target_cam_m, np.float64)
    steps: list[tuple[str, str, FloatArray]] = [(BASE_FRAME, VIRTUAL_CAMERA_FRAME, T)]
    if camera_frame != VIRTUAL_CAMERA_FRAME:
        steps.append((VIRTUAL_CAMERA_FRAME, camera_frame, np.eye(4)))
    return CameraPlacement(tuple(steps), True)


# ---------------------------------------------------------------- the writer
class MessageSink(Protocol):
    """Where scene messages go: :class:`follow.formats.mcap_recorder.McapRecorder` is one (its ``write_cdr``). A
    sink that also has ``write_cdr_ns(topic, typename, data, log_ns)`` gets integer-nanosecond log times; one with
    ``set_channel_metadata(topic, metadata)`` gets the latched QoS of ``/tf_static`` and ``/robot_description``."""

    def write_cdr(self, topic: str, typename: str, data: bytes, stamp_s: float) -> None:
        """Write one CDR-serialised message logged at ``stamp_s`` (s)."""


class SceneWriter:
    """Writes the 3-D scene of a run (module docstring) into ``recorder`` as the run goes.

    Args:
        recorder: the run's :class:`~follow.formats.mcap_recorder.McapRecorder` (or any :class:`MessageSink`).
        profile: the run's profile: ``robot.model`` (unless ``model``) and ``mapping`` (extrinsic, axis map).
            None: the defaults (UR5, the thesis' axis map).
        model: the arm (default: the profile's).
        camera_frame: the frame the targets and clouds are given in (the camera's optical frame id).
        joint_rate_hz: at most this many ``/tf`` messages a second (a joint state within 1 % of a period after the
            last one written is dropped); 0: every joint state.
        cloud_rate_hz: at most this many clouds a second; 0: every cloud.
        cloud_stride: keep every ``stride``-th pixel along both axes of an organised (H, W, 3) cloud, every
            ``stride²``-th point of a flat (N, 3) one (the same 1/stride² either way).
        cloud_max_points: at most this many points a cloud (evenly thinned beyond it).
        marker_diameter_m: the target and goal spheres' diameter, m.
        robot_meshes: write UR's link meshes on ``/follow/robot_meshes`` when the arm has them here
            (:func:`follow.formats.meshes.link_meshes`).

    Stamps (``stamp`` arguments) are float seconds of the run's clock or a ROS time (a message's
    ``header.stamp``): the scene's messages carry exactly the stamp given.
    """

    def __init__(self, recorder: MessageSink, profile: Profile | None = None, model: URModel | None = None, *,
                 camera_frame: str = DEFAULT_CAMERA_FRAME, joint_rate_hz: float = 50.0, cloud_rate_hz: float = 10.0,
                 cloud_stride: int = 4, cloud_max_points: int = 20_000, marker_diameter_m: float = 0.03,
                 robot_meshes: bool = True) -> None:
        if joint_rate_hz < 0 or cloud_rate_hz < 0 or cloud_stride < 1 or cloud_max_points < 1 or marker_diameter_m <= 0:
            raise ValueError("SceneWriter: rates must be ≥ 0 Hz, cloud_stride and cloud_max_points ≥ 1, the marker "
                             "diameter > 0 m")
        self.recorder = recorder
        self.profile = profile if profile is not None else Profile()
        self.model = model if model is not None else model_by_name(self.profile.robot.model)
        self.camera_frame = camera_frame.lstrip("/") or DEFAULT_CAMERA_FRAME
        self.joint_period_ns = round(1e9 / joint_rate_hz) if joint_rate_hz > 0 else 0
        self.cloud_period_ns = round(1e9 / cloud_rate_hz) if cloud_rate_hz > 0 else 0
        self.cloud_stride = int(cloud_stride)
        self.cloud_max_points = int(cloud_max_points)
        self.marker_diameter_m = float(marker_diameter_m)
        self.placement: CameraPlacement | None = extrinsic_placement(self.profile.mapping, self.camera_frame)
        self.link_meshes: tuple[meshes.LinkMesh, ...] = meshes.link_meshes(self.model) if robot_meshes else ()
        self.messages: dict[str, int] = {}
        self.bytes: dict[str, int] = {}
        self._write_ns = getattr(recorder, "write_cdr_ns", None)
        set_metadata = getattr(recorder, "set_channel_metadata", None)
        if set_metadata is not None:  # latched, as rosbag2 records a transient-local publisher
            for topic in LATCHED_TOPICS:
                set_metadata(topic, {"offered_qos_profiles": LATCHED_QOS_YAML})
        self._tf = JointTfPacker(self.model)
        self._start_ns: int | None = None
        self._T_start: FloatArray | None = None
        self._last_joint_ns: int | None = None
        self._last_cloud_ns: int | None = None
        self._target_shown = False
        self._urdf_xml: str | None = None

    # ---- output
    def _emit(self, topic: str, typename: str, msg: Any, log_ns: int) -> None:
        self._emit_cdr(topic, typename, rosmsg.serialize(msg, typename), log_ns)

    def _emit_cdr(self, topic: str, typename: str, data: bytes, log_ns: int) -> None:
        if self._write_ns is not None:
            self._write_ns(topic, typename, data, log_ns)
        else:
            self.recorder.write_cdr(topic, typename, data, log_ns * 1e-9)
        self.messages[topic] = self.messages.get(topic, 0) + 1
        self.bytes[topic] = self.bytes.get(topic, 0) + len(data)

    def _static_transforms(self) -> list[Any]:
        assert self._start_ns is not None
        out = [transform_stamped(self._start_ns, j.parent, j.child, j.origin()) for j in urdf.fixed_joints(self.model)]
        if self.placement is not None:
            out += [transform_stamped(self._start_ns, parent, child, T) for parent, child, T in self.placement.transforms]
        return out

    def warm_up(self) -> None:
        """Build every scene message type's schema and serializer and the URDF once, writing nothing: the first
        message of a type costs ≈ 0.1 s (rosbags builds its serializer), which a live session must not pay in its
        perception thread mid-run."""
        for typename in (STRING, TF_MESSAGE, POINT_CLOUD2, MARKER):
            rosmsg.msgdef(typename)
        rosmsg.msgdef(SCENE_UPDATE)
        self._urdf_xml = urdf.urdf_xml(self.model)
        rosmsg.serialize(string_msg(""), STRING)
        rosmsg.serialize(tf_message([transform_stamped(0, "base_link", "base", np.eye(4))]), TF_MESSAGE)
        self._tf.pack(0, np.zeros(6))
        cloud_cdr(0, self.camera_frame, self.decimate(np.zeros((2, 2, 3), dtype=np.float32)))
        sphere_marker_cdr(0, self.camera_frame, "target", np.zeros(3), self.marker_diameter_m, _TARGET_RGBA)
        rosmsg.serialize(sphere_marker(0, self.camera_frame, "target", None, self.marker_diameter_m, _TARGET_RGBA),
                         MARKER)

    @property
    def started(self) -> bool:
        """Whether :meth:`start` has run."""
        return self._start_ns is not None

    # ---- the run's events
    def start(self, stamp: Stamp, q_start_rad: FloatArray | None = None,
              first_target_cam_m: FloatArray | None = None) -> None:
        """Write ``/robot_description``, ``/tf_static`` (the URDF's fixed joints, and the camera frame when it is
        known) and ``/follow/robot_meshes`` (when the arm has meshes here), logged and stamped at ``stamp`` — at or
        before the run's first message.

        ``q_start_rad`` (6,): the joints the relative mapping starts from (default: the first :meth:`joint_state`);
        with ``first_target_cam_m`` (3,) too the virtual camera is known now (an offline export), else it is
        written at the first :meth:`target`.
        """
        if self._start_ns is not None:
            return
        ns = stamp_ns(stamp)
        self._start_ns = ns
        if q_start_rad is not None:
            self._T_start = self.model.fk(np.asarray(q_start_rad, dtype=np.float64))
        if self.placement is None and self._T_start is not None and first_target_cam_m is not None:
            self.placement = virtual_placement(self.profile.mapping, self.camera_frame, self._T_start,
                                               np.asarray(first_target_cam_m, dtype=np.float64))
        if self._urdf_xml is None:
            self._urdf_xml = urdf.urdf_xml(self.model)
        self._emit(ROBOT_DESCRIPTION_TOPIC, STRING, string_msg(self._urdf_xml), ns)
        self._emit(TF_STATIC_TOPIC, TF_MESSAGE, tf_message(self._static_transforms()), ns)
        if self.link_meshes:
            self._emit_cdr(ROBOT_MESHES_TOPIC, SCENE_UPDATE, robot_meshes_cdr(ns, self.link_meshes), ns)

    def joint_state(self, stamp: Stamp, q_rad: FloatArray) -> bool:
        """The arm's joints ``q_rad`` (6,) rad, UR order, at ``stamp``: a ``/tf`` of the six revolute joints, stamped
        as ``stamp``, unless one was written less than a period (``1/joint_rate_hz``) ago. True when written."""
        ns = stamp_ns(stamp)
        if self._start_ns is None:
            self.start(stamp)
        if self._T_start is None:
            self._T_start = self.model.fk(np.asarray(q_rad, dtype=np.float64).reshape(6))
        if not due(self._last_joint_ns, ns, self.joint_period_ns):
            return False
        self._last_joint_ns = ns
        q = np.asarray(q_rad, dtype=np.float64).reshape(6)
        self._emit_cdr(TF_TOPIC, TF_MESSAGE, self._tf.pack(ns, q), ns)
        return True

    def cloud_due(self, stamp: Stamp) -> bool:
        """Whether :meth:`cloud` would write a cloud at ``stamp`` (so a caller can skip back-projecting a frame)."""
        return due(self._last_cloud_ns, stamp_ns(stamp), self.cloud_period_ns)

    def cloud(self, stamp: Stamp, points_cam_m: FloatArray | Float32Array) -> bool:
        """Perceived points (N, 3) or an organised cloud (H, W, 3), camera frame, m: decimated (``cloud_stride``,
        ``cloud_max_points``, non-finite points dropped) onto ``/follow/cloud`` unless one was written less than
        ``1/cloud_rate_hz`` ago. True when written."""
        ns = stamp_ns(stamp)
        if self._start_ns is None:
            self.start(stamp)
        if not due(self._last_cloud_ns, ns, self.cloud_period_ns):
            return False
        self._last_cloud_ns = ns
        self._emit_cdr(CLOUD_TOPIC, POINT_CLOUD2, cloud_cdr(ns, self.camera_frame, self.decimate(points_cam_m)), ns)
        return True

    def decimate(self, points_cam_m: FloatArray | Float32Array) -> Float32Array:
        """The points :meth:`cloud` writes: (M, 3) float32, finite, thinned by ``cloud_stride`` and capped."""
        pts = np.asarray(points_cam_m)
        s = self.cloud_stride
        organised = pts.ndim == 3 and pts.shape[-1] == 3
        pts = pts[::s, ::s].reshape(-1, 3) if organised else pts.reshape(-1, 3)[:: s * s]
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if pts.shape[0] > self.cloud_max_points:
            pts = pts[:: math.ceil(pts.shape[0] / self.cloud_max_points)]
        return np.ascontiguousarray(pts, dtype=np.float32)

    def target(self, stamp: Stamp, p_cam_m: FloatArray | None) -> None:
        """The chosen target (3,) in the camera frame, m, as a sphere on ``/follow/target_marker``; None (no target):
        the sphere is deleted. The first target places the virtual camera (module docstring) when there is no
        extrinsic: a new ``/tf_static`` carrying every static transform."""
        ns = stamp_ns(stamp)
        if self._start_ns is None:
            self.start(stamp)
        finite = p_cam_m is not None and bool(np.all(np.isfinite(np.asarray(p_cam_m, dtype=np.float64))))
        if finite and self.placement is None and self._T_start is not None:
            assert p_cam_m is not None
            self.placement = virtual_placement(self.profile.mapping, self.camera_frame, self._T_start,
                                               np.asarray(p_cam_m, dtype=np.float64))
            if self.placement is not None:
                self._emit(TF_STATIC_TOPIC, TF_MESSAGE, tf_message(self._static_transforms()), ns)
        if not finite and not self._target_shown:
            return
        self._target_shown = finite
        if finite:
            assert p_cam_m is not None
            self._emit_cdr(TARGET_MARKER_TOPIC, MARKER, sphere_marker_cdr(ns, self.camera_frame, "target", p_cam_m,
                                                                          self.marker_diameter_m, _TARGET_RGBA), ns)
        else:
            self._emit(TARGET_MARKER_TOPIC, MARKER, sphere_marker(ns, self.camera_frame, "target", None,
                                                                  self.marker_diameter_m, _TARGET_RGBA), ns)

    def goal(self, stamp: Stamp, goal_base: FloatArray) -> None:
        """A published TCP goal in ``base``: its position (3,) m or its pose (4, 4), as a sphere on
        ``/follow/goal_marker``."""
        ns = stamp_ns(stamp)
        if self._start_ns is None:
            self.start(stamp)
        g = np.asarray(goal_base, dtype=np.float64)
        p = g[:3, 3] if g.shape == (4, 4) else g.reshape(3)
        self._emit_cdr(GOAL_MARKER_TOPIC, MARKER,
                       sphere_marker_cdr(ns, BASE_FRAME, "goal", p, self.marker_diameter_m, _GOAL_RGBA), ns)

    def bytes_per_s(self, duration_s: float) -> dict[str, float]:
        """Serialised (CDR, before chunk compression) bytes per second each scene topic added over ``duration_s``."""
        return {topic: n / duration_s for topic, n in self.bytes.items()} if duration_s > 0 else {}


def due(last_ns: int | None, ns: int, period_ns: int) -> bool:
    """Whether a rate-limited topic writes at ``ns``: the first time, or a period after the last write (1 % slack
    for stamps rounded off the period)."""
    return last_ns is None or period_ns == 0 or ns - last_ns >= period_ns - period_ns // 100
