"""The synthetic Kinect v2 camera: geometry of the clean render, the stream contract and determinism."""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np
import pytest

from follow.cameras.base import Camera
from follow.cameras.scenarios import SCENARIOS, fingertip_m
from follow.cameras.scene import FLOOR_Y_M, WALL_NORMAL, WALL_OFFSET_M, render_depth_m
from follow.cameras.synthetic import open_synthetic, render_frame
from follow.errors import ConfigError, DeviceError
from follow.frames import CameraInfo, depth_to_points, project
from follow.profile import CameraConfig

ScenarioName = Literal["thesis-xyz", "lissajous", "steps", "still"]

CLEAN = CameraConfig(noise_scale=0.0)


def _ranges_m(frame_depth_m: np.ndarray, info: CameraInfo) -> np.ndarray:
    pts = depth_to_points(frame_depth_m, info)
    r = np.linalg.norm(pts, axis=-1)
    return np.where(np.isnan(r), np.inf, r)


@pytest.mark.parametrize("scenario", list(SCENARIOS))
@pytest.mark.parametrize("t_s", [0.0, 4.0, 11.3, 19.0])
def test_clean_fingertip_pixel_backprojects_to_true_tip(scenario: ScenarioName, t_s: float) -> None:
    frame = render_frame(dataclasses.replace(CLEAN, scenario=scenario), t_s)
    info, tip = frame.info, frame.true_tip_m
    assert tip is not None
    u, v = project(tip[None], info)[0]
    ui, vi = round(u), round(v)
    z_m = frame.depth[vi, ui] * frame.depth_unit_m
    # The tip's own ray at the rendered depth of its pixel.
    backprojected = np.array([(u - info.cx) / info.fx * z_m, (v - info.cy) / info.fy * z_m, z_m])
    assert np.linalg.norm(backprojected - tip) < 0.001
    # The pixel centre itself: within 1 mm plus the pixel's footprint.
    centre = depth_to_points(frame.depth_m(), info)[vi, ui]
    assert np.linalg.norm(centre - tip) < 0.001 + 0.75 * z_m / info.fx


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_clean_nearest_point_is_the_fingertip(scenario: ScenarioName) -> None:
    for t_s in np.arange(0.0, SCENARIOS[scenario].default_duration_s, 2.7):
        frame = render_frame(dataclasses.replace(CLEAN, scenario=scenario), float(t_s))
        r = _ranges_m(frame.depth_m(), frame.info)
        v, u = np.unravel_index(np.argmin(r), r.shape)
        nearest = depth_to_points(frame.depth_m(), frame.info)[v, u]
        assert frame.true_tip_m is not None
        assert np.linalg.norm(nearest - frame.true_tip_m) < 0.005


def test_wall_and_floor_pixels_match_their_planes() -> None:
    frame = render_frame(CLEAN, 0.0)
    info = frame.info
    nx, ny, nz = WALL_NORMAL
    for v, u in [(5, 5), (10, 500), (60, 250), (150, 30)]:
        sx, sy = (u - info.cx) / info.fx, (v - info.cy) / info.fy
        z_wall_m = WALL_OFFSET_M / (nx * sx + ny * sy + nz)
        assert frame.depth[v, u] == round(z_wall_m * 1000.0)
    for v, u in [(423, 20), (420, 300)]:
        sy = (v - info.cy) / info.fy
        assert frame.depth[v, u] == round(FLOOR_Y_M / sy * 1000.0)


def test_bounding_box_restriction_changes_nothing() -> None:
    info = CameraInfo.kinect2_sd()
    for tip in fingertip_m("lissajous", [0.0, 5.0, 9.0, 17.0]):
        fast = render_depth_m(tip, info)
        full = render_depth_m(tip, info, restrict=False)
        np.testing.assert_array_equal(fast, full)


def test_hand_moves_rigidly_with_the_tip() -> None:
    info = CameraInfo.kinect2_sd()
    tips = fingertip_m("thesis-xyz", [0.0, 4.5])  # 0.12 m apart along X
    a, b = (render_depth_m(t, info) for t in tips)
    near_a = np.argwhere(a < tips[0][2] + 0.10)  # finger, palm and curled fingers
    near_b = np.argwhere(b < tips[1][2] + 0.10)
    assert len(near_a) > 300
    assert len(near_b) == pytest.approx(len(near_a), rel=0.1)
    shift_px = near_b.mean(axis=0) - near_a.mean(axis=0)
    assert tips[1][0] - tips[0][0] == pytest.approx(0.12)
    mean_depth_m = float(a[a < tips[0][2] + 0.10].mean())
    assert shift_px[1] == pytest.approx(0.12 * info.fx / mean_depth_m, rel=0.03)
    assert abs(shift_px[0]) < 1.0


def test_stream_contract() -> None:
    cam = open_synthetic(CameraConfig(scenario="still", duration_s=1.0, fps_hz=30.0, seed=3))
    assert isinstance(cam, Camera)
    assert cam.info == CameraInfo.kinect2_sd()
    assert cam.dropped_frames == 0
    frames = list(cam.frames())
    assert len(frames) == 30
    for k, f in enumerate(frames):
        assert f.index == k
        assert f.stamp_s == pytest.approx(k / 30.0)
        assert f.depth.dtype == np.uint16
        assert f.depth.shape == (424, 512)
        assert f.depth_unit_m == 0.001
        assert f.true_tip_m is not None
        np.testing.assert_allclose(f.true_tip_m, fingertip_m("still", k / 30.0)[0])
    cam.close()
    cam.close()
    with pytest.raises(DeviceError):
        next(iter(cam.frames()))


def test_stream_length_defaults_to_the_scenario() -> None:
    cam = open_synthetic(CameraConfig(scenario="thesis-xyz", fps_hz=10.0))
    assert cam.frame_count == round(SCENARIOS["thesis-xyz"].default_duration_s * 10.0)


def test_closing_mid_stream_ends_it() -> None:
    cam = open_synthetic(CameraConfig(scenario="still", duration_s=2.0))
    it = cam.frames()
    next(it)
    cam.close()
    assert list(it) == []


def test_deterministic_and_seeded() -> None:
    cfg = CameraConfig(scenario="lissajous", seed=7)
    a = render_frame(cfg, 2.0)
    b = render_frame(cfg, 2.0)
    assert a.depth.tobytes() == b.depth.tobytes()
    other = render_frame(dataclasses.replace(cfg, seed=8), 2.0)
    assert other.depth.tobytes() != a.depth.tobytes()
    np.testing.assert_array_equal(other.true_tip_m, a.true_tip_m)
    # Any stream frame is reproducible on its own, and frames differ from one another.
    stream = list(open_synthetic(dataclasses.replace(cfg, duration_s=0.2)).frames())
    for f in stream:
        assert render_frame(cfg, f.stamp_s).depth.tobytes() == f.depth.tobytes()
    assert stream[1].depth.tobytes() != stream[2].depth.tobytes()


def test_still_frames_differ_only_by_noise() -> None:
    cfg = CameraConfig(scenario="still", seed=1)
    f1, f2 = render_frame(cfg, 1.0), render_frame(cfg, 2.0)
    assert f1.depth.tobytes() != f2.depth.tobytes()
    clean_still = [render_frame(dataclasses.replace(CLEAN, scenario="still", seed=s), t) for s, t in [(1, 0.5), (2, 3)]]
    assert clean_still[0].depth.tobytes() == clean_still[1].depth.tobytes()


def test_rejects_other_camera_types_and_unknown_scenarios() -> None:
    with pytest.raises(ConfigError):
        open_synthetic(CameraConfig(type="mcap"))
    with pytest.raises(ConfigError, match="scenario"):
        render_frame(CameraConfig(scenario="circle"), 0.0)  # type: ignore[arg-type]


def test_render_frame_rejects_negative_time() -> None:
    with pytest.raises(ValueError, match="t_s"):
        render_frame(CLEAN, -0.5)
