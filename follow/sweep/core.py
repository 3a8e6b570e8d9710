"""`follow sweep`: run every configuration × recording on an executor, journal each unit as it finishes, and write
``results.csv``, ``summary.csv`` (and their ``.parquet`` twins with pyarrow), ``best.yaml`` and ``sweep.yaml`` in the
output folder.

The journal (``journal.jsonl``, one JSON line per finished unit, flushed and fsync'd) is the source of truth: it
survives ``kill -9``; ``--resume`` skips its ``ok`` units (a failed unit runs again) and the CSV files are rebuilt
from it, so rows are the same whatever the order units finished in, the backend or the number of workers.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

import yaml

from follow.sweep.executors import Executor
from follow.sweep.spec import (
    OBJECTIVES,
    STILL_PATH_COST_PCT_PER_MM_S,
    SweepError,
    SweepSpec,
    configuration_profile,
    freeze,
    reference_for,
)
from follow.sweep.unit import DETERMINISTIC_METRICS, METRICS, UnitTask, run_unit

JOURNAL = "journal.jsonl"
SPEC_FILE = "sweep.yaml"
RESULTS = "results.csv"
SUMMARY = "summary.csv"
BEST = "best.yaml"
# what the summary aggregates per configuration (mean and worst over its recordings)
SUMMARY_METRICS = ("worst_accuracy_pct", "accuracy_x_pct", "accuracy_y_pct", "accuracy_z_pct", "rmse_mm", "lag_ms",
                   "peak_tcp_speed_m_s", "arm_delay_ms", "perception_mean_ms",
                   "still_path_mm_s", "still_p2p_mm", "target_jump_fraction", "target_frames_without_hand",
                   "target_coverage", "rmse_still_mm", "accuracy_still_pct")
LARGER_IS_BETTER = {m: OBJECTIVES.get(m, m.endswith("_pct")) for m in SUMMARY_METRICS}
Progress = Callable[[int, int], None]


def fmt(value: Any) -> str:
    """A CSV cell: floats repr-exact (the shortest text that reads back as the same float), None empty."""
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def one_line(exc: BaseException) -> str:
    """An exception as one line: ``Type: message``."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class Journal:
    """The append-only record of finished units; each line is durable (flush + fsync) before the next unit counts."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: IO[str] | None = None

    def read(self) -> dict[str, dict[str, Any]]:
        """unit key → its latest entry; a line cut short by a kill is ignored (that unit simply runs again)."""
        entries: dict[str, dict[str, Any]] = {}
        if not self.path.exists():
            return entries
        for line in self.path.read_text(encoding="utf-8").splitlines():
            try:
                entry = json.loads(line)
                entries[str(entry["unit"])] = entry
            except (ValueError, KeyError, TypeError):
                continue
        return entries

    def append(self, entry: dict[str, Any]) -> None:
        """Write one entry durably."""
        if self._file is None:
            cut = self.path.exists() and self.path.stat().st_size > 0 and not self.path.read_bytes().endswith(b"\n")
            self._file = self.path.open("a", encoding="utf-8")
            if cut:  # the previous writer was killed mid-line: start on a fresh line
                self._file.write("\n")
        self._file.write(json.dumps(entry, sort_keys=True) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        """Close the file."""
        if self._file is not None:
            self._file.close()
            self._file = None


@dataclass
class ConfigResult:
    """One configuration's aggregate over its recordings (``None``: no ok recording had the metric)."""

    index: int
    overrides: dict[str, str]
    ok: int
    failed: int
    objective: float | None
    mean: dict[str, float | None] = field(default_factory=dict)
    worst: dict[str, float | None] = field(default_factory=dict)
    rank: int = 0

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {"rank": self.rank, "config": self.index, "overrides": self.overrides, "ok": self.ok,
                "failed": self.failed, "objective": self.objective, "mean": self.mean, "worst": self.worst}


@dataclass
class SweepSummary:
    """What a sweep did and where it wrote it."""

    out_dir: Path
    spec: SweepSpec
    executor: str
    units: int
    ran: int
    resumed: int
    failed: int
    configurations: list[ConfigResult]
    best: int | None
    files: dict[str, Path]

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``--json``."""
        return {"out_dir": str(self.out_dir), "executor": self.executor, "units": self.units, "ran": self.ran,
                "resumed": self.resumed, "failed": self.failed, "objective": self.spec.objective, "best": self.best,
                "keys": self.spec.keys, "ranking": [c.to_dict() for c in self.configurations],
                "files": {k: str(v) for k, v in self.files.items()}}


def recording_labels(recordings: Iterable[str]) -> list[str]:
    """The ``recording`` column: file names, or the full paths when two recordings share a name."""
    paths = list(recordings)
    names = [Path(p).name for p in paths]
    return names if len(set(names)) == len(names) else paths


def _per_recording_worst_accuracy(metrics: dict[str, Any]) -> float | None:
    values = [metrics.get(f"accuracy_{a}_pct") for a in "xyz"]
    present = [v for v in values if v is not None]
    return min(present) if present else None


def combined_metrics(metrics: dict[str, Any]) -> dict[str, float | None]:
    """One recording's derived scores, from its results.csv metrics:

    - ``worst_accuracy_pct``: its lowest per-axis accuracy (%);
    - ``rmse_still_mm`` = ``rmse_mm`` + ``still_p2p_mm``: the 3-D error in motion plus the arm's largest wobble at
      rest, both millimetres, so no weight is chosen (lower is better);
    - ``accuracy_still_pct`` = ``worst_accuracy_pct`` − :data:`~follow.sweep.spec.STILL_PATH_COST_PCT_PER_MM_S` ×
      ``still_path_mm_s``: accuracy less 0.05 points per mm/s of TCP path at rest (higher is better).

    Without a rest window (no ``still_*`` value) the stillness term is 0; without the accuracy term, None.
    """
    worst = _per_recording_worst_accuracy(metrics)
    rmse, p2p, path = metrics.get("rmse_mm"), metrics.get("still_p2p_mm"), metrics.get("still_path_mm_s")
    return {"worst_accuracy_pct": worst,
            "rmse_still_mm": None if rmse is None else float(rmse) + float(p2p or 0.0),
            "accuracy_still_pct": None if worst is None else float(worst) - STILL_PATH_COST_PCT_PER_MM_S * float(path or 0.0)}


def prepare_dir(out_dir: Path, spec: SweepSpec, resume: bool) -> None:
    """Create ``out_dir`` or check it may be (re)used: a folder holding a sweep needs ``--resume`` and the same spec."""
    spec_path, journal = out_dir / SPEC_FILE, out_dir / JOURNAL
    held = spec_path.exists() or journal.exists()
    if held and not resume:
        done = len(Journal(journal).read())
        raise SweepError(f"{out_dir} already holds a sweep ({done} finished unit(s) in {JOURNAL})",
                         "add --resume to finish it, or write to another folder with -o")
    if held and spec_path.exists():
        try:
            old = SweepSpec.from_dict(yaml.safe_load(spec_path.read_text(encoding="utf-8")))
        except (yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError) as exc:
            raise SweepError(f"{spec_path} is unreadable ({exc})", "write to another folder with -o") from None
        if old != spec:
            changed = [k for k, v in spec.to_dict().items() if old.to_dict().get(k) != v]
            what = "the resolved profiles" if changed == ["profiles_sha256"] else ", ".join(changed)
            raise SweepError(f"--resume: this sweep differs from the one in {spec_path} ({what} changed)",
                             "give the same recordings, profile and grid, or write to another folder with -o")
    out_dir.mkdir(parents=True, exist_ok=True)
    if not spec_path.exists():
        tmp = spec_path.with_suffix(".yaml.tmp")
        tmp.write_text(spec.to_yaml(), encoding="utf-8")
        os.replace(tmp, spec_path)


def build_tasks(spec: SweepSpec, profiles: list[Any], out_dir: Path, keep_runs: bool,
                config_ids: list[int] | None = None) -> list[UnitTask]:
    """Every unit, ordered (configuration, recording)."""
    tasks = []
    ids = config_ids if config_ids is not None else list(range(len(profiles)))
    for ci, prof in zip(ids, profiles, strict=True):
        data = prof.to_dict()
        for ri, rec in enumerate(spec.recordings):
            ref = reference_for(Path(rec), spec.ref_topic)
            run_path = str(out_dir / "runs" / f"c{ci:04d}-r{ri:03d}-{Path(rec).stem}.run.mcap") if keep_runs else None
            tasks.append(UnitTask(ci, ri, rec, str(ref) if ref else None, spec.ref_topic, data, run_path))
    return tasks


def execute(executor: Executor, tasks: list[UnitTask], journal: Journal, overrides: dict[int, dict[str, str]],
            progress: Progress | None = None, done_before: int = 0, total: int | None = None) -> int:
    """Run ``tasks``; journal each as it finishes; return how many failed."""
    total = total if total is not None else len(tasks) + done_before
    done, failed = done_before, 0
    if progress:
        progress(done, total)
    for task, outcome in executor.run(run_unit, tasks):
        entry: dict[str, Any] = {"unit": task.key, "config": task.config, "recording": task.recording_index,
                                 "overrides": overrides[task.config]}
        if isinstance(outcome, BaseException):
            failed += 1
            entry |= {"status": "failed", "error": one_line(outcome), "metrics": {}}
        else:
            entry |= {"status": "ok", "error": "", "metrics": outcome}
        journal.append(entry)
        done += 1
        if progress:
            progress(done, total)
    return failed


def write_results(out_dir: Path, spec: SweepSpec, entries: dict[str, dict[str, Any]],
                  overrides: dict[int, dict[str, str]]) -> list[ConfigResult]:
    """Rebuild ``results.csv`` and ``summary.csv`` from the journal's entries; return the ranked configurations."""
    labels = recording_labels(spec.recordings)
    keys = spec.keys
    by_config: dict[int, list[dict[str, Any]]] = {ci: [] for ci in overrides}
    rows = sorted((e for e in entries.values() if int(e["config"]) in overrides),
                  key=lambda e: (int(e["config"]), int(e["recording"])))
    _write_csv(out_dir / RESULTS, ["config", "recording", *keys, *METRICS, "status", "error"],
               ([e["config"], labels[int(e["recording"])], *(overrides[int(e["config"])].get(k, "") for k in keys),
                 *(e["metrics"].get(m) for m in METRICS), e["status"], e["error"]] for e in rows))
    for e in rows:
        by_config[int(e["config"])].append(e)
    maximize = OBJECTIVES[spec.objective]
    results = []
    for ci, units in by_config.items():
        ok = [u["metrics"] | combined_metrics(u["metrics"]) for u in units if u["status"] == "ok"]
        failed = len(units) - len(ok)
        res = ConfigResult(ci, overrides[ci], len(ok), failed, None)
        for m in SUMMARY_METRICS:
            values = [u.get(m) for u in ok]
            present = [float(v) for v in values if v is not None]
            res.mean[m] = math.fsum(present) / len(present) if present else None
            if len(present) != len(values) or not present:
                res.worst[m] = None
            else:
                res.worst[m] = min(present) if LARGER_IS_BETTER[m] else max(present)
        complete = failed == 0 and len(ok) == len(spec.recordings)
        res.objective = res.worst.get(spec.objective) if complete else None
        results.append(res)

    def order(r: ConfigResult) -> tuple[int, float, int]:
        if r.objective is None:
            return (1, 0.0, r.index)
        return (0, -r.objective if maximize else r.objective, r.index)

    results.sort(key=order)
    for rank, r in enumerate(results, 1):
        r.rank = rank
    header = ["rank", "config", *keys, "ok", "failed", f"objective_{spec.objective}",
              *(f"{agg}_{m}" for m in SUMMARY_METRICS for agg in ("mean", "worst"))]
    _write_csv(out_dir / SUMMARY, header,
               ([r.rank, r.index, *(r.overrides.get(k, "") for k in keys), r.ok, r.failed, r.objective,
                 *(getattr(r, agg)[m] for m in SUMMARY_METRICS for agg in ("mean", "worst"))] for r in results))
    return results


def _write_csv(path: Path, header: list[str], rows: Iterable[list[Any]]) -> None:
    """Write ``path`` (CSV, via a temporary file so a reader never sees half a table) and, when pyarrow is installed
    (the ``sweep`` extra), the same table as Parquet beside it (``results.parquet``) with typed columns."""
    table = [list(r) for r in rows]
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(header)
        for row in table:
            writer.writerow([fmt(v) for v in row])
    os.replace(tmp, path)
    _write_parquet(path.with_suffix(".parquet"), header, table)


def _write_parquet(path: Path, header: list[str], table: list[list[Any]]) -> None:
    """The table as Parquet: a column of numbers (and blanks) is float64 (int64 when all are integers), any other
    column text; nothing when pyarrow is missing."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return
    columns: dict[str, Any] = {}
    for j, name in enumerate(header):
        values = [row[j] for row in table]
        present = [v for v in values if v is not None and v != ""]
        if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
            columns[name] = pa.array([None if v in (None, "") else v for v in values], pa.int64())
        elif present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
            columns[name] = pa.array([None if v in (None, "") else float(v) for v in values], pa.float64())
        else:
            columns[name] = pa.array([None if v is None else str(v) for v in values], pa.string())
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(pa.table(columns), tmp)
    os.replace(tmp, path)


def write_best(out_dir: Path, spec: SweepSpec, best: ConfigResult) -> Path:
    """``best.yaml``: the winning configuration as a complete profile (extends resolved)."""
    prof = configuration_profile(spec, tuple(best.overrides.items()))
    swept = ", ".join(f"{k}={v}" for k, v in best.overrides.items()) or "no override"
    value = f"{best.objective:.4g}" if best.objective is not None else "n/a"
    prof = prof.replace(description=f"best of the sweep in {out_dir}: {spec.profile} with {swept} "
                                    f"({spec.objective} {value} at the worst of {len(spec.recordings)} recording(s))")
    path = out_dir / BEST
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(prof.to_yaml(), encoding="utf-8")
    os.replace(tmp, path)
    return path


def run_sweep(spec: SweepSpec, out_dir: str | Path, executor: Executor, *, resume: bool = False,
              keep_runs: bool = False, progress: Progress | None = None) -> SweepSummary:
    """Run ``spec`` on ``executor`` into ``out_dir`` (see the module doc for the files).

    Every configuration and recording is validated before any unit runs. ``resume``: continue a sweep in
    ``out_dir`` (same spec only), skipping its finished ``ok`` units. ``keep_runs``: keep each run MCAP under
    ``out_dir/runs/`` (a shared path on a cluster); by default each worker replays into a temporary file it deletes.
    Failed units are rows with ``status`` failed and their ``error``; the caller decides the exit code.
    """
    out = Path(out_dir)
    spec = replace(spec, recordings=tuple(str(Path(r).resolve()) for r in spec.recordings))
    frozen, profiles = freeze(spec)
    prepare_dir(out, frozen, resume)
    configs = frozen.configurations()
    overrides = {ci: dict(c) for ci, c in enumerate(configs)}
    journal = Journal(out / JOURNAL)
    entries = journal.read()
    tasks = [t for t in build_tasks(frozen, profiles, out, keep_runs)
             if entries.get(t.key, {}).get("status") != "ok"]
    total = len(configs) * len(frozen.recordings)
    try:
        execute(executor, tasks, journal, overrides, progress, done_before=total - len(tasks), total=total)
    finally:
        journal.close()
    return finish(out, frozen, overrides, executor.name, ran=len(tasks))


def finish(out: Path, spec: SweepSpec, overrides: dict[int, dict[str, str]], executor: str, ran: int) -> SweepSummary:
    """Rebuild the CSV files and best.yaml from the journal; summarise."""
    entries = Journal(out / JOURNAL).read()
    results = write_results(out, spec, entries, overrides)
    files = {"results": out / RESULTS, "summary": out / SUMMARY, "spec": out / SPEC_FILE, "journal": out / JOURNAL}
    for name in ("results", "summary"):  # the Parquet twins, when pyarrow wrote them
        twin = files[name].with_suffix(".parquet")
        if twin.exists():
            files[f"{name}_parquet"] = twin
    best = results[0] if results and results[0].objective is not None else None
    if best is not None:
        files["best"] = write_best(out, spec, best)
    units = len(overrides) * len(spec.recordings)
    failed = sum(1 for e in entries.values() if e["status"] != "ok" and int(e["config"]) in overrides)
    return SweepSummary(out, spec, executor, units, ran, units - ran, failed, results,
                        best.index if best else None, files)


def deterministic_columns() -> tuple[str, ...]:
    """The results.csv metric columns that are identical on every backend (the rest are measured timings)."""
    return DETERMINISTIC_METRICS


__all__ = ["ConfigResult", "Journal", "SweepSummary", "deterministic_columns", "run_sweep"]
