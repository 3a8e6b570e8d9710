"""`follow follow`, `follow replay --robot rtde://…` and `follow record --reference-robot rtde://…` end to end.

Every test runs the real `follow` entry point in a subprocess (exit codes and stderr as a user sees them); the
robot is the real-time simulator or the real ur_rtde client against the fake controller (its own subprocess on its
own loopback address). Assertions are on the run MCAP, the JSON summary and what the fake controller received.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from follow.cameras.scenarios import get_scenario
from follow.evaluate import Trajectory, evaluate
from follow.formats.mcap_reader import index_mcap, iter_messages, read_metadata
from follow.formats.topics import REFERENCE_POSE_TOPIC
from follow.formats.trajectories import RUN_TCP_TOPIC, arm_peak_tcp_speed_m_s, load_trajectory
from follow.mapping import reference_positions
from follow.profile import load_profile
from tests.conftest import REPO, run_cli, run_follow
from tests.fake_ur.harness import FakeUR, free_loopback, wait_for
from tests.fake_ur.plant import fk_ur5

# a loaded 2-core CI machine can delay the fake's 500 Hz stream: the other RTDE tests allow 0.3 s as well
# a loaded CI machine can delay the fake's stream, or this process between arming the watchdog and its first servoJ
# (at normal priority still): more slack than the 0.05 s / 20 Hz defaults; test_rtde tests those limits themselves
RTDE_SET = ["--set", "robot.rtde_data_timeout_s=0.3", "--set", "robot.rtde_watchdog_hz=5"]
# the stop follows the fault or the request at once, not after some timeout (bench/live.py measures how fast: within
# one control period; a test on a shared machine only checks it is immediate)
PROMPT_MS = 250.0


def _json(result: subprocess.CompletedProcess[str]) -> dict[str, Any]:
    assert result.returncode == 0, result.stderr[-3000:]
    data: dict[str, Any] = json.loads(result.stdout)
    return data


def _messages(path: Path, topic: str) -> list[tuple[float, Any]]:
    return [(t, msg) for _, _, t, msg in iter_messages(path, {topic})]


def _one_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


# ---------------------------------------------------------------- the simulator in real time
def test_follow_sim_synthetic_follows_the_fingertip_in_real_time(tmp_path: Path) -> None:
    run = tmp_path / "live.mcap"
    summary = _json(run_follow("follow", "--robot", "sim", "--camera", "synthetic", "--scenario", "lissajous",
                               "--duration", "2", "--record", str(run), "--json"))
    assert summary["stopped_by"] == "duration 2 s reached" and summary["error"] == ""
    assert summary["control_hz"] == 500.0
    # paced in wall time: ≈ 2 s of 2 ms periods (plus the start-up), each one run or counted as lost — a starved VM
    # loses some (`bench live` counts them beside cyclictest's floor); at least half are run
    assert 950 <= summary["cycles"] + summary["missed_cycles"] <= 1400 and summary["cycles"] >= 500
    # ≈ 60 at 30 Hz on an idle machine; a starved one skips the frames it is late for (never more than 30 Hz)
    assert 15 <= summary["frames"] <= 62 and summary["targets"] == summary["frames"]
    assert summary["stop_latency_ms"] < PROMPT_MS
    index = index_mcap(run)
    assert not index.truncated
    assert index.counts["/follow/target"] == summary["targets"]
    # every cycle from the first frame on is in the run (the ones before it are summed up by the start state)
    assert summary["cycles"] - 100 <= index.counts[RUN_TCP_TOPIC] <= summary["cycles"] + 1
    assert "follow.summary" in index.metadata and "follow.profile" in index.metadata
    tcp = load_trajectory(run, RUN_TCP_TOPIC)
    assert 1.8 < tcp.t_s[-1] - tcp.t_s[0] < 2.6  # stamped in the camera's clock: the scenario's seconds
    assert tcp.t_s[0] == pytest.approx(1 / 30, abs=0.02)
    # the robot followed the scripted fingertip: score it against the scenario's truth mapped to the robot
    t = np.arange(0.0, tcp.t_s[-1], 1 / 30)
    ref = reference_positions(get_scenario("lissajous").tip_m(t), load_profile("robust").mapping, tcp.p_m[0])
    ev = evaluate(Trajectory(t, ref), tcp)
    # it moved with the fingertip: the lissajous fades in from 1 s, so by 2 s the reference spans a ≈ 2.4 cm box
    ref_box_m = float(np.linalg.norm(np.ptp(ref, axis=0)))
    assert ref_box_m > 0.02 and np.linalg.norm(np.ptp(tcp.p_m, axis=0)) > 0.8 * ref_box_m
    assert ev.rmse_3d_mm < 8.0, ev.to_dict()


def test_target_loss_ends_with_a_controlled_stop(tmp_path: Path) -> None:
    run = tmp_path / "lost.mcap"
    summary = _json(run_follow("follow", "--duration", "20", "--record", str(run), "--json",
                               "--set", "perception.crop.max_depth_m=0.6",  # the hand is farther: never a target
                               "--set", "run.target_loss_stop_s=0.5"))
    assert summary["stopped_by"] == "target lost for 0.5 s"
    assert summary["targets"] == 0 and summary["frames"] >= 5
    assert summary["safety_events"].get("stale_target_halt") == 1  # held still, never moved
    assert index_mcap(run).counts.get("/follow/target", 0) == 0


def test_ctrl_c_stops_the_robot_and_exits_130(tmp_path: Path) -> None:
    run = tmp_path / "int.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "follow", "--duration", "30", "--record", str(run)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_for(run.exists, 20.0)
        # the run file opens before the loop starts (its process, the robot, the compiled kernels: seconds on a busy
        # machine); camera frames are written only once it runs (≈ 0.2 MB each, flushed every half second): wait for
        # a few megabytes of them rather than for a fixed time, then let it run a moment more
        assert wait_for(lambda: run.stat().st_size > 2_000_000, 60.0), run.stat().st_size
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert _one_line(err).startswith("interrupted: the robot was stopped and disconnected")
    meta = read_metadata(run)["follow.summary"]
    assert meta["interrupted"] == "True" and meta["stopped_by"] == "interrupted (Ctrl-C)"
    assert float(meta["stop_latency_ms"]) < PROMPT_MS
    assert index_mcap(run).counts[RUN_TCP_TOPIC] > 20 and int(meta["cycles"]) > 20


# ---------------------------------------------------------------- the real ur_rtde client against the fake controller
def test_follow_rtde_sends_servoj_and_stops(tmp_path: Path) -> None:
    run = tmp_path / "rtde.mcap"
    with FakeUR(free_loopback()) as fake:
        summary = _json(run_follow("follow", "--robot", f"rtde://{fake.host}", "--duration", "1.5",
                                   "--record", str(run), "--json", *RTDE_SET))
        commands = [c for c in fake.commands() if c != "none"]
        state = fake.state()
    assert summary["robot"] == f"rtde://{fake.host}" and summary["control_hz"] == 500.0
    assert summary["stopped_by"] == "duration 1.5 s reached" and summary["stop_latency_ms"] < PROMPT_MS
    assert commands[0] == "set_watchdog" and commands[-3:] == ["servoStop", "stopJ", "stop_script"]
    assert state["servoj_count"] >= 600
    # what the run logs as sent is what the controller received, and the TCP is the controller's
    (_, last_cmd), = _messages(run, "/follow/joint_command")[-1:]
    assert np.allclose(np.asarray(last_cmd.position), state["last_servoj_q"], atol=1e-9)
    # every logged cycle's TCP is the controller's pose of that cycle's joints: one sample, never two torn apart
    joints = _messages(run, "/follow/joint_states")
    poses = _messages(run, RUN_TCP_TOPIC)
    assert len(joints) == len(poses) >= 600 and [t for t, _ in joints] == [t for t, _ in poses]
    tcp_m = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in poses])
    fk_m = np.array([fk_ur5(np.asarray(m.position))[:3, 3] for _, m in joints])
    assert np.abs(tcp_m - fk_m).max() < 1e-6
    assert index_mcap(run).counts["/follow/target"] == summary["targets"] >= 20  # ≈ 45 on an idle machine


def test_follow_cb3_runs_at_125_hz(tmp_path: Path) -> None:
    with FakeUR(free_loopback(), "--version", "3.15.7.106331") as fake:
        summary = _json(run_follow("follow", "--robot", f"rtde://{fake.host}", "--duration", "1", "--json",
                                   *RTDE_SET))
        servoj = next(e for e in fake.events() if e.get("name") == "servoJ")
    assert summary["control_hz"] == 125.0 and 110 <= summary["cycles"] <= 200
    assert servoj["args"][8] == 0.008  # servoJ time = the CB3 period
    assert summary["period_ms"]["median"] == pytest.approx(8.0, abs=0.3)


FAULTS = [
    ("protective_stop", "protective stop on the robot at"),
    ("stop_program", "the control program on the robot at .* is stopped"),
    ("drop", "lost the RTDE connection to the robot at"),
    ("stall", "no RTDE data from the robot at"),
]

NATIVE_CRASHES = ("SIGSEGV", "SIGABRT")  # how ur_rtde's crash after a dropped link ends the loop process


@pytest.mark.parametrize(("kind", "message"), FAULTS, ids=[f[0] for f in FAULTS])
def test_fault_stops_cleanly_with_one_line(tmp_path: Path, kind: str, message: str) -> None:
    import re

    run = tmp_path / f"{kind}.mcap"
    with FakeUR(free_loopback(), "--faults", f"{kind}@0.6") as fake:
        result = run_follow("follow", "--robot", f"rtde://{fake.host}", "--duration", "8", "--record", str(run),
                            *RTDE_SET)
        commands = fake.commands()
        state = fake.state()
        deadline = time.monotonic() + 2.0  # after a drop, a re-sent last setpoint may still be settling
        while (kind == "drop" and state["mode"] not in ("halt", "stop")
               and max(abs(v) for v in state["qd_rad_s"]) >= 1e-3 and time.monotonic() < deadline):
            time.sleep(0.05)
            state = fake.state()
        fake_events = fake.events()
        events = [e["event"] for e in fake_events]
    assert result.returncode == 1, result.stderr
    line = _one_line(result.stderr)
    assert "fault" in events
    if kind == "drop" and any(f"the control loop process died ({sig})" in line for sig in NATIVE_CRASHES):
        # ur_rtde 1.6.5 can crash when a call races its own reconnect (see test_rtde's dropped-link test): a
        # segmentation fault, or an abort (seen once in 10 runs beside a busy core): the session still ends in one
        # line and exit 1, the arm at rest, the run readable up to the crash
        warnings.warn(f"ur_rtde crashed in the loop process after the link dropped: {line}", stacklevel=1)
        assert line.startswith("error: ") and " — " in line
        assert state["mode"] in ("halt", "stop") or max(abs(v) for v in state["qd_rad_s"]) < 1e-3, state
        assert not index_mcap(run).truncated and index_mcap(run).counts[RUN_TCP_TOPIC] > 200
        return
    assert line.startswith("error: ") and re.search(message, line), line
    assert fake.host in line and " — " in line  # what happened — what to do
    if kind == "stall":
        assert "servoStop" in commands  # the program still ran: the stop reached it
    elif kind == "drop":  # nothing is sent over a lost link; the controller holds the arm at rest (its watchdog
        # stopped the program, or the script ur_rtde re-uploaded while reconnecting holds the last target)
        assert state["mode"] in ("halt", "stop") or max(abs(v) for v in state["qd_rad_s"]) < 1e-3, state
    else:
        assert state["mode"] in ("halt", "stop")  # the controller itself brought the arm to rest
    # the run up to the fault is intact and readable
    index = index_mcap(run)
    meta = index.metadata["follow.summary"]
    # the cycles before the fault are in the run (how many ran depends on how fast this machine started the session)
    assert not index.truncated and index.counts["/follow/target"] >= 3
    assert 20 < index.counts[RUN_TCP_TOPIC] <= int(meta["cycles"]), meta
    assert re.search(message, meta["error"]) and meta["stopped_by"].startswith("robot: ")
    assert float(meta["stop_latency_ms"]) < PROMPT_MS  # the stop followed the fault at once
    assert len(_messages(run, "/follow/joint_command")) == index.counts["/follow/joint_command"]


def test_replay_on_a_robot_over_rtde(tmp_path: Path) -> None:
    rec = tmp_path / "short.mcap"
    run_cli("record", "--scenario", "lissajous", "--duration", "1", "-o", str(rec))
    run = tmp_path / "short.run.mcap"
    with FakeUR(free_loopback()) as fake:
        summary = _json(run_follow("replay", str(rec), "-o", str(run), "--robot", f"rtde://{fake.host}", "--json",
                                   *RTDE_SET))
        commands = [c for c in fake.commands() if c != "none"]
    assert summary["stopped_by"] == "end of stream" and summary["error"] == ""
    assert summary["frames"] + summary["dropped_frames"] == 29  # every frame after the warm-up one, paced
    assert summary["targets"] >= 10  # ≈ 29 on an idle machine; a starved one drops frames (counted above)
    assert commands[-3:] == ["servoStop", "stopJ", "stop_script"]
    tcp = load_trajectory(run, RUN_TCP_TOPIC)
    assert tcp.t_s[0] == pytest.approx(1 / 30, abs=0.02) and tcp.t_s[-1] > 0.9  # the recording's clock
    ev = evaluate(load_trajectory(rec.with_name("short.ref.csv")), tcp)  # the arm followed the lissajous
    # the fake answers like servoJ (≈ 40 ms behind over loopback) and one second is too short to identify that
    # delay, so the nominal 35 ms is predicted over; the lissajous' first second is still (it fades in from 1 s),
    # so following it is holding still: within a few mm of its start, no drift, no noise amplified into motion
    assert np.linalg.norm(np.ptp(tcp.p_m, axis=0)) < 0.005 and ev.rmse_3d_mm < 5.0, ev.to_dict()
    # the lagging controller's arm stayed under the TCP speed cap (its own joint speeds, in the controller's clock)
    peak = arm_peak_tcp_speed_m_s(run)
    assert peak is not None and 0.0 < peak <= 1.02 * 0.25, peak


def _reference_poses_on_disk(rec: Path) -> int:
    """Reference poses in the complete chunks of a recording being written (0 before its first chunk)."""
    from follow.errors import FollowError

    try:
        return index_mcap(rec).counts.get(REFERENCE_POSE_TOPIC, 0) if rec.exists() else 0
    except FollowError:  # not even its header yet
        return 0


def test_record_with_a_reference_robot_and_evaluate_against_it(tmp_path: Path) -> None:
    from follow.profile import RobotConfig
    from follow.robots.rtde import open_rtde

    rec = tmp_path / "ref.mcap"
    with FakeUR(free_loopback()) as fake:
        proc = subprocess.Popen([sys.executable, "-m", "cli.main", "record", "--duration", "2.5", "-o", str(rec),
                                 "--reference-robot", f"rtde://{fake.host}", "--json"],
                                cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        # the pendant program: a second client moves the arm while the camera records
        robot = open_rtde(RobotConfig(type="rtde", host=fake.host, rtde_data_timeout_s=0.3))
        try:
            q0 = robot.state().q_rad
            # move once the recording holds a reference pose (its first chunk is on disk): the start pose is in it
            # however long the recorder took to reach the robot
            assert wait_for(lambda: _reference_poses_on_disk(rec) > 0, 20.0, poll_s=0.05)  # each look reads the file
            robot.move_to(q0 + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0]), speed_rad_s=1.0, accel_rad_s2=4.0)
            q1 = robot.state().q_rad
        finally:
            robot.close()
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert json.loads(out)["reference_poses"] > 150
    index = index_mcap(rec)
    assert index.topics[REFERENCE_POSE_TOPIC] == "geometry_msgs/msg/PoseStamped"
    ref = load_trajectory(rec)  # a recording given as the reference: its reference topic
    assert ref.t_s.size == index.counts[REFERENCE_POSE_TOPIC]
    assert 2.0 < ref.t_s[-1] - ref.t_s[0] < 2.7 and 0.0 <= ref.t_s[0] < 0.1  # the recording clock (not Unix time)
    assert np.allclose(ref.p_m[0], fk_ur5(q0)[:3, 3], atol=1e-6)
    assert np.linalg.norm(ref.p_m[-1] - fk_ur5(q1)[:3, 3]) < 1e-3  # the move is in the reference
    assert np.linalg.norm(ref.p_m[-1] - ref.p_m[0]) > 0.1
    # `follow evaluate REC RUN` takes the reference from the recording
    run = tmp_path / "ref.run.mcap"
    run_cli("replay", str(rec), "-o", str(run))
    result = json.loads(run_cli("evaluate", str(rec), str(run), "--json").stdout)
    expected = evaluate(load_trajectory(rec, REFERENCE_POSE_TOPIC), load_trajectory(run, RUN_TCP_TOPIC))
    assert result["samples"] == expected.samples >= ref.t_s.size - 2  # all but the ones past the run's end
    assert result["rmse_3d_mm"] == pytest.approx(expected.rmse_3d_mm)


def test_move_to_start_moves_the_arm_before_servoing(tmp_path: Path) -> None:
    q_start_deg = (20.0, -95.0, 95.0, -90.0, -90.0, 5.0)
    with FakeUR(free_loopback()) as fake:
        result = run_follow("follow", "--robot", f"rtde://{fake.host}", "--duration", "0.5", "--move-to-start",
                            "--json", *RTDE_SET, "--set", f"robot.q_start_deg=[{','.join(map(str, q_start_deg))}]")
        assert result.returncode == 0, (result.stderr[-2000:], fake.events()[-30:])  # what the controller saw
        summary = _json(result)
        events = [e for e in fake.events() if e["event"] == "command" and e["name"] != "none"]
    names = [e["name"] for e in events]
    assert summary["stopped_by"] == "duration 0.5 s reached"
    assert names.index("moveJ") < names.index("servoJ")  # the move ends before the loop's first setpoint
    move = events[names.index("moveJ")]["args"]
    assert np.allclose(move[0:6], np.deg2rad(q_start_deg), atol=1e-6)
    assert move[6] == pytest.approx(0.3) and move[7] == pytest.approx(0.5)  # slow: rad/s, rad/s²
    first_servo = events[names.index("servoJ")]["args"][0:6]
    assert np.allclose(first_servo, np.deg2rad(q_start_deg), atol=1e-3)  # the session starts at the start joints


def test_replay_on_a_robot_can_move_to_the_start_first(tmp_path: Path) -> None:
    rec = tmp_path / "short.mcap"
    run_cli("record", "--scenario", "lissajous", "--duration", "0.5", "-o", str(rec))
    with FakeUR(free_loopback()) as fake:
        _json(run_follow("replay", str(rec), "-o", str(tmp_path / "run.mcap"), "--robot", f"rtde://{fake.host}",
                         "--move-to-start", "--json", *RTDE_SET, "--set", "robot.q_start_deg=[25,-90,90,-90,-90,0]"))
        names = [c for c in fake.commands() if c != "none"]
    assert "moveJ" in names and names.index("moveJ") < names.index("servoJ")
    refused = run_follow("replay", str(rec), "-o", str(tmp_path / "sim.mcap"), "--move-to-start")
    assert refused.returncode == 1 and "--move-to-start needs --robot rtde://HOST" in _one_line(refused.stderr)


def test_move_to_start_outside_the_envelope_moves_nothing(tmp_path: Path) -> None:
    with FakeUR(free_loopback()) as fake:
        result = run_follow("follow", "--robot", f"rtde://{fake.host}", "--duration", "0.5", "--move-to-start",
                            *RTDE_SET, "--set", "robot.q_start_deg=[30,-90,0,-90,-90,0]")
        names = [c for c in fake.commands() if c != "none"]
    assert result.returncode == 1
    line = _one_line(result.stderr)
    assert "outside the workspace box" in line and "safety.workspace" in line
    assert "moveJ" not in names and "servoJ" not in names


@pytest.mark.parametrize("depth_format", ["raw", "rvl"])
def test_a_live_run_keeps_its_camera_frames_and_replays_offline(tmp_path: Path, depth_format: str) -> None:
    run = tmp_path / "live.mcap"
    summary = _json(run_follow("follow", "--robot", "sim", "--scenario", "lissajous", "--duration", "1.5",
                               "--record", str(run), "--json", "--set", f"camera.depth_format={depth_format}"))
    index = index_mcap(run)
    depth_topic = "/kinect2/sd/image_depth_rect" + ("/compressedDepth" if depth_format == "rvl" else "")
    kept = index.counts[depth_topic]
    # every frame captured: the first (the warm-up frame), those the engine took, those overwritten in its one-frame
    # slot while it was busy (counted in dropped_frames), and one or two captured as the session stopped
    assert summary["frames"] + 1 <= kept <= summary["frames"] + summary["dropped_frames"] + 3
    assert index.counts["/kinect2/sd/camera_info"] == kept
    assert read_metadata(run)["follow"]["depth_format"] == depth_format
    # the live session reruns offline: the same frames give the same targets through the same profile
    rerun = tmp_path / "rerun.mcap"
    replayed = json.loads(run_cli("replay", str(run), "-o", str(rerun), "--profile", "robust", "--json").stdout)
    assert replayed["frames"] == kept
    live_targets = {round(t, 6): m.point for _, _, t, m in iter_messages(run, {"/follow/target"})}
    offline = {round(t, 6): m.point for _, _, t, m in iter_messages(rerun, {"/follow/target"})}
    common = sorted(set(live_targets) & set(offline))
    assert len(common) >= summary["targets"] - 1
    for t in common:
        a, b = live_targets[t], offline[t]
        assert np.allclose([a.x, a.y, a.z], [b.x, b.y, b.z], atol=1e-9)


def test_no_record_depth_keeps_the_run_topics_only(tmp_path: Path) -> None:
    run = tmp_path / "live.mcap"
    _json(run_follow("follow", "--robot", "sim", "--duration", "1", "--record", str(run), "--json",
                     "--no-record-depth"))
    topics = set(index_mcap(run).counts)
    assert "/follow/target" in topics and not any(t.startswith("/kinect2") for t in topics)
