"""Soak benchmark: a long synthetic session replayed twice on the simulated robot with the ``robust`` profile.

Records ``--duration`` seconds (default 600 s, ≈ 18,000 frames; ``--quick``: 60 s) of the ``lissajous`` scenario to a
temporary MCAP (after checking the free disk space), replays it twice (:func:`follow.sessions.engine.replay`), and prints:

- memory: the process's resident set size (RSS, MiB) sampled every 30 frames of each replay, its peak, its value
  after the first minute and at the end, and the growth rate fitted over the replay (MiB per minute);
- latency: per-frame engine time (``total_ms`` of the run's ``/follow/timing`` topic) in the first vs the last minute
  of the session, median and p95, and their ratio;
- determinism: the two runs' ``/follow/tcp_pose`` streams compared message by message (stamps and poses bit-exact).

The recording and the runs are deleted afterwards. Run it alone: ``python -m bench.soak [--quick] [--duration S]``
(``python -m bench soak`` runs the full one; ``FOLLOW_SOAK_QUICK=1`` makes that the quick one).
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from follow.formats.mcap_reader import iter_messages
from follow.formats.runlog import TCP_TOPIC, TIMING_TOPIC
from follow.profile import load_profile
from follow.sessions.engine import SessionSummary, replay
from follow.sessions.record import BYTES_PER_FRAME_ESTIMATE, record

RUN_BYTES_PER_SECOND = 400_000  # a run logs three messages per 2 ms control cycle, with margin
SAMPLE_EVERY_FRAMES = 30


def rss_mib() -> float:
    """The resident set size of this process now (MiB); the peak so far where /proc is not available."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


@dataclass
class ReplayFigures:
    """One replay: its summary, wall time, and the RSS samples ``(frame, MiB)`` taken while it ran."""

    summary: SessionSummary
    wall_s: float
    rss: list[tuple[int, float]] = field(default_factory=list)

    def rss_at_frame(self, frame: int) -> float:
        """The first RSS sample at or after ``frame`` (MiB)."""
        for k, mib in self.rss:
            if k >= frame:
                return mib
        return self.rss[-1][1]

    def growth_mib_per_min(self, fps_hz: float) -> float:
        """Slope of a least-squares line through the RSS samples after the first minute (MiB per minute)."""
        pts = np.array([(k, mib) for k, mib in self.rss if k >= 60 * fps_hz] or self.rss, dtype=np.float64)
        if len(pts) < 2:
            return 0.0
        slope_per_frame = float(np.polyfit(pts[:, 0], pts[:, 1], 1)[0])
        return slope_per_frame * fps_hz * 60.0


def timing_ms(run: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(stamp_s, total_ms)`` of every frame of a run, from its /follow/timing topic."""
    stamps, totals = [], []
    for _, _, t_s, msg in iter_messages(run, {TIMING_TOPIC}):
        values = {kv.key: kv.value for kv in msg.values}
        if "total_ms" in values:
            stamps.append(t_s)
            totals.append(float(values["total_ms"]))
    return np.array(stamps), np.array(totals)


def _tcp_stream(run: Path) -> Iterator[tuple[float, tuple[float, ...]]]:
    for _, _, t_s, msg in iter_messages(run, {TCP_TOPIC}):
        p, o = msg.pose.position, msg.pose.orientation
        yield t_s, (p.x, p.y, p.z, o.x, o.y, o.z, o.w)


def compare_tcp(run_a: Path, run_b: Path) -> tuple[int, int, float]:
    """``(messages compared, messages that differ, max |difference| in m)`` of two runs' TCP streams.

    A stream longer than the other counts its extra messages as differing.
    """
    n = differ = 0
    worst = 0.0
    a, b = _tcp_stream(run_a), _tcp_stream(run_b)
    sentinel = (float("nan"), ())
    while True:
        ma, mb = next(a, sentinel), next(b, sentinel)
        if ma is sentinel and mb is sentinel:
            return n, differ, worst
        n += 1
        if ma is sentinel or mb is sentinel:
            differ += 1
            continue
        if ma != mb:
            differ += 1
            worst = max(worst, float(np.max(np.abs(np.subtract(ma[1], mb[1])))) if ma[1] and mb[1] else float("inf"))


def _replay_once(recording: Path, output: Path) -> ReplayFigures:
    profile = load_profile("robust")
    samples: list[tuple[int, float]] = []

    def progress(done: int, total: int) -> None:
        if done % SAMPLE_EVERY_FRAMES == 0 or done == total:
            samples.append((done, rss_mib()))

    t0 = time.perf_counter()
    summary = replay(profile, recording, output, force=True, progress=progress)
    return ReplayFigures(summary, time.perf_counter() - t0, samples)


def _window(stamps: np.ndarray, values: np.ndarray, lo_s: float, hi_s: float) -> np.ndarray:
    return values[(stamps >= lo_s) & (stamps < hi_s)]


def main(argv: list[str] | None = None) -> None:
    """Record, replay twice, print the memory / latency / determinism table."""
    parser = argparse.ArgumentParser(prog="python -m bench.soak", description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="a 60 s session instead of 600 s")
    parser.add_argument("--duration", type=float, default=None, help="session length, s")
    parser.add_argument("--keep", type=Path, default=None, help="keep the recording and runs in this folder")
    args = parser.parse_args(argv if argv is not None else [])
    quick = args.quick or os.environ.get("FOLLOW_SOAK_QUICK") == "1"
    duration_s = args.duration or (60.0 if quick else 600.0)
    console = Console(width=150)

    folder = args.keep or Path(tempfile.mkdtemp(prefix="follow-soak-"))
    folder.mkdir(parents=True, exist_ok=True)
    rec_profile = load_profile("robust", ["camera.type=synthetic", "camera.scenario=lissajous",
                                          f"camera.duration_s={duration_s}"])
    frames_expected = int(duration_s * rec_profile.camera.fps_hz)
    need = frames_expected * BYTES_PER_FRAME_ESTIMATE + 2 * int(duration_s * RUN_BYTES_PER_SECOND)
    free = shutil.disk_usage(folder).free
    if free < 1.5 * need:
        console.print(f"[red]soak: {folder} has {free / 2**30:.1f} GiB free, the soak needs about "
                      f"{need / 2**30:.1f} GiB: skipped[/red]")
        return
    console.print(f"soak: {duration_s:.0f} s session (≈ {frames_expected} frames) in {folder}, "
                  f"{free / 2**30:.0f} GiB free, ≈ {need / 2**30:.1f} GiB needed")
    rss_start = rss_mib()
    try:
        recording = folder / "soak.mcap"
        t0 = time.perf_counter()
        rec = record(rec_profile, recording, force=True)
        record_wall_s = time.perf_counter() - t0
        rec_bytes = recording.stat().st_size
        runs = [folder / "run_a.mcap", folder / "run_b.mcap"]
        figures = [_replay_once(recording, run) for run in runs]
        run_bytes = runs[0].stat().st_size
        compared, differ, worst = compare_tcp(*runs)
        stamps, total = timing_ms(runs[0])
        stamps_b, total_b = timing_ms(runs[1])
    finally:
        if args.keep is None:
            shutil.rmtree(folder, ignore_errors=True)

    fps = rec_profile.camera.fps_hz
    t_first = float(stamps[0]) if stamps.size else 0.0
    t_last = float(stamps[-1]) if stamps.size else 0.0
    table = Table(title=f"Soak: {rec.frames} frames ({rec.duration_s:.0f} s) of lissajous replayed twice with robust "
                        "on the simulated UR5")
    for col in ("what", "run A", "run B", "note"):
        table.add_column(col, justify="right")
    table.add_row("recording", f"{rec_bytes / 2**20:.0f} MiB", "", f"recorded in {record_wall_s:.0f} s wall")
    table.add_row("replay wall time", f"{figures[0].wall_s:.0f} s", f"{figures[1].wall_s:.0f} s",
                  f"{figures[0].summary.cycles} control cycles each, run file {run_bytes / 2**20:.0f} MiB")
    table.add_row("RSS before recording", f"{rss_start:.0f} MiB", "", "")
    table.add_row("RSS after the first minute", *(f"{f.rss_at_frame(int(60 * fps)):.0f} MiB" for f in figures), "")
    table.add_row("RSS at the end", *(f"{f.rss[-1][1]:.0f} MiB" for f in figures), "")
    table.add_row("RSS peak during the replay", *(f"{max(m for _, m in f.rss):.0f} MiB" for f in figures),
                  f"process peak (ru_maxrss) {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")
    table.add_row("RSS growth after the first minute", *(f"{f.growth_mib_per_min(fps):+.2f} MiB/min" for f in figures),
                  "least-squares slope")
    for label, st, tt in (("run A", stamps, total), ("run B", stamps_b, total_b)):
        first = _window(st, tt, t_first, t_first + 60.0)
        last = _window(st, tt, t_last - 60.0, t_last + 1e-9)
        if first.size and last.size:
            table.add_row(f"per-frame engine time, {label}: first minute",
                          f"median {np.median(first):.2f} ms", f"p95 {np.percentile(first, 95):.2f} ms",
                          f"{first.size} frames")
            table.add_row(f"per-frame engine time, {label}: last minute",
                          f"median {np.median(last):.2f} ms", f"p95 {np.percentile(last, 95):.2f} ms",
                          f"last/first median ×{np.median(last) / np.median(first):.2f}, "
                          f"p95 ×{np.percentile(last, 95) / np.percentile(first, 95):.2f}")
    table.add_row("TCP stream (/follow/tcp_pose)", f"{compared} messages", f"{differ} differ",
                  "identical" if differ == 0 else f"max difference {worst:.3g} m")
    table.add_row("safety events", str(figures[0].summary.safety_events), str(figures[1].summary.safety_events), "")
    console.print(table)


if __name__ == "__main__":
    main(sys.argv[1:])
