"""The URDF built from the DH tables: pinocchio's URDF parser gives the DH FK for tool0, UR's names and order,
limits from the model, one tree of UR's links with primitive visuals."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from follow.formats import urdf
from follow.formats.rosmsg import UR_JOINT_NAMES
from follow.kinematics import MODELS, URModel, fk_numba

UR_LINKS = {"base_link", "base_link_inertia", "base", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
            "wrist_2_link", "wrist_3_link", "flange", "tool0"}


def _rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    s = np.linalg.norm([Ra.T @ Rb - (Ra.T @ Rb).T]) / (2.0 * np.sqrt(2.0))
    return float(np.arctan2(s, c))


@pytest.mark.parametrize("name", list(MODELS))
def test_pinocchio_fk_of_tool0_equals_the_dh_fk(name: str) -> None:
    model = MODELS[name]
    pm = pin.buildModelFromXML(urdf.urdf_xml(model))
    data = pm.createData()
    base, tool = pm.getFrameId("base"), pm.getFrameId("tool0")
    rng = np.random.default_rng(11)
    for _ in range(200):
        q = rng.uniform(model.q_min, model.q_max)
        pin.forwardKinematics(pm, data, q)
        pin.updateFramePlacements(pm, data)
        T = (data.oMf[base].inverse() * data.oMf[tool]).homogeneous
        for ref in (model.fk(q), fk_numba(model, q)):
            assert np.abs(T[:3, 3] - ref[:3, 3]).max() < 1e-9
            assert _rotation_angle(T[:3, :3], ref[:3, :3]) < 1e-9


@pytest.mark.parametrize("name", list(MODELS))
def test_joint_names_order_and_limits_are_the_models(name: str) -> None:
    model = MODELS[name]
    pm = pin.buildModelFromXML(urdf.urdf_xml(model))
    assert tuple(pm.names)[1:] == UR_JOINT_NAMES
    assert pm.nq == 6
    assert np.allclose(pm.lowerPositionLimit, model.q_min, atol=0)
    assert np.allclose(pm.upperPositionLimit, model.q_max, atol=0)
    assert np.allclose(pm.velocityLimit, model.max_joint_speed_rad_s, atol=0)
    assert tuple(j.name for j in urdf.revolute_joints(model)) == UR_JOINT_NAMES


@pytest.mark.parametrize("name", list(MODELS))
def test_one_tree_of_urs_links_with_primitive_visuals(name: str) -> None:
    root = ET.fromstring(urdf.urdf_xml(MODELS[name]))
    links = {link.get("name") for link in root.iter("link")}
    assert links == UR_LINKS
    parents: dict[str, str] = {}
    for joint in root.iter("joint"):
        child = joint.find("child").get("link")  # type: ignore[union-attr]
        assert child not in parents, f"{child} has two parents"
        parents[str(child)] = str(joint.find("parent").get("link"))  # type: ignore[union-attr]
    assert links - set(parents) == {"base_link"}  # one root
    assert not [x for x in root.iter() if x.tag == "mesh"]
    for link in root.iter("link"):
        if link.get("name") not in ("base", "flange", "tool0"):
            geometry = link.findall("visual/geometry/*")
            assert geometry and all(g.tag in ("cylinder", "box", "sphere") for g in geometry), link.get("name")
            for g in geometry:
                assert float(g.get("radius", "1")) > 0 and float(g.get("length", "1")) > 0


@pytest.mark.parametrize("name", list(MODELS))
def test_chain_transform_is_the_fk_and_the_base_is_urs(name: str) -> None:
    model = MODELS[name]
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 6)
        assert np.abs(urdf.chain_transform(model, q) - fk_numba(model, q)).max() < 1e-12
    # ROS' base_link is the controller's base turned 180° about z
    T = urdf.chain_transform(model, np.zeros(6), frame="base", root="base_link")
    assert np.allclose(T, np.diag([-1.0, -1.0, 1.0, 1.0]), atol=1e-15)


def test_ur5_layout_matches_ur_descriptions_default_kinematics() -> None:
    by_name = {j.name: j for j in urdf.joints(MODELS["UR5"])}
    assert by_name["shoulder_pan_joint"].xyz_m == (0.0, 0.0, 0.089159)
    assert by_name["elbow_joint"].xyz_m == (-0.425, 0.0, 0.0)
    assert by_name["wrist_1_joint"].xyz_m == (-0.39225, 0.0, 0.10915)
    assert by_name["wrist_2_joint"].xyz_m == (0.0, -0.09465, 0.0)
    assert by_name["wrist_3_joint"].xyz_m == (0.0, 0.0823, 0.0)
    # UR writes wrist_3's rpy as (π/2, π, π): the same rotation
    assert np.allclose(urdf.rpy_matrix(*by_name["wrist_3_joint"].rpy_rad), urdf.rpy_matrix(np.pi / 2, np.pi, np.pi))


def test_rpy_round_trip() -> None:
    rng = np.random.default_rng(5)
    for _ in range(100):
        r, p, y = rng.uniform(-np.pi, np.pi), rng.uniform(-1.5, 1.5), rng.uniform(-np.pi, np.pi)
        R = urdf.rpy_matrix(r, p, y)
        assert np.allclose(urdf.rpy_matrix(*urdf.matrix_rpy(R)), R, atol=1e-12)


def test_a_non_ur_flange_offset_stays_exact() -> None:
    """A DH table with a6 ≠ 0 and α6 ≠ 0 still gives the DH FK at tool0 (the flange → tool0 joint absorbs it)."""
    base = MODELS["UR5"]
    odd = URModel("odd", base.d_m, (*base.a_m[:5], 0.05), (*base.alpha_rad[:5], 0.3))
    pm = pin.buildModelFromXML(urdf.urdf_xml(odd))
    data = pm.createData()
    q = np.array([0.3, -1.0, 1.2, -0.4, 0.8, 2.0])
    pin.forwardKinematics(pm, data, q)
    pin.updateFramePlacements(pm, data)
    T = (data.oMf[pm.getFrameId("base")].inverse() * data.oMf[pm.getFrameId("tool0")]).homogeneous
    assert np.abs(T - fk_numba(odd, q)).max() < 1e-12
