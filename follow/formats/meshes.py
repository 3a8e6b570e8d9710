"""Universal Robots' own link meshes for the 3-D scene, placed on the links of :mod:`follow.formats.urdf`.

Where they come from: the ``example-robot-data`` package (BSD-2-Clause; the ``follow[meshes]`` extra, 6.0), whose
``ur_description`` carries ROS-Industrial's UR3, UR5 and UR10 meshes and URDFs. The e-Series arms have no meshes
there: their scene keeps the primitive model of :mod:`follow.formats.urdf` (as does any arm when the extra is not
installed). The collision meshes (STL, 0.2–1.9 MB a model) are used: the visual ones are COLLADA files of 1–2 MB
each, which neither Rerun nor a run file should carry.

Placement. ROS-Industrial's URDF hangs each mesh on its own link frames (the ROS 1 layout: joint axes along y,
``shoulder_link`` offsets of 0.13585 m …), which are not the DH-aligned frames of :mod:`follow.formats.urdf`. Both
chains turn about the same physical axes, so each link's frame in one is a fixed transform of the same link's frame
in the other: ``T_ours_theirs = T_base_ours(q)⁻¹ · T_base_theirs(q)``, taken here at q = 0 from both URDFs through
pinocchio's URDF reader. ``tests/unit/test_meshes.py`` checks that it is the same at random joints (so a mesh turns
with its link) and that every mesh lies on its link.

How viewers get them (:data:`MESH_MEDIA_TYPE`): the scene writer embeds each link's mesh as binary glTF in a
``foxglove_msgs/msg/SceneUpdate`` on ``/follow/robot_meshes`` (:mod:`follow.formats.foxglove_msgs`), attached to
the link's frame, so Foxglove (desktop and web) draws them from the file alone, offline, moved by ``/tf``; the
Rerun view (:mod:`follow.sessions.view3d`) reads the same messages back into ``Mesh3D``. glTF is y-up by its
specification and Foxglove turns every glTF model +90° about x into its z-up world, so the vertices are stored
turned −90° about x (:func:`to_gltf_axes`); STL would depend on a viewer setting (Foxglove's "mesh up axis").
"""

from __future__ import annotations

import functools
import importlib.metadata
import io
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from follow.formats import urdf
from follow.frames import FloatArray
from follow.kinematics import URModel

log = logging.getLogger(__name__)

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


@dataclass(frozen=True)
class LinkMesh:
    """One link's mesh.

    Attributes:
        link: the link of :mod:`follow.formats.urdf` it hangs on (``base_link``, ``shoulder_link``, …).
        T_link_mesh: the mesh's frame in that link's frame (4, 4), m.
        vertices_m: the mesh's vertices (n, 3) in its own frame, m.
        triangles: vertex indices (m, 3), counter-clockwise seen from outside.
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



def gltf_binary(vertices_m: FloatArray, triangles: NDArray[np.int64]) -> bytes:
    """A one-mesh binary glTF of z-up vertices (n, 3), m, and triangles (m, 3), stored in glTF's y-up axes
    (:func:`to_gltf_axes`; trimesh writes it)."""
    import trimesh

    data = trimesh.Trimesh(vertices=to_gltf_axes(vertices_m), faces=triangles, process=False).export(file_type="glb")
    assert isinstance(data, bytes)
    return data


def to_gltf_axes(points_m: FloatArray) -> FloatArray:
    """Points (n, 3) of a z-up frame in glTF's y-up axes (x kept, y ← z, z ← −y)."""
    return np.asarray(np.asarray(points_m, dtype=np.float64) @ _Z_UP_TO_GLTF.T)


def from_gltf_axes(points_m: FloatArray) -> FloatArray:
    """The inverse of :func:`to_gltf_axes` (what a z-up viewer does to a glTF model)."""
    return np.asarray(np.asarray(points_m, dtype=np.float64) @ _Z_UP_TO_GLTF)


def read_glb(data: bytes) -> tuple[FloatArray, NDArray[np.int64]]:
    """Vertices (n, 3) and triangles (m, 3) of a one-mesh binary glTF as :func:`gltf_binary` writes it, back in the
    z-up axes it was made from."""
    import trimesh

    mesh = trimesh.load(io.BytesIO(data), file_type="glb", force="mesh", process=False)
    assert isinstance(mesh, trimesh.Trimesh)
    return from_gltf_axes(np.asarray(mesh.vertices)), np.asarray(mesh.faces, dtype=np.int64)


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


def _frame_poses(pin_model: object, links: tuple[str, ...]) -> dict[str, FloatArray]:
    import pinocchio as pin

    data = pin_model.createData()  # type: ignore[attr-defined]
    pin.framesForwardKinematics(pin_model, data, pin.neutral(pin_model))
    return {link: np.array(data.oMf[pin_model.getFrameId(link)].homogeneous) for link in links}  # type: ignore[attr-defined]


def ur_description_link_offsets(model: URModel, path: Path) -> dict[str, FloatArray]:
    """Each meshed link's frame of ROS-Industrial's URDF at ``path`` in the same link's frame of ours (4, 4): the
    fixed ``T_ours_theirs`` of the module docstring, at q = 0 (both URDFs read by pinocchio)."""
    import pinocchio as pin

    links = tuple(_MESH_STEMS)
    ours = _frame_poses(pin.buildModelFromXML(urdf.urdf_xml(model)), links)
    theirs = _frame_poses(pin.buildModelFromUrdf(str(path)), links)
    return {link: np.linalg.inv(ours[link]) @ theirs[link] for link in links}


@functools.lru_cache(maxsize=8)
def _link_meshes(name: str, model: URModel) -> tuple[LinkMesh, ...]:
    path = ur_description_urdf(model)
    if path is None:
        return ()
    import trimesh

    offsets = ur_description_link_offsets(model, path)
    out = []
    for link, stem in _MESH_STEMS.items():
        source = path.parent.parent / "meshes" / name.lower() / "collision" / f"{stem}.stl"
        mesh = trimesh.load(source, file_type="stl", force="mesh")
        assert isinstance(mesh, trimesh.Trimesh)
        vertices, triangles = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
        out.append(LinkMesh(link, offsets[link], vertices, triangles, source, gltf_binary(vertices, triangles)))
    return tuple(out)


def link_meshes(model: URModel) -> tuple[LinkMesh, ...]:
    """The meshes of ``model``'s links (:data:`MODELS_WITH_MESHES`), base first; () when it has none here (an
    e-Series arm, or example-robot-data or trimesh not installed: the primitive model is then all there is)."""
    try:
        return _link_meshes(model.name, model)
    except ImportError:
        log.info("no meshes for the %s: trimesh is not installed (%s)", model.name, INSTALL_HINT)
        return ()
