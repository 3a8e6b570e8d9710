"""record → replay → evaluate through the CLI, on synthetic data and the simulated UR5."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from follow.formats.mcap_reader import index_mcap, iter_messages
from tests.conftest import run_cli, run_cli_json, run_follow


def test_record_writes_mcap_and_reference(short_recording: Path) -> None:
    ref = short_recording.with_name("liss.ref.csv")
    assert ref.is_file()
    rows = list(csv.reader(ref.open()))
    assert rows[0] == ["t", "x", "y", "z"]
    data = np.array(rows[1:], dtype=float)
    assert data.shape == (90, 4)  # 3 s at 30 Hz
    # the reference starts at the start TCP of q = [30, -90, 90, -90, -90, 0] deg
    assert data[0, 1:] == pytest.approx([-0.367, -0.338, 0.432], abs=0.002)
    index = index_mcap(short_recording)
    assert index.topics["/kinect2/sd/image_depth_rect"] == "sensor_msgs/msg/Image"
    assert index.topics["/kinect2/sd/camera_info"] == "sensor_msgs/msg/CameraInfo"
    assert index.counts["/kinect2/sd/image_depth_rect"] == 90
    assert "follow.profile" in index.metadata and "perception" in index.metadata["follow.profile"]["yaml"]


def test_rosbags_anyreader_reads_the_recording(short_recording: Path) -> None:
    from rosbags.highlevel import AnyReader

    with AnyReader([short_recording]) as reader:
        conns = [c for c in reader.connections if c.topic == "/kinect2/sd/image_depth_rect"]
        assert conns and conns[0].msgtype == "sensor_msgs/msg/Image"
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
        info_conn = [c for c in reader.connections if c.topic == "/kinect2/sd/camera_info"]
        info = next(reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=info_conn))
    assert len(msgs) == 90
    img = msgs[0]
    assert (img.width, img.height, img.encoding) == (512, 424, "16UC1")
    depth = np.frombuffer(img.data.tobytes(), "<u2").reshape(424, 512)
    assert 500 < np.median(depth[depth > 0]) < 4500  # millimetres, a real scene
    assert info.k[0] == pytest.approx(365.456)


def test_replay_and_evaluate_robust(short_recording: Path, tmp_path: Path) -> None:
    run = tmp_path / "liss.run.mcap"
    summary = run_cli_json("replay", "--profile", "robust", str(short_recording), "-o", str(run))
    assert summary["frames"] == 90
    assert summary["targets"] >= 88
    assert summary["cycles"] >= 3.0 / 0.002
    assert {"perception", "total"} <= set(summary["stage_ms"])
    topics = index_mcap(run).topics
    for topic, schema in {"/follow/target": "geometry_msgs/msg/PointStamped",
                          "/follow/tcp_goal": "geometry_msgs/msg/PoseStamped",
                          "/follow/tcp_pose": "geometry_msgs/msg/PoseStamped",
                          "/follow/joint_states": "sensor_msgs/msg/JointState",
                          "/follow/timing": "diagnostic_msgs/msg/DiagnosticStatus"}.items():
        assert topics[topic] == schema
    assert "robust" in index_mcap(run).metadata["follow.profile"]["yaml"]
    ref = short_recording.with_name("liss.ref.csv")
    plot = tmp_path / "plot.png"
    ev = run_cli_json("evaluate", str(ref), str(run), "--plot", str(plot))
    assert plot.stat().st_size > 10_000
    for axis in "xyz":
        assert ev["axes"][axis]["accuracy_pct"] > 95.0, ev
        assert ev["axes"][axis]["rmse_mm"] < 20.0
    assert ev["lag_s"] is not None and 0.0 <= ev["lag_s"] < 0.3


def test_replay_is_deterministic(short_recording: Path, tmp_path: Path) -> None:
    outs = []
    for i in range(2):
        run = tmp_path / f"r{i}.mcap"
        run_cli("replay", "--profile", "robust", str(short_recording), "-o", str(run), "--json")
        outs.append([m.pose.position.x for _, _, _, m in iter_messages(run, {"/follow/tcp_pose"})])
    assert outs[0] == outs[1]


def test_record_refuses_to_overwrite(short_recording: Path) -> None:
    before = short_recording.stat().st_size
    proc = run_follow("record", "--scenario", "still", "--duration", "0.2", "-o", str(short_recording))
    assert proc.returncode == 1
    assert "already exists" in proc.stderr and "--force" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert short_recording.stat().st_size == before


def test_bad_profile_key_is_one_line_exit_1(short_recording: Path, tmp_path: Path) -> None:
    proc = run_follow("replay", str(short_recording), "-o", str(tmp_path / "x.mcap"), "--set", "perception.sor.kk=3")
    assert proc.returncode == 1
    assert "perception.sor.kk" in proc.stderr and "perception.sor.k" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.mcap").exists()


def test_usage_error_exits_2() -> None:
    assert run_follow("replay", "--no-such-option").returncode == 2


def test_evaluate_no_overlap_is_clear(tmp_path: Path, short_recording: Path) -> None:
    ref = tmp_path / "late.csv"
    ref.write_text("t,x,y,z\n100,0.3,0.3,0.3\n101,0.3,0.3,0.4\n")
    proc = run_follow("evaluate", str(ref), str(short_recording.with_name("liss.ref.csv")))
    assert proc.returncode == 1
    assert "do not overlap" in proc.stderr


def test_profiles_commands(tmp_path: Path) -> None:
    listing = run_cli_json("profiles", "list")
    assert {"raw", "vg", "vg_sor", "vg_ror_sor", "robust"} <= set(listing)
    shown = run_cli("profiles", "show", "vg_sor", "--set", "perception.sor.k=30").stdout
    assert "k: 30" in shown
    bad = tmp_path / "bad.yaml"
    bad.write_text("planner:\n  typ: servo\n")
    proc = run_follow("profiles", "check", str(bad))
    assert proc.returncode == 1 and "planner.typ" in proc.stderr and "planner.type" in proc.stderr
    good = tmp_path / "good.yaml"
    good.write_text("extends: robust\nperception:\n  sor: {k: 30}\n")
    assert "valid profile" in run_cli("profiles", "check", str(good)).stdout


def test_rate_one_plays_in_real_time(short_recording: Path, tmp_path: Path) -> None:
    fast = run_cli_json("replay", str(short_recording), "-o", str(tmp_path / "fast.mcap"))
    real = run_cli_json("replay", str(short_recording), "-o", str(tmp_path / "real.mcap"), "--rate", "1.0")
    span = (90 - 1) / 30.0  # first to last frame of the 3 s recording
    assert real["wall_s"] >= span
    assert fast["duration_s"] == pytest.approx(real["duration_s"])
    a = [m.pose.position.x for _, _, _, m in iter_messages(tmp_path / "fast.mcap", {"/follow/tcp_pose"})]
    b = [m.pose.position.x for _, _, _, m in iter_messages(tmp_path / "real.mcap", {"/follow/tcp_pose"})]
    assert a == b  # pacing changes nothing but the wall clock
