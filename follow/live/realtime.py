"""Operating-system settings for a real-time thread: scheduling policy, CPU wake-up latency, memory locking, GIL.

Everything here asks the OS for something and accepts a refusal: each function reports what it obtained (for the
log) and never raises, so the control loop runs — less punctually — without root or on another OS.

* :func:`set_realtime_priority` / :func:`set_normal_priority`: SCHED_FIFO for the calling thread (fallback nice −10).
* :func:`set_thread_nice` / :func:`restore_thread_nice`: the live session's own threads at a negative nice.
* :func:`relax_helper_threads` / :func:`restore_helper_threads`: the process' other threads (the robot client's I/O
  threads) at normal scheduling, nice −10 and the default timer slack, so that their 10 kHz socket polling costs
  about half the CPU it costs at SCHED_FIFO while they stay ahead of the engine's normal threads.
* :class:`LowLatency`: for the life of a real-time section, holds the PM QoS CPU latency request at 0 µs
  (``/dev/cpu_dma_latency``, what ``cyclictest`` does: idle CPUs poll instead of entering deep C-states or halting
  the virtual CPU, which cuts wake-up latency) and shortens the GIL switch interval (a thread that needs the GIL
  waits at most this long for another to yield).
* :func:`lock_memory`: ``mlockall`` of what is mapped now, before the real-time part starts.

Pacing (the absolute-deadline sleep and the period grid) lives in :mod:`follow.pacing`.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import struct
import sys
import threading

CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
MCL_CURRENT = 1
DEFAULT_SWITCH_INTERVAL_S = 0.0005  # GIL hand-over bound inside the loop's process (Python's default is 0.005 s)
HELPER_NICE = -10  # the robot client's threads: ahead of the engine's normal threads (see relax_helper_threads)
HELPER_TIMER_SLACK_NS = 50_000  # their sleeps may end 50 µs late: the kernel batches their wake-ups (relax_helper_threads)
DEFAULT_TIMER_SLACK_NS = 50_000  # Linux's default timer slack for a normal thread


def set_realtime_priority(priority: int | None) -> str:
    """Give the calling thread SCHED_FIFO ``priority`` (Linux, needs CAP_SYS_NICE); else try nice −10.

    Returns what was obtained ("fifo 20", "nice -10" or "normal"); never raises.
    """
    if priority is None:
        return "normal"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # type: ignore[attr-defined]
        return f"fifo {priority}"
    except (OSError, AttributeError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, -10)
        return "nice -10"
    except OSError:
        return "normal"


def set_thread_nice(nice: int) -> tuple[int | None, str]:
    """Set the calling thread's nice (Linux: per thread; threads it starts afterwards inherit it).

    The live session gives its perception, capture and recording threads a negative nice, so that they keep the
    camera's rate beside other busy work on the host (a nice −5 thread gets ≈ 3× the CPU share of a nice 0 one
    when they compete). Returns the previous nice (None when it could not be read) and what was obtained, for the
    log ("nice -5", or "nice 0 (nice -5 refused: ...)"); never raises.
    """
    try:
        previous: int | None = os.getpriority(os.PRIO_PROCESS, 0)
    except (OSError, AttributeError):
        return None, "nice unchanged (not supported here)"
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
        return previous, f"nice {nice}"
    except OSError as exc:
        return previous, f"nice {previous} (nice {nice} refused: {exc.strerror}; needs root or CAP_SYS_NICE)"


def restore_thread_nice(previous: int | None) -> None:
    """Give the calling thread back the nice :func:`set_thread_nice` returned (never raises)."""
    if previous is not None:
        with contextlib.suppress(OSError, AttributeError):
            os.setpriority(os.PRIO_PROCESS, 0, previous)


def set_normal_priority() -> None:
    """Back to the default policy for the calling thread (never raises)."""
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # type: ignore[attr-defined]


def _other_threads() -> list[int]:
    """Thread ids of this process except the calling thread (Linux /proc; empty elsewhere)."""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return []
    return [t for t in tids if t != threading.get_native_id()]


def _write_timer_slack(tid: int, slack_ns: int) -> bool:
    """Set thread ``tid``'s timer slack (ns) through ``/proc/<tid>/timerslack_ns`` (Linux ≥ 4.6; needs
    CAP_SYS_NICE for another thread); False when refused."""
    try:
        with open(f"/proc/{tid}/timerslack_ns", "w") as f:
            f.write(str(int(slack_ns)))
        return True
    except OSError:
        return False


def relax_helper_threads(nice: int = HELPER_NICE, timer_slack_ns: int = HELPER_TIMER_SLACK_NS) -> str:
    """For the process' other threads (the robot client's I/O threads): normal scheduling at ``nice`` and a timer
    slack of ``timer_slack_ns``; returns what was obtained, for the log; never raises.

    ur_rtde's two receive threads poll their sockets every 100 µs (``sleep_for(100 µs)`` when no package is there):
    at SCHED_FIFO the kernel honours that to the microsecond (real-time threads get no timer slack), ≈ 10,000
    wake-ups a second each — 0.17 of a core on this kind of VM, as much as the loop itself, and perception starved
    beside it on 2 cores. At normal scheduling with the default 50 µs slack they cost about half of that. They must
    stay prompt: ur_rtde's servoJ waits until the control interface's receive thread has seen the controller ready
    for the next command, so a 0.5 ms slack (a third of the CPU) made the loop miss ≈ 4 % of its periods beside
    ``cyclictest`` (``python -m bench live``), 50 µs none. The negative nice keeps them ahead of the engine's normal
    threads, so neither that wait nor a lock they hold lasts.
    """
    threads = _other_threads()
    niced = slackened = 0
    for tid in threads:
        with contextlib.suppress(OSError, AttributeError):
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))  # type: ignore[attr-defined]
        try:
            os.setpriority(os.PRIO_PROCESS, tid, nice)
            niced += 1
        except OSError:
            pass
        slackened += _write_timer_slack(tid, timer_slack_ns)
    return f"{len(threads)} helper threads: nice {nice} ({niced}), timer slack {timer_slack_ns / 1e3:g} us ({slackened})"


def restore_helper_threads() -> None:
    """Undo :func:`relax_helper_threads`: nice 0 and the default 50 µs timer slack (never raises)."""
    for tid in _other_threads():
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, tid, 0)
        _write_timer_slack(tid, DEFAULT_TIMER_SLACK_NS)


def lock_memory() -> bool:
    """Lock the pages mapped now in RAM (``mlockall(MCL_CURRENT)``; Linux, needs CAP_IPC_LOCK or a high memlock
    limit): the kernel cannot reclaim them, so no major fault (code or data re-read from disk, tens of ms) can stall
    a later cycle. Later mappings are not locked (MCL_FUTURE was suspected in ur_rtde crashes after a dropped link).
    It faults every mapped page in first, which takes tens of ms in a big process: call it before the real-time
    part starts. Returns whether it was granted; never raises."""
    name = ctypes.util.find_library("c")
    if not sys.platform.startswith("linux") or name is None:
        return False
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        return int(libc.mlockall(MCL_CURRENT)) == 0
    except (OSError, AttributeError):
        return False


class LowLatency:
    """Context manager: CPU latency request (0 µs), short GIL switch interval; both undone on exit.

    ``obtained`` lists what the OS granted, e.g. ``["cpu latency 0 us", "gil 0.5 ms"]``.
    """

    def __init__(self, *, cpu_latency_us: int | None = 0,
                 switch_interval_s: float | None = DEFAULT_SWITCH_INTERVAL_S) -> None:
        self.cpu_latency_us = cpu_latency_us
        self.switch_interval_s = switch_interval_s
        self.obtained: list[str] = []
        self._qos_fd: int | None = None
        self._old_switch_s: float | None = None

    def __enter__(self) -> LowLatency:
        if self.cpu_latency_us is not None:
            try:
                fd = os.open(CPU_LATENCY_DEVICE, os.O_WRONLY)
                os.write(fd, struct.pack("i", int(self.cpu_latency_us)))  # held while the fd stays open
                self._qos_fd = fd
                self.obtained.append(f"cpu latency {self.cpu_latency_us} us")
            except OSError:
                self._qos_fd = None
        if self.switch_interval_s is not None:
            self._old_switch_s = sys.getswitchinterval()
            sys.setswitchinterval(self.switch_interval_s)
            self.obtained.append(f"gil {self.switch_interval_s * 1e3:g} ms")
        return self

    def __exit__(self, *exc: object) -> None:
        if self._qos_fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._qos_fd)
            self._qos_fd = None
        if self._old_switch_s is not None:
            sys.setswitchinterval(self._old_switch_s)
            self._old_switch_s = None

    def describe(self) -> str:
        """What was obtained, for the log ("none" when the OS refused everything)."""
        return ", ".join(self.obtained) or "none"

