"""The simulated plant as a standalone CAN node on a real (or injected) clock.

`rig plant` runs it against SocketCAN (vcan0), or udp_multicast between processes, so that
daemon and plant are two processes as on a bench. The driver follows the scenario's
profile, repeated. Its valves go safe when commands stop (PlantNode).
"""

from rig.loop.clock import CycleScheduler, MonotonicClock, VirtualClock
from rig.loop.stop import StopRequest
from rig.sim.plant_node import PlantDiverged, PlantNode, diverged_refusal


class PlantRunner:
    def __init__(self, setup, bus, clock=None, command_timeout_s=0.02, tamper=None,
                 tamper_rx=None, stop=None):
        self.setup = setup
        self.clock = clock or MonotonicClock()
        self.node = PlantNode(setup, bus, command_timeout_s, tamper=tamper, tamper_rx=tamper_rx)
        self.k = 0
        self.stop = stop if stop is not None else StopRequest()

    def step(self, now_s):
        """One plant period ending at now_s: take commands, advance, publish sensors."""
        self.node.receive(now_s)
        try:
            self.node.advance(self.k)      # the plant repeats the scenario's profile
        except PlantDiverged as exc:
            # the daemon beside it closes its log on the way out; the run is refused
            raise diverged_refusal(self.setup, f"at t = {self.k * self.setup.period_s:.4f} s "
                                               f"{exc}") from None
        self.node.publish(now_s)
        self.k += 1

    def run(self, duration_s=None):
        clock = self.clock
        start = clock.now()
        sched = CycleScheduler(self.setup.period_s, start)
        self.node.publish(start)
        while not self.stop.is_set():
            clock.sleep_until(sched.deadline_s)
            now = clock.now()
            if duration_s is not None and now - start >= duration_s:
                break
            sched.wake(now)
            self.step(now)
        return sched


class LockstepClock(VirtualClock):
    """A virtual clock that runs the plant for every plant period it passes: the daemon's
    sleep_until(deadline) first steps the plant up to the deadline, so daemon and plant run
    in lockstep in virtual time. stall(s) delays the daemon's next wake-up while the plant
    goes on (a frozen rig computer)."""

    def __init__(self, runner, period_s, start_s=0.0):
        super().__init__(start_s)
        self.runner = runner
        self.period_s = period_s
        self.next_plant = start_s + period_s
        self.hooks = []           # callables(now_s) run after each plant period (fault injection)

    def sleep_until(self, deadline_s):
        target = max(self.t, deadline_s) + self._stall
        self._stall = 0.0
        while self.next_plant <= target + 1e-12:
            self.t = self.next_plant
            self.runner.step(self.t)
            for hook in self.hooks:
                hook(self.t)
            self.next_plant += self.period_s
        self.t = target


class PacedPlantClock(MonotonicClock):
    """The real clock, with the simulated plant run in the daemon's own thread (`rig run
    --sim-plant`): after each sleep, every plant period that has passed is stepped (commands
    in, integrate, sensors out) before the loop wakes. Plant and loop never wait for each
    other's share of the interpreter, as a plant thread beside the loop did; a stall of the
    process delays both, and the plant catches up period by period."""

    def __init__(self, runner, period_s):
        super().__init__()
        self.runner = runner
        self.period_s = period_s
        self.next_plant = None

    def sleep_until(self, deadline_s):
        if self.next_plant is None:                  # the loop's start: first sensors out
            self.runner.node.publish(self.now())
            self.next_plant = deadline_s
        super().sleep_until(deadline_s)
        now = self.now()
        while self.next_plant <= now:
            self.runner.step(self.next_plant)
            self.next_plant += self.period_s
