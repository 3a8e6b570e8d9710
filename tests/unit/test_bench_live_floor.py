"""bench.live's machine floor: cyclictest's histogram is read right (late = wake-ups over one period)."""

from __future__ import annotations

import shutil

import pytest

from bench.live import CyclicTest, parse_cyclictest

SAMPLE = """# /dev/cpu_dma_latency set to 0us
# Histogram
000018 000001
000040 000490
001999 000002
002000 000003
002001 000001
004350 000002
# Total: 000000501
# Min Latencies: 00018
# Avg Latencies: 00041
# Max Latencies: 04350
# Histogram Overflows: 00002
# Histogram Overflow at cycle number:
# Thread 0: 00017 00230
"""


def test_late_wakeups_are_those_over_one_period_plus_the_overflows() -> None:
    floor = parse_cyclictest(SAMPLE, period_us=2000)
    assert floor is not None
    assert (floor.wakeups, floor.late, floor.max_ms) == (501, 1 + 2 + 2, 4.35)


def test_output_without_the_summary_is_no_floor() -> None:
    assert parse_cyclictest("cyclictest: unknown option\n", 2000) is None


@pytest.mark.skipif(shutil.which("cyclictest") is None, reason="rt-tests (cyclictest) is not installed")
def test_a_real_cyclictest_run_is_parsed() -> None:
    import time

    run = CyclicTest(0.002)
    time.sleep(0.5)
    floor = run.finish()
    assert floor is not None
    assert 150 <= floor.wakeups <= 300  # ≈ 250 wake-ups in 0.5 s at 2 ms
    assert 0.0 < floor.max_ms < 1000.0 and floor.late <= floor.wakeups
