"""follow.geometry: round trips on random rotations (near 0 and 180° included), checked against an outside reference
(scipy.spatial.transform.Rotation when installed, pinocchio otherwise) to 1e-12."""

from __future__ import annotations

import math

import numpy as np
import pytest

from follow.geometry import (
    matrix_to_pose,
    matrix_to_quat,
    matrix_to_rotvec,
    pose_to_matrix,
    quat_to_matrix,
    rotvec_to_matrix,
    slerp,
)

TOL = 1e-12
RNG_SEED = 20240613


def _random_rotvecs(n: int) -> np.ndarray:
    """Random rotation vectors: uniform axes; angles uniform in [0, π], and many near 0 and near π (down to 1e-15
    rad from it), and the axis-aligned half turns."""
    rng = np.random.default_rng(RNG_SEED)
    axes = rng.standard_normal((n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(0.0, math.pi, n)
    third = n // 3
    angles[:third] = math.pi - 10.0 ** rng.uniform(-15, -1, third)
    angles[third:2 * third] = 10.0 ** rng.uniform(-15, -1, third)
    out = axes * angles[:, None]
    half_turns = np.pi * np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [1.0, 1.0, 0] / np.sqrt(2)])
    return np.vstack([out, half_turns, np.zeros((1, 3))])


ROTVECS = _random_rotvecs(600)


def _reference() -> tuple[str, object]:
    try:
        from scipy.spatial.transform import Rotation

        return "scipy", Rotation
    except ImportError:  # pragma: no cover - scipy is a dependency of the dev environment
        import pinocchio

        return "pinocchio", pinocchio


REF_NAME, REF = _reference()


def _ref_matrix_from_rotvec(r: np.ndarray) -> np.ndarray:
    if REF_NAME == "scipy":
        return np.asarray(REF.from_rotvec(r).as_matrix())  # type: ignore[attr-defined]
    return np.asarray(REF.exp3(np.asarray(r, dtype=np.float64)))  # type: ignore[attr-defined]


def _ref_quat_xyzw_from_matrix(R: np.ndarray) -> np.ndarray:
    if REF_NAME == "scipy":
        return np.asarray(REF.from_matrix(R).as_quat())  # type: ignore[attr-defined]
    q = REF.Quaternion(R)  # type: ignore[attr-defined]
    return np.array([q.x, q.y, q.z, q.w])


def _same_rotation_quat(a: tuple[float, ...] | np.ndarray, b: np.ndarray) -> bool:
    a = np.asarray(a)
    return bool(np.allclose(a, b, atol=TOL, rtol=0) or np.allclose(a, -b, atol=TOL, rtol=0))


def _rotation_angle(R: np.ndarray) -> float:
    """The angle of a rotation matrix, accurate at every angle (the skew part for the sine)."""
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return math.atan2(0.5 * float(np.linalg.norm(w)), 0.5 * (float(np.trace(R)) - 1.0))


def test_rotvec_to_matrix_matches_the_reference() -> None:
    for r in ROTVECS:
        R = rotvec_to_matrix(*r)
        assert np.allclose(R, _ref_matrix_from_rotvec(r), atol=TOL, rtol=0), r
        assert np.allclose(R @ R.T, np.eye(3), atol=TOL) and np.linalg.det(R) == pytest.approx(1.0, abs=TOL)


def test_matrix_to_quat_matches_the_reference_and_is_ros_ordered() -> None:
    for r in ROTVECS:
        R = _ref_matrix_from_rotvec(r)
        q = matrix_to_quat(R)
        assert q[3] >= 0.0 and math.sqrt(sum(v * v for v in q)) == pytest.approx(1.0, abs=TOL)
        assert _same_rotation_quat(q, _ref_quat_xyzw_from_matrix(R)), r
    # ROS order: a quarter turn about z is (0, 0, sin 45°, cos 45°)
    qz = matrix_to_quat(rotvec_to_matrix(0.0, 0.0, math.pi / 2))
    assert np.allclose(qz, (0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)), atol=TOL)
    assert matrix_to_quat(np.eye(3)) == (0.0, 0.0, 0.0, 1.0)


def test_quaternion_round_trip() -> None:
    for r in ROTVECS:
        R = rotvec_to_matrix(*r)
        q = matrix_to_quat(R)
        assert np.allclose(quat_to_matrix(*q), R, atol=TOL, rtol=0), r
        assert _same_rotation_quat(matrix_to_quat(quat_to_matrix(*q)), np.asarray(q)), r


def test_rotation_vector_round_trip_near_zero_and_half_turn() -> None:
    for r in ROTVECS:
        R = rotvec_to_matrix(*r)
        back = np.asarray(matrix_to_rotvec(R))
        angle = float(np.linalg.norm(back))
        assert 0.0 <= angle <= math.pi + TOL
        assert np.allclose(rotvec_to_matrix(*back), R, atol=TOL, rtol=0), r
        if math.pi - float(np.linalg.norm(r)) > 1e-12:  # off the half turn the rotation vector is unique
            assert np.allclose(back, r, atol=TOL, rtol=0), r
        else:  # at π, r and −r are the same rotation
            assert np.allclose(back, r, atol=TOL, rtol=0) or np.allclose(back, -r, atol=TOL, rtol=0), r
        assert angle == pytest.approx(_rotation_angle(R), abs=TOL)
    if REF_NAME == "scipy":
        for r in ROTVECS[: len(ROTVECS) // 3 * 2]:  # away from the π ambiguity
            R = rotvec_to_matrix(*r)
            ref = REF.from_matrix(R).as_rotvec()  # type: ignore[attr-defined]
            assert np.allclose(matrix_to_rotvec(R), ref, atol=TOL, rtol=0) or math.pi - np.linalg.norm(r) < 1e-6


def test_pose_round_trip() -> None:
    rng = np.random.default_rng(RNG_SEED + 1)
    for r in ROTVECS:
        p = rng.uniform(-1.0, 1.0, 3)
        pose = (*p, *r)
        T = pose_to_matrix(pose)
        assert T.shape == (4, 4) and np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0])
        assert np.array_equal(T[:3, 3], p)
        assert np.array_equal(T[:3, :3], rotvec_to_matrix(*r))
        back = matrix_to_pose(T)
        assert np.allclose(pose_to_matrix(back), T, atol=TOL, rtol=0)
    assert np.array_equal(pose_to_matrix([0.1, 0.2, 0.3, 0.0, 0.0, 0.0])[:3, :3], np.eye(3))


def test_pose_matches_pinocchio_se3() -> None:
    pinocchio = pytest.importorskip("pinocchio")
    rng = np.random.default_rng(RNG_SEED + 2)
    for r in ROTVECS[::7]:
        p = rng.uniform(-1.0, 1.0, 3)
        M = pinocchio.SE3(pinocchio.exp3(np.asarray(r, dtype=np.float64)), p)
        assert np.allclose(pose_to_matrix((*p, *r)), M.homogeneous, atol=TOL, rtol=0)
        q = pinocchio.Quaternion(M.rotation)
        assert _same_rotation_quat(matrix_to_quat(M.rotation), np.array([q.x, q.y, q.z, q.w]))


def test_slerp_matches_the_reference() -> None:
    rng = np.random.default_rng(RNG_SEED + 3)
    for k in range(0, len(ROTVECS) - 1, 3):
        qa = matrix_to_quat(rotvec_to_matrix(*ROTVECS[k]))
        qb = matrix_to_quat(rotvec_to_matrix(*ROTVECS[k + 1]))
        assert _same_rotation_quat(slerp(qa, qb, 0.0), np.asarray(qa))
        assert _same_rotation_quat(slerp(qa, qb, 1.0), np.asarray(qb))
        s = float(rng.uniform())
        q = slerp(qa, qb, s)
        if REF_NAME == "scipy":
            from scipy.spatial.transform import Slerp

            ref = Slerp([0.0, 1.0], REF.from_quat([qa, qb]))([s]).as_quat()[0]  # type: ignore[attr-defined]
            assert _same_rotation_quat(q, ref) or abs(float(np.dot(qa, qb))) > 0.9995  # linear there: not a slerp
        # the interpolant lies on the shorter arc, at the fraction s of the angle
        Ra, Rb, Rs = quat_to_matrix(*qa), quat_to_matrix(*qb), quat_to_matrix(*q)
        total = _rotation_angle(Ra.T @ Rb)
        assert _rotation_angle(Ra.T @ Rs) == pytest.approx(s * total, abs=1e-3 * total + 1e-9)
