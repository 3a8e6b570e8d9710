"""Sweep objectives on what a person sees: the combined scores and the ranking they give, from journal entries."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import pytest

from follow.sweep.core import SUMMARY_METRICS, combined_metrics, write_results
from follow.sweep.spec import OBJECTIVES, SweepSpec
from follow.sweep.unit import DETERMINISTIC_METRICS, METRICS, PERSON_METRICS


def _metrics(acc: float, rmse: float, path: float | None, p2p: float | None) -> dict[str, Any]:
    return {"accuracy_x_pct": acc, "accuracy_y_pct": acc + 1.0, "accuracy_z_pct": acc + 2.0, "rmse_mm": rmse,
            "still_path_mm_s": path, "still_p2p_mm": p2p}


def test_combined_metrics_hand_computed() -> None:
    m = combined_metrics(_metrics(97.0, 4.0, 50.0, 8.0))
    assert m["worst_accuracy_pct"] == 97.0
    assert m["rmse_still_mm"] == pytest.approx(4.0 + 8.0)
    assert m["accuracy_still_pct"] == pytest.approx(97.0 - 0.05 * 50.0)
    no_rest = combined_metrics(_metrics(97.0, 4.0, None, None))  # no rest window: no stillness term
    assert (no_rest["rmse_still_mm"], no_rest["accuracy_still_pct"]) == (4.0, 97.0)
    assert combined_metrics({})["rmse_still_mm"] is None and combined_metrics({})["accuracy_still_pct"] is None


def test_every_objective_is_summarised_and_old_columns_keep_their_place() -> None:
    assert set(OBJECTIVES) <= set(SUMMARY_METRICS)
    assert METRICS[:9] == ("accuracy_x_pct", "accuracy_y_pct", "accuracy_z_pct", "rmse_mm", "lag_ms",
                           "peak_tcp_speed_m_s", "arm_delay_ms", "frames", "targets")
    assert METRICS[9:13] == ("perception_mean_ms", "perception_p99_ms", "total_mean_ms", "replay_wall_s")
    assert METRICS[13:] == PERSON_METRICS and set(PERSON_METRICS) <= set(DETERMINISTIC_METRICS)


@pytest.mark.parametrize(("objective", "order"), [
    ("worst_accuracy_pct", [0, 1]),       # the fidgety arm is more accurate
    ("accuracy_still_pct", [1, 0]),       # 98 − 0.05·60 = 95 < 97 − 0.05·2 = 96.9
    ("rmse_still_mm", [1, 0]),            # 3 + 14 > 3.5 + 1
    ("still_path_mm_s", [1, 0]),
])
def test_ranking_by_accuracy_and_stillness(tmp_path: Path, objective: str, order: list[int]) -> None:
    spec = SweepSpec(recordings=("/r/a.mcap",), objective=objective)
    entries = {
        "0:0": {"unit": "0:0", "config": 0, "recording": 0, "status": "ok", "error": "",
                "metrics": _metrics(98.0, 3.0, 60.0, 14.0)},
        "1:0": {"unit": "1:0", "config": 1, "recording": 0, "status": "ok", "error": "",
                "metrics": _metrics(97.0, 3.5, 2.0, 1.0)},
    }
    results = write_results(tmp_path, spec, entries, {0: {"k": "a"}, 1: {"k": "b"}})
    assert [r.index for r in results] == order
    with (tmp_path / "summary.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert f"objective_{objective}" in rows[0] and "worst_accuracy_still_pct" in rows[0]
    with (tmp_path / "results.csv").open(newline="") as f:
        header = next(csv.reader(f))
    assert header[-10:-2] == list(PERSON_METRICS)
