"""Cycle scheduling on an injected clock: absolute deadlines, overruns skipped and counted."""
import pytest

from rig.loop.clock import CycleScheduler, VirtualClock


def test_deadlines_are_absolute_and_do_not_drift():
    clock = VirtualClock(10.0)
    s = CycleScheduler(0.001, clock.now())
    wake_jitter = [0.0002, 0.0007, 0.0, 0.0004] * 250
    for j in wake_jitter:
        clock.sleep_until(s.deadline_s)
        clock.advance(j)                      # woke up late, but less than a period
        lateness, missed = s.wake(clock.now())
        assert missed == 0 and lateness == pytest.approx(j, abs=1e-9)
    assert s.deadline_s == pytest.approx(10.0 + 1001 * 0.001)
    assert s.overruns == 0 and s.cycles == 1000


def test_overrun_skips_and_counts_missed_cycles_without_burst():
    clock = VirtualClock(0.0)
    s = CycleScheduler(0.001, 0.0)
    clock.sleep_until(s.deadline_s)
    s.wake(clock.now())                       # cycle at 1 ms
    clock.stall(0.0503)                       # a 50 ms stall
    clock.sleep_until(s.deadline_s)           # wakes at 2 ms + 50.3 ms
    lateness, missed = s.wake(clock.now())
    assert missed == 50
    assert lateness == pytest.approx(0.0503, abs=1e-9)
    assert s.overruns == 50
    # the next deadline is the next one on the grid, not a burst of the missed ones
    assert s.deadline_s == pytest.approx(0.053)
    clock.sleep_until(s.deadline_s)
    assert s.wake(clock.now()) == (pytest.approx(0.0, abs=1e-12), 0)


def test_resume_restarts_the_grid_and_keeps_the_counts():
    s = CycleScheduler(0.001, 0.0)
    for k in range(1, 11):
        s.wake(k * 0.001)
    s.wake(0.0155)                           # 4 deadlines missed
    s.resume(2.0)                            # back after a reconnect
    assert s.deadline_s == pytest.approx(2.001)
    assert (s.cycles, s.overruns) == (11, 4)
