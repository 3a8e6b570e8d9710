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
    URModel,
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


def _wrapped(dq: np.ndarray) -> np.ndarray:
    """Joint differences into [−π, π) (rad)."""
    return np.mod(dq + math.pi, 2 * math.pi) - math.pi


def _pose_error(T: np.ndarray, T_ref: np.ndarray) -> tuple[float, float]:
    """Position error (m) and rotation angle (rad) between two poses; the angle from the skew part of R_refᵀ R
    (exact for small angles, where acos of the trace is not)."""
    R = T_ref[:3, :3].T @ T[:3, :3]
    w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    angle = math.atan2(float(np.linalg.norm(w)), 0.5 * (float(np.trace(R)) - 1.0))
    return float(np.linalg.norm(T[:3, 3] - T_ref[:3, 3])), angle


def _singular_q(model: URModel, rng: np.random.Generator, q5: float | None, q3: float | None,
                shoulder: bool) -> np.ndarray:
    """Random joints (rad) on the chosen singular families: q5 (0 or π: wrist), q3 (0: elbow straight, π: folded)
    and, with ``shoulder``, the wrist point o5 in the plane of axes 1 and 2 (its horizontal distance from the base
    axis equal to d4: a2·c2 + a3·c23 + d5·s234 = 0, solved for q2). A free q3 or q5 stays 1e-3 rad away from its
    singular values, and o5 without ``shoulder`` 1 mm away from that plane: near two singularities at once the
    joints are only defined to √(ε/δ) (a q5 7e-5 from π with a straight elbow leaves q3 at 2e-6), and near a third
    the wrist's hinted member can give way to another one (which still reproduces the pose);
    :func:`test_ik_near_the_wrist_singularity` covers being near one."""
    a2, a3, d5 = model.a_m[1], model.a_m[2], model.d_m[4]
    while True:
        q = rng.uniform(-math.pi, math.pi, 6)
        if min(abs(math.sin(q[2])), abs(math.sin(q[4]))) < 1e-3:
            continue
        if q5 is not None:
            q[4] = q5
        if q3 is not None:
            q[2] = q3
        if not shoulder:
            radial = a2 * math.cos(q[1]) + a3 * math.cos(q[1] + q[2]) + d5 * math.sin(q[1] + q[2] + q[3])
            if abs(radial) < 1e-3:  # o5 this near the plane of axes 1 and 2 is near the shoulder singularity
                continue
            return q
        q234 = rng.uniform(-math.pi, math.pi)
        # (a2 + a3·c3)·c2 − a3·s3·s2 = −d5·s234
        A, B, k = a2 + a3 * math.cos(q[2]), -a3 * math.sin(q[2]), -d5 * math.sin(q234)
        if abs(k) > math.hypot(A, B):
            continue
        q[1] = math.atan2(B, A) + rng.choice([-1.0, 1.0]) * math.acos(k / math.hypot(A, B))
        q[3] = q234 - q[1] - q[2]
        q[:4] = _wrapped(q[:4])
        return q


_FAMILIES = [(q5, q3, shoulder) for q5 in (None, 0.0, math.pi) for q3 in (None, 0.0, math.pi)
             for shoulder in (False, True)]


@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize(("q5", "q3", "shoulder"), _FAMILIES)
def test_ik_on_every_singular_family(name: str, q5: float | None, q3: float | None, shoulder: bool) -> None:
    model = MODELS[name]
    rng = np.random.default_rng(100 * list(MODELS).index(name) + _FAMILIES.index((q5, q3, shoulder)))
    for _ in range(40):
        q = _singular_q(model, rng, q5, q3, shoulder)
        T = model.fk(q)
        if shoulder:
            o5 = T[:3, 3] - model.d_m[5] * T[:3, 2]
            assert math.hypot(o5[0], o5[1]) == pytest.approx(model.d_m[3], rel=1e-12)
        sols = model.ik(T, q6_hint_rad=float(q[5]))
        assert len(sols) >= 1, q
        for s in sols:  # every solution reproduces the pose, not only some
            dp, dr = _pose_error(model.fk(s), T)
            assert dp < 1e-9 and dr < 1e-9, (q, s, dp, dr)
        # one of them is q itself (to 2π). At a straight or folded elbow q3 is √ of cos q3's roundoff (the pose only
        # moves by that roundoff): 3e-8 rad for cos q3 = 1 − 1e-15, up to 1.1e-6 rad seen over 36,000 draws when
        # q6's own ε/|sin q5| adds to it
        assert np.min(np.max(np.abs(_wrapped(sols - q)), axis=1)) < 1e-5, (q, sols)
        near = model.ik_nearest(T, q)
        assert near is not None, q
        assert np.max(np.abs(_wrapped(near - q))) < 1e-5, (q, near)
        # the default hint (0) gives the q6 = 0 member of a wrist-singular family, which reproduces the pose too
        # (the singularity is a branch's: the other shoulder branch of a q5 = 0 pose is not singular)
        for s in model.ik(T):
            dp, dr = _pose_error(model.fk(s), T)
            assert dp < 1e-9 and dr < 1e-9, (q, s, dp, dr)
            if abs(math.sin(s[4])) < 1e-10:
                assert abs(_wrapped(s[5:])[0]) < 1e-12


@pytest.mark.parametrize("q5_0", [0.0, math.pi])
@pytest.mark.parametrize("offset", [1e-3, 1e-5, 1e-7, 1e-9, 1e-11, 1e-13, -1e-8])
def test_ik_near_the_wrist_singularity(q5_0: float, offset: float) -> None:
    # close to q5 = 0 or π but not on it: acos(cos q5) used to lose half the digits here (pose errors to 1e-10)
    rng = np.random.default_rng(int(-math.log10(abs(offset))))
    for name, model in MODELS.items():
        for _ in range(20):
            q = _singular_q(model, rng, q5_0 + offset, None, False)
            while abs(math.sin(q[2])) < 0.1:  # a near-straight elbow would multiply q6's roundoff once more
                q = _singular_q(model, rng, q5_0 + offset, None, False)
            T = model.fk(q)
            sols = model.ik(T, q6_hint_rad=float(q[5]))
            assert len(sols) >= 1, (name, q)
            for s in sols:
                dp, dr = _pose_error(model.fk(s), T)
                assert dp < 1e-9 and dr < 1e-9, (name, q, s, dp, dr)
            near = model.ik_nearest(T, q)
            assert near is not None
            # below |sin q5| = 1e-10 q6 is the hint (q's own here); above it q6 carries ε/|sin q5| of roundoff, and
            # q2…q4 a few times that (they keep the pose: it hardly depends on q6 there)
            tol = 1e-6 if abs(offset) < 1e-10 else max(1e-6, 1e-14 / abs(offset))
            assert np.max(np.abs(near - q)) < tol, (name, q, near)


def test_ik_at_the_upright_tutorial_pose() -> None:
    # arm straight up: wrist (q5 = 0), elbow (q3 = 0) and shoulder singular at once
    q = np.radians([0.0, -90.0, 0.0, -90.0, 0.0, 0.0])
    T = UR5.fk(q)
    sols = UR5.ik(T)
    assert len(sols) >= 1
    assert np.min(np.max(np.abs(_wrapped(sols - q)), axis=1)) < 1e-6
    near = UR5.ik_nearest(T, q)
    assert near is not None and np.max(np.abs(near - q)) < 1e-6
    q[5] = 0.7  # another q6: the hint (or ik_nearest's seed) picks it
    T = UR5.fk(q)
    assert np.min(np.max(np.abs(_wrapped(UR5.ik(T, q6_hint_rad=0.7) - q)), axis=1)) < 1e-6
    near = UR5.ik_nearest(T, q)
    assert near is not None and np.max(np.abs(near - q)) < 1e-6


def test_ik_wrist_family_follows_the_hint() -> None:
    q = np.array([0.3, -1.2, 1.4, -0.7, 0.0, 0.9])
    T = UR5.fk(q)
    for hint in (-2.0, 0.0, 0.4, 3.0):
        sols = UR5.ik(T, q6_hint_rad=hint)
        assert len(sols) >= 1
        assert any(abs(_wrapped(s[5:] - hint)[0]) < 1e-12 for s in sols)
        for s in sols:
            if abs(math.sin(s[4])) < 1e-10:
                assert abs(_wrapped(s[5:] - hint)[0]) < 1e-12
            dp, dr = _pose_error(UR5.fk(s), T)
            assert dp < 1e-9 and dr < 1e-9
    # without a hint, q_ref's q6 is it
    assert any(abs(s[5] - 0.25) < 1e-12 for s in UR5.ik(T, np.full(6, 0.25)))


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
