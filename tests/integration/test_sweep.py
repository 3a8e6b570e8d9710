"""`follow sweep` end to end: a 2 × 2 grid on two 2 s recordings on the local pool and on a real Dask cluster
(same rows digit for digit, a worker SIGKILLed, a unit that raises), kill -9 and --resume, best.yaml usable."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from follow.profile import load_profile
from follow.sessions.record import record
from follow.sweep.unit import DETERMINISTIC_METRICS
from tests.conftest import REPO, run_cli, run_cli_json, run_follow

pytestmark = pytest.mark.slow

GRID = ["--grid", "mapping.smoothing.predict_s=0,0.03", "--grid", "planner.goal_extrapolation_s=0,0.05"]
KEYS = ["mapping.smoothing.predict_s", "planner.goal_extrapolation_s"]
SAME = ["config", "recording", *KEYS, *DETERMINISTIC_METRICS, "status", "error"]


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _same(rows: list[dict[str, str]]) -> list[list[str]]:
    return [[r[c] for c in SAME] for r in rows]


@pytest.fixture(scope="module")
def recs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    out = tmp_path_factory.mktemp("sweep_recs")
    paths = []
    for i in (1, 2):
        path = out / f"liss{i}.mcap"
        record(load_profile("robust", ["camera.scenario=lissajous", "camera.duration_s=2", f"camera.seed={i}"]), path)
        paths.append(path)
    return paths


@pytest.fixture(scope="module")
def local(recs: list[Path], tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("sweep_local") / "s"
    summary = run_cli_json("sweep", *map(str, recs), "--profile", "robust", *GRID, "-o", str(out), "--jobs", "2")
    return out, summary


def test_local_grid_rows_ranking_and_files(local: tuple[Path, dict[str, Any]], recs: list[Path]) -> None:
    out, summary = local
    rows = _rows(out / "results.csv")
    assert list(rows[0])[:4] == ["config", "recording", *KEYS]
    for col in ("accuracy_x_pct", "accuracy_y_pct", "accuracy_z_pct", "rmse_mm", "lag_ms", "peak_tcp_speed_m_s",
                "arm_delay_ms", "perception_mean_ms", "status", "error", "still_path_mm_s", "still_p2p_mm",
                "target_jumps", "target_frames_without_hand"):
        assert col in rows[0]
    # the lissajous recordings start still: every row has a rest window and a target stream
    assert all(0 < float(r["still_path_mm_s"]) < 200 and float(r["still_rest_s"]) > 0.3 for r in rows)
    assert all(r["target_frames_without_hand"] == "0" and float(r["target_coverage"]) > 0.95 for r in rows)
    assert [(r["config"], r["recording"]) for r in rows] == [(str(c), f"liss{i}.mcap") for c in range(4) for i in (1, 2)]
    assert [(r[KEYS[0]], r[KEYS[1]]) for r in rows[::2]] == [("0", "0"), ("0", "0.05"), ("0.03", "0"), ("0.03", "0.05")]
    assert all(r["status"] == "ok" and r["error"] == "" for r in rows)
    assert all(90 < float(r["accuracy_x_pct"]) <= 100 and float(r["rmse_mm"]) > 0 for r in rows)
    # the objective: the worst axis accuracy of a configuration's worst recording; ranked best first
    worst = {c: min(float(r[f"accuracy_{a}_pct"]) for r in rows if r["config"] == str(c) for a in "xyz") for c in range(4)}
    ranking = summary["ranking"]
    assert [r["config"] for r in ranking] == sorted(worst, key=lambda c: -worst[c])
    assert [r["objective"] for r in ranking] == [worst[r["config"]] for r in ranking]
    assert summary["best"] == ranking[0]["config"] and summary["units"] == 8 and summary["failed"] == 0
    srows = _rows(out / "summary.csv")
    assert [int(r["config"]) for r in srows] == [r["config"] for r in ranking]
    assert float(srows[0]["objective_worst_accuracy_pct"]) == worst[ranking[0]["config"]]
    assert "mapping.smoothing.predict_s" in (out / "sweep.yaml").read_text()
    assert len((out / "journal.jsonl").read_text().splitlines()) == 8
    # the summary names every file it wrote, the Parquet twins too (the sweep extra brings pyarrow)
    expect = {"results": "results.csv", "summary": "summary.csv", "spec": "sweep.yaml", "journal": "journal.jsonl",
              "best": "best.yaml", "results_parquet": "results.parquet", "summary_parquet": "summary.parquet"}
    assert {k: Path(v).name for k, v in summary["files"].items()} == expect


def test_parquet_twins_hold_the_csv_tables(local: tuple[Path, dict[str, Any]]) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    out, _ = local
    for name in ("results", "summary"):
        rows = _rows(out / f"{name}.csv")
        table = pq.read_table(out / f"{name}.parquet").to_pylist()
        assert [list(r) for r in table] == [list(r) for r in rows]  # same columns in the same order
        for csv_row, pq_row in zip(rows, table, strict=True):
            for col, text in csv_row.items():
                value = pq_row[col]
                if value is None:
                    assert text == "", (name, col)
                elif isinstance(value, float):
                    assert float(text) == value, (name, col)  # digit for digit: repr round-trips
                else:
                    assert str(value) == text, (name, col)
    results = pq.read_table(out / "results.parquet")
    assert str(results.schema.field("accuracy_x_pct").type) == "double"
    assert str(results.schema.field("config").type) == "int64"


def _evaluate(ref: Path, run: Path) -> dict[str, Any]:
    ev: dict[str, Any] = run_cli_json("evaluate", str(ref), str(run))
    return ev


def _matches(row: dict[str, str], ev: dict[str, Any], session: dict[str, Any]) -> None:
    for a in "xyz":
        assert float(row[f"accuracy_{a}_pct"]) == ev["axes"][a]["accuracy_pct"]
    assert float(row["rmse_mm"]) == ev["rmse_3d_mm"]
    assert float(row["lag_ms"]) == ev["lag_s"] * 1000.0
    assert float(row["peak_tcp_speed_m_s"]) == ev["peak_tcp_speed_m_s"]
    assert float(row["arm_delay_ms"]) == session["arm_delay_ms"]  # SessionSummary.arm_delay_ms
    assert int(row["frames"]) == session["frames"] and int(row["targets"]) == session["targets"]
    still, jumps = ev["stillness"], ev["target_jumps"]  # what a person sees: the same figures as follow evaluate's
    assert float(row["still_path_mm_s"]) == still["path_mm_s"] and float(row["still_p2p_mm"]) == still["p2p_max_mm"]
    assert float(row["still_std_mm"]) == still["std_max_mm"] and float(row["still_rest_s"]) == still["rest_s"]
    assert int(row["target_jumps"]) == jumps["count"] and float(row["target_jump_fraction"]) == jumps["fraction"]
    assert int(row["target_frames_without_hand"]) == ev["target_frames_without_hand"] == 0
    assert float(row["target_coverage"]) == ev["target_coverage"]


def test_best_yaml_checks_and_replays_to_its_row(local: tuple[Path, dict[str, Any]], recs: list[Path],
                                                 tmp_path: Path) -> None:
    out, summary = local
    best = out / "best.yaml"
    assert "valid profile" in run_cli("profiles", "check", str(best)).stdout
    assert "extends" not in best.read_text()
    run = tmp_path / "best.run.mcap"
    session = run_cli_json("replay", str(recs[0]), "--profile", str(best), "-o", str(run))
    row = next(r for r in _rows(out / "results.csv") if r["config"] == str(summary["best"]) and r["recording"] == "liss1.mcap")
    _matches(row, _evaluate(recs[0].with_name("liss1.ref.csv"), run), session)


def test_row_equals_replay_set_and_evaluate(local: tuple[Path, dict[str, Any]], recs: list[Path], tmp_path: Path) -> None:
    out, _ = local
    run = tmp_path / "c3.run.mcap"
    session = run_cli_json("replay", str(recs[1]), "--profile", "robust", "--set", "mapping.smoothing.predict_s=0.03",
                           "--set", "planner.goal_extrapolation_s=0.05", "-o", str(run))
    row = next(r for r in _rows(out / "results.csv") if r["config"] == "3" and r["recording"] == "liss2.mcap")
    _matches(row, _evaluate(recs[1].with_name("liss2.ref.csv"), run), session)


def test_kill_9_then_resume_gives_every_row_once(local: tuple[Path, dict[str, Any]], recs: list[Path],
                                                 tmp_path: Path) -> None:
    out = tmp_path / "killed"
    args = ["sweep", *map(str, recs), "--profile", "robust", *GRID, "-o", str(out), "--jobs", "1"]
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", *args], cwd=REPO, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    journal = out / "journal.jsonl"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (journal.exists() and journal.read_text().count("\n") >= 1):
            time.sleep(0.05)
        assert proc.poll() is None, "the sweep ended before it could be killed"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver and its pool, as kill -9 of the job would
        proc.wait()
    before = journal.read_text().count("\n")
    assert 1 <= before < 8
    # a changed spec is refused in one line; so is reusing the folder without --resume
    changed = run_follow(*args[:-2], "--grid", "run.max_frames=10", "--resume")
    assert changed.returncode == 1 and changed.stderr.strip().count("\n") == 0 and "differs" in changed.stderr
    again = run_follow(*args)
    assert again.returncode == 1 and "--resume" in again.stderr and "already holds a sweep" in again.stderr
    summary = run_cli_json(*args, "--resume")
    assert summary["resumed"] == before and summary["ran"] == 8 - before
    units = [json.loads(line)["unit"] for line in journal.read_text().splitlines()]
    assert sorted(units) == sorted({f"{c}:{r}" for c in range(4) for r in range(2)})  # each once
    assert _same(_rows(out / "results.csv")) == _same(_rows(local[0] / "results.csv"))


def test_missing_reference_and_unknown_key_are_one_line(recs: list[Path], tmp_path: Path) -> None:
    lonely = tmp_path / "lonely.mcap"
    shutil.copy(recs[0], lonely)
    res = run_follow("sweep", str(lonely), "--grid", "mapping.smoothing.predict_s=0,0.03", "-o", str(tmp_path / "o"))
    assert res.returncode == 1 and res.stderr.strip().count("\n") == 0
    assert "lonely.ref.csv" in res.stderr and "--ref-topic" in res.stderr
    res = run_follow("sweep", str(recs[0]), "--grid", "mapping.smothing.predict_s=0", "-o", str(tmp_path / "o"))
    assert res.returncode == 1 and "mapping.smothing" in res.stderr and "mapping.smoothing" in res.stderr
    assert not (tmp_path / "o").exists()  # refused before any work


@pytest.mark.parametrize(("blocked", "args", "what"), [
    ("distributed", ["sweep", "--scheduler", "tcp://127.0.0.1:1"], "--scheduler"),
    ("optuna", ["tune", "--param", "mapping.smoothing.predict_s=0:0.05", "--trials", "2"], "follow tune"),
])
def test_a_missing_extra_is_one_line_naming_the_install(recs: list[Path], tmp_path: Path, blocked: str,
                                                        args: list[str], what: str) -> None:
    # the interpreter as a user without the extra has it: the module cannot be imported
    code = (f"import sys; sys.modules[{blocked!r}] = None; sys.argv = ['follow'] + sys.argv[1:]; "
            "from cli.main import main; main()")
    res = subprocess.run([sys.executable, "-c", code, args[0], str(recs[0]), *args[1:], "-o", str(tmp_path / "o")],
                         capture_output=True, text=True, timeout=120, cwd=REPO)
    assert res.returncode == 1, res.stderr
    line = res.stderr.strip()
    assert line.count("\n") == 0 and "Traceback" not in line, line
    assert what in line and "pip install 'follow[sweep]'" in line, line


# ---------------------------------------------------------------- a real Dask cluster on 127.0.0.1


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    pytest.importorskip("distributed")
    from distributed import Client

    folder = tmp_path_factory.mktemp("dask")
    sched_file = folder / "scheduler.json"
    dask = str(Path(sys.executable).with_name("dask"))
    env = os.environ | {"PYTHONPATH": str(REPO)}
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--scheduler-file",
                               str(sched_file), "--dashboard-address", "127.0.0.1:0"], cwd=REPO, env=env,
                              start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        procs.append(subprocess.Popen([dask, "worker", "--scheduler-file", str(sched_file), "--host", "127.0.0.1",
                                       "--nworkers", "2", "--nthreads", "1", "--dashboard-address", "127.0.0.1:0"],
                                      cwd=REPO, env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        address = json.loads(sched_file.read_text())["address"]
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in reversed(procs):
            try:
                os.killpg(p.pid, signal.SIGTERM)
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
            except ProcessLookupError:
                pass


def test_dask_same_rows_and_a_raising_unit_is_a_failed_row(cluster: str, local: tuple[Path, dict[str, Any]],
                                                           recs: list[Path], tmp_path: Path) -> None:
    bad = tmp_path / "broken.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"corrupted on purpose" * 100)
    shutil.copy(recs[0].with_name("liss1.ref.csv"), tmp_path / "broken.ref.csv")
    out = tmp_path / "dask"
    res = run_follow("sweep", *map(str, recs), str(bad), "--profile", "robust", *GRID, "-o", str(out),
                     "--scheduler", cluster)
    assert res.returncode == 1 and "4 of 12 unit(s) failed" in res.stderr, res.stderr
    rows = _rows(out / "results.csv")
    failed = [r for r in rows if r["recording"] == "broken.mcap"]
    assert len(failed) == 4 and all(r["status"] == "failed" and "Error" in r["error"] for r in failed)
    assert all(r["accuracy_x_pct"] == "" for r in failed)
    ok = [r for r in rows if r["recording"] != "broken.mcap"]
    assert _same(ok) == _same(_rows(local[0] / "results.csv"))
    ranking = _rows(out / "summary.csv")
    assert all(r["objective_worst_accuracy_pct"] == "" and r["failed"] == "1" for r in ranking)


def test_dask_worker_killed_mid_sweep_still_gives_every_row(cluster: str, local: tuple[Path, dict[str, Any]],
                                                            recs: list[Path], tmp_path: Path) -> None:
    from distributed import Client

    from follow.sweep import DaskCluster, SweepSpec, parse_grid, run_sweep

    out = tmp_path / "killed"
    spec = SweepSpec(recordings=(str(recs[0]),), profile="robust",
                     grid=parse_grid(["mapping.smoothing.predict_s=0,0.03", "planner.goal_extrapolation_s=0,0.05"]))
    killed: list[int] = []

    def killer() -> None:
        journal = out / "journal.jsonl"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not journal.exists():
            time.sleep(0.05)
        with Client(cluster, timeout=30) as client:
            busy = [w for w, tasks in client.processing().items() if tasks]
            pid = client.run(os.getpid, workers=busy[:1])[busy[0]] if busy else None
        if pid:
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    thread = threading.Thread(target=killer)
    thread.start()
    with DaskCluster(cluster) as executor:
        summary = run_sweep(spec, out, executor)
    thread.join()
    assert killed, "no busy worker was found to kill"
    assert summary.failed == 0 and summary.units == 4
    expected = [r for r in _rows(local[0] / "results.csv") if r["recording"] == "liss1.mcap"]
    assert _same(_rows(out / "results.csv")) == _same(expected)


def test_tune_runs_trials_writes_best_and_resumes(recs: list[Path], tmp_path: Path) -> None:
    pytest.importorskip("optuna")
    out = tmp_path / "tune"
    args = ["tune", str(recs[0]), "--profile", "robust", "--param", "mapping.smoothing.predict_s=0:0.04",
            "--trials", "3", "--batch", "2", "--seed", "5", "-o", str(out), "--jobs", "2"]
    summary = run_cli_json(*args)
    rows = _rows(out / "results.csv")
    assert [r["config"] for r in rows] == ["0", "1", "2"] and all(r["status"] == "ok" for r in rows)
    values = [float(r["mapping.smoothing.predict_s"]) for r in rows]
    assert all(0 <= v <= 0.04 for v in values) and len(set(values)) == 3
    best = summary["ranking"][0]
    assert best["objective"] == max(min(float(r[f"accuracy_{a}_pct"]) for a in "xyz") for r in rows)
    assert "valid profile" in run_cli("profiles", "check", str(out / "best.yaml")).stdout
    again = run_cli_json(*args, "--resume")
    assert again["ran"] == 0 and _rows(out / "results.csv") == rows
