"""Determinism: two replays of the same recording with the same profile give bit-identical robot motion."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from follow.formats.mcap_reader import iter_messages
from follow.formats.runlog import COMMAND_TOPIC, TCP_TOPIC
from follow.profile import load_profile
from follow.sessions.engine import replay


def _stream(run: Path, topic: str) -> list[tuple[float, tuple[float, ...]]]:
    out: list[tuple[float, tuple[float, ...]]] = []
    for _, _, t_s, msg in iter_messages(run, {topic}):
        if topic == TCP_TOPIC:
            p, o = msg.pose.position, msg.pose.orientation
            out.append((t_s, (p.x, p.y, p.z, o.x, o.y, o.z, o.w)))
        else:
            out.append((t_s, tuple(float(v) for v in msg.position)))
    return out


def test_two_replays_give_identical_tcp_and_command_streams(short_recording: Path, tmp_path: Path) -> None:
    prof = load_profile("robust")
    runs = [tmp_path / "a.mcap", tmp_path / "b.mcap"]
    for run in runs:
        replay(prof, short_recording, run)
    for topic in (TCP_TOPIC, COMMAND_TOPIC):
        a, b = _stream(runs[0], topic), _stream(runs[1], topic)
        assert len(a) > 500
        assert a == b, f"{topic}: the two runs differ"
    moved = np.ptp(np.array([p for _, p in _stream(runs[0], TCP_TOPIC)])[:, :3], axis=0)
    assert np.max(moved) > 0.01  # the arm really followed something
