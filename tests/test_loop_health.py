"""Loop health is part of a bench test's verdict: every step records its loop's cycles,
skipped deadlines, lateness and compute p99 and faults by kind; a step whose loop skipped
more than the plan's `max_skipped_percent` of its deadlines, or lost a frame, is ERROR (an
invalid test), never PASS or FAIL; and the exit status says which (0 pass, 1 fail, 3 error).

The starved loop is the simulated plant's lockstep clock made to stall the daemon's wake-up
now and then (as a loaded machine would), counted here on its own so that the record's
figures are checked against an independent count."""
import json
import threading
import xml.etree.ElementTree as ET

import pytest

from rig.bench.plan import load_plan
from rig.bench.record import exit_status, write_outputs
from rig.bench.runner import PlanRunner, SimulatedOperator
from rig.sim.plant_runner import LockstepClock
from tests.conftest import ROOT

CC = ROOT / "config" / "closed_centre_ehps"


def plan_file(folder, max_skipped=None):
    lines = ['name = "loop health"', f'bench = "{CC / "bench.toml"}"']
    if max_skipped is not None:
        lines.append(f"max_skipped_percent = {max_skipped}")
    lines += ["", "[[steps]]", 'name = "at rest"', f'scenario = "{CC / "scenarios/at_rest.toml"}"',
              'set = ["scenario.duration_s=0.5"]', "[[steps.measures]]",
              'measure = "fault_events"', "max = 0"]
    path = folder / "plan.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


class StarvingClock(LockstepClock):
    """Every `every`-th wake-up of the daemon comes 1.5 periods late (the plant runs on):
    one deadline skipped each time, never a stall the watchdog (20 ms) would trip on."""

    def __init__(self, runner, period_s, every=0):
        super().__init__(runner, period_s)
        self.every = every
        self.sleeps = 0
        self.stalled = []              # the wake-ups that came late, by number

    def sleep_until(self, deadline_s):
        self.sleeps += 1
        if self.every and self.sleeps % self.every == 0:
            self.stall(1.5 * self.period_s)
            self.stalled.append(self.sleeps)
        super().sleep_until(deadline_s)

    @property
    def stalls(self):
        """Late wake-ups that ran a cycle (the last wake-up ends the run instead)."""
        return sum(1 for k in self.stalled if k < self.sleeps)


def run(tmp_path, every=None, max_skipped=None):
    plan = load_plan(plan_file(tmp_path, max_skipped), sim=True)
    clocks = []

    def sim_clock(runner, period_s):
        c = StarvingClock(runner, period_s, every or 0)
        clocks.append(c)
        return c
    out = tmp_path / "out"
    out.mkdir()
    runner = PlanRunner(plan, out, "SN-1", "ci", "hil-3", threading.Event(),
                        SimulatedOperator(), sim_clock=sim_clock)
    record = runner.run()
    write_outputs(plan, record, out, runner.runs)
    return record, clocks[0], out


def test_a_loop_that_keeps_time_passes_and_records_its_figures(tmp_path):
    record, clock, out = run(tmp_path)
    step = record["steps"][0]
    assert step["outcome"] == "pass" and record["verdict"] == "pass"
    loop = step["loop"]
    # every wake-up but the last ran a cycle: 0.5 s at 1 kHz
    assert loop["cycles"] == clock.sleeps - 1 == 499
    assert loop["skipped"] == 0 and loop["skipped_percent"] == 0.0
    assert loop["faults_by_kind"] == {} and loop["lost_frames"] == 0
    # lockstep: no lateness but the histogram's first bin (1 us)
    assert loop["compute_p99_s"] > 0.0 and loop["lateness_p99_s"] <= 1e-6
    assert "loop: 499 cycles, 0 deadlines skipped (0 %)" in (out / "report.html").read_text()
    assert json.loads((out / "record.json").read_text())["steps"][0]["loop"] == loop
    assert exit_status(record["verdict"]) == 0


@pytest.mark.parametrize("every", [4, 50])
def test_a_starved_loop_is_an_invalid_test_not_a_pass(tmp_path, every):
    """One deadline in 4, or in 50 (2 %), skipped: both over the default 0.1 %."""
    record, clock, out = run(tmp_path, every=every)
    step = record["steps"][0]
    loop = step["loop"]
    assert loop["skipped"] == clock.stalls > 0                  # the clock's own count
    deadlines = loop["cycles"] + loop["skipped"]
    assert deadlines == pytest.approx(500, abs=2)
    assert loop["skipped_percent"] == pytest.approx(100 * clock.stalls / deadlines)
    assert step["measures"][0]["outcome"] == "pass"             # the unit was not at fault
    assert step["outcome"] == "error" and record["verdict"] == "error"
    assert step["reason"].startswith(f"invalid test: the loop skipped {clock.stalls} of "
                                     f"{deadlines} deadlines")
    assert "the plan allows 0.1 %" in step["reason"]
    assert exit_status(record["verdict"]) == 3
    case = ET.parse(out / "junit.xml").getroot().find("testcase")
    assert case.find("error") is not None
    assert "invalid test" in (out / "report.html").read_text()


@pytest.mark.parametrize("allowed, outcome", [(2.5, "pass"), (1.5, "error")])
def test_the_plan_says_how_much_skipping_it_allows(tmp_path, allowed, outcome):
    """1 deadline in 50 (2 %) skipped: a valid test where the plan allows 2.5 %, an
    invalid one where it allows 1.5 %."""
    record, clock, _ = run(tmp_path, every=50, max_skipped=allowed)
    assert clock.stalls > 0 and record["steps"][0]["outcome"] == outcome


def test_the_loop_counts_its_faults_by_kind():
    """A sensor frame that stops (a timeout) and a frame with a bad CRC: counted by kind,
    and the total is their sum."""
    from tests.test_loop import Bench, running
    b = Bench()
    try:
        running(b)
        f = b.frames["SENSOR_LOAD"]
        data = bytearray(f.encode_values([0.0], 0))
        data[0] ^= 0xFF                           # the CRC no longer matches
        b.bus.send(__import__("can").Message(arbitration_id=f.frame_id, data=data))
        b.cycle(skip=("SENSOR_LOAD",))
        for _ in range(round(b.setup.bench.limits.sensor_timeout_s * 1000) + 2):
            b.cycle(skip=("SENSOR_LOAD",))
        assert b.loop.faults_by_kind == {"crc": 1, "sensor_timeout": 1}
        assert b.loop.fault_count == 2
    finally:
        b.close()


def test_a_lost_frame_makes_the_step_invalid(tmp_path):
    """The plant's sensor frames dropped for 20 ms (a timeout, then the stream again): the
    step's faults by kind name it, and the step is ERROR however its measures came out."""
    from rig.bench.record import invalid_loop
    health = {"cycles": 1000, "skipped": 0, "skipped_percent": 0.0,
              "faults_by_kind": {"sensor_timeout": 1, "counter_jump": 2, "crc": 1},
              "lost_frames": 3}
    assert invalid_loop(health, 0.1) == ("invalid test: 3 frames lost (counter_jump 2, "
                                         "sensor_timeout 1)")
    assert invalid_loop({**health, "faults_by_kind": {"crc": 1}, "lost_frames": 0}, 0.1) == ""
    assert invalid_loop(health, 0.1, max_lost_frames=3) == ""        # the plan allows 3
    assert invalid_loop(health, 0.1, max_lost_frames=2) == (
        "invalid test: 3 frames lost (counter_jump 2, sensor_timeout 1; the plan allows 2)")


def test_exit_status_for_every_verdict():
    from rig.bench.record import EXIT_STATUS, OUTCOMES
    assert set(EXIT_STATUS) == set(OUTCOMES) - {"not run"}
    assert [exit_status(v) for v in ("pass", "fail", "error", "aborted")] == [0, 1, 3, 3]
