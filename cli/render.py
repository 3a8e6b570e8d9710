"""Rendering of summaries: rich tables for people, JSON for scripts."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from follow.evaluate import Evaluation
from follow.sessions.engine import SessionSummary

console = Console(stderr=False)
err_console = Console(stderr=True)

THESIS_ACCURACY = {
    "thesis: Cartesian path, VG+ROR+SOR": (85.79, 87.14, 79.63),
    "thesis: time parameterisation, VG+SOR": (97.32, 93.34, 91.77),
}


def print_json(data: Any) -> None:
    """One JSON document on stdout."""
    print(json.dumps(data, indent=2, default=str))


@contextmanager
def progress_bar(label: str, enabled: bool = True) -> Iterator[Any]:
    """A rich progress bar on stderr; yields ``update(done, total)``."""
    if not enabled:
        yield lambda done, total: None
        return
    with Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=err_console, transient=True) as progress:
        task = progress.add_task(label, total=None)

        def update(done: int, total: int) -> None:
            progress.update(task, completed=done, total=total or None)

        yield update


@contextmanager
def staged_progress(enabled: bool = True) -> Iterator[Any]:
    """Rich progress bars on stderr, one per stage; yields ``stage(label) -> update(done, total)``."""
    if not enabled:
        yield lambda label: (lambda done, total: None)
        return
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=err_console) as progress:

        def stage(label: str) -> Any:
            task = progress.add_task(label, total=None)

            def update(done: int, total: int) -> None:
                progress.update(task, completed=done, total=total or None)

            return update

        yield stage


def evaluation_table(ev: Evaluation, title: str = "Accuracy per axis") -> Table:
    """Per-axis accuracy, MAPE, RMSE, p95 and max error, with the lag in the caption."""
    table = Table(title=title)
    for col in ("axis", "accuracy %", "MAPE %", "RMSE mm", "p95 mm", "max mm"):
        table.add_column(col, justify="right")
    for a in ev.axes:
        table.add_row(a.axis.upper(), f"{a.accuracy_pct:.2f}" if a.accuracy_pct is not None else "n/a",
                      f"{a.mape_pct:.3f}" if a.mape_pct is not None else "undefined",
                      f"{a.rmse_mm:.2f}", f"{a.p95_mm:.2f}", f"{a.max_mm:.2f}")
    lag = f"{ev.lag_s * 1000:.1f} ms" if ev.lag_s is not None else f"n/a ({ev.lag_note})"
    e = ev.error_3d_mm
    table.caption = f"3-D error: RMSE {ev.rmse_3d_mm:.2f} mm, mean {e['mean']:.2f}, median {e['median']:.2f}, " \
                    f"max {e['max']:.2f} mm · lag {lag} · {ev.samples} samples ({ev.association}) over " \
                    f"{ev.overlap_s[1] - ev.overlap_s[0]:.1f} s"
    return table


DASH = "—"


def _num(value: float | int | None, fmt: str = ".2f") -> str:
    """A number, or "—" when there is none."""
    return DASH if value is None else format(value, fmt)


def person_cells(ev: Evaluation) -> list[str]:
    """The cells of :data:`PERSON_COLUMNS` for one evaluation ("—": no rest window / no target stream)."""
    st, jumps, hand = ev.stillness, ev.target_jumps, ev.hand
    return [_num(st.path_mm_s if st else None, ".1f"), _num(st.p2p_max_mm if st else None),
            _num(st.std_max_mm if st else None), DASH if jumps is None else f"{jumps.count}/{jumps.triples}",
            _num(hand.target_frames_without_hand if hand else None, "d"),
            _num(hand.target_coverage * 100 if hand and hand.target_coverage is not None else None, ".1f")]


PERSON_COLUMNS = ("still path mm/s", "still p2p mm", "still std mm", "jumps", "targets w/o hand", "coverage %")


def person_table(ev: Evaluation, title: str = "What a person sees") -> Table:
    """The arm at the reference's rest (TCP path per second, peak-to-peak and std per axis, mm), the target's jumps
    and its frames without a hand; "—" where the run has no rest window or no target stream."""
    table = Table(title=title)
    table.add_column("at rest / target", justify="left")
    for col in ("X", "Y", "Z", "overall"):
        table.add_column(col, justify="right")
    st = ev.stillness
    if st is None:
        table.add_row("at rest", DASH, DASH, DASH, f"{DASH} no rest window (reference speed < 1 mm/s for > 0.5 s)")
    else:
        table.add_row("TCP path at rest, mm/s", "", "", "", f"{st.path_mm_s:.1f}")
        table.add_row("peak-to-peak at rest, mm", *(f"{v:.2f}" for v in st.p2p_mm), f"{st.p2p_max_mm:.2f}")
        table.add_row("std at rest, mm", *(f"{v:.2f}" for v in st.std_mm), f"{st.std_max_mm:.2f}")
        table.add_row("rest time, s", "", "", "", f"{st.rest_s:.2f} in {st.windows} window(s)")
    jumps, hand = ev.target_jumps, ev.hand
    if jumps is None:
        table.add_row("target jumps", "", "", "", f"{DASH} (no /follow/target stream)")
    else:
        frac = f" ({jumps.fraction * 100:.1f} %)" if jumps.fraction is not None else ""
        table.add_row(f"target jumps > {jumps.threshold_mm:g} mm", "", "", "", f"{jumps.count} of {jumps.triples}{frac}")
    if hand is not None:
        table.add_row("reference frames without a hand", "", "", "", str(hand.no_hand_frames))
        table.add_row("targets without a hand", "", "", "", _num(hand.target_frames_without_hand, "d"))
        table.add_row("frames with a hand that got a target, %", "", "", "",
                      _num(hand.target_coverage * 100 if hand.target_coverage is not None else None, ".1f"))
    table.caption = ("at rest: where the reference moves < 1 mm/s, after 0.5 s of settling, on the arm's measured TCP; "
                     "jumps: second differences of consecutive targets")
    return table


def person_comparison_table(rows: dict[str, Evaluation]) -> Table:
    """What a person sees, one row per run (:func:`person_cells`): the arm at the reference's rest, the target's
    jumps (count / judged triples), targets without a hand and coverage."""
    table = Table(title="What a person sees: the arm at rest (largest axis), the target's jumps and frames without a hand")
    for col in ("run", *PERSON_COLUMNS):
        table.add_column(col, justify="right")
    for name, ev in rows.items():
        table.add_row(name, *person_cells(ev))
    table.caption = "—: no rest window (reference < 1 mm/s for more than 0.5 s) or no /follow/target stream"
    return table


def comparison_table(rows: dict[str, Evaluation], peak_tcp_m_s: dict[str, float | None] | None = None,
                     arm_delay_ms: dict[str, float | None] | None = None) -> Table:
    """Accuracy per axis of several runs next to the thesis' numbers; with the arm's measured peak TCP speed (m/s)
    and the command → motion delay it ran with (ms) when given."""
    table = Table(title="Per-axis accuracy (100 − MAPE), %")
    extra = [c for c, given in (("arm's peak TCP m/s", peak_tcp_m_s), ("arm delay ms", arm_delay_ms)) if given]
    for col in ("run", "X", "Y", "Z", "3-D RMSE mm", "lag ms", *extra):
        table.add_column(col, justify="right")
    for name, ev in rows.items():
        acc = [f"{a.accuracy_pct:.2f}" if a.accuracy_pct is not None else "n/a" for a in ev.axes]
        cells = [name, *acc, f"{ev.rmse_3d_mm:.2f}", f"{ev.lag_s * 1000:.1f}" if ev.lag_s is not None else "n/a"]
        for values in (peak_tcp_m_s, arm_delay_ms):
            if values:
                v = values.get(name)
                cells.append("n/a" if v is None else f"{v:.3f}" if values is peak_tcp_m_s else f"{v:.1f}")
        table.add_row(*cells)
    for name, (x, y, z) in THESIS_ACCURACY.items():
        table.add_row(f"[dim]{name}[/dim]", f"[dim]{x:.2f}[/dim]", f"[dim]{y:.2f}[/dim]", f"[dim]{z:.2f}[/dim]",
                      "", "[dim]140 (latency)[/dim]", *([""] * len(extra)))
    return table


def session_table(s: SessionSummary, title: str = "Replay") -> Table:
    """Frames, targets and per-stage compute latency of a session."""
    table = Table(title=f"{title}: {s.frames} frames, {s.targets} with a target, {s.cycles} control cycles, "
                        f"{s.duration_s:.1f} s simulated in {s.wall_s:.1f} s")
    for col in ("stage", "mean ms", "p99 ms", "max ms"):
        table.add_column(col, justify="right")
    for name, st in s.stage_stats.items():
        table.add_row(name, f"{st.mean_ms:.3f}", f"{st.p99_ms:.3f}", f"{st.max_ms:.3f}")
    captions = []
    if s.safety_events:
        captions.append("safety: " + ", ".join(f"{k} ×{v}" for k, v in sorted(s.safety_events.items())))
    if s.arm_delay_ms is not None:
        captions.append(f"arm's command → motion delay {s.arm_delay_ms:.1f} ms ({s.arm_delay_status})")
    if captions:
        table.caption = "\n".join(captions)
    return table


def arm_delay_warning(s: SessionSummary) -> str | None:
    """One line for a session whose arm delay could not be identified (the run stayed safe on the nominal one)."""
    if not s.arm_delay_status.startswith("not identified"):
        return None
    return (f"the arm's command → motion delay was {s.arm_delay_status} — the envelope and the prediction stayed on "
            "it; if the arm moved, fix the delay with --set robot.arm_delay_s=SECONDS")
