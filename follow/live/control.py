"""The real-time control loop: state → planner → safety envelope → robot, once per control period.

It runs in its own process by default (``mode="process"``) so that Python work elsewhere (perception, recording,
the live panel) cannot hold the GIL across a 2 ms period: ``bench/control_loop.py`` measures a thread-mode loop
at ≈ 5–8 ms periods next to a CPU-bound perception thread (the GIL switch interval is 5 ms) and the process-mode loop
at the nominal period. ``mode="thread"`` remains for the simulator and tests.

Every cycle the loop reads the robot state, takes the newest goal from a shared "latest goal" slot, asks the planner
for a setpoint, passes it through the envelope, sends the envelope's command, and appends one fixed-width row to a
bounded shared ring (the recorder drains it). Envelope events are sent when their set changes. On a stop request,
any exception, a robot fault or (optionally) a halt lasting ``halt_stop_s``, the robot is stopped and closed in
``finally``; the outcome comes back as a :class:`LoopResult` whose error is the original FollowError class.

Times given to and logged by the loop are host ``time.monotonic()`` seconds (one clock for every process of the
machine); ``robot_t_s`` is the controller's own clock.

Plug-in objects (built inside the loop by picklable factories, e.g. ``functools.partial`` of module functions):

* ``robot_factory() -> Robot`` (``functools.partial(follow.robots.open_robot, profile.robot)``)
* ``planner_factory(state) -> planner`` with ``set_goal(T_base_tool (4,4) | None, t_s)`` and
  ``update(q_actual_rad, t_s) -> q_set (6,)``
* ``envelope_factory(state) -> envelope`` with ``filter(q_set, t_s, last_target_t_s, q_measured, qd_measured) ->
  decision`` having
  ``q_command_rad``, ``events`` (objects with ``kind`` / ``detail``, or strings) and ``halted``.

What the loop tells the engine goes through one queue, as frozen dataclasses (:data:`LoopMessage`): a
:class:`LoopReady` once the robot is open, a :class:`LoopEvent` whenever the envelope's events change, and a
:class:`LoopDone` at the end (the engine turns it into the :class:`LoopResult`).
"""

from __future__ import annotations

import contextlib
import gc
import logging
import math
import multiprocessing as mp
import os
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from multiprocessing.context import BaseContext
from typing import TYPE_CHECKING, Any, Literal, NamedTuple, Protocol

import numpy as np

from follow import errors
from follow.errors import DeviceError, FollowError
from follow.frames import FloatArray
from follow.geometry import matrix_to_quat
from follow.live.realtime import (
    LowLatency,
    lock_memory,
    relax_helper_threads,
    restore_helper_threads,
    set_normal_priority,
    set_realtime_priority,
)
from follow.robots.base import Robot, RobotState

if TYPE_CHECKING:
    from multiprocessing.queues import Queue

log = logging.getLogger(__name__)

# Columns of one log row (fixed width, float64).
COLUMNS: tuple[str, ...] = (
    "t_s", "robot_t_s", "period_s", "busy_s",
    *(f"q_actual_rad_{i}" for i in range(6)), *(f"q_command_rad_{i}" for i in range(6)),
    "tcp_x_m", "tcp_y_m", "tcp_z_m", "tcp_qx", "tcp_qy", "tcp_qz", "tcp_qw",
    "safety_mode", "runtime_state", "halted", "goal_t_s", "arm_delay_s", "arm_delay_identified",
)
WIDTH = len(COLUMNS)
COL = {name: i for i, name in enumerate(COLUMNS)}


class Planner(Protocol):
    """What the loop needs from a planner (see follow.planning.Planner)."""

    def set_goal(self, T_base_tool_goal: FloatArray | None, t_s: float) -> None: ...

    def update(self, q_actual_rad: FloatArray, t_s: float) -> FloatArray: ...


class Decision(Protocol):
    """What the loop reads of an envelope's decision (see follow.safety.SafetyDecision)."""

    @property
    def q_command_rad(self) -> FloatArray:
        """The joint command to send this cycle (6,), rad."""
        ...

    @property
    def events(self) -> Sequence[object]:
        """The events that began this cycle: objects with ``kind`` and ``detail`` (str), or plain strings."""
        ...

    @property
    def halted(self) -> bool:
        """True while the envelope brings the arm to (or holds it at) rest."""
        ...


class Envelope(Protocol):
    """What the loop needs from a safety envelope (see follow.safety.SafetyEnvelope)."""

    def filter(self, q_setpoint_rad: FloatArray, t_s: float, last_target_t_s: float | None,
               q_measured_rad: FloatArray | None = None, qd_measured_rad_s: FloatArray | None = None) -> Decision: ...


class StopFlag(Protocol):
    """The stop request the loop polls every cycle (a ``multiprocessing`` or ``threading`` Event)."""

    def is_set(self) -> bool: ...


class Outbox(Protocol):
    """Where the loop sends its messages (a ``multiprocessing`` or ``queue`` Queue)."""

    def put(self, item: LoopMessage, /) -> None: ...


@dataclass(frozen=True)
class LoopSpec:
    """What the loop runs; every callable must be picklable for ``mode="process"``.

    Attributes:
        robot_factory: opens the robot (inside the loop's process).
        planner_factory: builds the planner from the first state.
        envelope_factory: builds the envelope from the first state.
        halt_stop_s: end the loop when the envelope has halted this long (None: keep holding).
        max_s: end the loop after this long (None: until stopped).
        start_q_rad: before the first cycle, a blocking joint move (moveJ) to these joints (rad); None: start
            where the arm is. The caller checks them against the envelope first.
        move_speed_rad_s / move_accel_rad_s2: that move's joint speed (rad/s) and acceleration (rad/s²).
    """

    robot_factory: Callable[[], Robot]
    planner_factory: Callable[[RobotState], Planner]
    envelope_factory: Callable[[RobotState], Envelope]
    halt_stop_s: float | None = None
    max_s: float | None = None
    start_q_rad: tuple[float, ...] | None = None
    move_speed_rad_s: float = 0.3
    move_accel_rad_s2: float = 0.5


@dataclass(frozen=True)
class LoopReady:
    """The loop's first message: the robot is open (and at the start joints, when asked) and cycling starts.

    Attributes:
        control_period_s: the robot's control period, s (1/500 e-Series, 1/125 CB3; the profile's on the simulator).
        q_rad: the joints (6,) the loop starts from, rad.
    """

    control_period_s: float
    q_rad: tuple[float, ...]


@dataclass(frozen=True)
class LoopEvent:
    """Envelope or robot events that became active at ``t_s``.

    Attributes:
        t_s: the cycle they began in, host monotonic s.
        kinds: the event kinds (e.g. ``stale_target``, ``tcp_speed_clamped``), one per event.
        details: what each one did (the envelope's text), in ``kinds``' order; empty strings where there is none.
    """

    t_s: float
    kinds: list[str]
    details: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class ErrorPayload:
    """A :class:`follow.errors.FollowError` in a form that crosses the process boundary as plain data.

    Attributes:
        class_name: the error's class in :mod:`follow.errors` (``DeviceError``, ``SafetyError``, …).
        what: what went wrong (the error's first line).
        fix: what to do about it.
    """

    class_name: str
    what: str
    fix: str

    @classmethod
    def of(cls, exc: BaseException) -> ErrorPayload:
        """The payload of what ended the loop: a FollowError as itself, Ctrl-C and anything else as DeviceError."""
        if isinstance(exc, FollowError):
            return cls(type(exc).__name__, exc.what, exc.fix)
        if isinstance(exc, KeyboardInterrupt):
            return cls("DeviceError", "the control loop was interrupted", "")
        return cls("DeviceError", f"the control loop failed: {type(exc).__name__}: {exc}", "this is a bug: report it")

    def rebuild(self) -> FollowError:
        """The error again, as its own class (DeviceError when the name is not a FollowError of follow.errors)."""
        cls = getattr(errors, self.class_name, DeviceError)
        if not (isinstance(cls, type) and issubclass(cls, FollowError)):
            cls = DeviceError
        return cls(self.what, self.fix)


@dataclass(frozen=True)
class LoopDone:
    """The loop's last message: how it ended (the fields of :class:`LoopResult`, with the error as plain data)."""

    reason: str
    error: ErrorPayload | None
    cycles: int
    missed_cycles: int
    stop_sent_t_s: float | None
    fault_t_s: float | None
    stopped_t_s: float | None
    closed_t_s: float
    cpu_s: float
    wall_s: float

    def result(self) -> LoopResult:
        """The :class:`LoopResult`, its error rebuilt as its own class."""
        return LoopResult(reason=self.reason, error=self.error.rebuild() if self.error is not None else None,
                          cycles=self.cycles, missed_cycles=self.missed_cycles, stop_sent_t_s=self.stop_sent_t_s,
                          fault_t_s=self.fault_t_s, stopped_t_s=self.stopped_t_s, closed_t_s=self.closed_t_s,
                          cpu_s=self.cpu_s, wall_s=self.wall_s)


LoopMessage = LoopReady | LoopEvent | LoopDone  # what the loop puts on its queue, in this order (events: any number)


@dataclass
class LoopResult:
    """How the loop ended.

    Attributes:
        reason: "stopped" (requested), "halted" (envelope halt beyond halt_stop_s), "finished" (max_s) or "error".
        error: the FollowError that ended it, reconstructed with its class, or None.
        cycles: control cycles run.
        missed_cycles: periods the robot's pacing lost (overruns), as the backend counts them.
        stop_sent_t_s: host monotonic time the stop was sent (None when the robot never opened).
        fault_t_s: host monotonic time the loop caught the error (None without an error).
        stopped_t_s: host monotonic time ``robot.stop()`` returned (the arm at rest or the wait given up).
        closed_t_s: host monotonic time the robot was closed.
        cpu_s: CPU time (s) the loop used from its first cycle to its stop: the whole loop process (the robot
            client's threads included) in process mode, the loop thread alone in thread mode.
        wall_s: wall time (s) over which ``cpu_s`` was counted.
    """

    reason: str
    error: FollowError | None = None
    cycles: int = 0
    missed_cycles: int = 0
    stop_sent_t_s: float | None = None
    fault_t_s: float | None = None
    stopped_t_s: float | None = None
    closed_t_s: float | None = None
    cpu_s: float = 0.0
    wall_s: float = 0.0

    @property
    def cpu_share(self) -> float:
        """Cores the loop kept busy on average (``cpu_s / wall_s``; 0 before it ran)."""
        return self.cpu_s / self.wall_s if self.wall_s > 0 else 0.0

    def raise_for_error(self) -> None:
        """Raise the error that ended the loop, if any."""
        if self.error is not None:
            raise self.error


@dataclass
class LoopLog:
    """Rows drained from the ring: ``rows`` (n, WIDTH) in :data:`COLUMNS` order; ``dropped`` rows lost to overflow."""

    rows: FloatArray
    dropped: int = 0

    def column(self, name: str) -> FloatArray:
        """One column by name."""
        return np.asarray(self.rows[:, COL[name]])

    @property
    def q_actual_rad(self) -> FloatArray:
        """The measured joints of every row (n, 6), rad."""
        return np.asarray(self.rows[:, COL["q_actual_rad_0"]:COL["q_actual_rad_0"] + 6])

    @property
    def q_command_rad(self) -> FloatArray:
        """The joint commands sent (n, 6), rad."""
        return np.asarray(self.rows[:, COL["q_command_rad_0"]:COL["q_command_rad_0"] + 6])


# ---------------------------------------------------------------------- shared primitives
class GoalSample(NamedTuple):
    """A goal taken from the :class:`GoalSlot` (a named tuple: it is made in the loop's cycle).

    Attributes:
        seq: the slot's sequence number it was read at (give it to the next :meth:`GoalSlot.take`).
        T_base_tool: the goal TCP pose (4, 4), base frame, m; None: the frame had no fresh target.
        t_s: when that frame was captured, host monotonic s.
    """

    seq: float
    T_base_tool: FloatArray | None
    t_s: float


class GoalSlot:
    """The latest goal, written by perception and read by the loop; shared across threads and processes.

    A seqlock, so the loop never waits on the writer (a lock held by a preempted perception thread would stall the
    real-time loop: priority inversion). Layout: [sequence, has_pose, t_s, T (16, row-major)]; the sequence is odd
    while a write is in progress. Writers in one process are serialized by a thread lock.
    """

    def __init__(self, ctx: BaseContext) -> None:
        self._arr = ctx.Array("d", 19, lock=False)
        self._write_lock = threading.Lock()

    def put(self, T_base_tool: FloatArray | None, t_s: float) -> None:
        """Publish a goal pose (4, 4) perceived at ``t_s`` (host monotonic s); None: no fresh target."""
        values = [0.0 if T_base_tool is None else 1.0, t_s]
        values += np.asarray(T_base_tool, dtype=float).reshape(16).tolist() if T_base_tool is not None else [0.0] * 16
        with self._write_lock:
            a = self._arr
            a[0] = a[0] + 1.0  # odd: writing
            a[1:19] = values
            a[0] = a[0] + 1.0  # even: consistent

    def take(self, last_seq: float) -> GoalSample | None:
        """The goal when a consistent one newer than ``last_seq`` is there, else None.

        Never blocks: a goal being written right now is picked up at the next cycle.
        """
        a = self._arr
        seq = a[0]
        if seq == last_seq or int(seq) % 2 == 1:
            return None
        values = a[1:19]
        if a[0] != seq:
            return None
        T = np.array(values[2:18]).reshape(4, 4) if values[0] else None
        return GoalSample(seq, T, values[1])

    def __getstate__(self) -> dict[str, Any]:
        return {"_arr": self._arr}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self._arr = state["_arr"]
        self._write_lock = threading.Lock()


class LogRing:
    """A bounded single-producer / single-consumer ring of fixed-width float64 rows in shared memory."""

    def __init__(self, ctx: BaseContext, rows: int) -> None:
        self.capacity = rows
        self._data = ctx.Array("d", rows * WIDTH, lock=False)
        self._head = ctx.Value("q", 0, lock=False)
        self._tail = 0
        self._view: FloatArray | None = None

    def _rows(self) -> FloatArray:
        if self._view is None:
            self._view = np.frombuffer(self._data, dtype=np.float64).reshape(self.capacity, WIDTH)  # type: ignore[call-overload]
        return self._view

    def push(self, row: FloatArray) -> None:
        """Append one row (producer side)."""
        head = int(self._head.value)
        self._rows()[head % self.capacity] = row
        self._head.value = head + 1

    def drain(self) -> LoopLog:
        """Every row since the last drain (consumer side)."""
        head = int(self._head.value)
        dropped = max(0, head - self._tail - self.capacity)
        start = self._tail + dropped
        idx = np.arange(start, head) % self.capacity
        rows = self._rows()[idx].copy()
        self._tail = head
        return LoopLog(rows=rows, dropped=dropped)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_view"] = None
        return state


# ---------------------------------------------------------------------- the loop body
def _event_kinds(events: Sequence[object] | None) -> tuple[list[str], list[str]]:
    kinds, details = [], []
    for e in events or ():
        kinds.append(str(getattr(e, "kind", e)))
        details.append(str(getattr(e, "detail", "")))
    return kinds, details


def run_loop(spec: LoopSpec, goal: GoalSlot, ring: LogRing, stop: StopFlag, out: Outbox,
             realtime_priority: int | None = None, own_process: bool = False) -> None:
    """The loop body (thread or process): runs until ``stop`` is set or something fails; reports on ``out``
    (:data:`LoopMessage`: a :class:`LoopReady`, the :class:`LoopEvent` s, a :class:`LoopDone`).

    After the first cycle the calling thread gets ``realtime_priority`` and the process a :class:`LowLatency`
    section (CPU latency request 0 µs, short GIL switch interval; with ``own_process`` also the robot client's own
    threads at nice −10 with normal scheduling: :func:`follow.live.realtime.relax_helper_threads`). All is undone
    before the stop is sent: a stop that waits inside the client on a stalled link must not starve the client's
    own threads.
    """
    robot: Robot | None = None
    raised = False
    low_latency = LowLatency()
    reason, fault_t = "stopped", None
    error: ErrorPayload | None = None
    cycles, stop_sent = 0, None
    cpu_clock = time.process_time if own_process else time.thread_time
    cpu0, wall0 = cpu_clock(), time.monotonic()
    try:
        robot = spec.robot_factory()
        state = robot.state()
        if spec.start_q_rad is not None:
            move_to = getattr(robot, "move_to", None)
            if move_to is None:
                raise DeviceError(f"{type(robot).__name__} cannot move to the start joints", "start without it")
            log.info("moving to the start joints %s rad at %.2f rad/s", list(spec.start_q_rad), spec.move_speed_rad_s)
            state = move_to(np.asarray(spec.start_q_rad, dtype=np.float64), spec.move_speed_rad_s,
                            spec.move_accel_rad_s2)
        planner = spec.planner_factory(state)
        envelope = spec.envelope_factory(state)
        period_s = robot.control_period_s
        if own_process:
            # what the factories imported and built (numba, pinocchio, the robot client) joins the frozen generation:
            # a full collection scanning it would take tens of ms in a cycle
            gc.collect()
            gc.freeze()
            if realtime_priority is not None:
                # before the first command arms the controller's watchdog (locking takes tens of ms); what is mapped
                # now only: locking later mappings too (MCL_FUTURE) was suspected in ur_rtde crashes after a drop
                t0 = time.monotonic()
                locked = lock_memory()
                log.info("control loop process: memory %s (%.0f ms)", "locked" if locked else "not locked",
                         (time.monotonic() - t0) * 1e3)
        out.put(LoopReady(control_period_s=float(period_s), q_rad=tuple(float(v) for v in state.q_rad)))
        cpu0, wall0 = cpu_clock(), time.monotonic()
        t_start = prev_t = time.monotonic()
        fault_t = None
        last_seq, last_target_t, goal_t = 0.0, None, float("nan")
        halted_since: float | None = None
        active: tuple[str, ...] = ()
        row = np.zeros(WIDTH)
        while not stop.is_set():
            t = time.monotonic()
            got = goal.take(last_seq)
            if got is not None:
                last_seq, T_goal, goal_t = got
                planner.set_goal(T_goal, goal_t)
                if T_goal is not None:
                    last_target_t = goal_t
            q_set = planner.update(state.q_rad, t)
            decision = envelope.filter(q_set, t, last_target_t, state.q_rad, state.qd_rad_s)
            sent = robot.command(decision.q_command_rad)
            kinds, details = _event_kinds(decision.events)
            if tuple(kinds) != active and kinds:
                out.put(LoopEvent(t, kinds, details))
            active = tuple(kinds)
            T = state.T_base_tool
            row[0:4] = (t, state.t_s, t - prev_t, time.monotonic() - t)
            row[4:10] = state.q_rad
            row[10:16] = sent
            row[16:19] = T[:3, 3]
            row[19:23] = matrix_to_quat(T[:3, :3])
            row[23:27] = (state.safety_mode, state.runtime_state, float(bool(decision.halted)), goal_t)
            row[27] = getattr(envelope, "arm_delay_s", math.nan)
            row[28] = float(getattr(envelope, "identified_delay_s", None) is not None)
            ring.push(row)
            prev_t = t
            cycles += 1
            if decision.halted:
                halted_since = t if halted_since is None else halted_since
                if spec.halt_stop_s is not None and t - halted_since >= spec.halt_stop_s:
                    reason = "halted"
                    break
            else:
                halted_since = None
            if spec.max_s is not None and t - t_start >= spec.max_s:
                reason = "finished"
                break
            state = robot.wait_cycle()
            if cycles == 1 and realtime_priority is not None:
                scheduling = set_realtime_priority(realtime_priority)
                helpers = relax_helper_threads() if own_process else "shared with the engine"
                low_latency.__enter__()
                raised = True
                log.info("control loop thread: scheduling %s; %s; %s", scheduling, low_latency.describe(), helpers)
    except BaseException as exc:  # every failure ends in a stop; the parent re-raises the FollowError
        reason, error, fault_t = "error", ErrorPayload.of(exc), time.monotonic()
        if not isinstance(exc, FollowError):
            log.exception("control loop failed")
    finally:
        cpu_s, wall_s = cpu_clock() - cpu0, time.monotonic() - wall0
        missed, stopped_t = 0, None
        if raised:  # first: a stop call that busy-waits inside the client (a stalled link) must not starve its threads
            low_latency.__exit__(None, None, None)
            set_normal_priority()
            if own_process:
                restore_helper_threads()
        if robot is not None:
            stop_sent = time.monotonic()
            with contextlib.suppress(Exception):
                robot.stop()
            stopped_t = time.monotonic()
            missed = int(getattr(robot, "missed_cycles", 0))
            with contextlib.suppress(Exception):
                robot.close()
        out.put(LoopDone(reason=reason, error=error, cycles=cycles, missed_cycles=missed, stop_sent_t_s=stop_sent,
                         fault_t_s=fault_t if error else None, stopped_t_s=stopped_t, closed_t_s=time.monotonic(),
                         cpu_s=cpu_s, wall_s=wall_s))


def _process_main(spec: LoopSpec, goal: GoalSlot, ring: LogRing, stop: StopFlag, out: Queue[LoopMessage],
                  realtime_priority: int | None) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the engine, which requests the stop
    gc.freeze()
    run_loop(spec, goal, ring, stop, out, realtime_priority, own_process=True)
    out.close()
    out.join_thread()
    # the robot is stopped and closed and the result delivered: skip interpreter teardown (ur_rtde's destructors
    # would sleep in disconnect() again)
    os._exit(0)


# ---------------------------------------------------------------------- the engine's handle
class ControlLoop:
    """Runs :func:`run_loop` in a process (default) or a thread; the engine's handle on it.

    ``realtime_priority``: SCHED_FIFO priority of the loop thread from its second cycle (falls back to nice −10,
    then normal); None leaves the scheduling alone. It matters on a loaded machine: the loop sleeps most of each
    period and must run the moment its deadline comes.

    Use::

        loop = ControlLoop(spec)
        ready = loop.start()                 # opens the robot inside the loop; raises its open error
        loop.set_goal(T_base_tool, t_s)      # from perception, any thread; t_s = time.monotonic() of the frame
        log = loop.drain()                   # rows for the recorder (call often: the ring is bounded)
        for e in loop.events(): ...          # envelope events as they change
        result = loop.poll()                 # None while running; the LoopResult once it ended
        result = loop.stop()                 # request the stop, wait, return the LoopResult
    """

    def __init__(self, spec: LoopSpec, *, mode: Literal["process", "thread"] = "process", ring_rows: int = 65536,
                 start_method: str = "spawn", realtime_priority: int | None = 20) -> None:
        self.spec = spec
        self.mode = mode
        self.realtime_priority = realtime_priority
        self._ctx: Any = mp.get_context(start_method)
        self.goal = GoalSlot(self._ctx)
        self.ring = LogRing(self._ctx, ring_rows)
        self._stop = self._ctx.Event()
        self._out: Any = self._ctx.Queue() if mode == "process" else queue.Queue()
        self._runner: Any = None
        self._events: list[LoopEvent] = []
        self._result: LoopResult | None = None
        self.info: LoopReady | None = None  # the loop's LoopReady, once it started

    def start(self, timeout_s: float = 60.0) -> LoopReady:
        """Start the loop; wait until the robot is open (returns its control period and joints) or raise."""
        args = (self.spec, self.goal, self.ring, self._stop, self._out)
        if self.mode == "process":
            self._runner = self._ctx.Process(target=_process_main, args=(*args, self.realtime_priority),
                                             name="follow-control", daemon=True)
        else:
            self._runner = threading.Thread(target=run_loop, args=(*args, self.realtime_priority),
                                            name="follow-control", daemon=True)
        self._runner.start()
        deadline = time.monotonic() + timeout_s
        while self.info is None:
            self._pump(block_s=0.05)
            if self._result is not None:
                self._join(5.0)
                self._result.raise_for_error()
                raise DeviceError("the control loop ended before it started", "see the log")
            if time.monotonic() > deadline or (self.mode == "process" and not self._runner.is_alive()
                                               and self._result is None and self._out.empty()):
                self.stop()
                raise DeviceError("the control loop did not start in time", "check the robot connection")
        return self.info

    def set_goal(self, T_base_tool: FloatArray | None, t_s: float) -> None:
        """Publish the newest goal (thread-safe; the loop reads it at its next cycle)."""
        self.goal.put(T_base_tool, t_s)

    def drain(self) -> LoopLog:
        """Rows logged since the previous drain."""
        return self.ring.drain()

    def events(self) -> list[LoopEvent]:
        """Events received since the previous call."""
        self._pump()
        out, self._events = self._events, []
        return out

    @property
    def exitcode(self) -> int | None:
        """The loop process' exit code once it ended (negative: killed by that signal); None in thread mode."""
        if self.mode != "process" or self._runner is None:
            return None
        code = self._runner.exitcode
        return int(code) if code is not None else None

    def poll(self) -> LoopResult | None:
        """The result once the loop ended (by itself or stopped), else None."""
        self._pump()
        return self._result

    @property
    def running(self) -> bool:
        """True while the loop runs."""
        return self.poll() is None and self._runner is not None

    def stop(self, timeout_s: float = 15.0) -> LoopResult:
        """Ask the loop to stop the robot and end; wait for it; return the result (errors are not raised)."""
        self._stop.set()
        deadline = time.monotonic() + timeout_s
        while self._result is None and time.monotonic() < deadline:
            self._pump(block_s=0.05)
            if self._runner is None or (not self._runner.is_alive() and self._out.empty()):
                break
        self._pump()
        self._join(max(0.1, deadline - time.monotonic()))
        if self._result is None:
            self._result = LoopResult("error", DeviceError("the control loop did not report how it ended",
                                                           "check the robot: it may still hold its last target"))
        return self._result

    def __enter__(self) -> ControlLoop:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _join(self, timeout_s: float) -> None:
        if self._runner is not None:
            self._runner.join(timeout_s)
            if self.mode == "process" and self._runner.is_alive():
                self._runner.terminate()
                self._runner.join(1.0)

    def _pump(self, block_s: float = 0.0) -> None:
        """Take the loop's messages off the queue (waiting up to ``block_s`` for the first)."""
        while True:
            try:
                message: LoopMessage = self._out.get(timeout=block_s) if block_s else self._out.get_nowait()
            except (queue.Empty, EOFError, OSError):
                return
            block_s = 0.0
            if isinstance(message, LoopReady):
                self.info = message
            elif isinstance(message, LoopEvent):
                self._events.append(message)
            elif isinstance(message, LoopDone):
                self._result = message.result()
