"""Hysteresis between fingertips (perception.tracking): the tracker's rules, the candidates, the pipeline, the run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.perception import jumps_mm, open_hand_depth_m, open_hand_frames, open_hand_tip
from follow.cameras.synthetic import render_frame
from follow.errors import ConfigError
from follow.frames import CameraInfo, DepthFrame
from follow.perception import make_pipeline, organized
from follow.perception.tracking import TipTracker
from follow.profile import CameraConfig, TrackingConfig, load_profile

CFG = TrackingConfig(enabled=True, switch_margin_m=0.015, switch_frames=3, gate_radius_m=0.04)
A = np.array([0.0, 0.0, 0.60])  # followed tip
B = np.array([0.06, 0.0, 0.60])  # another tip 6 cm beside it


def step(tr: TipTracker, pts: list[np.ndarray]) -> tuple[int, str]:
    """One frame: candidates sorted nearest first, as the pipeline gives them; returns (chosen point index in
    ``pts``, action)."""
    rng = np.array([np.linalg.norm(p) for p in pts])
    order = np.argsort(rng, kind="stable")
    d = tr.update(np.array(pts)[order], rng[order])
    return (int(order[d.chosen]) if d.chosen >= 0 else -1), d.action


def test_first_frame_acquires_the_nearest() -> None:
    tr = TipTracker(CFG)
    assert step(tr, [B + np.array([0, 0, 0.001]), A]) == (1, "acquire")


def test_a_tip_nearer_by_less_than_the_margin_never_takes_over() -> None:
    tr = TipTracker(CFG)
    step(tr, [A])
    for k in range(50):
        # B alternates between 14 mm nearer and level: noise at the margin's scale does not switch
        chosen, action = step(tr, [A, B - [0, 0, 0.014 if k % 2 else 0.0]])
        assert chosen == 0 and action in ("keep", "hold")


def test_a_tip_nearer_by_the_margin_takes_over_after_switch_frames() -> None:
    tr = TipTracker(CFG)
    step(tr, [A])
    nearer = B - np.array([0, 0, 0.03])
    assert step(tr, [A, nearer]) == (0, "hold")
    assert step(tr, [A, nearer]) == (0, "hold")
    assert step(tr, [A, nearer]) == (1, "switch")  # the 3rd frame: switch_frames
    assert step(tr, [A, nearer]) == (1, "keep")


def test_the_challenger_count_restarts_when_it_drops_back_or_changes() -> None:
    tr = TipTracker(CFG)
    step(tr, [A])
    step(tr, [A, B - np.array([0, 0, 0.03])])
    step(tr, [A, B - np.array([0, 0, 0.03])])
    assert step(tr, [A, B])[0] == 0  # back within the margin: count reset
    step(tr, [A, B - np.array([0, 0, 0.03])])
    step(tr, [A, B - np.array([0, 0, 0.03])])
    # a different challenger (12 cm away from B) starts from 1
    assert step(tr, [A, B * [-1, 1, 1] - np.array([0, 0, 0.03])]) == (0, "hold")


def test_a_lost_tip_gives_way_at_once_without_lost_s() -> None:
    tr = TipTracker(CFG)
    step(tr, [A])
    assert step(tr, []) == (-1, "lost")  # lost_s 0: dropped at once, no target this frame
    assert step(tr, [A + np.array([0.01, 0, 0]), B]) == (0, "acquire")  # the nearest, at once (acquire_s 0)
    assert step(tr, [B, A + np.array([0.2, 0, 0.01])]) == (0, "acquire")  # A moved 19 cm: beyond the gate


def timed(tr: TipTracker, pts: list[np.ndarray], t_s: float) -> tuple[int, str]:
    """As :func:`step`, at time ``t_s`` (s)."""
    rng = np.array([np.linalg.norm(p) for p in pts])
    order = np.argsort(rng, kind="stable")
    d = tr.update(np.array(pts).reshape(-1, 3)[order], rng[order], t_s)
    assert d.has_target == (d.chosen >= 0)
    return (int(order[d.chosen]) if d.chosen >= 0 else -1), d.action


def test_a_new_tip_is_followed_only_after_acquire_s_and_a_break_restarts_it() -> None:
    tr = TipTracker(TrackingConfig(enabled=True, acquire_s=0.1))
    dt = 1 / 30
    got = [timed(tr, [A], k * dt)[1] for k in range(5)]
    assert got == ["acquiring", "acquiring", "acquiring", "acquire", "keep"]  # seen 0.1 s at the 4th frame
    tr.reset()
    assert [timed(tr, [A], k * dt)[1] for k in range(2)] == ["acquiring", "acquiring"]
    assert timed(tr, [], 2 * dt) == (-1, "none")  # the tentative tip breaks off: forgotten
    assert timed(tr, [A], 3 * dt) == (-1, "acquiring")  # and starts again from nothing


def test_a_followed_tip_coasts_for_lost_s_then_is_dropped() -> None:
    tr = TipTracker(TrackingConfig(enabled=True, lost_s=0.12))
    dt = 1 / 30
    assert timed(tr, [A], 0.0) == (0, "acquire")
    assert [timed(tr, [B], k * dt)[1] for k in (1, 2, 3)] == ["coast", "coast", "coast"]  # B is 6 cm away: no match
    assert timed(tr, [A + np.array([0.002, 0, 0]), B], 4 * dt) == (0, "keep")  # A back within the gate: kept, no switch
    assert [timed(tr, [], k * dt)[1] for k in (5, 6, 7, 8)] == ["coast", "coast", "coast", "lost"]  # 0.13 s


def test_the_gate_follows_the_prediction_through_a_fast_wave() -> None:
    # two tips 35 mm apart (across the wave) wave 0.3 m at 1.3 Hz (up to 2.45 m/s: 82 mm a frame at 30 Hz,
    # 20 m/s²), with 1 mm of noise: a gate around the last position loses the tip; around the prediction it keeps it
    dt = 1 / 30
    tr = TipTracker(TrackingConfig(enabled=True, gate_radius_m=0.04))
    other = np.array([0.0, 0.035, 0.0])
    noise = np.random.default_rng(3)
    still = TipTracker(TrackingConfig(enabled=True, gate_radius_m=0.04))  # no time stamps: no prediction
    lost = 0
    actions = []
    for k in range(90):
        t = k * dt
        x = 0.3 * (1.0 - np.cos(2 * np.pi * 1.3 * t))  # from rest
        tip = A + np.array([x, 0.0, 0.0]) + noise.normal(0.0, 0.001, 3)
        chosen, action = timed(tr, [tip, tip + other + [0, 0, 0.001]], t)
        actions.append(action)
        assert chosen == 0
        lost += step(still, [tip, tip + other + [0, 0, 0.001]])[1] == "acquire"
    assert set(actions[1:]) == {"keep"}
    assert lost > 40  # the fixed gate drops the tip in most frames of the wave


def test_the_tracked_tip_follows_its_own_motion() -> None:
    tr = TipTracker(CFG)
    step(tr, [A])
    p = A.copy()
    for _ in range(20):  # A moves 3 cm per frame away from the camera, B stays level with A's start
        p = p + np.array([0.0, 0.0, 0.003])
        chosen, _ = step(tr, [p, B])
    # B is nearer by 60 mm − margin for ≥ 3 frames: it takes over, as a genuine switch must
    assert chosen == 1


# ---------------------------------------------------------------- profile keys
def test_tracking_is_validated() -> None:
    # the cloud chains ignore it (follow filter / view start from the default profile with backend=exact)
    exact = load_profile("robust", ["perception.backend=exact"]).perception
    assert exact.tracking.enabled and make_pipeline(exact, CameraInfo.kinect2_sd()).tracker is None
    with pytest.raises(ConfigError, match="window_m"):
        load_profile("robust", ["perception.tracking.window_m=0.01"])
    with pytest.raises(ConfigError, match="switch_frames"):
        load_profile("robust", ["perception.tracking.switch_frames=0"])
    with pytest.raises(ConfigError, match=r"did you mean 'perception\.tracking\.switch_margin_m'"):
        load_profile("robust", ["perception.tracking.switch_margin=0.01"])
    t = load_profile("robust").perception.tracking
    assert t.enabled and t.switch_frames == 3 and t.switch_margin_m == 0.015
    with pytest.raises(ConfigError, match=r"gate_radius_m \(0\.01 m\) must be at least .*separation_m"):
        load_profile("robust", ["perception.tracking.gate_radius_m=0.01"])
    with pytest.raises(ConfigError, match=r"acquire_s \(0\.01 s\) is shorter than one camera frame"):
        load_profile("robust", ["perception.tracking.acquire_s=0.01"])
    with pytest.raises(ConfigError, match=r"lost_s \(0\.02 s\) is shorter than one camera frame .*0\.0333"):
        load_profile("robust", ["perception.tracking.lost_s=0.02"])
    assert load_profile("robust", ["perception.tracking.acquire_s=0.01", "camera.fps_hz=120"])


# ---------------------------------------------------------------- candidates and the pipeline
def test_the_first_candidate_is_the_robust_seed() -> None:
    n = load_profile("robust").perception.nearest
    frame = render_frame(CameraConfig(seed=2), 4.0)
    rays = organized.Rays.of(frame.info)
    prep = organized.prepare(frame.depth, frame.depth_unit_m, 0.5, 1.85, rays)
    sr = organized.robust_search(prep, rays, n.support_radius_m, n.min_support, n.min_support_fraction, 0,
                                 n.refine_radius_m)
    c = organized.candidates(prep, rays, n.support_radius_m, n.min_support, n.min_support_fraction, 0, 0.05, 0.02, 8)
    assert (int(c.v[0]), int(c.u[0])) == (sr.v, sr.u)
    assert np.all(np.diff(c.range_m) >= 0)
    d = np.linalg.norm(c.points_m[:, None] - c.points_m[None], axis=2)
    assert np.all(d[~np.eye(len(d), dtype=bool)] >= 0.02)


def test_a_lone_pointing_finger_gives_the_same_targets_with_tracking() -> None:
    info = CameraInfo.kinect2_sd()
    off = make_pipeline(load_profile("robust", ["perception.tracking.enabled=false"]).perception, info)
    on = make_pipeline(load_profile("robust").perception, info)
    for k in range(0, 240, 8):
        frame = render_frame(CameraConfig(scenario="thesis-xyz", seed=1), k / 30.0)
        a, b = off.process(frame), on.process(frame)
        assert b.tracking is not None and b.tracking.chosen == 0
        assert a.point_m is not None and b.point_m is not None
        np.testing.assert_array_equal(a.point_m, b.point_m)
        assert a.confidence == b.confidence


def test_tracking_stops_the_hops_on_an_open_hand() -> None:
    info = CameraInfo.kinect2_sd()
    runs = {}
    for tracking in (False, True):
        pipe = make_pipeline(load_profile("robust", [f"perception.tracking.enabled={str(tracking).lower()}"])
                             .perception, info)
        runs[tracking] = jumps_mm([pipe.process(f).point_m for f in open_hand_frames(90)])
    assert np.count_nonzero(runs[False] > 20.0) >= 5  # the scene does make the plain robust point hop
    assert np.count_nonzero(runs[True] > 20.0) == 0
    assert np.percentile(runs[True], 95) < 5.0


def test_a_genuine_switch_takes_switch_frames() -> None:
    """The hand steady, then another finger pushed 4 cm ahead of the followed one: followed within 3 frames."""
    info = CameraInfo.kinect2_sd()
    pipe = make_pipeline(load_profile("robust").perception, info)
    tip = open_hand_tip(0.0)
    still = DepthFrame(0.0, np.rint(open_hand_depth_m(tip, info) * 1000).astype(np.uint16), 0.001, info)
    for _ in range(5):
        followed = pipe.process(still).point_m
    assert followed is not None and np.linalg.norm(followed - tip) < 0.08  # one of the hand's fingertips
    ahead = open_hand_depth_m(tip, info)
    # a capsule finger pointing at the camera, its tip 4 cm nearer than the followed tip, 8 cm above it
    from follow.cameras.scene import Capsule, composite_min_m

    tip2 = followed + np.array([0.0, -0.08, -0.04])
    finger = Capsule(tuple(tip2 + np.array([0, 0, 0.0805])), tuple(tip2 + np.array([0, 0, 0.0085])), 0.0085)
    composite_min_m(ahead, [finger], info, True)
    frame = DepthFrame(0.0, np.rint(ahead * 1000).astype(np.uint16), 0.001, info)
    chosen = [pipe.process(frame) for _ in range(4)]
    assert [d.tracking.action for d in chosen if d.tracking] == ["hold", "hold", "switch", "keep"]
    assert chosen[2].point_m is not None and np.linalg.norm(chosen[2].point_m - tip2) < 0.01


def test_runs_carry_candidates_and_decisions(tmp_path: Path) -> None:
    from follow.formats import rosmsg
    from follow.formats.mcap_reader import iter_messages
    from follow.formats.runlog import CANDIDATES_TOPIC, TRACKING_TOPIC, RunLog

    info = CameraInfo.kinect2_sd()
    pipe = make_pipeline(load_profile("robust").perception, info)
    run = RunLog(tmp_path / "r.mcap", load_profile("robust"), force=True, camera_frame="cam")
    det = pipe.process(next(open_hand_frames(1)))
    assert det.candidates_m is not None and det.tracking is not None
    run.candidates(1.0, det.candidates_m)
    run.tracking(1.0, det.tracking)
    run.close()
    msgs = {topic: (typ, msg) for topic, typ, _, msg in iter_messages(tmp_path / "r.mcap")}
    typ, poses = msgs[CANDIDATES_TOPIC]
    assert typ == "geometry_msgs/msg/PoseArray" and poses.header.frame_id == "cam"
    got = np.array([[p.position.x, p.position.y, p.position.z] for p in poses.poses])
    np.testing.assert_allclose(got, det.candidates_m)
    typ, diag = msgs[TRACKING_TOPIC]
    assert typ == rosmsg.DIAGNOSTIC_STATUS
    values = {kv.key: kv.value for kv in diag.values}
    assert values["action"] == "acquire" and int(values["candidates"]) == len(got)
