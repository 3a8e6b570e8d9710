"""A live run logs its control cycles in batches (RunLog.cycles): the same messages, byte for byte, as one
RunLog.cycle call per cycle, and the MCAP it writes reads back with the mcap library's own reader."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from follow.formats import rosmsg
from follow.formats.runlog import COMMAND_TOPIC, JOINTS_TOPIC, TCP_TOPIC, RunLog
from follow.geometry import matrix_to_quat, quat_to_matrix
from follow.kinematics import UR5
from follow.profile import load_profile


def _messages(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
    with path.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            out[channel.topic].append((message.log_time, bytes(message.data)))
    return out


def _cycles(n: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    stamps = 1000.0 + np.cumsum(rng.uniform(0.0015, 0.0025, n))
    q = rng.uniform(-3.0, 3.0, (n, 6))
    qd = rng.normal(0.0, 1.0, (n, 6))
    qc = q + rng.normal(0.0, 0.01, (n, 6))
    T = np.array([UR5.fk(qi) for qi in q])
    return stamps, T, q, qd, qc


def test_batched_cycles_write_the_same_messages_as_one_call_per_cycle(tmp_path: Path) -> None:
    profile = load_profile("robust")
    stamps, T, q, qd, qc = _cycles(700, 3)  # several chunks' worth at the scene's 50 Hz /tf
    one = RunLog(tmp_path / "one.mcap", profile, force=False, camera_frame="camera")
    for i in range(stamps.size):
        one.cycle(float(stamps[i]), T[i], q[i], qd[i], qc[i])
    one.close()
    batched = RunLog(tmp_path / "batched.mcap", profile, force=False, camera_frame="camera")
    quat = np.array([matrix_to_quat(Ti[:3, :3]) for Ti in T])
    for part in np.array_split(np.arange(stamps.size), [1, 2, 50, 333, 334]):  # batches of 1, 48, 283 …
        batched.cycles(stamps[part], T[part, :3, 3], quat[part], q[part], qd[part], qc[part])
    batched.close()
    a, b = _messages(tmp_path / "one.mcap"), _messages(tmp_path / "batched.mcap")
    assert set(a) == set(b) and {TCP_TOPIC, JOINTS_TOPIC, COMMAND_TOPIC, "/tf"} <= set(a)
    for topic in a:
        assert a[topic] == b[topic], topic
    assert len(b[TCP_TOPIC]) == len(b[JOINTS_TOPIC]) == len(b[COMMAND_TOPIC]) == stamps.size


def test_rows_equal_the_scalar_serialisers_for_any_stamp() -> None:
    rng = np.random.default_rng(8)
    stamps = np.concatenate(([0.0, 1e-9, 0.5e-9, 1.5e-9, 2.5e-9, 1.0, 1.999999999, 1_700_000_000.123456789],
                             rng.uniform(0, 2e9, 50)))
    q = rng.normal(size=(stamps.size, 6))
    qd = rng.normal(size=(stamps.size, 6))
    xyz = rng.normal(size=(stamps.size, 3))
    quat = rng.normal(size=(stamps.size, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    quat[quat[:, 3] < 0] *= -1
    poses = rosmsg.pose_cdr_rows(stamps, xyz, quat, "base_link")
    with_velocity = rosmsg.joint_state_cdr_rows(stamps, q, qd)
    without = rosmsg.joint_state_cdr_rows(stamps, q)
    for i, stamp in enumerate(stamps.tolist()):
        T = np.eye(4)
        T[:3, 3] = xyz[i]
        T[:3, :3] = quat_to_matrix(*quat[i])
        expect_q = matrix_to_quat(T[:3, :3])
        row = rosmsg.pose_cdr_rows(np.array([stamp]), xyz[i:i + 1], np.asarray(expect_q)[None, :], "base_link")[0]
        assert row.tobytes() == rosmsg.pose_cdr(stamp, T, "base_link")
        assert poses[i, :12].tobytes() == row[:12].tobytes()  # the stamp, rounded as the scalar form rounds it
        assert with_velocity[i].tobytes() == rosmsg.joint_state_cdr(stamp, q[i], qd[i])
        assert without[i].tobytes() == rosmsg.joint_state_cdr(stamp, q[i])
