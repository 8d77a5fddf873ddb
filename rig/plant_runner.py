"""The simulated plant as a standalone CAN node on a real (or injected) clock.

`rig plant` runs it against SocketCAN (vcan0), or udp_multicast between processes, so that
daemon and plant are two processes as on a bench. The driver follows the scenario's
steering-wheel profile, repeated. Its valves go safe when commands stop (PlantNode).
"""
from rig.clock import CycleScheduler, MonotonicClock, VirtualClock
from rig.plant_node import PlantNode


class PlantRunner:
    def __init__(self, setup, bus, clock=None, command_timeout_s=0.02, tamper=None,
                 tamper_rx=None):
        self.setup = setup
        self.clock = clock or MonotonicClock()
        self.node = PlantNode(setup, bus, command_timeout_s, tamper=tamper, tamper_rx=tamper_rx)
        theta, omega = setup.driver_reference()
        self.theta, self.omega = theta.tolist(), omega.tolist()
        self.k = 0
        self.stop_requested = False

    def step(self, now_s):
        """One plant period ending at now_s: take commands, advance, publish sensors."""
        n = len(self.theta)
        i = self.k % n
        self.node.receive(now_s)
        self.node.advance(self.theta[i], self.omega[i])
        self.node.publish(now_s)
        self.k += 1

    def run(self, duration_s=None):
        clock = self.clock
        start = clock.now()
        sched = CycleScheduler(self.setup.period_s, start)
        self.node.publish(start)
        while not self.stop_requested:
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
