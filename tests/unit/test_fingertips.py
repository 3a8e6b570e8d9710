"""Fingertips by their 3-D shape (follow/perception/fingertips.py) and the ``hands`` profile that follows them.

The oracle is the synthetic scene's own geometry, not the detector: every fingertip of the rendered hand
(``Scenario.all_fingertips_m``) and the frames where no hand is in view (``Scenario.hand_visible``), on frames with
Kinect v2 noise. The scenes hold what a real camera shows besides a hand: a body behind it, a head and shoulder
crossing the crop as the person walks out, a chair inside the depth crop.
"""

from __future__ import annotations

import numpy as np
import pytest

from follow.cameras.scenarios import get_scenario
from follow.cameras.synthetic import render_frame
from follow.perception import make_pipeline, organized
from follow.perception.fingertips import REJECTIONS, Fingertips, find_fingertips
from follow.profile import load_profile

FPS = 30.0


def tips_of(scenario: str, t_s: float) -> tuple[Fingertips, np.ndarray, bool]:
    """The detector's fingertips in the noisy frame at ``t_s``, the scene's true fingertips, whether a hand is in
    view."""
    frame = render_frame(load_profile("hands", [f"camera.scenario={scenario}"]).camera, t_s)
    t = load_profile("hands").perception.tracking
    rays = organized.Rays.of(frame.info)
    prep = organized.prepare(np.asarray(frame.depth), frame.depth_unit_m, 0.5, 1.85, rays)
    tips = find_fingertips(prep, rays, finger_width_m=t.finger_width_m, finger_length_m=t.finger_length_m,
                           min_tip_fraction=t.min_tip_fraction, separation_m=t.separation_m,
                           max_candidates=t.max_candidates)
    sc = get_scenario(scenario)
    return tips, sc.all_fingertips_m(t_s)[0], bool(sc.hand_visible(t_s)[0])


@pytest.mark.parametrize("scenario", ["open-hand-wave", "enter-leave", "furniture"])
def test_no_hand_no_fingertip(scenario: str) -> None:
    """Empty room with a chair in the crop, the head and shoulder of a person walking out: never a fingertip."""
    sc = get_scenario(scenario)
    times = np.arange(0.0, sc.default_duration_s, 0.2)
    empty = times[~sc.hand_visible(times)]
    assert len(empty) >= 10
    for t in empty:
        tips, _, _ = tips_of(scenario, float(t))
        assert len(tips.range_m) == 0, f"{scenario} at {t:.1f} s: a fingertip at {tips.points_m[0]}"
        assert tips.why_none().startswith("no hand")


def test_open_hand_tips_are_true_fingertips() -> None:
    """Palm towards the camera, five fingers spread, still and waving at 2-3 m/s: every frame has a fingertip and
    every one found lies on a true fingertip, no two on the same one."""
    sc = get_scenario("open-hand-wave")
    times = np.arange(0.0, 8.0, 0.2)
    assert sc.hand_visible(times).all()
    counts = []
    for t in times:
        tips, true_m, _ = tips_of("open-hand-wave", float(t))
        counts.append(len(tips.range_m))
        d = np.linalg.norm(tips.points_m[:, None, :] - true_m[None, :, :], axis=2)  # (found, true) m
        assert (d.min(axis=1) < 0.02).all(), f"at {t:.1f} s: {np.round(d.min(axis=1) * 1e3, 1)} mm from a true tip"
        assert len(set(d.argmin(axis=1))) == len(tips.range_m)
    assert min(counts) >= 1 and np.mean(counts) >= 1.25


def test_pointing_tip_is_found_in_front_of_the_body() -> None:
    sc = get_scenario("enter-leave")
    times = np.arange(0.0, sc.default_duration_s, 0.2)
    shown = times[sc.hand_visible(times)]
    found = 0
    for t in shown:
        tips, true_m, _ = tips_of("enter-leave", float(t))
        if len(tips.range_m):
            found += 1
            assert np.nanmin(np.linalg.norm(true_m - tips.points_m[0], axis=1)) < 0.015
    assert found >= 0.9 * len(shown)


def test_rejections_are_named() -> None:
    tips, _, _ = tips_of("furniture", 1.0)
    assert tips.seeds > 0 and set(tips.rejected) <= set(REJECTIONS[1:])
    assert tips.rejected.get(REJECTIONS[2], 0) > 0  # the chair: too wide


def test_hands_profile_follows_one_fingertip_through_the_wave_or_nothing() -> None:
    """The whole open-hand session through the ``hands`` pipeline: a target in ≥ 95 % of the frames with a hand
    in view, on a true fingertip, no hops (second differences > 50 mm), none once the person has left."""
    prof = load_profile("hands", ["camera.scenario=open-hand-wave"])
    sc = get_scenario("open-hand-wave")
    pipe = None
    points, shown = [], []
    for k in range(int(sc.default_duration_s * FPS)):
        t = k / FPS
        frame = render_frame(prof.camera, t)
        pipe = pipe or make_pipeline(prof.perception, frame.info)
        det = pipe.process(frame)
        assert det.tracking is not None and det.tracking.reason
        visible = bool(sc.hand_visible(t)[0])
        shown.append(visible)
        points.append(det.point_m)
        if det.point_m is not None:
            assert visible, f"a target at {t:.2f} s with no hand in view"
            # on a fingertip: within its end cap of the apex, nearer than the next tip (30-40 mm)
            assert np.nanmin(np.linalg.norm(sc.all_fingertips_m(t)[0] - det.point_m, axis=1)) < 0.025
    has = np.array([p is not None for p in points])
    seen = np.array(shown)
    assert has[seen].mean() >= 0.95
    p = np.array([q if q is not None else [np.nan] * 3 for q in points])
    second = np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=1)
    assert np.count_nonzero(second > 0.05) == 0
    assert np.count_nonzero(np.isfinite(second)) > 200
