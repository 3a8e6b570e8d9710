"""The ``rtde`` robot backend: a real UR controller driven with ur_rtde (RTDEControlInterface / RTDEReceiveInterface).

Opening checks, in order, so each failure is one clear message: the host answers on the RTDE port (short connect
timeout), the dashboard reports the controller version (500 Hz for e-Series, major ≥ 5; 125 Hz for CB3), the
receive interface streams, the arm is not in protective stop / e-stop and is powered, and the control interface
uploads and starts its script (which fails when remote control is off or the input registers are held by a fieldbus
adapter or another client).

Each cycle reads ``actual_q``, ``actual_qd``, ``actual_TCP_pose``, safety mode and bits, runtime state and robot status
bits; a protective stop, an emergency stop, a stopped program, a lost connection or a data stream that went quiet for
``robot.rtde_data_timeout_s`` raises (:class:`SafetyError` / :class:`DeviceError`) at the first cycle that sees it.
The controller's watchdog is armed with the first setpoint, so the program stops if this host stalls.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import re
import socket
import threading
import time
from typing import Any

import numpy as np

from follow.errors import ConfigError, DeviceError, SafetyError
from follow.frames import FloatArray
from follow.geometry import pose_to_matrix as pose_to_matrix  # also for follow.sessions.reference_robot
from follow.pacing import PacedCycles, PeriodicPacer
from follow.profile import RobotConfig
from follow.robots.base import SKIP_START_CYCLES, RobotState
from follow.robots.ur_modes import (
    ESTOP_MODES,
    ROBOT_MODE_NAMES,
    ROBOT_MODE_RUNNING,
    RUNTIME_PLAYING,
    RUNTIME_STATE_NAMES,
    SAFETY_MODE_NAMES,
    SAFETY_OK,
    SAFETY_PROTECTIVE_STOP,
)

log = logging.getLogger(__name__)

SNAPSHOT_TRIES = 4  # reads of the receive buffer before accepting one that a new sample may have torn
STOP_WAIT_S = 2.0  # longest wait for servoStop / stopJ / the arm at rest (1 s of it) before giving the stop up

RTDE_PORT, DASHBOARD_PORT = 30004, 29999

RECEIVE_VARIABLES = [
    "timestamp", "actual_q", "actual_qd", "actual_TCP_pose", "target_q", "robot_mode", "safety_mode",
    "safety_status_bits", "runtime_state", "robot_status_bits", "speed_scaling",
]

BIT_PROTECTIVE, BIT_ROBOT_ESTOP, BIT_SYSTEM_ESTOP, BIT_ESTOP = 1 << 2, 1 << 6, 1 << 5, 1 << 7
BIT_POWER_ON, BIT_PROGRAM_RUNNING = 1, 2
E_SERIES_HZ, CB3_HZ = 500.0, 125.0


def parse_host(host: str | None) -> str:
    """``rtde://HOST`` or ``HOST`` → HOST; a missing host is a ConfigError."""
    if not host:
        raise ConfigError("robot.host is not set for robot.type 'rtde'", "give --robot rtde://HOST or set robot.host")
    text = host.strip()
    if text.startswith("rtde://"):
        text = text[len("rtde://"):]
    text = text.strip("/")
    if not text or "/" in text or ":" in text:
        raise ConfigError(f"robot.host {host!r} is not a host name or IP address",
                          "write rtde://HOST, e.g. rtde://192.168.1.10 (the ports are fixed)")
    return text


def frequency_for_version(major: int) -> float:
    """The controller's servo rate: 500 Hz on e-Series (major version ≥ 5), 125 Hz on CB3."""
    return E_SERIES_HZ if major >= 5 else CB3_HZ


def _probe(host: str, port: int, timeout_s: float) -> None:
    """Fail fast and clearly when nothing answers at ``host:port`` (ur_rtde's own connect may hang for minutes)."""
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except TimeoutError as exc:
        raise DeviceError(f"robot host {host} is unreachable: no answer on port {port} within {timeout_s:g} s",
                          "check the IP address, the cable and that the controller is on (ping it)") from exc
    except OSError as exc:
        raise DeviceError(f"robot host {host} is unreachable: port {port} refused the connection ({exc.strerror})",
                          "check the IP address and that the controller (not a PC) is at it; "
                          "the RTDE interface must be enabled") from exc


def _link_lost_error(host: str) -> DeviceError:
    return DeviceError(f"lost the RTDE connection to the robot at {host}",
                       "check the cable and the controller; the controller's watchdog stops the program")


def _map_error(host: str, exc: BaseException, during: str) -> DeviceError | SafetyError:
    """One clear FollowError for a ur_rtde exception raised while ``during``."""
    text = " ".join(str(exc).split())
    low = text.lower()
    if "remote control" in low:
        return DeviceError(f"remote control is off on the robot at {host}",
                           "enable remote control on the pendant (Settings → System → Remote Control) "
                           "and switch the pendant to Remote mode")
    if "already in use" in low:
        return DeviceError(f"the RTDE input registers on {host} are held by another program",
                           "disable the EtherNet/IP, PROFINET and MODBUS adapters in the installation, "
                           "or close the other RTDE client")
    if "could not connect" in low or "connection refused" in low or "host not found" in low:
        return DeviceError(f"robot host {host} is unreachable ({text})", "check the IP address and the cable")
    if "control script" in low or "timeout" in low:
        return DeviceError(f"the RTDE control program did not start on {host} ({text})",
                           "check the pendant for a protective stop, a popup or a running program; "
                           "enable remote control")
    return DeviceError(f"ur_rtde failed while {during} on {host}: {text}",
                       "check the controller and the network, then retry")


class RtdeRobot(PacedCycles):
    """A UR arm behind ur_rtde; see the module docstring. Build it with :func:`open_rtde`.

    ``cycles`` and ``missed_cycles`` (:class:`follow.pacing.PacedCycles`): periods waited, and periods lost to
    overruns after the first ``SKIP_START_CYCLES`` (the servoJ pacing grid's count).
    """

    def __init__(self, config: RobotConfig, host: str, control: Any, receive: Any, frequency_hz: float,
                 version: tuple[int, ...]) -> None:
        self.config = config
        self.host = host
        self.version = version
        self._ctrl = control
        self._recv = receive
        self._period_s = 1.0 / frequency_hz
        self._lookahead_s = config.servoj_lookahead_s
        self._gain = config.servoj_gain
        self._watchdog_armed = False
        self._closed = False
        self._stopped = False
        self._link_lost = False
        self._pacer = PeriodicPacer(self._period_s, skip_first=SKIP_START_CYCLES)
        self._last_ts: float | None = None
        self._last_fresh_host_s = time.monotonic()
        self.stop_sent_s: float | None = None  # host monotonic time of the last stop command
        self._state = self._read()

    # ------------------------------------------------------------------ protocol
    @property
    def control_period_s(self) -> float:
        """The servo period, s (1/500 on e-Series, 1/125 on CB3, or 1/``robot.rtde_frequency_hz``)."""
        return self._period_s

    def state(self) -> RobotState:
        """The latest state read by :meth:`wait_cycle` (or at open)."""
        return self._state

    def command(self, q_rad: FloatArray) -> FloatArray:
        """Send ``servoJ(q, 0, 0, period, lookahead, gain)``; return the joints sent (6,), rad."""
        q = np.asarray(q_rad, dtype=float).reshape(-1)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise SafetyError(f"refusing a joint command that is not 6 finite numbers: {q_rad!r}",
                              "this is a bug in the planner or envelope: report it")
        if not self._watchdog_armed:
            self._arm_watchdog()  # a command round trip (a few ms): the pacing grid restarts after it
            self._pacer.restart()
        self._stopped = False
        # a command into a client whose link just dropped races ur_rtde's own reconnect (it can crash the process):
        # look at the link first — this narrows that window to the microseconds before servoJ
        if self._link_lost or not (self._ctrl.isConnected() and self._recv.isConnected()):
            self._link_lost = True
            raise _link_lost_error(self.host)
        try:
            ok = self._ctrl.servoJ(q.tolist(), 0.0, 0.0, self._period_s, self._lookahead_s, self._gain)
        except RuntimeError as exc:
            # the link can drop between the check above and servoJ: ur_rtde then fails inside its own reconnect
            # (e.g. "PolyScopeVersion::parse failed"), which is the lost link, not a fault of the command
            if not (self._ctrl.isConnected() and self._recv.isConnected()):
                self._link_lost = True
                raise _link_lost_error(self.host) from exc
            raise _map_error(self.host, exc, "sending servoJ") from exc
        if not ok:
            self._diagnose()
            raise DeviceError(f"the controller at {self.host} did not accept servoJ: the control program is not "
                              "running", "check the pendant (stopped program, popup), then restart the run")
        return q

    def wait_cycle(self) -> RobotState:
        """Sleep to the next period boundary (absolute deadlines), read and check the new state."""
        self._pacer.wait()
        state = self._read()
        self._check(state)
        self._state = state
        return state

    def stop(self) -> None:
        """servoStop then stopJ (decelerate to rest); never raises (it runs in ``finally`` blocks)."""
        if self._closed or self._stopped:
            return
        self._stopped = True
        if self._link_lost:
            # any call into ur_rtde while it reconnects on its own can crash the client (SIGSEGV, seen under load):
            # leave the stop to the controller — the watchdog armed with the first setpoint stops the program when
            # the link stays down; a script that ur_rtde re-uploads holds its last target, at rest
            log.info("robot %s: the connection is lost, no stop can be sent; the controller's watchdog "
                        "(%.0f Hz) stops the program", self.host, self.config.rtde_watchdog_hz)
            return
        self.stop_sent_s = time.monotonic()
        # ur_rtde's servoStop sends at once, then waits for the script's answer in the data stream: when that stream
        # stalled, the wait has no end. Send from a helper thread and wait for it a bounded time; past it, leave the
        # rest to the controller (the watchdog) and make no further call into the client.
        sender = threading.Thread(target=self._send_stop, name="follow-rtde-stop", daemon=True)
        sender.start()
        sender.join(STOP_WAIT_S)
        if sender.is_alive():
            self._link_lost = True
            log.info("robot %s: the stop was sent but not acknowledged within %.1f s (no data from the "
                     "controller); its watchdog stops the program", self.host, STOP_WAIT_S)

    def _send_stop(self) -> None:
        try:
            ok_servo = self._ctrl.servoStop(self.config.rtde_servo_stop_accel_m_s2)
            # asynchronous: a blocking stopJ sends no input package while it waits, so an armed watchdog could
            # stop the program under it; the controller decelerates either way
            ok_stop = self._ctrl.stopJ(self.config.max_joint_accel_rad_s2, True)
            log.info("robot %s: servoStop %s, stopJ %s", self.host, ok_servo, ok_stop)
            self._wait_at_rest(1.0)
        except RuntimeError as exc:
            log.warning("robot %s: stop could not be sent (%s); the controller's watchdog stops the program",
                        self.host, " ".join(str(exc).split()))

    def close(self) -> None:
        """Stop the control script and disconnect both interfaces (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._link_lost:  # no call into ur_rtde while it may be reconnecting (see stop()); just let go of it
            _retire(self._ctrl)
            _retire(self._recv)
            return
        with contextlib.suppress(RuntimeError):
            if self._ctrl.isConnected():
                self._ctrl.stopScript()
        # ur_rtde's disconnect() sleeps ≈ 0.5 s with the GIL released: both at once
        closer = threading.Thread(target=_disconnect_quietly, args=(self._recv,), daemon=True)
        closer.start()
        _disconnect_quietly(self._ctrl)
        closer.join(5.0)
        _retire(self._ctrl)
        _retire(self._recv)

    def _diagnose(self, timeout_s: float = 0.02) -> None:
        """After a refused command: raise the specific cause once the receive stream shows it (it may lag)."""
        deadline = time.monotonic() + timeout_s
        while True:
            self._check(self._read())
            if time.monotonic() > deadline:
                return
            time.sleep(self._period_s / 2)

    def _wait_at_rest(self, timeout_s: float) -> None:
        """Poll the received joint speeds until the arm rests (|qd| < 1e-3 rad/s) or ``timeout_s`` passed."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not self._recv.isConnected() or np.all(np.abs(self._recv.getActualQd()) < 1e-3):
                return
            time.sleep(self._period_s)

    # ------------------------------------------------------------------ extras for the live loop
    def move_to(self, q_rad: FloatArray, speed_rad_s: float = 0.5, accel_rad_s2: float = 1.0) -> RobotState:
        """Blocking moveJ to ``q_rad`` (before servoing starts, e.g. to ``robot.q_start_deg``)."""
        q = np.asarray(q_rad, dtype=float).reshape(6)
        try:
            ok = self._ctrl.moveJ(q.tolist(), speed_rad_s, accel_rad_s2, False)
        except RuntimeError as exc:
            raise _map_error(self.host, exc, "moving to the start joints") from exc
        state = self._read()
        self._check(state)
        if not ok:
            raise DeviceError(f"moveJ to the start joints was refused by {self.host}", "check the pendant")
        self._state = state
        self._pacer.restart()
        return state

    # ------------------------------------------------------------------ internals
    def _arm_watchdog(self) -> None:
        try:
            ok = self._ctrl.setWatchdog(self.config.rtde_watchdog_hz)
        except RuntimeError as exc:
            raise _map_error(self.host, exc, "arming the watchdog") from exc
        if not ok:
            self._diagnose()
            raise DeviceError(f"the controller at {self.host} refused to arm the watchdog",
                              "check that the control program runs (pendant)")
        self._watchdog_armed = True

    def _read(self) -> RobotState:
        """One controller sample, whole.

        ur_rtde's receive thread replaces a whole package under one lock, but each getter takes that lock on its own,
        so a package can land between two getters (joints of one sample, TCP of the next). The controller timestamp
        is read before and after: the read is kept when both agree, and repeated otherwise (at most
        ``SNAPSHOT_TRIES`` times; a read takes tens of µs against a 2 ms package period, so the first read is nearly
        always kept).
        """
        r = self._recv
        try:
            ts_after = float(r.getTimestamp())
            for _ in range(SNAPSHOT_TRIES):
                ts = ts_after
                q = np.asarray(r.getActualQ(), dtype=float)
                qd = np.asarray(r.getActualQd(), dtype=float)
                pose = r.getActualTCPPose()
                extra = {
                    "safety_status_bits": float(r.getSafetyStatusBits()),
                    "robot_status_bits": float(r.getRobotStatus()),
                    "robot_mode": float(r.getRobotMode()),
                    "speed_scaling": float(r.getSpeedScaling()),
                }
                safety_mode, runtime_state = int(r.getSafetyMode()), int(r.getRuntimeState())
                ts_after = float(r.getTimestamp())
                if ts_after == ts:
                    break
            extra["connected"] = float(bool(r.isConnected()) and bool(self._ctrl.isConnected()))
        except RuntimeError as exc:
            raise _map_error(self.host, exc, "reading the robot state") from exc
        now = time.monotonic()
        if ts != self._last_ts:
            self._last_ts, self._last_fresh_host_s = ts, now
        extra["data_age_s"] = now - self._last_fresh_host_s
        return RobotState(t_s=ts, q_rad=q, qd_rad_s=qd, T_base_tool=pose_to_matrix(pose), safety_mode=safety_mode,
                          runtime_state=runtime_state, extra=extra)

    def _check(self, s: RobotState) -> None:
        """Raise on a safety stop, a stopped program, a lost connection or a silent data stream."""
        host = self.host
        if not s.extra.get("connected", 1.0):
            self._link_lost = True
            raise _link_lost_error(host)
        bits = int(s.extra.get("safety_status_bits", 1))
        if s.safety_mode in ESTOP_MODES or bits & (BIT_ESTOP | BIT_ROBOT_ESTOP | BIT_SYSTEM_ESTOP):
            raise SafetyError(f"emergency stop on the robot at {host}",
                              "find out why it was pressed, release it, then power on and restart the run")
        if s.safety_mode == SAFETY_PROTECTIVE_STOP or bits & BIT_PROTECTIVE:
            raise SafetyError(f"protective stop on the robot at {host}",
                              "find the cause (collision, limit), clear it on the pendant, then restart the run")
        if s.safety_mode not in SAFETY_OK:
            name = SAFETY_MODE_NAMES.get(s.safety_mode, str(s.safety_mode))
            raise SafetyError(f"the robot at {host} is in safety mode {name!r}",
                              "clear the safety condition on the pendant, then restart the run")
        status = int(s.extra.get("robot_status_bits", 3))
        if s.runtime_state != RUNTIME_PLAYING or not status & BIT_PROGRAM_RUNNING:
            state = RUNTIME_STATE_NAMES.get(s.runtime_state, str(s.runtime_state))
            raise DeviceError(f"the control program on the robot at {host} is {state}",
                              "it was stopped on the pendant, or the watchdog stopped it because this host "
                              "stalled; restart the run")
        age_s = s.extra.get("data_age_s", 0.0)
        if age_s > self.config.rtde_data_timeout_s:
            raise DeviceError(f"no RTDE data from the robot at {host} for {age_s * 1000:.0f} ms",
                              "the controller or the network stalls: check the cable, the switch and the "
                              "controller's load; raise robot.rtde_data_timeout_s only if this is expected")


def _retire(iface: Any) -> None:
    """Never destroy a disconnected ur_rtde interface.

    Measured with ur_rtde 1.6.5: each interface's destructor disconnects again and sleeps 0.5 s *with the GIL held*,
    even after ``disconnect()``, which would freeze every Python thread (perception, recording) for a second per
    robot closed. A disconnected interface holds no socket, so it is kept alive for the life of the process.
    """
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(iface))


def _disconnect_quietly(iface: Any) -> None:
    with contextlib.suppress(RuntimeError):
        iface.disconnect()


def _controller_version(host: str) -> tuple[int, ...]:
    """The PolyScope version from the dashboard server, e.g. (5, 11, 1, 108318)."""
    try:
        import dashboard_client
    except ImportError as exc:  # pragma: no cover - ur_rtde ships it
        raise DeviceError("ur_rtde is not installed", "pip install ur-rtde") from exc
    client = dashboard_client.DashboardClient(host)
    try:
        client.connect()
        text = str(client.polyscopeVersion())
    except RuntimeError as exc:
        raise _map_error(host, exc, "asking the dashboard for the controller version") from exc
    finally:
        with contextlib.suppress(RuntimeError):
            client.disconnect()
    m = re.search(r"(\d+)\.(\d+)\.(\d+)(?:\.(\d+))?", text)
    if m is None:
        raise DeviceError(f"the dashboard at {host} gave no controller version ({text!r})",
                          "check that the host is a UR controller")
    return tuple(int(g) for g in m.groups() if g is not None)


PROGRAM_START_WAIT_S = 1.0  # how long open_rtde waits for the data stream to show the program it started


def _program_running(s: RobotState) -> bool:
    """Whether a state shows the control program playing (runtime state and the program-running status bit)."""
    return s.runtime_state == RUNTIME_PLAYING and bool(int(s.extra.get("robot_status_bits", 3)) & BIT_PROGRAM_RUNNING)


def open_rtde(config: RobotConfig) -> RtdeRobot:
    """Connect to the UR controller at ``config.host`` and return a checked, ready :class:`RtdeRobot`.

    Raises:
        ConfigError: no host, or servoJ lookahead/gain out of range.
        DeviceError: unreachable host, remote control off, registers in use, program not starting.
        SafetyError: the arm is in protective stop or emergency stop.
    """
    host = parse_host(config.host)
    if not 0.03 <= config.servoj_lookahead_s <= 0.2:
        raise ConfigError(f"robot.servoj_lookahead_s {config.servoj_lookahead_s} is out of range",
                          "allowed: 0.03 to 0.2 s")
    if not 100.0 <= config.servoj_gain <= 2000.0:
        raise ConfigError(f"robot.servoj_gain {config.servoj_gain} is out of range", "allowed: 100 to 2000")
    try:
        import rtde_control
        import rtde_receive
    except ImportError as exc:  # pragma: no cover - a dependency
        raise DeviceError("ur_rtde is not installed", "pip install ur-rtde") from exc

    _probe(host, DASHBOARD_PORT, config.rtde_connect_timeout_s)
    _probe(host, RTDE_PORT, config.rtde_connect_timeout_s)
    version = _controller_version(host)
    frequency_hz = config.rtde_frequency_hz or frequency_for_version(version[0])
    receive = control = None
    try:
        try:
            receive = rtde_receive.RTDEReceiveInterface(host, frequency_hz, RECEIVE_VARIABLES)
        except RuntimeError as exc:
            raise _map_error(host, exc, "starting the receive interface") from exc
        _check_before_control(host, receive)
        try:
            control = rtde_control.RTDEControlInterface(host, frequency_hz)
        except RuntimeError as exc:
            raise _map_error(host, exc, "starting the control interface") from exc
        robot = RtdeRobot(config, host, control, receive, frequency_hz, version)
        # the control interface has just started the program; on a loaded host the receive thread may still hold a
        # package from the moment before (program stopped): give the stream up to PROGRAM_START_WAIT_S to show it
        state = robot.state()
        deadline = time.monotonic() + PROGRAM_START_WAIT_S
        while not _program_running(state) and time.monotonic() < deadline:
            time.sleep(0.005)
            state = robot.state()
        robot._check(state)
        log.info("robot %s: PolyScope %s, %g Hz, lookahead %g s, gain %g", host,
                 ".".join(map(str, version)), frequency_hz, config.servoj_lookahead_s, config.servoj_gain)
        return robot
    except BaseException:
        for iface in (control, receive):
            if iface is not None:
                _disconnect_quietly(iface)
                _retire(iface)
        raise


def _check_before_control(host: str, receive: Any) -> None:
    """Refuse to upload the control script onto a stopped or unpowered arm (ur_rtde would wait 5 s, then fail)."""
    deadline = time.monotonic() + 1.0
    while receive.getTimestamp() == 0.0 and time.monotonic() < deadline:
        time.sleep(0.002)
    safety_mode, bits = int(receive.getSafetyMode()), int(receive.getSafetyStatusBits())
    if safety_mode in ESTOP_MODES or bits & (BIT_ESTOP | BIT_ROBOT_ESTOP | BIT_SYSTEM_ESTOP):
        raise SafetyError(f"the robot at {host} is in emergency stop",
                          "release the emergency stop, power on the arm, then retry")
    if safety_mode == SAFETY_PROTECTIVE_STOP or bits & BIT_PROTECTIVE:
        raise SafetyError(f"the robot at {host} is in protective stop",
                          "find the cause, clear it on the pendant (or the dashboard: unlock protective stop), "
                          "then retry")
    if safety_mode not in SAFETY_OK:
        raise SafetyError(f"the robot at {host} is in safety mode {SAFETY_MODE_NAMES.get(safety_mode, safety_mode)!r}",
                          "clear it on the pendant, then retry")
    robot_mode = int(receive.getRobotMode())
    if robot_mode != ROBOT_MODE_RUNNING or not int(receive.getRobotStatus()) & BIT_POWER_ON:
        mode = ROBOT_MODE_NAMES.get(robot_mode, "unknown")
        raise DeviceError(f"the arm at {host} is not powered on and running (robot mode {robot_mode}: {mode})",
                          "power on the arm and release the brakes on the pendant, then retry")
