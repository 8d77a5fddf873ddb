"""Clocks and the fixed-rate cycle scheduler. The only place the daemon reads time.

CycleScheduler is pure logic over an injected clock: absolute deadlines (deadline k is
start + k*period, so there is no drift), and on an overrun the missed deadlines are skipped
and counted, never run in a burst (as ros2_control does).
"""
import math
import time


class MonotonicClock:
    """CLOCK_MONOTONIC. sleep_until sleeps to an absolute deadline; CPython's time.sleep
    already sleeps to an absolute monotonic deadline internally, so recomputing
    deadline - now each cycle does not drift.

    With spin_s > 0 it sleeps to spin_s before the deadline and busy-waits the rest: the
    wake-up's own latency (timer expiry, the scheduler) is then paid before the deadline
    instead of after it ([realtime] spin_us). `now` and `sleep` are the time source and
    the sleep (time.monotonic and time.sleep; injected in tests)."""

    def __init__(self, spin_s=0.0, *, now=time.monotonic, sleep=time.sleep):
        self.spin_s = spin_s
        self.now = now
        self._sleep = sleep

    def sleep_until(self, deadline_s):
        now = self.now
        delay = deadline_s - self.spin_s - now()
        if delay > 0:
            self._sleep(delay)
        if self.spin_s > 0:
            while now() < deadline_s:
                pass


class VirtualClock:
    """Time that moves only when told: sleep_until jumps to the deadline. `stall(s)` makes
    the next wake-up that much late (a frozen process, as these VMs do at random)."""

    def __init__(self, start_s=0.0):
        self.t = start_s
        self._stall = 0.0

    def now(self):
        return self.t

    def advance(self, dt_s):
        self.t += dt_s

    def stall(self, seconds):
        self._stall += seconds

    def sleep_until(self, deadline_s):
        self.t = max(self.t, deadline_s) + self._stall
        self._stall = 0.0


class CycleScheduler:
    def __init__(self, period_s, start_s):
        if period_s <= 0:
            raise ValueError("period must be positive")
        self.period_s = period_s
        self.start_s = start_s
        self.index = 1                 # deadline index of the next cycle
        self.overruns = 0              # deadlines skipped because we woke up too late
        self.cycles = 0

    @property
    def deadline_s(self):
        return self.start_s + self.index * self.period_s

    def resume(self, now_s):
        """Start the deadline grid afresh from now_s (after the loop was away on purpose, as
        while reconnecting a bus), keeping the cycle and overrun counts."""
        self.start_s = now_s
        self.index = 1

    def wake(self, now_s):
        """Account for waking at now_s for the deadline slept to. Returns (lateness_s, missed):
        lateness from that deadline (a 50 ms stall reads 50 ms); the deadlines that passed
        meanwhile are skipped and counted, and the cycle runs as the latest one."""
        lateness = now_s - self.deadline_s
        missed = 0
        if lateness >= self.period_s:
            missed = int(math.floor(lateness / self.period_s))
            self.overruns += missed
            self.index += missed
        self.index += 1
        self.cycles += 1
        return lateness, missed
