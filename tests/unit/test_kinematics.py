"""Kinematics: FK anchors, IK round trips (all branches), nearest branch, Jacobian, pinocchio cross-check."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from follow.errors import ConfigError
from follow.kinematics import (
    MODELS,
    UR5,
    UR10e,
    base_to_ros_base_link,
    manipulability_condition,
    model_by_name,
    ros_base_link_to_base,
)

Q_START = np.radians([30.0, -90.0, 90.0, -90.0, -90.0, 0.0])


def test_ur5_start_pose_matches_the_controller() -> None:
    T = UR5.fk(Q_START)
    assert np.allclose(T[:3, 3], [-0.3671, -0.3380, 0.4319], atol=5e-4)
    # tool z points down at this pose
    assert np.allclose(T[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)


def test_ur5_zero_pose_is_the_published_one() -> None:
    # all joints 0: the arm stretched along −x of the base; flange at x = a2 + a3, y = −(d4 + d6), z = d1 − d5
    T = UR5.fk(np.zeros(6))
    assert np.allclose(T[:3, 3], [-0.425 - 0.39225, -0.10915 - 0.0823, 0.089159 - 0.09465], atol=1e-12)


@pytest.mark.parametrize("name", list(MODELS))
def test_ik_round_trip_every_branch(name: str) -> None:
    model = MODELS[name]
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(300):
        q = rng.uniform(-math.pi, math.pi, 6)
        T = model.fk(q)
        sols = model.ik(T, q)
        assert 1 <= len(sols) <= 8
        for s in sols:
            worst = max(worst, float(np.max(np.abs(model.fk(s) - T))))
        near = model.ik_nearest(T, q)
        assert near is not None
        assert np.max(np.abs(near - q)) < 1e-6
    assert worst < 1e-9


def test_ik_finds_eight_distinct_branches_at_a_generic_pose() -> None:
    sols = UR5.ik(UR5.fk(Q_START), Q_START)
    assert sols.shape == (8, 6)
    wrapped = np.mod(sols + math.pi, 2 * math.pi)
    assert len({tuple(np.round(r, 6)) for r in wrapped}) == 8


def test_ik_wrist_singularity_keeps_q6() -> None:
    q = np.array([0.3, -1.2, 1.4, -0.7, 0.0, 0.9])  # q5 = 0: q4 and q6 axes aligned
    T = UR5.fk(q)
    sols = UR5.ik(T, q)
    assert len(sols) >= 1
    for s in sols:
        assert np.max(np.abs(UR5.fk(s) - T)) < 1e-9
    near = UR5.ik_nearest(T, q)
    assert near is not None
    assert near[5] == pytest.approx(0.9)
    assert np.max(np.abs(near - q)) < 1e-6


def test_ik_respects_joint_limits_and_2pi_equivalents() -> None:
    q = np.array([3.0, -1.0, 1.2, -1.5, -1.5, 6.0])  # q6 beyond π: nearest must stay there
    near = UR5.ik_nearest(UR5.fk(q), q)
    assert near is not None
    assert near[5] == pytest.approx(6.0, abs=1e-9)
    limited = UR5.with_limits((-math.pi,) * 6, (math.pi,) * 6)
    for s in limited.ik(UR5.fk(q), q):
        assert np.all(s >= -math.pi) and np.all(s <= math.pi)
    near_l = limited.ik_nearest(UR5.fk(q), q)
    assert near_l is not None
    assert near_l[5] == pytest.approx(6.0 - 2 * math.pi, abs=1e-9)


@pytest.mark.parametrize("bad", ["far", "nan", "inf"])
def test_ik_unreachable_or_invalid_gives_nothing(bad: str) -> None:
    T = UR5.fk(Q_START)
    if bad == "far":
        T[:3, 3] = [2.0, 0.0, 0.5]
    elif bad == "nan":
        T[0, 3] = math.nan
    else:
        T[2, 2] = math.inf
    assert UR5.ik(T).shape == (0, 6)
    assert UR5.ik_nearest(T, Q_START) is None


def test_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(-math.pi, math.pi, 6)
        J = UR5.jacobian(q)
        h = 1e-7
        T0 = UR5.fk(q)
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = h
            T1 = UR5.fk(q + dq)
            assert np.allclose((T1[:3, 3] - T0[:3, 3]) / h, J[:3, i], atol=1e-5)
            dR = (T1[:3, :3] - T0[:3, :3]) / h @ T0[:3, :3].T  # skew(ω)
            w = np.array([dR[2, 1], dR[0, 2], dR[1, 0]])
            assert np.allclose(w, J[3:, i], atol=1e-5)


@pytest.mark.parametrize("name", ["UR5", "UR10e", "UR3"])
def test_pinocchio_model_from_the_same_table_agrees(name: str) -> None:
    model = MODELS[name]
    pm, pd = model.to_pinocchio()
    fid = pm.getFrameId("tool0")  # type: ignore[attr-defined]
    rng = np.random.default_rng(11)
    for _ in range(25):
        q = rng.uniform(-math.pi, math.pi, 6)
        pin.forwardKinematics(pm, pd, q)
        pin.updateFramePlacements(pm, pd)
        assert np.allclose(pd.oMf[fid].homogeneous, model.fk(q), atol=1e-12)  # type: ignore[attr-defined]
        J = pin.computeFrameJacobian(pm, pd, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        assert np.allclose(J, model.jacobian(q), atol=1e-12)


def test_ros_base_link_is_180_degrees_about_z() -> None:
    T = UR5.fk(Q_START)
    R = base_to_ros_base_link(T)
    assert np.allclose(R[:3, 3], [0.3671, 0.3380, 0.4319], atol=5e-4)
    assert np.allclose(ros_base_link_to_base(R), T)


def test_model_by_name() -> None:
    assert model_by_name("UR10e") is UR10e
    assert model_by_name("ur5") is UR5
    with pytest.raises(ConfigError, match="UR7"):
        model_by_name("UR7")


def test_condition_number_grows_toward_the_elbow_singularity() -> None:
    q = Q_START.copy()
    c_far = manipulability_condition(UR5.jacobian(q))
    q[2] = 0.02  # elbow almost straight
    c_near = manipulability_condition(UR5.jacobian(q))
    assert c_far < 17.0 < c_near
