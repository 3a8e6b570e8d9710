"""The URDF of a Universal Robots arm, built from the DH table of :mod:`follow.kinematics` (no meshes).

Names and frames are Universal Robots' own (ur_description): the root link ``base_link``; ``base_link_inertia``
and ``base`` hang off it turned 180° about z (``base`` is the controller's base frame, the frame every pose of a run
is in); the six revolute joints ``shoulder_pan_joint`` … ``wrist_3_joint`` (:data:`follow.formats.rosmsg.UR_JOINT_NAMES`)
carry ``shoulder_link`` … ``wrist_3_link``; ``flange`` (x along the tool axis, ROS-Industrial's convention) and
``tool0`` (= the DH flange frame, what :meth:`URModel.fk` returns) are fixed to ``wrist_3_link``.

Joint ``i``'s origin is ``Tx(a_{i-1}) · Rx(α_{i-1}) · Tz(d_i)`` of the DH table (``a_0 = α_0 = 0``, measured from
``base_link_inertia``), i.e. translation ``(a_{i-1}, −d_i sin α_{i-1}, d_i cos α_{i-1})`` and rpy ``(α_{i-1}, 0, 0)``;
its axis is z. So ``T_base_tool0(q)`` of this URDF is the DH product ``A_1 ⋯ A_6`` exactly (to rounding), which
``tests/unit/test_urdf.py`` checks with pinocchio's URDF parser for every model. For the UR tables this is the same
layout as ur_description's ``default_kinematics.yaml`` (it writes wrist_3's rpy as (π/2, π, π), the same rotation).

Visuals are primitives sized from the DH lengths (cylinders for the joint housings and the links), so the model
renders offline in every viewer (Foxglove desktop and web, Rerun, rviz2) with nothing to resolve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal
from xml.sax.saxutils import quoteattr

import numpy as np

from follow.formats.rosmsg import UR_JOINT_NAMES
from follow.frames import FloatArray
from follow.kinematics import URModel

ROOT_LINK = "base_link"
BASE_FRAME = "base"  # the controller's base frame (runs' poses are in it)
TOOL_FRAME = "tool0"  # the flange as URModel.fk gives it
LINK_NAMES = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")

# Nominal joint torque limits (N·m) per model, as ur_description's joint_limits.yaml gives them; the URDF needs an
# effort attribute on a revolute limit, nothing here uses the values.
_EFFORT_NM: dict[str, tuple[float, ...]] = {
    "UR3": (56.0, 56.0, 28.0, 12.0, 12.0, 12.0),
    "UR3e": (54.0, 54.0, 28.0, 9.0, 9.0, 9.0),
    "UR5": (150.0, 150.0, 150.0, 28.0, 28.0, 28.0),
    "UR5e": (150.0, 150.0, 150.0, 28.0, 28.0, 28.0),
    "UR10": (330.0, 330.0, 150.0, 56.0, 56.0, 56.0),
    "UR10e": (330.0, 330.0, 150.0, 56.0, 56.0, 56.0),
}

_GREY = (0.70, 0.72, 0.74, 1.0)
_BLUE = (0.16, 0.43, 0.67, 1.0)  # UR's joint caps
_DARK = (0.20, 0.20, 0.22, 1.0)


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint: ``T_parent_child(q) = T_origin · Rz(q)`` for a revolute joint (axis z), ``T_origin`` for a
    fixed one.

    Attributes:
        name, kind, parent, child: as in the URDF (``kind`` "revolute" or "fixed").
        xyz_m: the origin's translation, m.
        rpy_rad: the origin's roll, pitch, yaw (fixed axes x, y, z: ``R = Rz(y) Ry(p) Rx(r)``), rad.
        lower_rad, upper_rad, velocity_rad_s, effort_nm: the revolute limits (0 for a fixed joint).
    """

    name: str
    kind: Literal["revolute", "fixed"]
    parent: str
    child: str
    xyz_m: tuple[float, float, float]
    rpy_rad: tuple[float, float, float]
    lower_rad: float = 0.0
    upper_rad: float = 0.0
    velocity_rad_s: float = 0.0
    effort_nm: float = 0.0

    def origin(self) -> FloatArray:
        """``T_origin`` (4, 4): the child's frame in the parent's at q = 0 (m)."""
        T = np.eye(4)
        T[:3, :3] = rpy_matrix(*self.rpy_rad)
        T[:3, 3] = self.xyz_m
        return T

    def transform(self, q_rad: float = 0.0) -> FloatArray:
        """``T_parent_child`` (4, 4) at joint angle ``q_rad`` (ignored for a fixed joint), m."""
        T = self.origin()
        if self.kind == "revolute":
            c, s = math.cos(q_rad), math.sin(q_rad)
            T[:3, :3] = T[:3, :3] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return T


def rpy_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """URDF's rpy: ``Rz(yaw) · Ry(pitch) · Rx(roll)`` (3, 3)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def matrix_rpy(R: FloatArray) -> tuple[float, float, float]:
    """The rpy (rad) of a rotation matrix, :func:`rpy_matrix`'s inverse (pitch in [−π/2, π/2])."""
    R = np.asarray(R, dtype=np.float64)
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-12:  # gimbal lock: yaw folded into roll
        return math.atan2(-R[1, 2], R[1, 1]), pitch, 0.0
    return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])


def _sin_cos(angle: float) -> tuple[float, float]:
    """sin and cos, exact (0, ±1) at multiples of π/2 so the URDF text carries no 6e-17 residues."""
    s, c = math.sin(angle), math.cos(angle)
    return (0.0 if abs(s) < 1e-15 else s), (0.0 if abs(c) < 1e-15 else c)


def _clean(values: tuple[float, ...] | FloatArray) -> tuple[float, float, float]:
    x, y, z = (0.0 if abs(float(v)) < 1e-15 else float(v) for v in values)
    return x, y, z


# ROS-Industrial's flange: x along the tool axis (the DH z6), from wrist_3_link; tool0 = the DH flange frame
_FLANGE_RPY = (0.0, -math.pi / 2, -math.pi / 2)


def joints(model: URModel) -> tuple[UrdfJoint, ...]:
    """Every joint of the URDF, parents before children: two fixed joints at the base, the six revolute joints in
    :data:`UR_JOINT_NAMES` order, then ``wrist_3-flange`` and ``flange-tool0``."""
    out = [
        UrdfJoint("base_link-base_link_inertia", "fixed", ROOT_LINK, "base_link_inertia", (0.0, 0.0, 0.0),
                  (0.0, 0.0, math.pi)),
        UrdfJoint("base_link-base_fixed_joint", "fixed", ROOT_LINK, BASE_FRAME, (0.0, 0.0, 0.0), (0.0, 0.0, math.pi)),
    ]
    effort = _EFFORT_NM.get(model.name, _EFFORT_NM["UR5"])
    parent = "base_link_inertia"
    a_prev, alpha_prev = 0.0, 0.0
    for i, (name, child) in enumerate(zip(UR_JOINT_NAMES, LINK_NAMES, strict=True)):
        d = model.d_m[i]
        s, c = _sin_cos(alpha_prev)
        out.append(UrdfJoint(name, "revolute", parent, child, _clean((a_prev, -d * s, d * c)), _clean((alpha_prev, 0.0, 0.0)),
                             float(model.q_min_rad[i]), float(model.q_max_rad[i]),
                             float(model.max_joint_speed_rad_s[i]), effort[i]))
        parent, a_prev, alpha_prev = child, model.a_m[i], model.alpha_rad[i]
    # wrist_3_link → tool0 is Tx(a6) Rx(α6) (the identity for UR tables), split at the flange
    flange = UrdfJoint("wrist_3-flange", "fixed", LINK_NAMES[-1], "flange", (0.0, 0.0, 0.0), _FLANGE_RPY)
    s, c = _sin_cos(alpha_prev)
    last = np.eye(4)
    last[:3, :3] = [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
    last[0, 3] = a_prev
    T_flange_tool = np.linalg.inv(flange.origin()) @ last
    tool = UrdfJoint("flange-tool0", "fixed", "flange", TOOL_FRAME, _clean(T_flange_tool[:3, 3]),
                     _clean(matrix_rpy(T_flange_tool[:3, :3])))
    return (*out, flange, tool)


def revolute_joints(model: URModel) -> tuple[UrdfJoint, ...]:
    """The six revolute joints, in :data:`UR_JOINT_NAMES` order."""
    return tuple(j for j in joints(model) if j.kind == "revolute")


def fixed_joints(model: URModel) -> tuple[UrdfJoint, ...]:
    """The fixed joints (what ``/tf_static`` carries)."""
    return tuple(j for j in joints(model) if j.kind == "fixed")


def link_names(model: URModel) -> tuple[str, ...]:
    """Every link of the URDF, the root first."""
    return (ROOT_LINK, *(j.child for j in joints(model)))


def chain_transform(model: URModel, q_rad: FloatArray, frame: str = TOOL_FRAME, root: str = BASE_FRAME) -> FloatArray:
    """``T_root_frame`` (4, 4, m) composed along the URDF tree at joints ``q_rad`` (6,) rad (frames are link names)."""
    q = np.asarray(q_rad, dtype=np.float64)
    by_child = {j.child: j for j in joints(model)}
    angle = {name: float(q[i]) for i, name in enumerate(UR_JOINT_NAMES)}

    def from_root_link(link: str) -> FloatArray:
        T = np.eye(4)
        while link != ROOT_LINK:
            j = by_child[link]
            T = j.transform(angle.get(j.name, 0.0)) @ T
            link = j.parent
        return T

    return np.linalg.inv(from_root_link(root)) @ from_root_link(frame)  # type: ignore[no-any-return]


# ---------------------------------------------------------------- visuals
def _num(x: float) -> str:
    """A float as the shortest text that reads back as the same double."""
    return repr(float(x)) if x != 0.0 else "0"


def _vec(values: tuple[float, ...]) -> str:
    return " ".join(_num(v) for v in values)


@dataclass(frozen=True)
class _Cylinder:
    radius_m: float
    length_m: float
    xyz_m: tuple[float, float, float]
    rpy_rad: tuple[float, float, float]
    material: str


def _along(start: FloatArray, end: FloatArray, radius: float, material: str) -> _Cylinder | None:
    """A cylinder from ``start`` to ``end`` (link frame, m); None when they coincide."""
    v = np.asarray(end, dtype=np.float64) - np.asarray(start, dtype=np.float64)
    length = float(np.linalg.norm(v))
    if length < 1e-6:
        return None
    u = v / length
    # rotate z onto u: pitch about y then yaw about z
    rpy = (0.0, math.atan2(math.hypot(u[0], u[1]), u[2]), math.atan2(u[1], u[0]))
    mid = (np.asarray(start) + np.asarray(end)) / 2.0
    mm = 4  # visuals to 0.1 mm: they need no more, and the text stays short
    return _Cylinder(round(radius, mm), round(length, mm), _clean(tuple(round(float(v), mm) for v in mid)), _clean(rpy),
                     material)


def _visuals(model: URModel) -> dict[str, list[_Cylinder]]:
    """Primitive visuals per link, in the link's frame. Radii from the arm's size: joint housings of the shoulder
    and elbow 7.5 % of the upper arm + forearm length (about 6 cm on a UR5), the wrist's 70 % of that."""
    reach = abs(model.a_m[1]) + abs(model.a_m[2])
    r_big = 0.075 * reach
    r_wrist = 0.7 * r_big
    out: dict[str, list[_Cylinder]] = {name: [] for name in link_names(model)}
    d1 = model.d_m[0]
    base = _along(np.zeros(3), np.array([0.0, 0.0, 0.75 * d1]), 1.15 * r_big, "follow_dark")
    if base is not None:
        out[ROOT_LINK].append(base)
    by_parent = {j.parent: j for j in joints(model) if j.kind == "revolute"}
    # shoulder column: from the base's top up to the shoulder pan housing (in base_link_inertia, which is base_link
    # turned about z: a z segment is the same in both)
    column = _along(np.array([0.0, 0.0, 0.75 * d1]), np.array([0.0, 0.0, d1]), r_big, "follow_grey")
    if column is not None:
        out["base_link_inertia"].append(column)
    for i, link in enumerate(LINK_NAMES):
        radius = r_big if i < 3 else r_wrist
        # the housing of the joint that moves this link, along its z axis
        housing = _along(np.array([0.0, 0.0, -1.1 * radius]), np.array([0.0, 0.0, 1.1 * radius]), radius, "follow_blue")
        if housing is not None:
            out[link].append(housing)
        nxt = by_parent.get(link)
        if nxt is None:  # wrist_3: a flange disc along z
            disc = _along(np.zeros(3), np.array([0.0, 0.0, 0.25 * radius]), 0.8 * radius, "follow_dark")
            if disc is not None:
                out[link].append(disc)
            continue
        a = model.a_m[i]
        corner = np.array([a, 0.0, 0.0])
        end = np.asarray(nxt.xyz_m, dtype=np.float64)
        tube = 0.75 * radius
        for start, stop in ((np.zeros(3), corner), (corner, end)):  # along the link (a), then the offset (d)
            cyl = _along(start, stop, tube, "follow_grey")
            if cyl is not None:
                out[link].append(cyl)
    return out


def urdf_xml(model: URModel, robot_name: str | None = None, primitives: bool = True) -> str:
    """The URDF text of ``model`` (UR names, DH-exact origins, revolute limits from the model, primitive visuals).

    ``robot_name``: the ``<robot name>`` (default: the model's name in lower case, e.g. ``ur5e``).
    ``primitives``: False leaves the links without visuals (a viewer that draws the meshes of
    :mod:`follow.formats.meshes` on them instead).
    """
    name = robot_name or model.name.lower()
    visuals = _visuals(model) if primitives else {}
    lines = ['<?xml version="1.0"?>',
             f"<!-- {model.name} built by follow.formats.urdf from the DH table of follow.kinematics: "
             "primitives only, no meshes -->",
             f"<robot name={quoteattr(name)}>"]
    for mat, rgba in (("follow_grey", _GREY), ("follow_blue", _BLUE), ("follow_dark", _DARK)):
        lines.append(f'  <material name="{mat}"><color rgba="{_vec(rgba)}"/></material>')
    for link in link_names(model):
        cyls = visuals.get(link, [])
        if not cyls:
            lines.append(f'  <link name="{link}"/>')
            continue
        lines.append(f'  <link name="{link}">')
        for c in cyls:
            lines += ["    <visual>",
                      f'      <origin xyz="{_vec(c.xyz_m)}" rpy="{_vec(c.rpy_rad)}"/>',
                      f'      <geometry><cylinder radius="{_num(c.radius_m)}" length="{_num(c.length_m)}"/></geometry>',
                      f'      <material name="{c.material}"/>',
                      "    </visual>"]
        lines.append("  </link>")
    for j in joints(model):
        lines.append(f'  <joint name="{j.name}" type="{j.kind}">')
        lines.append(f'    <parent link="{j.parent}"/>')
        lines.append(f'    <child link="{j.child}"/>')
        lines.append(f'    <origin xyz="{_vec(j.xyz_m)}" rpy="{_vec(j.rpy_rad)}"/>')
        if j.kind == "revolute":
            lines.append('    <axis xyz="0 0 1"/>')
            lines.append(f'    <limit lower="{_num(j.lower_rad)}" upper="{_num(j.upper_rad)}" '
                         f'effort="{_num(j.effort_nm)}" velocity="{_num(j.velocity_rad_s)}"/>')
        lines.append("  </joint>")
    lines.append("</robot>")
    return "\n".join(lines) + "\n"
