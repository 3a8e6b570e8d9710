"""The fake UR controller: dashboard (29999), script (30003) and RTDE (30004) servers, a 500 Hz plant,
the rtde_control script's register handshake, the watchdog, and injectable faults.

It mimics what the ur_rtde client sees from a real controller: RTDE recipes answered with the right types (or
``NOT_FOUND`` / ``IN_USE``), output packages streamed at the requested frequency, the control program started when
the client uploads its script, and commands decoded from the input registers as that script does (command id in
``input_int_register_0``, arguments in ``input_double_register_*``, ``output_int_register_0`` 1 = ready, 2 = done).
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import math
import os
import re
import socket
import struct
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tests.fake_ur import protocol as p
from tests.fake_ur.plant import Plant, tcp_pose

log = logging.getLogger("fake_ur")

DASHBOARD_PORT, SCRIPT_PORT, RTDE_PORT = 29999, 30003, 30004
CONTROL_PORT = 30100
# SCHED_FIFO of the plant and RTDE threads. Below the host's loop (20): a thread-mode loop that busy-waits inside
# ur_rtde needs a CPU left for ur_rtde's own (normal) threads; a fake above it took both CPUs and stalled the client.
CONTROLLER_PRIORITY = 10
# a tick this late means the fake itself was not running (a busy machine): the client's packages may sit unread in
# its sockets, so the watchdog waits this long before judging the client's silence (a real controller never stalls)
FAKE_STALL_S = 0.01
FAKE_STALL_GRACE_S = 0.1
GIL_SWITCH_INTERVAL_S = 0.0002  # the plant thread waits at most this long for the GIL held by a non-real-time thread

# Command ids of the ur_rtde control script (read from the script the client uploads).
CMD_NAMES = {0: "none", 1: "moveJ", 2: "moveJ_IK", 3: "moveL", 4: "moveL_FK", 9: "speedJ", 10: "speedL", 11: "servoJ",
             12: "servoC", 15: "speedStop", 16: "servoStop", 24: "watchdog_kick", 31: "protective_stop", 33: "stopL",
             34: "stopJ", 35: "set_watchdog", 47: "is_steady", 255: "stop_script"}
REALTIME_CMDS = {24, 11, 9, 10, 6, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71}

# safety_status_bits / robot_status_bits
SAFETY_NORMAL_BIT, SAFETY_PROTECTIVE_BIT, SAFETY_ROBOT_ESTOP_BIT, SAFETY_ESTOP_BIT = 1, 1 << 2, 1 << 6, 1 << 7
STATUS_POWER_ON, STATUS_PROGRAM_RUNNING = 1, 2
RUNTIME_STOPPED, RUNTIME_PLAYING, RUNTIME_PAUSED = 1, 2, 4
SAFETY_MODE_NORMAL, SAFETY_MODE_PROTECTIVE, SAFETY_MODE_ROBOT_ESTOP = 1, 3, 7
ROBOT_MODE_POWER_OFF, ROBOT_MODE_RUNNING = 3, 7

_INPUT_INT = re.compile(r"^input_int_register_(\d+)$")
_INPUT_DOUBLE = re.compile(r"^input_double_register_(\d+)$")
_OUTPUT_INT = re.compile(r"^output_int_register_(\d+)$")
_OUTPUT_DOUBLE = re.compile(r"^output_double_register_(\d+)$")


@dataclass
class Options:
    """How the fake behaves (command-line options)."""

    host: str = "127.0.0.2"
    version: tuple[int, int, int, int] = (5, 11, 1, 108318)
    remote_control: bool = True
    registers_in_use: bool = False
    protective_stop: bool = False
    plant_hz: float = 500.0
    control_port: int = CONTROL_PORT
    log_path: Path | None = None
    script_path: Path | None = None
    realtime: bool = True
    servo_delay_s: float = 0.005  # servoJ transport delay inside the controller (on top of the network's), s
    faults: list[tuple[str, float, float]] = field(default_factory=list)  # (kind, arg, at_s after first servoJ)


class Session:
    """One RTDE client connection: its recipes and streaming state."""

    def __init__(self, sock: socket.socket, sid: int) -> None:
        self.sock, self.sid = sock, sid
        self.outputs: list[p.Recipe] = []
        self.inputs: dict[int, p.Recipe] = {}
        self.started = False
        self.next_send_s = 0.0
        self.send_lock = threading.Lock()

    def send(self, data: bytes) -> bool:
        """Send bytes; False when the peer is gone or too slow (then the session is dropped)."""
        try:
            with self.send_lock:
                self.sock.sendall(data)
            return True
        except OSError:
            return False

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            self.sock.close()


class FakeController:
    """The simulated controller; ``serve_forever()`` runs it until ``shutdown()``."""

    def __init__(self, options: Options) -> None:
        self.opt = options
        self.lock = threading.RLock()
        from follow.servoj import warm_up

        warm_up()  # the servo law's compiled kernel, before the first tick needs it
        self.plant = Plant(period_s=1.0 / options.plant_hz, transport_delay_s=options.servo_delay_s)
        self.t_s = 0.0
        self.runtime_state = RUNTIME_STOPPED
        self.safety_mode = SAFETY_MODE_NORMAL
        self.safety_bits = SAFETY_NORMAL_BIT
        self.robot_mode = ROBOT_MODE_RUNNING
        self.power_on = True
        if options.protective_stop:
            self._set_protective_stop()
        self.in_int = [0] * 48
        self.in_double = [0.0] * 48
        self.in_other: dict[str, Any] = {}
        self.out_int = [0] * 48
        self.out_double = [0.0] * 48
        self.owned: dict[str, int] = {}
        if options.registers_in_use:  # a fieldbus adapter (EtherNet/IP, PROFINET, MODBUS) holds the lower registers
            for i in range(24):
                self.owned[f"input_int_register_{i}"] = -1
                self.owned[f"input_double_register_{i}"] = -1
        self.sessions: list[Session] = []
        self.other_socks: list[socket.socket] = []
        self.events: list[dict[str, Any]] = []
        self.servoj_count = 0
        self.last_servoj_q: list[float] | None = None
        self.first_servoj_s: float | None = None
        self.executing = False
        self.pending_done = False
        self.last_cmd = 0
        self.watchdog_hz: float | None = None
        self._cpu_latency_fd: int | None = None  # the PM QoS request stays while this fd is open
        self.watchdog_last_s = 0.0
        self.watchdog_grace_until_s = 0.0  # after a stall of the fake itself (see FAKE_STALL_S)
        self.watchdog_register = "input_int_register_0"
        self.stream_pause_until_s = 0.0
        self.stalled = False
        self.scripts: list[str] = []
        self._stop = threading.Event()
        self._listeners: list[socket.socket] = []
        self._sid = 0
        self._schedule = sorted(options.faults, key=lambda f: f[2])
        self._resolvers: dict[str, Callable[[], Any]] = {}
        self._input_slots: dict[str, tuple[str, int]] = {}
        self._tcp_cache: tuple[float, tuple[float, ...]] = (math.nan, ())

    # ------------------------------------------------------------------ events
    def event(self, what: str, **data: Any) -> None:
        """Record something the controller did or received (the test's evidence)."""
        entry = {"t_s": round(self.t_s, 4), "event": what, **data}
        self.events.append(entry)
        log.info("%s", entry)

    # ------------------------------------------------------------------ program state
    @property
    def program_running(self) -> bool:
        return self.runtime_state == RUNTIME_PLAYING

    def _start_program(self, name: str) -> None:
        if self.safety_mode != SAFETY_MODE_NORMAL or not self.power_on:
            self.event("program_refused", program=name, safety_mode=self.safety_mode)
            return
        self.runtime_state = RUNTIME_PLAYING
        self.executing = False
        self.pending_done = False
        self.watchdog_hz = None
        self.out_int[0] = 1  # the script's first signal_ready()
        self.event("program_started", program=name)

    def _stop_program(self, reason: str) -> None:
        if self.runtime_state != RUNTIME_STOPPED:
            self.event("program_stopped", reason=reason)
        self.runtime_state = RUNTIME_STOPPED
        self.out_int[0] = 0
        self.watchdog_hz = None
        self.plant.stop(self.plant.max_accel_rad_s2)

    def _set_protective_stop(self) -> None:
        self.safety_mode = SAFETY_MODE_PROTECTIVE
        self.safety_bits = SAFETY_PROTECTIVE_BIT
        if self.runtime_state == RUNTIME_PLAYING:
            self.runtime_state = RUNTIME_PAUSED
        self.plant.halt()

    # ------------------------------------------------------------------ faults
    def inject(self, kind: str, arg: float = 0.0) -> None:
        """Inject a fault now: drop, protective_stop, estop, stop_program, delay (arg s), stall, clear."""
        with self.lock:
            self.event("fault", kind=kind, arg=arg)
            if kind == "protective_stop":
                self._set_protective_stop()
            elif kind == "estop":
                self.safety_mode = SAFETY_MODE_ROBOT_ESTOP
                self.safety_bits = SAFETY_ROBOT_ESTOP_BIT | SAFETY_ESTOP_BIT
                self.robot_mode, self.power_on = ROBOT_MODE_POWER_OFF, False
                self.runtime_state = RUNTIME_STOPPED
                self.out_int[0] = 0
                self.plant.halt()
            elif kind == "stop_program":
                self._stop_program("stopped from the pendant")
            elif kind == "delay":
                self.stream_pause_until_s = self.t_s + arg
            elif kind == "stall":
                self.stalled = True
            elif kind == "clear":
                self.stalled = False
                self.stream_pause_until_s = 0.0
                self.safety_mode, self.safety_bits = SAFETY_MODE_NORMAL, SAFETY_NORMAL_BIT
                self.robot_mode, self.power_on = ROBOT_MODE_RUNNING, True
            elif kind == "drop":
                sessions, self.sessions = self.sessions, []
                others, self.other_socks = self.other_socks, []
            else:
                raise ValueError(f"unknown fault {kind!r}")
        if kind == "drop":
            for s in sessions:
                s.close()
            for sock in others:
                with contextlib.suppress(OSError):
                    sock.shutdown(socket.SHUT_RDWR)
                    sock.close()

    # ------------------------------------------------------------------ command processing (the script's loop)
    def _process_commands(self) -> None:
        if not self.program_running:
            return
        cmd = self.in_int[0]
        if cmd != self.last_cmd:
            self.event("command", cmd=cmd, name=CMD_NAMES.get(cmd, f"cmd{cmd}"), args=[round(v, 6) for v in self.in_double[:11]],
                       int_args=self.in_int[1:3])
            self.last_cmd = cmd
        if cmd in REALTIME_CMDS:
            self._realtime(cmd)
            self.out_int[0] = 1
            return
        if cmd == 0:
            self.executing = False
            self.pending_done = False
            self.out_int[0] = 1
            return
        if not self.executing:
            self.executing = True
            self._regular(cmd)
        if self.pending_done and self._op_finished():
            self.pending_done = False
            self.out_int[0] = 2

    def _realtime(self, cmd: int) -> None:
        d = self.in_double
        if cmd == 11:
            self.plant.servo(np.array(d[0:6]), min(max(d[9], 0.03), 0.2), min(max(d[10], 100.0), 2000.0))
        elif cmd == 26:  # get_steptime
            self.out_double[0] = 1.0 / self.opt.plant_hz
        elif cmd == 9:
            self.plant.move(self.plant.q_rad + np.array(d[0:6]) * 0.1, self.plant.max_speed_rad_s, max(d[6], 0.1))

    def _regular(self, cmd: int) -> None:
        d = self.in_double
        self.pending_done = True
        self._waiting_for = "none"
        if cmd == 1:  # moveJ (q, speed, accel, async)
            self.plant.move(np.array(d[0:6]), d[6], d[7])
            self._waiting_for = "none" if self.in_int[1] == 1 else "arrival"
        elif cmd == 16 or cmd == 15:  # servoStop(a)
            self.plant.stop(d[0] if d[0] > 0 else 10.0)
        elif cmd in (33, 34):  # stopL / stopJ (a, async)
            self.plant.stop(d[0] if d[0] > 0 else 2.0)
            self._waiting_for = "none" if self.in_int[1] == 1 else "rest"
        elif cmd == 35:  # set_watchdog(min frequency)
            self.watchdog_hz = d[0]
            self.watchdog_last_s = time.perf_counter()
            self.event("watchdog_armed", min_frequency_hz=d[0])
        elif cmd == 31:
            self._set_protective_stop()
            self.event("protective_stop", reason="requested by the client")
        elif cmd == 255:
            self._stop_program("stop script command")
            self.pending_done = False

    def _op_finished(self) -> bool:
        if self._waiting_for == "arrival":
            return self.plant.arrived
        if self._waiting_for == "rest":
            return self.plant.at_rest
        return True

    # ------------------------------------------------------------------ inputs
    def apply_inputs(self, values: dict[str, Any]) -> None:
        """Store an input package's fields (under the lock)."""
        for name, v in values.items():
            where = self._input_slots.get(name)
            if where is None:
                m = _INPUT_INT.match(name)
                where = ("int", int(m.group(1))) if m else None
                if where is None:
                    m = _INPUT_DOUBLE.match(name)
                    where = ("double", int(m.group(1))) if m else ("other", 0)
                self._input_slots[name] = where
            kind, index = where
            if kind == "int":
                self.in_int[index] = int(v)
            elif kind == "double":
                self.in_double[index] = float(v)
            else:
                self.in_other[name] = v
        if self.watchdog_register in values:
            self.watchdog_last_s = time.perf_counter()
        if self.in_int[0] == 11 and "input_double_register_0" in values:
            self.servoj_count += 1
            self.last_servoj_q = list(self.in_double[0:6])
            if self.first_servoj_s is None:
                self.first_servoj_s = self.t_s

    # ------------------------------------------------------------------ outputs
    def output_value(self, name: str) -> Any:
        """The current value of output field ``name``."""
        return self._resolver(name)()

    def _resolver(self, name: str) -> Callable[[], Any]:
        """A function returning output field ``name``'s current value, built once per name (a tick resolves ≈ 40
        fields for every connected client: looking each up anew cost most of the fake's CPU)."""
        found = self._resolvers.get(name)
        if found is not None:
            return found
        pl = self.plant
        simple: dict[str, Callable[[], Any]] = {
            "timestamp": lambda: self.t_s,
            "runtime_state": lambda: self.runtime_state,
            "safety_mode": lambda: self.safety_mode,
            "safety_status": lambda: self.safety_mode,
            "safety_status_bits": lambda: self.safety_bits,
            "robot_mode": lambda: self.robot_mode,
            "robot_status_bits": lambda: ((STATUS_POWER_ON if self.power_on else 0)
                                          | (STATUS_PROGRAM_RUNNING if self.program_running else 0)),
            "speed_scaling": lambda: 1.0,
            "target_speed_fraction": lambda: 1.0,
            "actual_q": lambda: tuple(pl.q_rad), "target_q": lambda: tuple(pl.q_rad),
            "actual_qd": lambda: tuple(pl.qd_rad_s), "target_qd": lambda: tuple(pl.qd_rad_s),
            "actual_TCP_pose": self._tcp_pose_now, "target_TCP_pose": self._tcp_pose_now,
            "joint_mode": lambda: (253,) * 6,
        }
        fn = simple.get(name)
        if fn is None:
            for rx, arr in ((_OUTPUT_INT, self.out_int), (_OUTPUT_DOUBLE, self.out_double), (_INPUT_INT, self.in_int),
                            (_INPUT_DOUBLE, self.in_double)):
                m = rx.match(name)
                if m:
                    index = int(m.group(1))
                    fn = functools.partial(arr.__getitem__, index)
                    break
        if fn is None:
            tp = p.field_type(name) or "DOUBLE"
            if tp.startswith("VECTOR"):
                zeros = (0,) * (3 if tp == "VECTOR3D" else 6)
                fn = functools.partial(lambda z: z, zeros)
            else:
                fn = functools.partial(self.in_other.get, name, 0)
        self._resolvers[name] = fn
        return fn

    def _tcp_pose_now(self) -> tuple[float, ...]:
        """The flange pose at the current plant state, computed once per tick."""
        if self._tcp_cache[0] != self.t_s:
            self._tcp_cache = (self.t_s, tuple(tcp_pose(self.plant.q_rad)))
        return self._tcp_cache[1]

    # ------------------------------------------------------------------ the 500 Hz tick
    def _tick(self, dt_s: float, late_s: float = 0.0) -> list[tuple[Session, bytes]]:
        """One plant period; ``late_s``: how late this tick started (s), i.e. how long the fake itself stalled."""
        with self.lock:
            self.t_s += dt_s
            self._run_schedule()
            now = time.perf_counter()
            if late_s > FAKE_STALL_S:
                self.watchdog_grace_until_s = now + FAKE_STALL_GRACE_S
            silent_s = now - self.watchdog_last_s  # wall time: plant catch-up bursts must not count
            if (self.watchdog_hz and self.program_running and silent_s > 1.0 / self.watchdog_hz
                    and now >= self.watchdog_grace_until_s):
                self.event("watchdog_expired", silent_s=round(silent_s, 4))
                self._stop_program("watchdog: no input package in time")
            self._process_commands()
            self.plant.step(dt_s)
            if self.stalled or self.t_s < self.stream_pause_until_s:
                return []
            out: list[tuple[Session, bytes]] = []
            for s in self.sessions:
                if not s.started or self.t_s + 1e-9 < s.next_send_s:
                    continue
                for r in s.outputs:
                    values = {n: self._resolver(n)() for n in r.names}
                    out.append((s, p.message(p.DATA_PACKAGE, r.pack(values))))
                    s.next_send_s = self.t_s + 1.0 / r.frequency_hz - 1e-9
            return out

    def _run_schedule(self) -> None:
        while self._schedule and self.first_servoj_s is not None and self.t_s - self.first_servoj_s >= self._schedule[0][2]:
            kind, arg, _ = self._schedule.pop(0)
            threading.Thread(target=self.inject, args=(kind, arg), daemon=True).start()

    def _realtime_thread(self) -> None:
        """A real controller's servo and RTDE threads are real-time (on a machine of their own): ask for SCHED_FIFO
        ``CONTROLLER_PRIORITY``, ignore a refusal."""
        if self.opt.realtime:
            with contextlib.suppress(OSError, AttributeError):
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(CONTROLLER_PRIORITY))

    def _tick_loop(self) -> None:
        self._realtime_thread()
        dt_s = 1.0 / self.opt.plant_hz
        next_s = time.perf_counter()
        while not self._stop.is_set():
            next_s += dt_s
            for s, data in self._tick(dt_s, time.perf_counter() - (next_s - dt_s)):
                if not s.send(data):
                    self._drop_session(s)
            delay = next_s - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:  # fell far behind (machine busy): do not try to catch up in a burst
                next_s = time.perf_counter()

    # ------------------------------------------------------------------ RTDE server
    def _drop_session(self, s: Session) -> None:
        with self.lock:
            if s in self.sessions:
                self.sessions.remove(s)
            for name in [n for n, owner in self.owned.items() if owner == s.sid]:
                del self.owned[name]
        s.close()

    def _rtde_client(self, sock: socket.socket) -> None:
        self._realtime_thread()
        with self.lock:
            self._sid += 1
            s = Session(sock, self._sid)
            self.sessions.append(s)
        try:
            while not self._stop.is_set():
                msg = p.read_message(sock)
                if msg is None:
                    break
                self._rtde_message(s, *msg)
        except OSError:
            pass
        finally:
            self._drop_session(s)

    def _rtde_message(self, s: Session, kind: int, body: bytes) -> None:
        if kind == p.REQUEST_PROTOCOL_VERSION:
            (version,) = struct.unpack(">H", body[:2])
            s.send(p.message(kind, bytes([1 if version in (1, 2) else 0])))
        elif kind == p.GET_URCONTROL_VERSION:
            s.send(p.message(kind, struct.pack(">IIII", *self.opt.version)))
        elif kind == p.SETUP_OUTPUTS:
            (freq,) = struct.unpack(">d", body[:8])
            names = p.split_names(body[8:])
            types = [p.field_type(n) or "NOT_FOUND" for n in names]
            rid = len(s.outputs) + 1
            if "NOT_FOUND" not in types:
                with self.lock:
                    s.outputs.append(p.Recipe(rid, names, types, min(max(freq, 1.0), self.opt.plant_hz)))
            else:
                rid = 0
            s.send(p.message(kind, p.types_reply(rid, types)))
        elif kind == p.SETUP_INPUTS:
            names = p.split_names(body)
            with self.lock:
                types = []
                for n in names:
                    tp = p.field_type(n)
                    owner = self.owned.get(n)
                    types.append("NOT_FOUND" if tp is None else "IN_USE" if owner not in (None, s.sid) else tp)
                ok = all(t in p.TYPE_FORMATS for t in types)
                rid = len(s.inputs) + 1 if ok else 0
                if ok:
                    s.inputs[rid] = p.Recipe(rid, names, types)
                    for n in names:
                        self.owned[n] = s.sid
                else:
                    self.event("input_recipe_refused", names=names, types=types)
            s.send(p.message(kind, p.types_reply(rid, types)))
        elif kind == p.START:
            with self.lock:
                s.started, s.next_send_s = True, self.t_s
            s.send(p.message(kind, b"\x01"))
        elif kind == p.PAUSE:
            with self.lock:
                s.started = False
            s.send(p.message(kind, b"\x01"))
        elif kind == p.DATA_PACKAGE:
            recipe = s.inputs.get(body[0]) if body else None
            if recipe is not None:
                values = recipe.unpack(body[1:])
                with self.lock:
                    self.apply_inputs(values)
        elif kind == p.TEXT_MESSAGE:
            self.event("text_message", text=body.decode("ascii", "replace"))

    # ------------------------------------------------------------------ script server (30003)
    def _script_client(self, sock: socket.socket) -> None:
        buffer = ""
        try:
            while not self._stop.is_set():
                data = sock.recv(65536)
                if not data:
                    break
                buffer += data.decode("utf-8", "replace")
                buffer = self._take_programs(buffer)
        except OSError:
            pass
        finally:
            with contextlib.suppress(OSError):
                sock.close()

    def _take_programs(self, buffer: str) -> str:
        """Run every complete program in ``buffer`` (``def name(): … end`` or one line); return the rest."""
        while buffer:
            lines = buffer.split("\n")
            if not lines[0].startswith("def ") and not lines[0].startswith("sec "):
                if len(lines) == 1:
                    return buffer
                self.event("script_line", line=lines[0].strip())
                buffer = "\n".join(lines[1:])
                continue
            end_idx = next((i for i, line in enumerate(lines) if line.rstrip() == "end"), None)
            if end_idx is None:
                return buffer
            program = "\n".join(lines[: end_idx + 1]) + "\n"
            buffer = "\n".join(lines[end_idx + 1:])
            name = program.split("(", 1)[0][4:].strip()
            self.scripts.append(program)
            if self.opt.script_path is not None:
                self.opt.script_path.write_text(program)
            with self.lock:
                self.event("script_received", program=name, size=len(program))
                self._start_program(name)
        return buffer

    # ------------------------------------------------------------------ dashboard (29999)
    def _dashboard_client(self, sock: socket.socket) -> None:
        f = sock.makefile("rwb", buffering=0)
        try:
            f.write(b"Connected: Universal Robots Dashboard Server\n")
            for raw in f:
                line = raw.decode("ascii", "replace").strip()
                with self.lock:
                    reply = self._dashboard(line)
                f.write((reply + "\n").encode())
                if line == "quit":
                    break
        except OSError:
            pass
        finally:
            with contextlib.suppress(OSError):
                sock.close()

    def _dashboard(self, line: str) -> str:
        v = self.opt.version
        if line == "PolyscopeVersion":
            return f"URSoftware {v[0]}.{v[1]}.{v[2]}.{v[3]} (Jan 01 2024)"
        if line == "get serial number":
            return "20185500001"
        if line == "is in remote control":
            return "true" if self.opt.remote_control else "false"
        if line == "robotmode":
            return "Robotmode: RUNNING" if self.robot_mode == ROBOT_MODE_RUNNING else "Robotmode: POWER_OFF"
        if line in ("safetymode", "safetystatus"):
            names = {1: "NORMAL", 3: "PROTECTIVE_STOP", 7: "ROBOT_EMERGENCY_STOP"}
            return f"{'Safetymode' if line == 'safetymode' else 'Safetystatus'}: {names.get(self.safety_mode, 'FAULT')}"
        if line == "programState":
            return "PLAYING rtde_control" if self.program_running else "STOPPED rtde_control"
        if line == "running":
            return f"Program running: {'true' if self.program_running else 'false'}"
        if line == "stop":
            self._stop_program("dashboard stop")
            return "Stopped"
        if line == "unlock protective stop":
            self.safety_mode, self.safety_bits = SAFETY_MODE_NORMAL, SAFETY_NORMAL_BIT
            return "Protective stop releasing"
        if line == "get robot model":
            return "UR5"
        if line in ("close popup", "close safety popup"):
            return "closing popup"
        if line == "quit":
            return "Disconnected"
        self.event("dashboard_unknown", line=line)
        return f"could not understand: '{line}'"

    # ------------------------------------------------------------------ control channel (tests)
    def _control_client(self, sock: socket.socket) -> None:
        f = sock.makefile("rwb", buffering=0)
        try:
            for raw in f:
                words = raw.decode().split()
                if not words:
                    continue
                reply: Any
                if words[0] == "fault":
                    try:
                        self.inject(words[1], float(words[2]) if len(words) > 2 else 0.0)
                        reply = {"ok": True}
                    except (ValueError, IndexError) as exc:
                        reply = {"error": str(exc)}
                elif words[0] == "state":
                    reply = self.state()
                elif words[0] == "events":
                    with self.lock:
                        reply = list(self.events)
                elif words[0] == "shutdown":
                    f.write(b'{"ok": true}\n')
                    self.shutdown()
                    break
                else:
                    reply = {"error": f"unknown request {words[0]!r}"}
                f.write((json.dumps(reply) + "\n").encode())
        except OSError:
            pass
        finally:
            with contextlib.suppress(OSError):
                sock.close()

    def state(self) -> dict[str, Any]:
        """A JSON-able summary of the controller state."""
        with self.lock:
            return {"t_s": self.t_s, "q_rad": list(map(float, self.plant.q_rad)),
                    "qd_rad_s": list(map(float, self.plant.qd_rad_s)), "mode": self.plant.mode,
                    "runtime_state": self.runtime_state, "safety_mode": self.safety_mode,
                    "servoj_count": self.servoj_count, "last_servoj_q": self.last_servoj_q,
                    "watchdog_hz": self.watchdog_hz, "sessions": len(self.sessions), "scripts": len(self.scripts)}

    # ------------------------------------------------------------------ lifecycle
    def _listen(self, port: int, handler: Any, track: bool) -> None:
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind((self.opt.host, port))
        srv.listen(8)
        self._listeners.append(srv)

        def accept() -> None:
            while not self._stop.is_set():
                try:
                    conn, _ = srv.accept()
                except OSError:
                    return
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                if track:
                    with self.lock:
                        self.other_socks.append(conn)
                threading.Thread(target=handler, args=(conn,), daemon=True).start()

        threading.Thread(target=accept, daemon=True).start()

    def start(self) -> None:
        """Bind every server and start the plant (real-time settings first, when ``realtime``)."""
        if self.opt.realtime:
            sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
            with contextlib.suppress(OSError):  # idle CPUs poll instead of halting: prompt wake-ups (PM QoS, 0 us)
                self._cpu_latency_fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
                os.write(self._cpu_latency_fd, struct.pack("i", 0))
        self._listen(DASHBOARD_PORT, self._dashboard_client, True)
        self._listen(SCRIPT_PORT, self._script_client, True)
        self._listen(RTDE_PORT, self._rtde_client, False)
        self._listen(self.opt.control_port, self._control_client, False)
        threading.Thread(target=self._tick_loop, daemon=True).start()

    def wait(self) -> None:
        """Block until shutdown."""
        self._stop.wait()

    def shutdown(self) -> None:
        """Stop serving; write the event log."""
        self._stop.set()
        for srv in self._listeners:
            with contextlib.suppress(OSError):
                srv.shutdown(socket.SHUT_RDWR)  # wakes the thread blocked in accept(), so the port is free
            with contextlib.suppress(OSError):
                srv.close()
        with self.lock:
            others, self.other_socks = self.other_socks, []
        for sock in others:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            with contextlib.suppress(OSError):
                sock.close()
        with self.lock:
            sessions = list(self.sessions)
        for s in sessions:
            s.close()
        self.write_log()

    def write_log(self) -> None:
        if self.opt.log_path is not None:
            with self.lock:
                data = {"events": self.events, "state": self.state()}
            self.opt.log_path.write_text(json.dumps(data, indent=1))


def parse_fault(text: str) -> tuple[str, float, float]:
    """``KIND[=ARG]@AT_S`` → (kind, arg, at_s); AT_S counts from the first servoJ."""
    spec, _, at = text.partition("@")
    kind, _, arg = spec.partition("=")
    return kind, float(arg or 0.0), float(at or 0.0)
