"""The library functions behind `follow evaluate` and `follow record`: the CLI only parses and renders them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from follow.formats.mcap_reader import index_mcap, profile_yaml_of
from follow.formats.topics import REFERENCE_POSE_TOPIC
from follow.profile import load_profile
from follow.sessions import reference_robot
from follow.sessions.evaluate import evaluate_run
from follow.sessions.record import record_session, reference_path_for
from tests.conftest import run_cli, run_cli_json


@pytest.fixture(scope="module")
def run_mcap(short_recording: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run") / "run.mcap"
    run_cli("replay", str(short_recording), "-o", str(out))
    return out


def test_evaluate_run_is_what_the_command_prints(short_recording: Path, run_mcap: Path, tmp_path: Path) -> None:
    ref = reference_path_for(short_recording)
    result = evaluate_run(ref, run_mcap, plot=tmp_path / "p.png")
    assert result.plot == tmp_path / "p.png" and result.plot.is_file()
    assert result.arm_delay_ms is not None and result.peak_tcp_speed_m_s is not None and result.joints is not None
    printed = run_cli_json("evaluate", str(ref), str(run_mcap), "-o", str(tmp_path / "q.png"))
    assert printed == result.to_dict() | {"plot": str(tmp_path / "q.png")}
    nearest = evaluate_run(ref, run_mcap, association="nearest", max_diff_s=0.02)
    assert nearest.evaluation.association == "nearest"
    assert run_cli_json("evaluate", str(ref), str(run_mcap), "--associate", "nearest", "--max-diff", "0.02") == \
        nearest.to_dict()


class FakeReference:
    """Stands in for the RTDE reference robot: one identity pose per frame."""

    def __init__(self, host: str, config: Any) -> None:
        self.host, self.written, self.closed = host, 0, False

    def on_frame(self, recorder: Any, frame: Any) -> None:
        recorder.write_pose(REFERENCE_POSE_TOPIC, frame.stamp_s, np.eye(4), "base")
        self.written += 1

    def finish(self, recorder: Any) -> None:
        pass

    def __enter__(self) -> FakeReference:
        return self

    def __exit__(self, *exc: object) -> None:
        self.closed = True


def test_record_session_logs_the_reference_robot_in_real_time(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(reference_robot, "open_reference_robot", FakeReference)
    profile = load_profile("robust", ["camera.scenario=still", "camera.duration_s=0.3", "camera.realtime=false"])
    out = tmp_path / "rec.mcap"
    summary = record_session(profile, out, reference_robot="rtde://10.0.0.2")
    assert summary.reference_robot == "rtde://10.0.0.2" and summary.reference_poses == summary.frames > 0
    assert summary.to_dict()["reference_poses"] == summary.frames
    assert index_mcap(out).counts[REFERENCE_POSE_TOPIC] == summary.frames
    stored = yaml.safe_load(profile_yaml_of(out) or "")
    assert stored["camera"]["realtime"] is True  # the robot moves in real time: so does the camera
    plain = record_session(profile, tmp_path / "plain.mcap")
    assert plain.reference_poses is None and "reference_poses" not in plain.to_dict()
