"""Operating-system settings for a real-time thread: scheduling policy, CPU wake-up latency, memory locking, GIL.

Everything here asks the OS for something and accepts a refusal: each function reports what it obtained (for the
log) and never raises, so the control loop runs — less punctually — without root or on another OS.

* :func:`set_realtime_priority` / :func:`set_normal_priority`: SCHED_FIFO for the calling thread (fallback nice −10).
* :func:`set_helper_threads_priority`: SCHED_FIFO for the process' other threads (the robot client's I/O threads),
  so a call that waits on their lock cannot stall behind a preempted normal thread (priority inversion).
* :class:`LowLatency`: for the life of a real-time section, holds the PM QoS CPU latency request at 0 µs
  (``/dev/cpu_dma_latency``, what ``cyclictest`` does: idle CPUs poll instead of entering deep C-states or halting
  the virtual CPU, which cuts wake-up latency) and shortens the GIL switch interval (a thread that needs the GIL
  waits at most this long for another to yield).
* :func:`lock_memory`: ``mlockall`` of what is mapped now, before the real-time part starts.
* :func:`sleep_until`: a coarse sleep, then a short spin, to an absolute deadline.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import struct
import sys
import threading
import time

CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
MCL_CURRENT = 1
DEFAULT_SWITCH_INTERVAL_S = 0.0005  # GIL hand-over bound inside the loop's process (Python's default is 0.005 s)
# sleep_until wakes this early and spins the rest: above the wake-up latency cyclictest measures here with the 0 µs
# CPU latency request (≈ 25 µs typical), and a tenth of a 2 ms period of CPU instead of the fifth a 0.2 ms margin cost
SPIN_MARGIN_S = 1e-4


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


def set_helper_threads_priority(priority: int | None) -> None:
    """SCHED_FIFO ``priority`` for the process' other threads (None: back to normal); never raises."""
    for tid in _other_threads():
        with contextlib.suppress(OSError, AttributeError):
            if priority is None:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))  # type: ignore[attr-defined]
            else:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))  # type: ignore[attr-defined]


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


def sleep_until(deadline_s: float, spin_margin_s: float = SPIN_MARGIN_S) -> None:
    """Sleep until ``time.perf_counter()`` reaches ``deadline_s`` (s): a coarse sleep to ``spin_margin_s`` before it,
    then a spin, so the wake-up is on time to the microsecond while the CPU is mostly free."""
    remaining = deadline_s - time.perf_counter()
    if remaining > spin_margin_s:
        time.sleep(remaining - spin_margin_s)
    while time.perf_counter() < deadline_s:
        pass
