"""Sweep throughput: replays per minute with 1 and 2 local workers and a 2-worker Dask cluster (127.0.0.1), and the
per-task overhead of each executor (a no-op task), as ratios measured in the same run.

Each backend is warmed first (its workers have imported follow and run one replay), so the figures are steady-state
throughput; the cold start is printed beside them."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
UNITS = 8  # replays per measurement (2 s recordings, 60 frames each)
NOOPS = 40


def _noop(x: int) -> int:
    return x


@contextmanager
def _dask_cluster(folder: Path) -> Iterator[str]:
    dask = str(Path(sys.executable).with_name("dask"))
    env = os.environ | {"PYTHONPATH": str(REPO)}
    sched = folder / "scheduler.json"
    quiet: dict[str, Any] = {"cwd": REPO, "env": env, "start_new_session": True, "stdout": subprocess.DEVNULL,
                             "stderr": subprocess.DEVNULL}
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--scheduler-file", str(sched),
                               "--dashboard-address", "127.0.0.1:0"], **quiet)]
    try:
        while not sched.exists():
            time.sleep(0.1)
        procs.append(subprocess.Popen([dask, "worker", "--scheduler-file", str(sched), "--host", "127.0.0.1",
                                       "--nworkers", "2", "--nthreads", "1", "--dashboard-address", "127.0.0.1:0"],
                                      **quiet))
        yield json.loads(sched.read_text())["address"]
    finally:
        for p in reversed(procs):
            os.killpg(p.pid, signal.SIGTERM)
            p.wait()


def _measure(executor: Any, tasks: list[Any]) -> tuple[float, float]:
    from follow.sweep.unit import run_unit

    t0 = time.perf_counter()
    list(executor.run(run_unit, tasks[:executor.workers]))  # warm: every worker imports follow and replays once
    cold = time.perf_counter() - t0
    t0 = time.perf_counter()
    outcomes = list(executor.run(run_unit, tasks))
    wall = time.perf_counter() - t0
    assert all(not isinstance(o, BaseException) for _, o in outcomes), outcomes
    return len(tasks) / wall * 60.0, cold


def _overhead(executor: Any) -> float:
    list(executor.run(_noop, list(range(4))))
    t0 = time.perf_counter()
    list(executor.run(_noop, list(range(NOOPS))))
    return (time.perf_counter() - t0) / NOOPS * 1000.0


def main() -> None:
    """Print replays per minute and per-task overhead of each executor."""
    from follow.profile import load_profile
    from follow.sessions.record import record
    from follow.sweep import DaskCluster, LocalPool, SweepSpec, parse_grid
    from follow.sweep.core import build_tasks
    from follow.sweep.spec import freeze

    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        folder = Path(tmp)
        recs = []
        for i in (1, 2):
            path = folder / f"liss{i}.mcap"
            record(load_profile("robust", ["camera.scenario=lissajous", "camera.duration_s=2", f"camera.seed={i}"]), path)
            recs.append(str(path))
        spec, profiles = freeze(SweepSpec(recordings=tuple(recs), grid=parse_grid(
            ["mapping.smoothing.predict_s=0,0.01,0.02,0.03"])))
        tasks = build_tasks(spec, profiles, folder, keep_runs=False)[:UNITS]
        figures: dict[str, tuple[float, float, float]] = {}
        for jobs in (1, 2):
            with LocalPool(jobs) as pool:
                rate, cold = _measure(pool, tasks)
                figures[f"local pool, {jobs} worker(s)"] = (rate, cold, _overhead(pool))
        try:
            with _dask_cluster(folder) as address, DaskCluster(address, timeout_s=60) as cluster:
                cluster.client.wait_for_workers(2, timeout=60)
                cluster.workers = 2
                rate, cold = _measure(cluster, tasks)
                figures["Dask cluster, 2 workers (127.0.0.1)"] = (rate, cold, _overhead(cluster))
        except ImportError:
            print("[bench] dask not installed (pip install 'follow[sweep]'): Dask skipped")
    base = figures["local pool, 1 worker(s)"][0]
    print(f"{UNITS} replays of a 2 s, 60-frame recording (robust profile) per measurement; {os.cpu_count()} cores")
    print(f"{'executor':40} {'replays/min':>12} {'× 1 worker':>11} {'cold start s':>13} {'per-task overhead ms':>21}")
    for name, (rate, cold, overhead) in figures.items():
        print(f"{name:40} {rate:12.1f} {rate / base:11.2f} {cold:13.1f} {overhead:21.2f}")


if __name__ == "__main__":
    main()
