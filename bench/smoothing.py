"""Target smoothing at rest and in motion: each smoother replayed through `robust` on the same recordings.

Records three synthetic Kinect v2 sessions — ``still`` (a fingertip that never moves: only the sensor's noise),
``lissajous`` and ``thesis-xyz`` (smooth motion) — and replays each through the ``robust`` profile on the simulated
UR5 (servoJ's ≈ 35 ms command → motion delay) with every smoother of :data:`SMOOTHERS`, each with its own tuning.
Everything is measured on the arm's *measured* TCP (``/follow/tcp_pose``):

- at rest (``still``, after the first second): the TCP's path per second (mm/s) and peak-to-peak per axis (mm),
  :func:`follow.evaluate.stillness`;
- in motion: per-axis accuracy (100 − MAPE, %) and the lag left (ms), :func:`follow.evaluate.evaluate`;
- the arm's measured peak TCP speed over all three runs (m/s; the envelope caps it at 0.25).

Ratios are against the One Euro filter (Casiez et al. 2012), tuned in the same way and measured in the same run.
``FOLLOW_BENCH_QUICK=1`` (or ``--quick``): 4 s still, 8 s of each smooth scene — a smoke run, not the figures.
Runs are written without their 3-D scene (``run.scene=false``): the same engine, a tenth of the replay time.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console
from rich.table import Table

from follow.evaluate import evaluate, stillness
from follow.formats.trajectories import RUN_TCP_TOPIC, load_trajectory, run_peak_tcp_speed_m_s
from follow.profile import load_profile
from follow.sessions.engine import replay
from follow.sessions.record import record

_S = "mapping.smoothing."
# Each smoother with its own best tuning on these recordings (still: path ≤ 5 mm/s, then the least lag), and the
# servo planner's goal extrapolation it was tuned with (s). "adaptive" is the robust profile as shipped.
SMOOTHERS: dict[str, list[str]] = {
    "none": [_S + "type=none", "planner.goal_extrapolation_s=0.05"],
    "one_euro (tuned)": [_S + "type=one_euro", _S + "min_cutoff_hz=0.5", _S + "beta=100", _S + "d_cutoff_hz=1",
                         "planner.goal_extrapolation_s=0.05"],
    "kalman (old robust)": [_S + "type=kalman", _S + "process_accel_m_s2=2.0", _S + "measurement_noise_m=0.002",
                               _S + "predict_s=0.015", "planner.goal_extrapolation_s=0.05"],
    "adaptive (robust)": [],
}
ANCHOR = "one_euro (tuned)"
STILL = "still"
MOVING = ("lissajous", "thesis-xyz")
SETTLE_S = 1.0  # stillness is measured after the first second
QUICK_S = {"still": 4.0, "lissajous": 8.0, "thesis-xyz": 8.0}


@dataclass
class Row:
    """One smoother's figures: still path (mm/s) and peak-to-peak per axis (mm); per moving scene the per-axis
    accuracy (%) and lag (ms, None when undefined); the measured peak TCP speed over all runs (m/s)."""

    still_path_mm_s: float
    still_p2p_mm: tuple[float, float, float]
    accuracy_pct: dict[str, tuple[float, float, float]]
    lag_ms: dict[str, float | None]
    peak_tcp_m_s: float


def measure(overrides: list[str], recordings: dict[str, tuple[Path, Path]], tmp: Path) -> Row:
    """Replay every recording (scene → recording, its reference CSV) with ``robust`` + ``overrides``; the figures
    of :class:`Row`."""
    profile = load_profile("robust", [*overrides, "run.scene=false"])
    still_path, still_p2p = float("nan"), (float("nan"),) * 3
    accuracy: dict[str, tuple[float, float, float]] = {}
    lag: dict[str, float | None] = {}
    peak = 0.0
    for scene, (rec, ref) in recordings.items():
        run = tmp / f"{scene}.run.mcap"
        replay(profile, rec, run, force=True)
        reference = load_trajectory(ref)
        tcp = load_trajectory(run, RUN_TCP_TOPIC)
        peak = max(peak, run_peak_tcp_speed_m_s(run, tcp) or 0.0)
        if scene == STILL:
            rest = stillness(reference, tcp, settle_s=SETTLE_S)
            if rest is not None:
                still_path, still_p2p = rest.path_mm_s, rest.p2p_mm
            continue
        ev = evaluate(reference, tcp)
        acc = [a.accuracy_pct if a.accuracy_pct is not None else float("nan") for a in ev.axes]
        accuracy[scene] = (acc[0], acc[1], acc[2])
        lag[scene] = ev.lag_s * 1e3 if ev.lag_s is not None else None
    return Row(still_path, (still_p2p[0], still_p2p[1], still_p2p[2]), accuracy, lag, peak)


def _ratio(value: float | None, anchor: float | None) -> str:
    if value is None or anchor is None or anchor == 0.0:
        return "n/a"
    return f"{value / anchor:.2f}×"


def main(argv: list[str] | None = None) -> None:
    """Record, replay with each smoother, print the table."""
    ap = argparse.ArgumentParser(prog="python -m bench.smoothing")
    ap.add_argument("--quick", action="store_true", help="short recordings (a smoke run)")
    args = ap.parse_args(argv if argv is not None else [])
    quick = args.quick or os.environ.get("FOLLOW_BENCH_QUICK") == "1"
    console = Console(width=220)
    rows: dict[str, Row] = {}
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        recordings: dict[str, tuple[Path, Path]] = {}
        for scene in (STILL, *MOVING):
            rec = tmp / f"{scene}.mcap"
            extra = [f"camera.duration_s={QUICK_S[scene]}"] if quick else []
            summary = record(load_profile("robust", [f"camera.scenario={scene}", *extra]), rec, force=True)
            assert summary.reference is not None
            recordings[scene] = (rec, Path(summary.reference))
        for name, overrides in SMOOTHERS.items():
            console.print(f"[bench.smoothing] {name} ...")
            rows[name] = measure(overrides, recordings, tmp)
    anchor = rows[ANCHOR]
    title = ("Smoothing through robust on the simulated UR5, measured TCP (still: after 1 s; accuracy = 100 − MAPE; "
             f"ratios against {ANCHOR} in the same run){' — QUICK' if quick else ''}")
    table = Table(title=title)
    cols = ["smoother", "still path mm/s", "still p2p X/Y/Z mm"]
    for scene in MOVING:
        cols += [f"{scene} X/Y/Z %", f"{scene} lag ms"]
    cols += ["peak TCP m/s", "path ×1€", "p2p ×1€", *(f"{s} lag ×1€" for s in MOVING)]
    for col in cols:
        table.add_column(col, justify="left" if col == "smoother" else "right")
    for name, row in rows.items():
        cells = [name, f"{row.still_path_mm_s:.1f}", "/".join(f"{v:.2f}" for v in row.still_p2p_mm)]
        for scene in MOVING:
            lag = row.lag_ms[scene]
            cells += ["/".join(f"{v:.2f}" for v in row.accuracy_pct[scene]), f"{lag:.1f}" if lag is not None else "n/a"]
        cells += [f"{row.peak_tcp_m_s:.3f}", _ratio(row.still_path_mm_s, anchor.still_path_mm_s),
                  _ratio(max(row.still_p2p_mm), max(anchor.still_p2p_mm)),
                  *(_ratio(row.lag_ms[s], anchor.lag_ms[s]) for s in MOVING)]
        table.add_row(*cells)
    console.print(table)
    console.print("targets: still path ≤ 5 mm/s and p2p ≤ 2 mm per axis; accuracy ≥ 99.5 % per axis; lag ≤ 20 ms; "
                  "peak TCP < 0.25 m/s")


if __name__ == "__main__":
    main()
