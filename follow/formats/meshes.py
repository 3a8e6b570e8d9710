"""Universal Robots' own link meshes for the 3-D scene, placed on the links of :mod:`follow.formats.urdf`.

Where they come from: the ``example-robot-data`` package (BSD-2-Clause; the ``follow[meshes]`` extra, 6.0), whose
``ur_description`` carries ROS-Industrial's UR3, UR5 and UR10 meshes and URDFs. The e-Series arms have no meshes
there: their scene keeps the primitive model of :mod:`follow.formats.urdf` (as does any arm when the extra is not
installed). The collision meshes (STL, 0.2–1.9 MB a model) are used: the visual ones are COLLADA files of 1–2 MB
each, which neither Rerun nor a run file should carry.

Placement. ROS-Industrial's URDF hangs each mesh on its own link frames (the ROS 1 layout: joint axes along y,
``shoulder_link`` offsets of 0.13585 m …), which are not the DH-aligned frames of :mod:`follow.formats.urdf`. Both
chains turn about the same physical axes, so each link's frame in one is a fixed transform of the same link's frame
in the other: ``T_ours_theirs = T_base_ours(q)⁻¹ · T_base_theirs(q)``, taken here at q = 0 (both chains composed
from their joint origins). ``tests/unit/test_meshes.py`` checks, with pinocchio's URDF reader on both URDFs, that
every vertex lands where ROS-Industrial's URDF puts it at random joints (so a mesh turns with its link).

How viewers get them (:data:`MESH_MEDIA_TYPE`): the scene writer embeds each link's mesh as binary glTF in a
``foxglove_msgs/msg/SceneUpdate`` on ``/follow/robot_meshes`` (:mod:`follow.formats.foxglove_msgs`), attached to
the link's frame, so Foxglove (desktop and web) draws them from the file alone, offline, moved by ``/tf``; the
Rerun view (:mod:`follow.sessions.view3d`) logs the same meshes, read from the installed package, as ``Mesh3D``
(it builds the arm from the model, as it builds the URDF). glTF is y-up by its
specification and Foxglove turns every glTF model +90° about x into its z-up world, so the vertices are stored
turned −90° about x (:func:`to_gltf_axes`); STL would depend on a viewer setting (Foxglove's "mesh up axis").

The STL reader and the glTF writer are this module's own (a binary STL is a 50-byte record a triangle; a one-mesh
glTF is a JSON header and two buffers): trimesh, which does both, takes 1.9 s to import (``python -X importtime -c
"import trimesh"`` beside numpy), which every replay would pay; the tests read both through trimesh as the oracle.
"""

from __future__ import annotations

import functools
import importlib.metadata
import json
import math
import struct
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from follow.formats import urdf
from follow.frames import FloatArray
from follow.kinematics import URModel

DISTRIBUTION = "example-robot-data"
INSTALL_HINT = "pip install 'follow[meshes]'"
UR_DESCRIPTION = "cmeel.prefix/share/example-robot-data/robots/ur_description"  # inside the distribution
MESH_MEDIA_TYPE = "model/gltf-binary"
MODELS_WITH_MESHES = ("UR3", "UR5", "UR10")
# link → the mesh file's stem in ur_description (meshes/<model>/collision/<stem>.stl)
_MESH_STEMS = {"base_link": "base", "shoulder_link": "shoulder", "upper_arm_link": "upperarm",
               "forearm_link": "forearm", "wrist_1_link": "wrist1", "wrist_2_link": "wrist2", "wrist_3_link": "wrist3"}
# glTF's y-up axes from z-up ones: a turn of −90° about x
_Z_UP_TO_GLTF = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
_STL_RECORD = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])  # 50 bytes


@dataclass(frozen=True)
class LinkMesh:
    """One link's mesh.

    Attributes:
        link: the link of :mod:`follow.formats.urdf` it hangs on (``base_link``, ``shoulder_link``, …).
        T_link_mesh: the mesh's frame in that link's frame (4, 4), m.
        vertices_m: the mesh's vertices (n, 3) in its own frame, m.
        triangles: vertex indices (m, 3), in the STL's winding.
        source: the mesh file it was read from.
        glb: the mesh as binary glTF (:func:`gltf_binary`), what a run embeds.
    """

    link: str
    T_link_mesh: FloatArray
    vertices_m: FloatArray
    triangles: NDArray[np.int64]
    source: Path
    glb: bytes

    def vertices_in_link(self) -> FloatArray:
        """The vertices (n, 3) in the link's frame, m."""
        R, p = self.T_link_mesh[:3, :3], self.T_link_mesh[:3, 3]
        return np.asarray(self.vertices_m @ R.T + p)


def to_gltf_axes(points_m: FloatArray) -> FloatArray:
    """Points (n, 3) of a z-up frame in glTF's y-up axes (x kept, y ← z, z ← −y)."""
    return np.asarray(np.asarray(points_m, dtype=np.float64) @ _Z_UP_TO_GLTF.T)


def read_stl(path: Path) -> tuple[FloatArray, NDArray[np.int64]]:
    """A binary STL's vertices (n, 3), m, each distinct corner once, and its triangles (m, 3) as indices into them.

    Raises:
        ValueError: the file is not a binary STL (an ASCII one, or a size that does not match its triangle count).
    """
    raw = path.read_bytes()
    count = struct.unpack_from("<I", raw, 80)[0] if len(raw) >= 84 else -1
    if count < 0 or len(raw) != 84 + _STL_RECORD.itemsize * count:
        raise ValueError(f"{path} is not a binary STL ({len(raw)} bytes)")
    corners = np.frombuffer(raw, dtype=_STL_RECORD, count=count, offset=84)["v"].reshape(-1, 3)
    vertices, index = np.unique(corners, axis=0, return_inverse=True)
    return vertices.astype(np.float64), index.reshape(-1, 3).astype(np.int64)


def gltf_binary(vertices_m: FloatArray, triangles: NDArray[np.int64]) -> bytes:
    """A one-mesh binary glTF 2.0 (``.glb``) of z-up vertices (n, 3), m, and triangles (m, 3): positions float32
    stored in glTF's y-up axes (:func:`to_gltf_axes`), indices uint32, no normals (viewers shade it flat)."""
    positions = np.ascontiguousarray(to_gltf_axes(vertices_m), dtype="<f4")
    indices = np.ascontiguousarray(triangles, dtype="<u4").reshape(-1)
    binary = positions.tobytes() + indices.tobytes()
    binary += b"\x00" * (-len(binary) % 4)
    document = {
        "asset": {"version": "2.0", "generator": "follow.formats.meshes"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": 4}]}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": len(positions), "type": "VEC3",
             "min": positions.min(axis=0).tolist(), "max": positions.max(axis=0).tolist()},
            {"bufferView": 1, "componentType": 5125, "count": len(indices), "type": "SCALAR"}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": positions.nbytes, "target": 34962},
            {"buffer": 0, "byteOffset": positions.nbytes, "byteLength": indices.nbytes, "target": 34963}],
        "buffers": [{"byteLength": len(binary)}],
    }
    text = json.dumps(document, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(text), b"JSON") + text
            + struct.pack("<I4s", len(binary), b"BIN\x00") + binary)


def vertex_normals(vertices_m: FloatArray, triangles: NDArray[np.int64]) -> FloatArray:
    """Unit normals (n, 3) at the vertices: the area-weighted mean of their triangles' normals (for shading)."""
    v = np.asarray(vertices_m, dtype=np.float64)
    a, b, c = v[triangles[:, 0]], v[triangles[:, 1]], v[triangles[:, 2]]
    face = np.cross(b - a, c - a)  # length: twice the area
    out = np.zeros_like(v)
    for k in range(3):
        np.add.at(out, triangles[:, k], face)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return np.asarray(np.divide(out, length, out=np.zeros_like(out), where=length > 0))


def ur_description_dir() -> Path | None:
    """``ur_description`` of the installed example-robot-data, or None when the extra is not installed."""
    try:
        dist = importlib.metadata.distribution(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        return None
    path = Path(str(dist.locate_file(UR_DESCRIPTION)))
    return path if path.is_dir() else None


def ur_description_urdf(model: URModel) -> Path | None:
    """ROS-Industrial's URDF of ``model`` in example-robot-data, or None (no meshes for it, or not installed)."""
    root = ur_description_dir()
    if root is None or model.name not in MODELS_WITH_MESHES:
        return None
    path = root / "urdf" / f"{model.name.lower()}_robot.urdf"
    return path if path.is_file() else None


def _origin(element: ET.Element | None) -> FloatArray:
    """The 4×4 of a URDF ``<origin xyz rpy>`` (rpy: R = Rz(yaw) · Ry(pitch) · Rx(roll))."""
    T = np.eye(4)
    if element is None:
        return T
    x, y, z = (float(v) for v in element.get("xyz", "0 0 0").split())
    roll, pitch, yaw = (float(v) for v in element.get("rpy", "0 0 0").split())
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw),
                              math.sin(yaw))
    T[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                 [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                 [-sp, cp * sr, cp * cr]]
    T[:3, 3] = (x, y, z)
    return T


def urdf_links_at_zero(path: Path) -> dict[str, FloatArray]:
    """Every link's frame in the root link's (4, 4), m, of the URDF at ``path`` with every joint at 0 (a joint at 0
    is its origin, whatever its axis)."""
    joints: dict[str, tuple[str, FloatArray]] = {}
    for joint in ET.parse(path).getroot().findall("joint"):  # the robot's own (not a transmission's joint names)
        parent, child = joint.find("parent"), joint.find("child")
        if parent is not None and child is not None:
            joints[child.get("link", "")] = (parent.get("link", ""), _origin(joint.find("origin")))

    def in_root(link: str) -> FloatArray:
        T = np.eye(4)
        while link in joints:
            parent, origin = joints[link]
            T = origin @ T
            link = parent
        return T

    return {link: in_root(link) for link in joints}


def ur_description_link_offsets(model: URModel, path: Path) -> dict[str, FloatArray]:
    """Each meshed link's frame of ROS-Industrial's URDF at ``path`` in the same link's frame of ours (4, 4): the
    fixed ``T_ours_theirs`` of the module docstring, at q = 0 (both URDFs are rooted at ``base_link``)."""
    theirs = urdf_links_at_zero(path)
    zero = np.zeros(6)
    out = {}
    for link in _MESH_STEMS:
        ours = urdf.chain_transform(model, zero, link, root=urdf.ROOT_LINK)
        out[link] = np.linalg.inv(ours) @ theirs.get(link, np.eye(4))  # the root link is no joint's child
    return out


@functools.lru_cache(maxsize=8)
def _link_meshes(model: URModel) -> tuple[LinkMesh, ...]:
    path = ur_description_urdf(model)
    if path is None:
        return ()
    offsets = ur_description_link_offsets(model, path)
    out = []
    for link, stem in _MESH_STEMS.items():
        source = path.parent.parent / "meshes" / model.name.lower() / "collision" / f"{stem}.stl"
        vertices, triangles = read_stl(source)
        out.append(LinkMesh(link, offsets[link], vertices, triangles, source, gltf_binary(vertices, triangles)))
    return tuple(out)


def link_meshes(model: URModel) -> tuple[LinkMesh, ...]:
    """The meshes of ``model``'s links (:data:`MODELS_WITH_MESHES`), base first; () when it has none here (an
    e-Series arm, or example-robot-data not installed: the primitive model is then all there is)."""
    return _link_meshes(model)
