"""The five-finger synthetic scenes: the hand's proportions, its ground truth (the apex of the followed finger, NaN
exactly where no hand is in view), the wave's speeds, the still windows, the body and the chair in the crop, the
recorded reference's nan rows; and the single-finger scenarios still render bit for bit as before."""

from __future__ import annotations

import dataclasses
import hashlib
import math
from pathlib import Path

import numpy as np
import pytest

from follow.cameras.hand import (
    CHAIR_BACK_LO_M,
    FOLLOWED,
    OPEN_FINGERS,
    PALM_SEMI_AXES_M,
    body_depth_m,
    render_state_depth_m,
    room_depth_m,
)
from follow.cameras.scenarios import HAND_SCENARIOS, SCENARIOS, WAVE_WINDOWS_S, get_scenario, reference_m
from follow.cameras.scene import composite_min_m
from follow.cameras.synthetic import render_frame
from follow.formats.trajectories import load_trajectory
from follow.frames import CameraInfo, depth_to_points, project
from follow.profile import CameraConfig, Profile
from follow.sessions.record import record

INFO = CameraInfo.kinect2_sd()
FPS_HZ = 30.0
CROP_M = (0.5, 1.85)


def _times(name: str) -> np.ndarray:
    return np.arange(0.0, get_scenario(name).default_duration_s, 1.0 / FPS_HZ)


def _nearest_point_m(depth_m: np.ndarray) -> np.ndarray:
    """The 3-D point of the least-range finite pixel of a clean render (m)."""
    pts = depth_to_points(np.where(np.isfinite(depth_m), depth_m, np.nan).astype(np.float32), INFO)
    r = np.linalg.norm(pts, axis=-1)
    v, u = np.unravel_index(np.nanargmin(r), r.shape)
    return np.asarray(pts[v, u], dtype=np.float64)


def _alone(prims: list) -> np.ndarray:  # type: ignore[type-arg]
    depth = np.full((INFO.height, INFO.width), np.inf, dtype=np.float32)
    composite_min_m(depth, prims, INFO, True)
    return depth


# ---------------------------------------------------------------- the single-finger scenarios are unchanged
#: sha256 (first 16 hex) of ``render_frame(CameraConfig(scenario, noise_scale, seed=3), t).depth``, computed with the
#: code before the five-finger scenes were added.
PINNED = {
    ("thesis-xyz", 2.0, 1.0): "384d35da44b8f2b5",
    ("thesis-xyz", 7.7, 0.0): "39424cdddfab54ef",
    ("lissajous", 2.0, 0.0): "df494ebee8236c8b",
    ("lissajous", 7.7, 1.0): "b0aa5ff5f55db66b",
    ("steps", 2.0, 1.0): "45bd7e616876bd7d",
    ("steps", 7.7, 0.0): "f7912f3afaa81ef1",
    ("still", 0.0, 1.0): "58a92dd0b180fbca",
    ("still", 7.7, 1.0): "94520da78174d804",
    ("teleport", 7.7, 1.0): "c4384403ac532f5e",
    ("teleport", 7.7, 0.0): "b7c9df652b7e2739",
}


@pytest.mark.parametrize(("name", "t_s", "noise"), list(PINNED))
def test_single_finger_scenarios_render_bit_for_bit_as_before(name: str, t_s: float, noise: float) -> None:
    frame = render_frame(CameraConfig(scenario=name, noise_scale=noise, seed=3), t_s)  # type: ignore[arg-type]
    assert hashlib.sha256(frame.depth.tobytes()).hexdigest()[:16] == PINNED[(name, t_s, noise)]


def test_single_finger_reference_csv_is_byte_identical(tmp_path: Path) -> None:
    profile = Profile()
    profile = profile.replace(camera=dataclasses.replace(profile.camera, scenario="lissajous", duration_s=2.0,
                                                         fps_hz=10.0))
    summary = record(profile, tmp_path / "x.mcap")
    assert summary.reference is not None
    digest = hashlib.sha256(summary.reference.read_bytes()).hexdigest()
    assert digest == "63638cf19ac61415190766dadc2d66656547d90f734444d9eca9c718e93c9b35"


def test_registries() -> None:
    assert set(SCENARIOS) == {"thesis-xyz", "lissajous", "steps", "still", "teleport"}
    assert set(HAND_SCENARIOS) == {"open-hand-wave", "point-rotate", "enter-leave", "furniture", "point-still"}
    for name in SCENARIOS:
        t = _times(name)[::30]
        assert get_scenario(name).hand_visible(t).all()
        np.testing.assert_array_equal(get_scenario(name).all_fingertips_m(t)[:, 0], get_scenario(name).tip_m(t))


# ---------------------------------------------------------------- the hand
def test_open_hand_has_real_proportions() -> None:
    tips = get_scenario("open-hand-wave").all_fingertips_m(0.0)[0]
    radii = [f.radius_m for f in OPEN_FINGERS]
    assert min(radii[1:]) >= 0.008 and max(radii[1:]) <= 0.009 and 0.009 <= radii[0] <= 0.0095
    lengths = [f.length_m + f.radius_m for f in OPEN_FINGERS]  # knuckle → tip
    assert min(lengths) >= 0.055 and max(lengths) <= 0.085
    adjacent = np.linalg.norm(np.diff(tips[1:], axis=0), axis=1)  # index-middle, middle-ring, ring-little
    assert np.all((adjacent >= 0.030) & (adjacent <= 0.045)), adjacent
    assert 0.075 <= 2 * PALM_SEMI_AXES_M[0] <= 0.085
    assert np.all((tips[:, 2] > 0.5) & (tips[:, 2] < 0.7))


@pytest.mark.parametrize("name", sorted(HAND_SCENARIOS))
def test_truth_is_the_apex_of_the_followed_finger(name: str) -> None:
    sc = get_scenario(name)
    for t_s in _times(name)[::17]:
        state = sc.state_at(float(t_s))
        assert state is not None
        tip = sc.tip_m(t_s)[0]
        if not np.all(np.isfinite(tip)):
            continue
        assert state.hand is not None
        finger = state.hand.finger_primitives()[FOLLOWED[state.hand.shape]]
        axis = np.subtract(finger.b_m, finger.a_m)
        np.testing.assert_allclose(tip, np.asarray(finger.b_m) + finger.radius_m * axis / np.linalg.norm(axis),
                                   atol=1e-12)


def test_open_hand_middle_tip_leads_by_5_to_10_mm_at_the_start() -> None:
    state = get_scenario("open-hand-wave").state_at(0.0)
    assert state is not None and state.hand is not None
    parts = state.hand.primitives()  # five fingers, then the palm
    nearest_z = [float(_alone([p]).min()) for p in parts]
    middle = nearest_z[2]
    others = nearest_z[:2] + nearest_z[3:]
    assert 0.005 <= min(others) - middle <= 0.010, nearest_z
    assert max(nearest_z) - middle <= 0.03  # fingertips and palm within ≈ 2–3 cm of the same depth
    # The whole clean scene's nearest point is on the middle fingertip's cap (≈ 10 mm from its apex, which faces
    # up, not the camera), far from every other fingertip.
    p = _nearest_point_m(render_state_depth_m(state, INFO))
    d = np.linalg.norm(state.hand.fingertips_m() - p, axis=1)
    assert d[2] < 0.013 and np.delete(d, 2).min() > 0.03


@pytest.mark.parametrize("name", ["point-rotate", "point-still", "enter-leave"])
def test_pointing_tip_is_the_nearest_point_of_the_clean_scene(name: str) -> None:
    sc = get_scenario(name)
    t = _times(name)
    if name == "enter-leave":
        t = t[(t >= 3.9) & (t <= 7.9)]  # raised, in front of the body
    for t_s in t[::7]:
        state = sc.state_at(float(t_s))
        assert state is not None
        p = _nearest_point_m(render_state_depth_m(state, INFO))
        assert np.linalg.norm(p - sc.tip_m(t_s)[0]) < 0.005


def test_open_hand_nearest_point_of_the_followed_finger_is_on_its_end_cap() -> None:
    sc = get_scenario("open-hand-wave")
    t = _times("open-hand-wave")
    for t_s in t[(t < 8.0)][::5]:
        state = sc.state_at(float(t_s))
        assert state is not None and state.hand is not None
        finger = state.hand.finger_primitives()[2]
        p = _nearest_point_m(_alone([finger]))
        assert np.linalg.norm(p - sc.tip_m(t_s)[0]) < 2 * finger.radius_m  # on the cap, not along the finger


def test_restricted_render_equals_the_whole_image_cast() -> None:
    for name, t_s in (("open-hand-wave", 2.1), ("point-rotate", 3.0), ("enter-leave", 3.5)):
        state = get_scenario(name).state_at(t_s)
        assert state is not None
        np.testing.assert_array_equal(render_state_depth_m(state, INFO),
                                      render_state_depth_m(state, INFO, restrict=False))


# ---------------------------------------------------------------- no hand in view: NaN exactly there
def _tip_in_image(tip: np.ndarray) -> bool:
    u, v = project(tip[None], INFO)[0]
    return bool(0 <= u <= INFO.width - 1 and 0 <= v <= INFO.height - 1 and CROP_M[0] <= tip[2] <= CROP_M[1])


@pytest.mark.parametrize("name", sorted(HAND_SCENARIOS))
def test_nan_exactly_where_no_hand_is_in_view(name: str) -> None:
    sc = get_scenario(name)
    t = _times(name)
    tip = sc.tip_m(t)
    visible = sc.hand_visible(t)
    assert np.array_equal(np.isnan(tip).all(axis=1), ~visible)
    assert np.array_equal(np.isnan(tip).any(axis=1), ~visible)
    assert np.array_equal(np.isnan(sc.all_fingertips_m(t)).all(axis=(1, 2)), ~visible)
    for t_s in t[::11]:
        state = sc.state_at(float(t_s))
        assert state is not None
        finite = bool(np.isfinite(sc.tip_m(t_s)).all())
        if state.hand is None:
            assert not finite
        else:
            assert finite == _tip_in_image(state.hand.followed_tip_m())
    expected_visible = {
        "furniture": (t < 0.0),
        "point-still": (t >= 0.0),
        "point-rotate": (t >= 0.0),
    }
    if name in expected_visible:
        assert np.array_equal(visible, expected_visible[name])
    if name == "open-hand-wave":
        assert visible[t < 8.0].all() and not visible[t > 8.45].any()
    if name == "enter-leave":
        assert not visible[t < 3.1].any() and visible[(t > 3.6) & (t < 8.1)].all() and not visible[t > 8.6].any()


def test_frames_without_a_hand_carry_no_truth() -> None:
    for name, t_s, has in (("furniture", 1.0, False), ("enter-leave", 1.0, False), ("enter-leave", 5.0, True),
                           ("open-hand-wave", 11.0, False), ("open-hand-wave", 0.5, True)):
        frame = render_frame(CameraConfig(scenario=name), t_s)  # type: ignore[arg-type]
        assert (frame.true_tip_m is not None) == has
        assert frame.depth.dtype == np.uint16 and frame.depth.shape == (424, 512)


def test_reference_csv_writes_nan_rows_and_loads(tmp_path: Path) -> None:
    profile = Profile()
    profile = profile.replace(camera=dataclasses.replace(profile.camera, scenario="enter-leave",  # type: ignore[arg-type]
                                                         duration_s=4.0, fps_hz=5.0))
    summary = record(profile, tmp_path / "el.mcap")
    assert summary.reference is not None
    lines = summary.reference.read_text().splitlines()
    assert lines[0] == "t,x,y,z" and len(lines) == 21
    rows = [line.split(",") for line in lines[1:]]
    t = np.array([float(r[0]) for r in rows])
    nan_rows = [r[1:] == ["nan", "nan", "nan"] for r in rows]
    assert nan_rows == list(~get_scenario("enter-leave").hand_visible(t))
    ref = load_trajectory(summary.reference)  # the reader drops the rows without a position
    assert ref.t_s.size == len(rows) - sum(nan_rows) and np.isfinite(ref.p_m).all()
    # The first row in view is the start TCP (a relative mapping starts from the first tip seen), as reference_m.
    expected = reference_m("enter-leave", t, ref.p_m[0])
    np.testing.assert_allclose(ref.p_m, expected[~np.array(nan_rows)], atol=2e-6)


# ---------------------------------------------------------------- motion
def test_wave_reaches_2_to_3_m_s_without_hops() -> None:
    t = _times("open-hand-wave")
    tip = get_scenario("open-hand-wave").tip_m(t)
    step = np.linalg.norm(np.diff(tip, axis=0), axis=1)
    speed = step * FPS_HZ
    assert 2.0 <= np.nanmax(speed) <= 3.0
    fast = step > 0.060
    assert fast.sum() >= 20 and np.nanmax(step) <= 0.100
    # Several frames in a row at 60–100 mm: motion, not a hop (a hop is a large second difference).
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate(([0], fast.astype(int), [0])))))[::2]
    assert runs.max() >= 3
    assert np.nanmax(np.linalg.norm(np.diff(tip, 2, axis=0), axis=1)) < 0.050
    # Still before, between and after the waves (until the hand leaves at 8.0 s).
    for lo, hi in ((0.0, WAVE_WINDOWS_S[0][0]), (WAVE_WINDOWS_S[0][1], WAVE_WINDOWS_S[1][0]),
                   (WAVE_WINDOWS_S[1][1], 8.0)):
        inside = (t[1:] > lo) & (t[1:] < hi)
        assert speed[inside].max() < 1e-9
        assert hi - lo >= 0.2
    assert WAVE_WINDOWS_S[1][0] - WAVE_WINDOWS_S[0][1] >= 1.5 and WAVE_WINDOWS_S[0][0] >= 1.5


def test_wave_turns_the_wrist_20_to_30_degrees_about_the_view_axis() -> None:
    sc = get_scenario("open-hand-wave")
    angles = []
    for t_s in np.arange(1.5, 3.9, 0.01):
        state = sc.state_at(float(t_s))
        assert state is not None and state.hand is not None
        up = np.asarray(state.hand.rotation)[:, 1]
        angles.append(math.degrees(math.atan2(up[0], -up[1])))
    assert 20.0 <= max(angles) <= 30.0 and -30.0 <= min(angles) <= -20.0


def test_point_rotate_is_slow_with_still_windows_and_turns() -> None:
    sc = get_scenario("point-rotate")
    t = _times("point-rotate")
    tip = sc.tip_m(t)
    speed = np.linalg.norm(np.diff(tip, axis=0), axis=1) * FPS_HZ
    assert speed.max() < 0.3
    still = speed < 1e-9
    # Still windows of at least 1.5 s (45 frames).
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate(([0], still.astype(int), [0])))))[::2]
    assert (runs >= 44).sum() >= 3
    axes, rolls = [], []
    for t_s in t[::5]:
        state = sc.state_at(float(t_s))
        assert state is not None and state.hand is not None
        r = np.asarray(state.hand.rotation)
        axes.append(r[:, 1])
        rolls.append(r[:, 2])
    axes_a, rolls_a = np.array(axes), np.array(rolls)
    tilt = np.degrees(np.arccos(np.clip(axes_a @ axes_a[0], -1.0, 1.0)))
    assert 15.0 <= tilt.max() <= 35.0
    roll = np.degrees(np.arccos(np.clip(rolls_a @ rolls_a[0], -1.0, 1.0)))
    assert roll.max() >= 40.0  # the palm turns about the finger, beyond what the tilt alone gives


# ---------------------------------------------------------------- the room, the body
def test_the_empty_room_has_only_the_chair_in_the_crop() -> None:
    depth = room_depth_m(INFO)
    in_crop = (depth >= CROP_M[0]) & (depth <= CROP_M[1])
    assert in_crop.sum() > 2000
    _, u = np.nonzero(in_crop)
    assert u.min() > 360  # near the image's right border
    back = np.abs(depth - CHAIR_BACK_LO_M[2]) < 0.005
    assert back.sum() > 1000 and np.all(depth[in_crop] >= CHAIR_BACK_LO_M[2] - 1e-6)
    # A noisy furniture frame: every crop pixel that is not the chair's is a speckle or a flying pixel (at the
    # chair's edges against the wall).
    frame = render_frame(CameraConfig(scenario="furniture"), 2.0)  # type: ignore[arg-type]
    noisy = frame.depth * frame.depth_unit_m
    crop = (noisy >= CROP_M[0]) & (noisy <= CROP_M[1])
    assert 0 < (crop & ~in_crop).sum() <= frame.meta["flying_px"] + frame.meta["speckle_px"]
    assert (crop & in_crop).sum() > 0.8 * in_crop.sum()


def test_walking_out_the_shoulder_crosses_the_crop_at_about_0_6_m() -> None:
    sc = get_scenario("open-hand-wave")
    nearest = []
    for t_s in np.arange(8.6, 9.9, 0.05):
        state = sc.state_at(float(t_s))
        assert state is not None and state.body is not None
        body = body_depth_m(INFO, state.body)
        nearest.append(float(body[body >= CROP_M[0]].min()))
    assert 0.55 <= min(nearest) <= 0.65
    end = sc.state_at(10.5)
    assert end is not None
    np.testing.assert_array_equal(render_state_depth_m(end, INFO), room_depth_m(INFO))


def test_body_stands_behind_the_raised_hand() -> None:
    sc = get_scenario("enter-leave")
    state = sc.state_at(5.5)
    assert state is not None and state.body is not None
    body = body_depth_m(INFO, state.body)
    torso = body < CROP_M[1]
    assert torso.sum() > 20000  # torso and head fill much of the image at 0.8 m
    tip = sc.tip_m(5.5)[0]
    assert body.min() > tip[2] + 0.1
