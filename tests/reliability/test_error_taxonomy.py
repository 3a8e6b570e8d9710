"""The error taxonomy through the real entry point (``python -m cli.main`` in a subprocess): each class of bad input
gives one line on stderr — what is wrong and what to do — and exit code 1; a usage error exits 2; ``--debug`` adds
the traceback.
"""

from __future__ import annotations

import csv
import subprocess
from pathlib import Path

import pytest

from tests.conftest import run_cli, run_follow


def assert_one_line_error(proc: subprocess.CompletedProcess[str], *needles: str, code: int = 1) -> str:
    """Exit ``code``, exactly one non-empty stderr line starting ``error:`` with a fix after `` — ``, no traceback."""
    assert proc.returncode == code, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr + proc.stdout
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    line = lines[0]
    assert line.startswith("error: "), line
    assert "internal error" not in line, line
    assert " — " in line, f"no fix given: {line}"
    for needle in needles:
        assert needle in line, f"{needle!r} not in {line!r}"
    return line


@pytest.fixture(scope="module")
def run_mcap(short_recording: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run of the short recording (an MCAP with no depth images)."""
    out = tmp_path_factory.mktemp("run") / "run.mcap"
    run_cli("replay", str(short_recording), "-o", str(out), "--set", "run.max_frames=10")
    return out


def test_unknown_profile_key(short_recording: Path, tmp_path: Path) -> None:
    proc = run_follow("replay", str(short_recording), "-o", str(tmp_path / "r.mcap"), "--set", "perception.voxl.enabled=true")
    assert_one_line_error(proc, "perception.voxl", "perception.voxel")
    assert not (tmp_path / "r.mcap").exists()


def test_bad_value(short_recording: Path, tmp_path: Path) -> None:
    proc = run_follow("replay", str(short_recording), "-o", str(tmp_path / "r.mcap"), "--set", "robot.control_period_s=0.5")
    assert_one_line_error(proc, "robot.control_period_s", "out of range", "<= 0.05")


def test_missing_recording(tmp_path: Path) -> None:
    proc = run_follow("replay", str(tmp_path / "nope.mcap"), "-o", str(tmp_path / "r.mcap"))
    assert_one_line_error(proc, "nope.mcap")


def test_not_an_mcap(tmp_path: Path) -> None:
    fake = tmp_path / "notes.mcap"
    fake.write_text("these are my notes, not a recording\n" * 20, encoding="utf-8")
    proc = run_follow("replay", str(fake), "-o", str(tmp_path / "r.mcap"))
    assert_one_line_error(proc, "notes.mcap")


def test_mcap_without_depth(run_mcap: Path, tmp_path: Path) -> None:
    proc = run_follow("replay", str(run_mcap), "-o", str(tmp_path / "r.mcap"))
    assert_one_line_error(proc, "run.mcap", "depth")


def test_existing_output_without_force(short_recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "exists.mcap"
    out.write_bytes(b"precious")
    proc = run_follow("record", "--scenario", "still", "--duration", "0.2", "-o", str(out))
    assert_one_line_error(proc, "exists.mcap", "--force")
    assert out.read_bytes() == b"precious"
    proc = run_follow("replay", str(short_recording), "-o", str(out))
    assert_one_line_error(proc, "exists.mcap", "--force")
    assert out.read_bytes() == b"precious"


def test_unwritable_output_directory(tmp_path: Path) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory", encoding="utf-8")
    proc = run_follow("record", "--scenario", "still", "--duration", "0.2", "-o", str(blocker / "out.mcap"))
    assert_one_line_error(proc, "a_file", "-o")


def _write_csv(path: Path, rows: list[tuple[float, float, float, float]], header: tuple[str, ...] = ("t", "x", "y", "z")) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def test_no_overlap_in_evaluate(run_mcap: Path, tmp_path: Path) -> None:
    ref = tmp_path / "later.csv"
    _write_csv(ref, [(1000.0 + 0.1 * k, 0.1, 0.2, 0.3) for k in range(50)])
    proc = run_follow("evaluate", str(ref), str(run_mcap))
    assert_one_line_error(proc, "overlap")


@pytest.mark.parametrize(("content", "needle"), [
    ("time,a,b,c\n0,1,2,3\n", "t,x,y,z"),  # wrong header
    ("t,x,y,z\n0,1,two,3\n", "ref.csv"),  # not a number
    ("t,x,y,z\n", "reference 0"),  # no rows
])
def test_bad_reference_csv(content: str, needle: str, run_mcap: Path, tmp_path: Path) -> None:
    ref = tmp_path / "ref.csv"
    ref.write_text(content, encoding="utf-8")
    proc = run_follow("evaluate", str(ref), str(run_mcap))
    assert_one_line_error(proc, needle)


def test_usage_error_exits_2() -> None:
    proc = run_follow("replay", "--no-such-option")
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "--no-such-option" in proc.stderr or "No such option" in proc.stderr
    proc = run_follow("no-such-command")
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr


def test_debug_shows_the_traceback(tmp_path: Path) -> None:
    proc = run_follow("--debug", "replay", str(tmp_path / "nope.mcap"), "-o", str(tmp_path / "r.mcap"))
    assert proc.returncode == 1
    assert "Traceback (most recent call last)" in proc.stderr
    assert any(line.startswith("error: ") and "nope.mcap" in line for line in proc.stderr.splitlines())
