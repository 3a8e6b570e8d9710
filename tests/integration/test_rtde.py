"""The rtde backend and the control loop, driving the real ur_rtde client against the fake controller.

Each test runs its own fake (a subprocess: ur_rtde holds the GIL in its constructors) on its own loopback address,
because UR's ports are fixed. Assertions are on what the fake controller received and did.
"""

from __future__ import annotations

import functools
import json
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator

import numpy as np
import pytest

from follow.errors import ConfigError, DeviceError, FollowError, SafetyError
from follow.live.control import ControlLoop, LoopSpec
from follow.profile import RobotConfig
from follow.robots import open_robot
from follow.robots.rtde import RtdeRobot, open_rtde, parse_host, pose_to_matrix
from tests.conftest import REPO
from tests.fake_ur.harness import FakeUR, free_loopback, offset_planner, pass_envelope, wait_for
from tests.fake_ur.plant import fk_ur5


def _host() -> str:
    return free_loopback()


def _config(host: str, **kw: object) -> RobotConfig:
    # a loaded CI machine can delay the fake's 500 Hz stream: allow 0.3 s unless a test wants the default
    kw.setdefault("rtde_data_timeout_s", 0.3)
    return RobotConfig(type="rtde", host=f"rtde://{host}", **kw)  # type: ignore[arg-type]


@pytest.fixture
def fake() -> Iterator[FakeUR]:
    with FakeUR(_host()) as f:
        yield f


def _servo(robot: RtdeRobot, target: np.ndarray, cycles: int) -> None:
    for _ in range(cycles):
        robot.command(target)
        robot.wait_cycle()


# ---------------------------------------------------------------- helpers
def test_parse_host_and_pose_conversion() -> None:
    assert parse_host("rtde://192.168.1.10") == "192.168.1.10"
    assert parse_host("ur5.lab") == "ur5.lab"
    with pytest.raises(ConfigError, match=r"robot.host is not set"):
        parse_host(None)
    with pytest.raises(ConfigError, match=r"not a host name"):
        parse_host("rtde://host:30004")
    q = np.array([0.2, -1.0, 1.2, -1.3, -1.6, 0.3])
    from tests.fake_ur.plant import tcp_pose

    assert np.allclose(pose_to_matrix(tcp_pose(q)), fk_ur5(q), atol=1e-9)


# ---------------------------------------------------------------- normal operation
def test_servoj_moves_the_plant_and_stop_is_sent(fake: FakeUR) -> None:
    robot = open_rtde(_config(fake.host, servoj_lookahead_s=0.05, servoj_gain=500.0))
    try:
        assert robot.control_period_s == pytest.approx(0.002)
        assert robot.version[0] == 5
        s0 = robot.state()
        assert s0.safety_mode == 1 and s0.runtime_state == 2
        assert np.allclose(s0.T_base_tool, fk_ur5(s0.q_rad), atol=1e-9)
        target = s0.q_rad + np.array([0.1, -0.05, 0.0, 0.0, 0.0, 0.0])
        waits0 = robot.cycles
        _servo(robot, target, 150)  # 0.3 s
        s1 = robot.state()
        moved = s1.q_rad - s0.q_rad
        assert 0.09 < moved[0] <= 0.1 + 1e-9 and -0.05 - 1e-9 <= moved[1] < -0.045
        assert np.allclose(s1.T_base_tool, fk_ur5(s1.q_rad), atol=1e-6)
        # one controller period per command (how many periods a busy machine overruns is counted by the pacer,
        # tests/unit/test_pacing.py, and measured by `python -m bench live`)
        assert robot.cycles - waits0 == 150
    finally:
        robot.stop()
        robot.close()
        robot.close()  # idempotent
    events = fake.events()
    cmds = [e for e in events if e["event"] == "command"]
    servoj = next(e for e in cmds if e["name"] == "servoJ")
    assert np.allclose(servoj["args"][:6], target, atol=1e-6)
    assert servoj["args"][8:11] == [0.002, 0.05, 500.0]  # time = period, lookahead, gain from the profile
    names = [e["name"] for e in cmds if e["name"] != "none"]
    assert names == ["set_watchdog", "servoJ", "servoStop", "stopJ", "stop_script"]
    assert next(e for e in events if e["event"] == "watchdog_armed")["min_frequency_hz"] == 20.0
    assert fake.state()["servoj_count"] >= 140


def test_cb3_controller_runs_at_125_hz() -> None:
    with FakeUR(_host(), "--version", "3.15.7.106331") as fake:
        robot = open_rtde(_config(fake.host))
        try:
            assert robot.control_period_s == pytest.approx(0.008)
            q = robot.state().q_rad
            robot.command(q)
            robot.wait_cycle()
            t0 = time.perf_counter()
            for _ in range(10):
                robot.command(q)
                robot.wait_cycle()
            assert time.perf_counter() - t0 == pytest.approx(0.08, abs=0.03)
        finally:
            robot.close()
        servoj = next(e for e in fake.events() if e.get("name") == "servoJ")
        assert servoj["args"][8] == 0.008


# ---------------------------------------------------------------- refusals at open
def test_unreachable_host_fails_fast() -> None:
    t0 = time.monotonic()
    with pytest.raises(DeviceError, match=r"unreachable") as info:
        open_rtde(_config(_host()))
    assert time.monotonic() - t0 < 1.0
    assert "check the IP" in info.value.fix


def test_remote_control_off() -> None:
    with FakeUR(_host(), "--remote-control", "off") as fake, \
            pytest.raises(DeviceError, match=r"remote control is off") as info:
        open_rtde(_config(fake.host))
    assert "enable remote control on the pendant" in info.value.fix


def test_registers_held_by_a_fieldbus_adapter() -> None:
    with FakeUR(_host(), "--registers-in-use") as fake, \
            pytest.raises(DeviceError, match=r"input registers .* are held by another program") as info:
        open_rtde(_config(fake.host))
    assert "EtherNet/IP" in info.value.fix


def test_registers_held_by_another_client(fake: FakeUR) -> None:
    first = open_rtde(_config(fake.host))
    try:
        with pytest.raises(DeviceError, match=r"held by another program"):
            open_rtde(_config(fake.host))
    finally:
        first.close()


def test_protective_stop_at_open_refuses_before_uploading() -> None:
    with FakeUR(_host(), "--protective-stop") as fake:
        with pytest.raises(SafetyError, match=r"is in protective stop"):
            open_rtde(_config(fake.host))
        assert not [e for e in fake.events() if e["event"] == "script_received"]


def test_out_of_range_servoj_parameters_are_config_errors() -> None:
    with pytest.raises(ConfigError, match=r"servoj_gain"):
        open_rtde(RobotConfig(type="rtde", host="127.0.0.1", servoj_gain=50.0))


# ---------------------------------------------------------------- faults while servoing
FAULTS = [
    ("protective_stop", SafetyError, "protective stop on the robot"),
    ("estop", SafetyError, "emergency stop on the robot"),
    ("stop_program", DeviceError, "control program on the robot at .* is stopped"),
    ("stall", DeviceError, "no RTDE data from the robot"),
]


@pytest.mark.parametrize(("kind", "error", "message"), FAULTS, ids=[f[0] for f in FAULTS])
def test_fault_while_servoing_is_detected_and_stops(fake: FakeUR, kind: str, error: type[FollowError],
                                                    message: str) -> None:
    robot = open_rtde(_config(fake.host, rtde_data_timeout_s=0.05))
    try:
        q0 = robot.state().q_rad
        _servo(robot, q0 + 0.05, 50)
        fake.fault(kind)
        t_fault = time.monotonic()
        with pytest.raises(error, match=message) as info:
            _servo(robot, q0 + 0.05, 2000)
        t_seen = time.monotonic()
        assert "\n" not in str(info.value) and info.value.fix
    finally:
        robot.stop()
        robot.close()
    assert robot.stop_sent_s is not None and robot.stop_sent_s - t_seen < 0.002  # stop sent within one period
    assert robot.state().safety_mode >= 1
    limit_s = 0.05 + 0.05 if kind == "stall" else 0.25
    assert t_seen - t_fault < limit_s
    st = fake.state()
    if kind in ("protective_stop", "estop", "stop_program"):
        assert st["mode"] in ("halt", "stop")  # the controller brought the arm to rest
    if kind == "stall":
        assert "servoStop" in fake.commands()  # the program still ran: the stop reached it


def _arm_comes_to_rest(fake: FakeUR) -> None:
    """The controller brings the arm to rest: its watchdog stops the program, or the script ur_rtde re-uploaded
    settles on the last setpoint it re-sent."""
    deadline = time.monotonic() + 2.0
    st = fake.state()
    while st["mode"] not in ("halt", "stop") and max(abs(v) for v in st["qd_rad_s"]) >= 1e-3:
        assert time.monotonic() < deadline, st
        time.sleep(0.05)
        st = fake.state()


def test_a_dropped_link_is_detected_nothing_more_is_sent_and_the_arm_stops(fake: FakeUR) -> None:
    """The link drops while servoing: the client reports it in one line and sends nothing over it (no stop), and
    the controller's watchdog brings the arm to rest. Run in a child process: ur_rtde 1.6.5 can crash (SIGSEGV, or SIGABRT)
    when a command races its own reconnect (2 of about 25 runs under load before the link check in
    ``command``); a crash is accepted only after the drop, and the arm must come to rest either way — in
    ``follow follow`` the client lives in the loop process, so the session survives (test_live's drop case)."""
    child = subprocess.Popen([sys.executable, "-m", "tests.integration.rtde_drop_child", fake.host],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert child.stdout is not None
        assert child.stdout.readline().strip() == "READY"
        fake.fault("drop")
        out, err = child.communicate(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
    if child.returncode in (-signal.SIGSEGV, -signal.SIGABRT):  # ur_rtde's crash, after the drop: say so
        name = signal.Signals(-child.returncode).name
        warnings.warn(f"ur_rtde crashed ({name}) after the link dropped: {err.strip()[-300:]}", stacklevel=1)
    else:
        assert child.returncode == 0, err
        result = json.loads(next(line for line in out.splitlines() if line.startswith("RESULT "))[len("RESULT "):])
        assert result["error"].startswith(f"lost the RTDE connection to the robot at {fake.host} — check the cable")
        assert not result["stop_sent"] and result["finite_state"]
    _arm_comes_to_rest(fake)


def test_delayed_packages_beyond_the_data_timeout(fake: FakeUR) -> None:
    robot = open_rtde(_config(fake.host, rtde_data_timeout_s=0.05))
    try:
        _servo(robot, robot.state().q_rad, 20)
        fake.fault("delay", 0.03)  # shorter than the timeout: tolerated
        _servo(robot, robot.state().q_rad, 50)
        fake.fault("delay", 0.5)
        with pytest.raises(DeviceError, match=r"no RTDE data .* for (5[0-9]|6[0-9]) ms"):
            _servo(robot, robot.state().q_rad, 500)
    finally:
        robot.stop()
        robot.close()


def test_watchdog_stops_the_program_when_the_host_stalls(fake: FakeUR) -> None:
    robot = open_rtde(_config(fake.host, rtde_watchdog_hz=10.0))
    try:
        _servo(robot, robot.state().q_rad, 10)
        time.sleep(0.25)  # the host stalls: no input package for 0.25 s > 1/10 Hz
        assert wait_for(lambda: any(e["event"] == "watchdog_expired" for e in fake.events()), 2.0)
        with pytest.raises(DeviceError, match=r"control program .* is stopped"):
            robot.wait_cycle()
    finally:
        robot.close()
    expired = next(e for e in fake.events() if e["event"] == "watchdog_expired")
    assert 0.1 <= expired["silent_s"] < 0.12


# ---------------------------------------------------------------- the control loop (its own process)
def _spec(host: str, **kw: object) -> LoopSpec:
    return LoopSpec(robot_factory=functools.partial(open_robot, _config(host)),
                    planner_factory=functools.partial(offset_planner, (0.1, 0.0, 0.0, 0.0, 0.0, -0.1), 0.2),
                    envelope_factory=functools.partial(pass_envelope, kw.pop("stale_s", None)), **kw)  # type: ignore[arg-type]


def test_control_loop_process_logs_every_cycle_and_stops(fake: FakeUR) -> None:
    loop = ControlLoop(_spec(fake.host))
    info = loop.start()
    assert info.control_period_s == pytest.approx(0.002)
    q0 = np.asarray(info.q_rad)
    for _ in range(8):
        loop.set_goal(np.eye(4), time.monotonic())
        time.sleep(0.05)
    result = loop.stop()
    log = loop.drain()
    assert result.reason == "stopped" and result.error is None
    assert len(log.rows) == result.cycles and result.cycles > 100 and log.dropped == 0
    assert np.allclose(log.q_command_rad[-1], q0 + np.array([0.1, 0, 0, 0, 0, -0.1]))
    assert log.q_actual_rad[-1][0] - q0[0] > 0.05  # the plant followed
    assert np.median(log.column("period_s")[5:]) == pytest.approx(0.002, abs=2e-4)
    assert np.all(log.column("safety_mode") == 1)
    assert [c for c in fake.commands() if c != "none"][-3:] == ["servoStop", "stopJ", "stop_script"]


def test_control_loop_reports_a_protective_stop_with_its_class(fake: FakeUR) -> None:
    loop = ControlLoop(_spec(fake.host))
    loop.start()
    time.sleep(0.1)
    fake.fault("protective_stop")
    assert wait_for(lambda: loop.poll() is not None, 3.0)
    result = loop.stop()
    assert result.reason == "error" and isinstance(result.error, SafetyError)
    assert "protective stop" in str(result.error)
    assert result.stop_sent_t_s is not None and result.fault_t_s is not None and result.stopped_t_s is not None
    # the stop is the loop's next act after the fault: no cycle ran in between (how many microseconds that takes on
    # a busy machine is measured by `python -m bench live`, "stop after ms")
    assert result.fault_t_s <= result.stop_sent_t_s <= result.stopped_t_s
    assert loop.drain().column("t_s")[-1] < result.fault_t_s
    with pytest.raises(SafetyError):
        result.raise_for_error()


def test_control_loop_ends_on_a_lasting_halt_in_a_thread(fake: FakeUR) -> None:
    loop = ControlLoop(_spec(fake.host, stale_s=0.05, halt_stop_s=0.1), mode="thread")
    loop.start()
    assert wait_for(lambda: loop.poll() is not None, 3.0)
    result = loop.stop()
    events = loop.events()
    assert result.reason == "halted" and result.error is None
    assert events and events[0].kinds == ["stale_target"]
    assert np.all(loop.drain().column("halted")[-10:] == 1.0)


def test_control_loop_open_error_is_raised_by_start() -> None:
    loop = ControlLoop(_spec(_host()))
    with pytest.raises(DeviceError, match=r"unreachable"):
        loop.start()
