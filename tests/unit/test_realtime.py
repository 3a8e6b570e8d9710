"""follow.live.realtime: what the OS grants is really in effect, and everything is undone afterwards."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import threading

import pytest

from follow.live.realtime import CPU_LATENCY_DEVICE, LowLatency, set_normal_priority, set_realtime_priority

ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
needs_root = pytest.mark.skipif(not ROOT or not sys.platform.startswith("linux"), reason="needs root on Linux")


def _cpu_latency_us() -> int:
    """The machine's current aggregated PM QoS CPU latency request (µs), read from the device."""
    with open(CPU_LATENCY_DEVICE, "rb") as f:
        raw = f.read(4)
    return int(struct.unpack("i", raw)[0]) if len(raw) == 4 else int(raw.decode().strip(), 16)


def test_switch_interval_is_shortened_inside_and_restored_after() -> None:
    before = sys.getswitchinterval()
    with LowLatency(cpu_latency_us=None, switch_interval_s=0.0003) as low:
        assert sys.getswitchinterval() == pytest.approx(0.0003)
        assert "gil 0.3 ms" in low.obtained
    assert sys.getswitchinterval() == pytest.approx(before)


@needs_root
def test_cpu_latency_request_holds_zero_only_inside() -> None:
    if not os.path.exists(CPU_LATENCY_DEVICE):
        pytest.skip("no PM QoS device on this kernel")
    outside = _cpu_latency_us()
    if outside == 0:
        pytest.skip("another process holds a 0 µs request (a fake controller, cyclictest): nothing to tell apart")
    with LowLatency(switch_interval_s=None) as low:
        assert low.obtained == ["cpu latency 0 us"]
        assert _cpu_latency_us() == 0
    assert _cpu_latency_us() == outside


@needs_root
def test_realtime_priority_is_fifo_for_the_calling_thread_only() -> None:
    seen: dict[str, int | str] = {}

    def body() -> None:
        seen["got"] = set_realtime_priority(7)
        seen["policy"] = os.sched_getscheduler(0)
        seen["priority"] = os.sched_getparam(0).sched_priority
        set_normal_priority()
        seen["after"] = os.sched_getscheduler(0)

    t = threading.Thread(target=body)
    t.start()
    t.join()
    assert seen == {"got": "fifo 7", "policy": os.SCHED_FIFO, "priority": 7, "after": os.SCHED_OTHER}
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the test's own thread was not touched


def test_no_priority_asked_changes_nothing() -> None:
    assert set_realtime_priority(None) == "normal"
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


@needs_root
def test_lock_memory_locks_the_pages_of_the_process() -> None:
    code = ("from follow.live.realtime import lock_memory\n"
            "ok = lock_memory()\n"
            "kb = [int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmLck')][0]\n"
            "print(ok, kb)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True).stdout
    ok, locked_kb = out.split()
    assert ok == "True"
    assert int(locked_kb) > 10_000  # at least the interpreter and numpy are resident and locked
