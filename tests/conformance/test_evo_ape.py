"""`follow evaluate --associate nearest` gives evo's APE (translation, no alignment) on the files evo ships.

The expected figures were produced with evo 1.38.1 (``evo.core.sync.associate_trajectories`` with max_diff 0.01, then
``metrics.APE(PoseRelation.translation_part)``) on these same files; they are an outside oracle, not our output.
"""

from __future__ import annotations

import pytest

from follow.evaluate import evaluate, nearest_pairs
from follow.formats.trajectories import load_trajectory
from tests.conftest import run_cli_json, shared_data

# evo 1.38.1, metres: pairs, rmse, mean, median, std, min, max
EVO_TUM = (785, 0.020079418378506592, 0.01806251843069654, 0.016517756173282168, 0.008770887660884508,
           0.0012561023047507462, 0.04328943388403233)
EVO_BAG = (2550, 8.508008262611, 7.666484943579911, 7.889073060827965, 3.689337773438425, 0.020253401736551945,
           15.074987094815434)


def _check(ev_json: dict[str, object], expected: tuple[float, ...]) -> None:
    pairs, rmse, mean, median, std, lo, hi = expected
    e = ev_json["error_3d_mm"]
    assert isinstance(e, dict)
    assert ev_json["samples"] == pairs and ev_json["association"] == "nearest"
    assert ev_json["rmse_3d_mm"] == pytest.approx(rmse * 1000, rel=1e-9)
    for key, want in (("mean", mean), ("median", median), ("std", std), ("min", lo), ("max", hi)):
        assert e[key] == pytest.approx(want * 1000, rel=1e-9), key


def test_tum_files_give_evos_ape() -> None:
    folder = shared_data("trajectories")
    ev = run_cli_json("evaluate", str(folder / "freiburg1_xyz-groundtruth.txt"),
                      str(folder / "freiburg1_xyz-rgbdslam.txt"), "--associate", "nearest")
    _check(ev, EVO_TUM)


def test_ros1_bag_topics_give_evos_ape() -> None:
    bag = shared_data("ros", "ROS_example.bag")
    ev = run_cli_json("evaluate", str(bag), str(bag), "--ref-topic", "groundtruth", "--run-topic", "ORB-SLAM",
                      "--associate", "nearest")
    _check(ev, EVO_BAG)


def test_interpolation_differs_from_nearest_but_agrees_within_a_millimetre() -> None:
    """Our default resamples the run at every reference time: other samples, nearly the same error."""
    folder = shared_data("trajectories")
    ref = load_trajectory(folder / "freiburg1_xyz-groundtruth.txt")
    run = load_trajectory(folder / "freiburg1_xyz-rgbdslam.txt")
    nearest = evaluate(ref, run, association="nearest")
    interpolated = evaluate(ref, run)
    assert interpolated.samples > nearest.samples == EVO_TUM[0]
    assert abs(interpolated.rmse_3d_mm - nearest.rmse_3d_mm) < 1.0
    _, i_run = nearest_pairs(ref, run)
    assert len(set(i_run.tolist())) == i_run.size  # the sparser trajectory's poses are each used once
