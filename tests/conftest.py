"""Shared fixtures: the CLI runner, the shared data folder, a short synthetic recording."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from cli.main import app

REPO = Path(__file__).resolve().parent.parent
SHARED_DATA = REPO.parent / "shared" / "data"


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the run-time numba kernels once, before any test (numba caches them beside the modules): on a fresh
    clone the first `follow` subprocess would otherwise spend tens of seconds of a busy machine compiling them,
    inside a test that times a live session."""
    import numpy as np

    from follow.cameras.synthetic import render_frame
    from follow.frames import CameraInfo
    from follow.live.loop import live_envelope, live_planner
    from follow.profile import load_profile
    from follow.robots.sim import SimRobot
    from follow.sessions.engine import EngineCore

    profile = load_profile("robust")
    robot = SimRobot(profile.robot)
    state = robot.state()
    core = EngineCore(profile, CameraInfo.kinect2_sd(), state.q_rad, 0.0)
    core.warm_up(render_frame(profile.camera, 0.0))
    core.on_cycle(state)
    state.extra["control_period_s"] = profile.robot.control_period_s
    live_envelope(profile, state).filter(live_planner(profile, state).update(state.q_rad, 0.0), 0.0, 0.0,
                                         state.q_rad, np.zeros(6))


def shared_data(*parts: str) -> Path:
    """A path under ../shared/data, skipping the test when the folder is absent (a user's clone has none)."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"{path} is not present (the shared data folder only exists in the lab checkout)")
    return path


def run_cli(*args: str, expect: int = 0) -> Any:
    """Invoke the app in-process; assert the exit code; return the result."""
    result = CliRunner().invoke(app, list(args), catch_exceptions=False)
    assert result.exit_code == expect, result.output
    return result


def run_cli_json(*args: str) -> Any:
    """Invoke with --json and parse stdout."""
    return json.loads(run_cli(*args, "--json").stdout)


def run_follow(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """Run the real `follow` entry point in a subprocess (exit codes and stderr as a user sees them)."""
    return subprocess.run([sys.executable, "-m", "cli.main", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=REPO)


@pytest.fixture(scope="session")
def short_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 3 s synthetic lissajous recording (+ its .ref.csv)."""
    out = tmp_path_factory.mktemp("rec") / "liss.mcap"
    run_cli("record", "--scenario", "lissajous", "--duration", "3", "-o", str(out))
    return out
