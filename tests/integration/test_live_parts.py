"""The live engine's parts: the paced simulator, the goal filter, the frame slot, the row → pose conversion and the
option parsers; and one in-process session with the loop as a thread."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cli.grammar import parse_camera, parse_robot
from follow.errors import ConfigError
from follow.formats.mcap_reader import index_mcap
from follow.frames import CameraInfo, DepthFrame
from follow.geometry import matrix_to_quat as _quat_xyzw
from follow.geometry import quat_to_matrix
from follow.live.capture import LatestFrame
from follow.live.control import COL, WIDTH
from follow.live.loop import FreshGoalPlanner, PacedSimRobot, robot_at_rate
from follow.live.session import row_pose, run_live
from follow.profile import RobotConfig, load_profile


def test_paced_sim_runs_in_wall_time_and_reports_its_period() -> None:
    robot = PacedSimRobot(RobotConfig(control_period_s=0.004, sim_plant="ideal", sim_latency_s=0.0))
    assert robot.state().extra["control_period_s"] == 0.004
    q0 = robot.state().q_rad
    t0 = time.perf_counter()
    for _ in range(50):
        robot.command(q0 + 0.01)
        robot.wait_cycle()
    wall = time.perf_counter() - t0
    assert 50 * 0.004 - 0.005 < wall < 50 * 0.004 + 0.3  # paced to the wall clock (a busy machine only adds)
    assert robot.state().t_s == pytest.approx(50 * 0.004)
    assert np.allclose(robot.state().q_rad, q0 + 0.01, atol=1e-6)  # the plant reached the setpoint
    robot.stop()
    robot.close()


def test_robot_at_rate_takes_the_opened_robots_period() -> None:
    cfg = RobotConfig()
    robot = PacedSimRobot(RobotConfig(control_period_s=0.008))
    assert robot_at_rate(cfg, robot.state()).control_period_s == 0.008
    assert robot_at_rate(cfg, PacedSimRobot(cfg).state()) is cfg


class _Recorder:
    def __init__(self) -> None:
        self.goals: list[float] = []

    def set_goal(self, T: np.ndarray | None, t_s: float) -> None:
        self.goals.append(t_s)

    def update(self, q: np.ndarray, t_s: float) -> np.ndarray:
        return q


def test_fresh_goal_planner_forwards_only_changed_goals() -> None:
    inner = _Recorder()
    planner = FreshGoalPlanner(inner)
    T = np.eye(4)
    planner.set_goal(T, 1.0)
    planner.set_goal(T.copy(), 2.0)  # the same goal, republished to keep the target fresh
    T2 = T.copy()
    T2[0, 3] = 0.01
    planner.set_goal(T2, 3.0)
    planner.set_goal(None, 4.0)
    assert inner.goals == [1.0, 3.0, 4.0]
    assert np.array_equal(planner.update(np.ones(6), 5.0), np.ones(6))


def test_latest_frame_keeps_the_newest_and_counts_the_overwritten() -> None:
    slot = LatestFrame()
    info = CameraInfo.kinect2_sd()
    frames = [DepthFrame(stamp_s=k / 30, depth=np.zeros((2, 2), np.uint16), depth_unit_m=0.001, info=info, index=k)
              for k in range(3)]
    for k, f in enumerate(frames):
        slot.put(f, 10.0 + k)
    got = slot.take(0.0)
    assert got is not None and got[0].index == 2 and got[1] == 12.0
    assert slot.overwritten == 2 and slot.captured == 3
    assert slot.take(0.01) is None
    waker = threading.Timer(0.02, slot.finish, args=(RuntimeError("camera unplugged"),))
    waker.start()
    t0 = time.monotonic()
    assert slot.take(5.0) is None and time.monotonic() - t0 < 1.0  # finish() wakes the waiting engine
    assert slot.ended and isinstance(slot.error, RuntimeError)


def test_row_pose_inverts_the_loops_quaternion() -> None:
    from follow.kinematics import model_by_name

    T = model_by_name("UR5").fk(np.array([0.3, -1.1, 1.4, -1.2, -1.5, 0.4]))
    row = np.zeros(WIDTH)
    row[COL["tcp_x_m"]:COL["tcp_x_m"] + 3] = T[:3, 3]
    row[COL["tcp_qx"]:COL["tcp_qx"] + 4] = _quat_xyzw(T[:3, :3])
    assert np.allclose(row_pose(row), T, atol=1e-12)
    assert np.allclose(quat_to_matrix(0.0, 0.0, 0.0, 1.0), np.eye(3))


def test_option_parsers(tmp_path: Path) -> None:
    assert parse_camera("synthetic") == ["camera.type=synthetic"]
    rec = tmp_path / "r.mcap"
    rec.write_bytes(b"x")
    assert parse_camera(f"mcap:{rec}") == ["camera.type=mcap", f"camera.path={rec}"]
    with pytest.raises(ConfigError, match="does not exist"):
        parse_camera(f"mcap:{tmp_path / 'missing.mcap'}")
    with pytest.raises(ConfigError, match="not a camera"):
        parse_camera("webcam")
    assert parse_robot("sim") == ["robot.type=sim"]
    assert parse_robot("rtde://192.168.1.10") == ["robot.type=rtde", "robot.host=192.168.1.10"]
    with pytest.raises(ConfigError, match="not a robot"):
        parse_robot("192.168.1.10")


def test_thread_loop_session_in_process(tmp_path: Path) -> None:
    run = tmp_path / "thread.mcap"
    seen: list[int] = []
    summary = run_live(load_profile("robust"), run, duration_s=0.8, loop_mode="thread", status_interval_s=0.1,
                       status=lambda st: seen.append(st.cycles))
    assert summary.stopped_by == "duration 0.8 s reached" and summary.frames >= 15 and summary.targets >= 15
    # 400 periods of 2 ms; a loop thread shares the GIL with perception in this process (the reason the process mode
    # is the default), so a busy 2-core machine loses some: at least half of them, or it was not paced at all
    assert summary.cycles >= 200 and seen and seen == sorted(seen)  # the panel's snapshots advance
    counts = index_mcap(run).counts
    assert counts["/follow/target"] == summary.targets and counts["/follow/tcp_pose"] >= 200
