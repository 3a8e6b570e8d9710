"""Scripted fingertip motions: smooth, slow enough for the robot, inside the crop and the image, as described; and
the one deliberately not smooth (``teleport``) jumps as described."""

from __future__ import annotations

import numpy as np
import pytest

from follow.cameras.scenarios import SCENARIOS, THESIS_AXIS_MAP, TIP_HOME_M, fingertip_m, reference_m
from follow.errors import ConfigError
from follow.frames import CameraInfo, project

DT_S = 1.0 / 240.0
SMOOTH = [name for name in SCENARIOS if name != "teleport"]  # teleport jumps on purpose (the robot must not)


def _sampled(name: str, extra_s: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, SCENARIOS[name].default_duration_s + extra_s, DT_S)
    return t, fingertip_m(name, t)


def _speed_m_s(p: np.ndarray) -> np.ndarray:
    return np.asarray(np.linalg.norm(np.diff(p, axis=0), axis=1) / DT_S)


@pytest.mark.parametrize("name", SMOOTH)
def test_speed_stays_under_the_tcp_cap(name: str) -> None:
    _, p = _sampled(name)
    assert _speed_m_s(p).max() < 0.25 * 0.7


@pytest.mark.parametrize("name", SMOOTH)
def test_smooth_no_jumps_in_velocity(name: str) -> None:
    _, p = _sampled(name)
    v = np.diff(p, axis=0) / DT_S
    accel_m_s2 = np.linalg.norm(np.diff(v, axis=0), axis=1) / DT_S
    assert accel_m_s2.max() < 0.5


def test_teleport_jumps_12_to_27_cm_and_holds_still_between() -> None:
    t, p = _sampled("teleport", extra_s=0.0)
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    jumps = np.flatnonzero(step > 0)
    assert len(jumps) == 7  # eight held positions, the last one home
    assert np.all((step[jumps] > 0.11) & (step[jumps] < 0.28)), step[jumps]
    assert np.allclose(np.diff(t[jumps + 1]), 2.5, atol=2 * DT_S)  # held 2.5 s each
    assert np.allclose(p[-1], TIP_HOME_M)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_starts_still_at_home_and_stays_in_crop_and_image(name: str) -> None:
    _, p = _sampled(name)
    np.testing.assert_allclose(p[0], TIP_HOME_M)
    assert _speed_m_s(p[: round(0.5 / DT_S)]).max() < 1e-9
    assert p[:, 2].min() > 0.5 + 0.3
    assert p[:, 2].max() < 1.85 - 0.5
    uv = project(p, CameraInfo.kinect2_sd())
    assert uv[:, 0].min() > 100 and uv[:, 0].max() < 512 - 100
    assert uv[:, 1].min() > 100 and uv[:, 1].max() < 424 - 100


@pytest.mark.parametrize("name", ["thesis-xyz", "lissajous", "steps"])
def test_amplitudes_are_about_ten_to_fifteen_cm(name: str) -> None:
    _, p = _sampled(name)
    span = np.abs(p - np.asarray(TIP_HOME_M)).max(axis=0)
    assert np.all(span >= 0.08)
    assert np.all(span <= 0.15 + 1e-9)


def test_thesis_xyz_moves_x_then_y_then_z_out_and_back() -> None:
    t, p = _sampled("thesis-xyz", extra_s=0.0)
    assert 20.0 <= SCENARIOS["thesis-xyz"].default_duration_s <= 30.0
    d = p - np.asarray(TIP_HOME_M)
    moving = np.abs(d) > 1e-6
    assert not np.any(moving.sum(axis=1) > 1), "one axis at a time"
    first = [t[np.argmax(moving[:, k])] for k in range(3)]
    assert first[0] < first[1] < first[2]
    np.testing.assert_allclose(np.abs(d).max(axis=0), [0.12, 0.12, 0.12], atol=1e-9)
    np.testing.assert_allclose(p[-1], TIP_HOME_M, atol=1e-12)
    # Still pauses between the segments.
    still = _speed_m_s(p) < 1e-9
    assert still.mean() > 0.3
    # Under the thesis map every excursion is positive along robot X, Z and Y.
    ref = reference_m("thesis-xyz", t, (0.0, 0.0, 0.0))
    assert ref.min() > -1e-9 and ref.max() == pytest.approx(0.12)


def test_lissajous_moves_all_axes_at_once() -> None:
    _, p = _sampled("lissajous", extra_s=0.0)
    v = np.abs(np.diff(p, axis=0)) / DT_S
    assert np.any(np.all(v > 0.02, axis=1))


def test_steps_pause_between_min_jerk_moves() -> None:
    _, p = _sampled("steps", extra_s=0.0)
    moving = _speed_m_s(p) > 1e-6
    starts = np.flatnonzero(~moving[:-1] & moving[1:])
    assert len(starts) >= 5
    ends = np.flatnonzero(moving[:-1] & ~moving[1:])
    assert np.all(np.diff(ends) > 1.0 / DT_S)


def test_still_is_motionless() -> None:
    _, p = _sampled("still")
    assert np.ptp(p, axis=0).max() == 0.0


def test_vectorised_and_scalar_agree() -> None:
    t = np.linspace(0.0, 25.0, 51)
    many = fingertip_m("steps", t)
    assert many.shape == (51, 3)
    for ti, row in zip(t[::10], many[::10], strict=True):
        np.testing.assert_array_equal(fingertip_m("steps", float(ti))[0], row)


def test_reference_is_start_plus_mapped_motion() -> None:
    t = np.array([0.0, 3.0, 8.0, 15.0])
    tcp = np.array([0.1, -0.4, 0.3])
    ref = reference_m("lissajous", t, tcp)
    tips = fingertip_m("lissajous", t)
    expected = tcp + (tips - tips[0]) @ np.array(THESIS_AXIS_MAP).T
    np.testing.assert_allclose(ref, expected)
    np.testing.assert_allclose(ref[0], tcp)
    # Kinect Z towards the camera is robot +Y.
    dz = tips[:, 2] - tips[0, 2]
    np.testing.assert_allclose(ref[:, 1] - tcp[1], -dz)


def test_unknown_scenario_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="thesis-xyz"):
        fingertip_m("thesis_xyz", 0.0)
