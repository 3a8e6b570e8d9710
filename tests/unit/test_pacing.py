"""follow.pacing.PeriodicPacer on a scripted clock: every period since the first wait is either waited for or counted
as missed, overruns in the first ``skip_first`` waits are not counted, and a stall never causes catch-up cycles."""

from __future__ import annotations

import pytest

from follow import pacing


class ScriptedClock:
    """``time.monotonic`` and ``sleep_until`` of a machine whose work between waits takes scripted times (s)."""

    def __init__(self) -> None:
        self.now_s = 100.0
        self.sleeps: list[float] = []

    def monotonic(self) -> float:
        return self.now_s

    def sleep_until(self, deadline_s: float, spin_margin_s: float = 0.0) -> None:
        self.sleeps.append(deadline_s)
        self.now_s = max(self.now_s, deadline_s)


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> ScriptedClock:
    c = ScriptedClock()
    monkeypatch.setattr(pacing.time, "monotonic", c.monotonic)
    monkeypatch.setattr(pacing, "sleep_until", c.sleep_until)
    return c


def test_on_time_cycles_keep_the_grid_and_miss_nothing(clock: ScriptedClock) -> None:
    pacer = pacing.PeriodicPacer(0.002)
    for _ in range(100):
        clock.now_s += 0.0005  # the cycle's work: a quarter of the period
        pacer.wait()
    assert pacer.waits == 100 and pacer.missed == 0
    assert clock.sleeps == pytest.approx([100.0005 + 0.002 * k for k in range(1, 101)], abs=1e-9)


@pytest.mark.parametrize("stall_s", [0.0021, 0.0049, 0.0101, 0.5])
def test_an_overrun_counts_the_lost_periods_and_restarts_after_now(clock: ScriptedClock, stall_s: float) -> None:
    pacer = pacing.PeriodicPacer(0.002)
    pacer.wait()  # lays the grid at 100.0, sleeps to 100.002
    start = clock.sleeps[0] - 0.002
    clock.now_s += stall_s
    pacer.wait()
    clock.now_s += 0.0001
    pacer.wait()
    lost = int(stall_s / 0.002)  # boundaries the stall ran past
    assert pacer.missed == lost
    # every boundary from the grid's start to the last sleep was waited for or counted, none twice
    periods = round((clock.sleeps[-1] - start) / 0.002)
    assert periods == pacer.waits + pacer.missed
    assert clock.sleeps[1] > clock.sleeps[0] + stall_s - 0.002  # the next wake is after the stall: no burst
    assert all(b > a for a, b in zip(clock.sleeps, clock.sleeps[1:], strict=False))


def test_overruns_while_settling_are_not_counted(clock: ScriptedClock) -> None:
    pacer = pacing.PeriodicPacer(0.002, skip_first=2)
    pacer.wait()
    clock.now_s += 0.01  # a slow first cycle (raising the priority, locking memory)
    pacer.wait()
    assert pacer.missed == 0
    clock.now_s += 0.01
    pacer.wait()
    assert pacer.missed == 5


def test_restart_lays_a_new_grid_from_now(clock: ScriptedClock) -> None:
    pacer = pacing.PeriodicPacer(0.002)
    pacer.wait()
    clock.now_s += 3.0  # a blocking move to the start joints
    pacer.restart()
    pacer.wait()
    assert pacer.missed == 0 and clock.sleeps[-1] == pytest.approx(clock.now_s)
    assert clock.sleeps[-1] == pytest.approx(100.002 + 3.0 + 0.002)


def test_a_period_must_be_positive() -> None:
    with pytest.raises(ValueError, match="period"):
        pacing.PeriodicPacer(0.0)
