"""`follow evaluate` on a real replay: what a person sees (stillness at rest, target jumps, no-hand frames) beside the
accuracy, in --json and in the table; a reference with no-hand rows; a run without a target stream."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from follow.formats.mcap_reader import iter_messages
from tests.conftest import run_cli, run_cli_json


@pytest.fixture(scope="module")
def robust_run(short_recording: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The session's 3 s lissajous recording (still for its first second) replayed with ``robust``."""
    run = tmp_path_factory.mktemp("person") / "liss.robust.run.mcap"
    run_cli("replay", "--profile", "robust", str(short_recording), "-o", str(run), "--json")
    return run


def test_evaluate_reports_stillness_jumps_and_coverage(short_recording: Path, robust_run: Path) -> None:
    ref = short_recording.with_name("liss.ref.csv")
    ev = run_cli_json("evaluate", str(ref), str(robust_run))
    still = ev["stillness"]
    assert still["windows"] == 1
    assert 0.3 < still["rest_s"] < 1.0  # rest 0–1.x s less the 0.5 s of settling
    assert 1.0 < still["path_mm_s"] < 200.0  # the arm never rests exactly (sensor noise through the prediction)
    assert 0.1 < still["p2p_max_mm"] < 20.0 and still["p2p_max_mm"] == max(still["p2p_mm"].values())
    assert 0.01 < still["std_max_mm"] < 5.0 and set(still["std_mm"]) == {"x", "y", "z"}
    jumps = ev["target_jumps"]
    assert jumps["threshold_mm"] == 50.0 and 85 <= jumps["triples"] <= 88 and jumps["count"] <= 1
    assert (ev["no_hand_frames"], ev["target_frames_without_hand"]) == (0, 0)
    assert ev["target_coverage"] >= 0.97
    table = run_cli("evaluate", str(ref), str(robust_run)).stdout
    assert "What a person sees" in table and f"{still['path_mm_s']:.1f}" in table


def test_no_hand_rows_are_left_out_and_their_targets_counted(short_recording: Path, robust_run: Path,
                                                             tmp_path: Path) -> None:
    rows = list(csv.reader(short_recording.with_name("liss.ref.csv").open()))
    gap = range(46, 61)  # frames 45–59 (1.5–1.97 s): nobody in view
    for i in gap:
        rows[i][1:4] = ["nan", "nan", "nan"]
    ref = tmp_path / "gap.ref.csv"
    with ref.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    stamps = [row[0] for row in rows[1:]]
    targets = {f"{m.header.stamp.sec + m.header.stamp.nanosec * 1e-9:.6f}"
               for *_, m in iter_messages(robust_run, {"/follow/target"})}
    expected = sum(1 for i in gap if stamps[i - 1] in targets)  # the run still saw a target there
    ev = run_cli_json("evaluate", str(ref), str(robust_run))
    assert ev["no_hand_frames"] == 15
    assert ev["samples"] == 90 - 15
    assert ev["target_frames_without_hand"] == expected and expected >= 14
    assert any("15 reference frames have no hand" in w for w in ev["warnings"])


def test_run_without_targets_still_evaluates(short_recording: Path) -> None:
    ref = short_recording.with_name("liss.ref.csv")
    ev = run_cli_json("evaluate", str(ref), str(ref))  # a CSV run: no /follow/target stream
    assert ev["target_jumps"] is None and ev["target_frames_without_hand"] is None and ev["target_coverage"] is None
    assert ev["stillness"]["path_mm_s"] < 1.0  # the reference itself, below the 1 mm/s of rest
    table = run_cli("evaluate", str(ref), str(ref)).stdout
    assert "—" in table and "no /follow/target" in table
