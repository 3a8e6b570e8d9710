"""Pacing in wall time: an absolute-deadline sleep and a fixed-period grid that counts the periods it lost.

Every clock here is ``time.monotonic()`` seconds (on Linux CLOCK_MONOTONIC, the clock ``time.perf_counter`` reads
too), one clock for every process of the machine.

* :func:`sleep_until` sleeps to an absolute deadline with ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)``: the
  thread is off the CPU (and, from Python, off the GIL) until the kernel wakes it, and a wake-up interrupted by a
  signal resumes toward the same deadline instead of drifting. No spin by default: on this kind of VM a thread at
  SCHED_FIFO with the 0 µs CPU latency request wakes ≈ 20–60 µs after its deadline (``python -m bench live`` measures
  it), which is a small part of a 2 ms period, while a spin of that length costs the same share of a core on every
  cycle — CPU that perception, on a 2-core host, needs.
* :class:`PeriodicPacer` keeps a grid of period boundaries: ``wait()`` sleeps to the next one; a cycle that overran
  one or more boundaries counts them in ``missed`` (after the first ``skip_first`` waits, while the caller settles
  its priority) and the grid restarts from the next boundary after now, so a stall never causes a burst of
  catch-up cycles.
* :class:`PacedCycles` gives a robot backend paced by one its ``cycles`` and ``missed_cycles``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
import time

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1
EINTR = 4


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load_clock_nanosleep() -> object | None:
    """libc's ``clock_nanosleep`` (Linux), or None where it is missing (then ``time.sleep`` is used)."""
    if not sys.platform.startswith("linux"):
        return None
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        fn = ctypes.CDLL(name, use_errno=True).clock_nanosleep
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.POINTER(_Timespec)]
    fn.restype = ctypes.c_int
    return fn


_CLOCK_NANOSLEEP = _load_clock_nanosleep()


def sleep_until(deadline_s: float, spin_margin_s: float = 0.0) -> None:
    """Sleep until ``time.monotonic()`` reaches ``deadline_s`` (s), with an absolute-time kernel sleep.

    ``spin_margin_s`` > 0 wakes that much early and busy-waits the rest (s): only for a caller that measured its
    wake-up latency and needs the deadline to the microsecond; it costs that much CPU every call.
    """
    wake_s = deadline_s - spin_margin_s
    if wake_s > time.monotonic():
        fn = _CLOCK_NANOSLEEP
        if fn is not None:
            sec = int(wake_s)
            ts = _Timespec(sec, int((wake_s - sec) * 1e9))
            while fn(CLOCK_MONOTONIC, TIMER_ABSTIME, ctypes.byref(ts), None) == EINTR:  # type: ignore[operator]
                pass
        else:
            remaining = wake_s - time.monotonic()
            if remaining > 0:
                time.sleep(remaining)
    if spin_margin_s > 0:
        while time.monotonic() < deadline_s:
            pass


class PeriodicPacer:
    """A grid of period boundaries in ``time.monotonic()`` seconds (see the module docstring).

    Attributes:
        period_s: the period (s).
        missed: boundaries overrun after the first ``skip_first`` waits.
        waits: how many times :meth:`wait` returned.
    """

    def __init__(self, period_s: float, skip_first: int = 0) -> None:
        if not period_s > 0:
            raise ValueError(f"period must be > 0 s, got {period_s!r}")
        self.period_s = float(period_s)
        self.skip_first = int(skip_first)
        self.missed = 0
        self.waits = 0
        self._deadline_s: float | None = None

    def restart(self) -> None:
        """Start a new grid at the next :meth:`wait` (after a blocking call such as a move to the start joints)."""
        self._deadline_s = None

    def wait(self) -> float:
        """Sleep to the next boundary; return it (s). The first wait after a (re)start lays the grid from now."""
        now = time.monotonic()
        if self._deadline_s is None:
            self._deadline_s = now
        self._deadline_s += self.period_s
        if now > self._deadline_s:  # overran: count the boundaries lost and restart the grid after now
            lost = int((now - self._deadline_s) / self.period_s) + 1
            if self.waits >= self.skip_first:
                self.missed += lost
            self._deadline_s += lost * self.period_s
        sleep_until(self._deadline_s)
        self.waits += 1
        return self._deadline_s


class PacedCycles:
    """The cycle counts of a robot backend paced by a :class:`PeriodicPacer` in ``self._pacer`` (a mixin: the
    backend sets ``_pacer`` in its ``__init__``). The live loop reads ``missed_cycles`` when it ends."""

    _pacer: PeriodicPacer

    @property
    def cycles(self) -> int:
        """Control periods waited so far (:attr:`PeriodicPacer.waits`)."""
        return self._pacer.waits

    @property
    def missed_cycles(self) -> int:
        """Periods lost to overruns after the pacer's first ``skip_first`` waits (:attr:`PeriodicPacer.missed`)."""
        return self._pacer.missed
