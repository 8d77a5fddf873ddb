"""`rig test PLAN.toml --dut SERIAL`: a test plan run against one unit, a verdict per step,
and a record that traces it.

A plan (TOML) names its article's bench and a list of steps:

    name = "boost-curve conformity"
    bench = "../bench.toml"                     # relative to the plan file
    [[steps]]
    name = "zero the torque sensor"
    kind = "tare"                               # scenario (default) | manual | tare
    signals = ["torsion_bar_torque_nm"]
    [[steps]]
    name = "boost curve, slow ramp"
    scenario = "../scenarios/ramp.toml"
    set = ["scenario.duration_s=3.0"]           # --set overrides for this step
    on_fail = "stop"                            # continue (default) | stop: the rig safe
    [[steps.measures]]
    measure = "load_pressure_at_torque_bar"     # rig/studies/measures.py
    torque_nm = 2.0
    branch = "rising"
    ref = 30.0                                  # within tol of ref; or min / max / equals
    tol = 3.0

Steps run one after the other on the bench (`BenchDaemon` on the real clock and the
bench's bus) or, with --sim, against the simulated plant in lockstep (the same daemon on a
virtual bus, its clock stepping the plant: no waiting) — the same plan, the same measures
and the same verdict logic, which is OpenHTF's: each step is an OpenHTF phase, each
measure an OpenHTF measurement with its validator, the unit's serial the test record's DUT
id. From that record the run's folder is written: a log per step, `record.json`,
`junit.xml` and a self-contained `report.html` (rig/bench/report.py).

- **scenario** step: the scenario's profile. Where a steering robot drives it
  (the article's DRIVES_PROFILE) it runs unattended; otherwise it is the operator's part:
  the step's instruction (or the scenario's) is shown and the step's clock starts when the
  operator confirms (on the simulated plant its driver does it). Confirming is the
  operator's enable request for that step.
- **manual** step: an instruction and a duration, the rig enabled; on the simulated plant
  the step's scenario (default: the article's `scenarios/at_rest.toml`) stands in for the
  operator.
- **tare** step: zero offsets at rest (rig.bench.calibration), the rig armed and never enabled;
  the new offsets are in force for every later step, written to the run's folder
  (`calibration.toml`), and in the record.

Everything is validated before a step runs (every step's configuration, scenario,
measures, limits): a bad plan is one line, exit 2, nothing run.
"""
import select
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from rig.bench.plan import now_utc
from rig.bench.record import StepResult, loop_health
from rig.errors import RigInputError, one_line


# -- the operator ---------------------------------------------------------------------------
def operator_lines(stdin, stop):
    """The lines an operator's input gives while no stop is asked (polled every 0.2 s, so
    that a stop signal ends the wait), then "" at its end; None when the input fails or a
    stop ends the wait."""
    while not stop.is_set():
        try:
            ready, _, _ = select.select([stdin], [], [], 0.2)
        except (OSError, ValueError):
            yield None
            return
        if ready:
            line = stdin.readline()
            yield line
            if line == "":
                return
    yield None


class ConsoleOperator:
    """The operator at the bench's terminal: an instruction is shown, Enter confirms (the
    step's clock starts then), `a` aborts the plan, as does the end of the input or a stop
    signal while it waits."""

    def __init__(self, stop, stdin=None, out=None):
        self.stop = stop
        self.stdin = stdin or sys.stdin
        self.out = out or sys.stdout

    def confirm(self, step, instruction):
        self.out.write(f"  operator: {one_line(instruction)}\n  press Enter to start the step "
                       f"(its clock starts then), or a + Enter to abort the plan\n")
        self.out.flush()
        for line in operator_lines(self.stdin, self.stop):
            if line == "":
                self.out.write("  no operator at the console (end of input): aborted\n")
            return bool(line) and line.strip().lower() not in ("a", "abort")
        return False


class ChannelOperator:
    """The operator at a station (rig station), over a machine channel: each instruction goes
    out as a `prompt` event (rig.bench.runner.Events) with its id, and the step waits for
    one JSON line on the input, {"prompt": ID, "answer": "done" | "abort"}. The end of the
    input or a stop signal while it waits aborts the plan, as at the console; a line that is
    not an answer to the open prompt is told so (an `answer_refused` event) and changes
    nothing."""

    def __init__(self, stop, events, stdin=None):
        self.stop = stop
        self.events = events
        self.stdin = stdin or sys.stdin
        self._ids = iter(range(1, 1 << 30))

    def confirm(self, step, instruction):
        import json
        prompt = next(self._ids)
        self.events.emit("prompt", prompt=prompt, step=step, instruction=instruction)
        for line in operator_lines(self.stdin, self.stop):
            if line is None:
                return False
            if line == "":
                self.events.emit("answer", prompt=prompt, answer="abort",
                                 why="the station's channel closed")
                return False
            try:
                answer = json.loads(line, parse_constant=lambda c: None)
            except (ValueError, RecursionError):
                answer = None
            if not isinstance(answer, dict) or answer.get("prompt") != prompt \
                    or answer.get("answer") not in ("done", "abort"):
                self.events.emit("answer_refused", prompt=prompt,
                                 why=f'expected {{"prompt": {prompt}, "answer": "done" | '
                                     f'"abort"}}')
                continue
            self.events.emit("answer", prompt=prompt, answer=answer["answer"])
            return answer["answer"] == "done"
        return False


class Events:
    """The run told as it goes, one strict-JSON object a line (`rig test --json-lines`): what
    a station shows of a plan while it runs. Every event has `event` (its kind) and `t_utc`;
    the kinds: plan (the steps and their measures' limits), step (running, measured,
    aborted), prompt and answer (ChannelOperator), measure (a value, its unit, limit and
    outcome by its limit), progress (a console line), verdict, stored. stream: where they go
    (None: nowhere)."""

    def __init__(self, stream=None):
        self.stream = stream

    def emit(self, kind, **fields):
        if self.stream is None:
            return
        from rig.strict_json import dumps
        try:
            self.stream.write(dumps({"event": kind, "t_utc": now_utc(), **fields}) + "\n")
            self.stream.flush()
        except (OSError, ValueError):
            pass                        # a station that went away stops no plan


def measure_event(step_index, m, value, reason):
    """A `measure` event's fields: the value as the record has it, its unit, its limit and
    its outcome by the limit (the step's outcome, which also weighs the loop's health, is
    the verdict's)."""
    from rig.results.record_in import measure_unit
    from rig.studies.measures import meets_limit
    outcome = None if value is None else ("pass" if meets_limit(value, m.limit()) else "fail")
    return {"index": step_index, "key": m.key, "measure": m.measure, "value": value,
            "unit": measure_unit(m.measure), "limit": m.limit(), "limit_text": m.limit_text(),
            "outcome": outcome, "reason": reason}


class SimulatedOperator:
    """--sim: the simulated plant's driver does the operator's part; nothing waits."""

    def __init__(self, out=None):
        self.out = out or sys.stdout

    def confirm(self, step, instruction):
        self.out.write(f"  operator (the simulated driver): {one_line(instruction)}\n")
        return True


# -- running a step -------------------------------------------------------------------------
_channels = iter(range(10 ** 9))


@dataclass
class StepRun:
    log: Path | None = None
    start_utc: str = ""
    end_utc: str = ""
    final_state: str = ""
    fault_count: int = 0
    ended_on: str = ""
    aborted: bool = False
    values: dict = field(default_factory=dict)
    reasons: dict = field(default_factory=dict)
    offsets: dict = field(default_factory=dict)
    error: str = ""
    read: object = field(default=None, repr=False)     # the log as read for the measures
    loop: dict | None = None                        # loop_health() of its run


class PlanRunner:
    """Runs a validated Plan; see the module docstring (the bench's --interface/--channel
    overrides are already in the steps' setups). realtime: apply [realtime] (the bench)."""

    def __init__(self, plan, out_dir, dut, operator_name, station, stop, operator,
                 calibration=None, realtime=False, progress=None, control_dir=None,
                 sim_clock=None, rework=None, events=None, sim_bus="lockstep"):
        import uuid
        self.plan = plan
        # the run's identity in every results store it reaches (rig.results), and why the
        # unit came back, for a retest after rework (rig test --rework)
        self.run_id = str(uuid.uuid4())
        self.rework = rework
        # --sim: the clock the daemon and the simulated plant share, made per step as
        # sim_clock(plant runner, period s) (rig.sim.plant_runner.LockstepClock by default)
        self.sim_clock = sim_clock
        # --sim: the bus between them, "lockstep" (rig.canbus.lockstep) or python-can's
        # "virtual" (the same frames, order, timestamps and payloads: the tests compare them)
        if sim_bus not in ("lockstep", "virtual"):
            raise ValueError(f"sim_bus {sim_bus!r}: 'lockstep' or 'virtual'")
        self.sim_bus = sim_bus
        self.out = Path(out_dir)
        self.dut, self.operator_name, self.station = dut, operator_name, station
        self.stop = stop
        self.operator = operator
        self.calibration = calibration
        self.calibration_start = calibration
        self.realtime = realtime
        self.progress = progress or (lambda line: None)
        self.events = events or Events()          # the machine channel's (--json-lines)
        self.control_dir = control_dir
        self.runs = {}
        self.aborted = False
        self.start_utc = self.end_utc = ""

    @property
    def unit(self):
        return {"dut": self.dut, "operator": self.operator_name, "station": self.station}

    def _daemon(self, st, log_path, sampler=None, enable=True):
        """The step's BenchDaemon: on the bench's bus and clock, or (--sim) against the
        simulated plant in lockstep, on the lockstep bus (sim_bus)."""
        from rig.bench.daemon import BenchDaemon
        from rig.canbus.canio import open_bus
        setup = st.setup
        # the step's log says what it ran with beside the record: its plan and step, the
        # run's --set and the step's set, the deviation (rig inspect shows them)
        notes = {"plan": self.plan.file.name, "step": st.spec.name,
                 "set": " ".join(list(self.plan.overrides) + list(st.spec.set)) or "none",
                 "deviation": self.plan.deviation or "none"}
        if self.plan.sim:
            notes["sim_bus"] = self.sim_bus          # the bus the metadata's interface became
        kw = dict(duration_s=st.duration_s, install_signals=False, stop=self.stop,
                  auto_enable=enable, calibration=self.calibration, sampler=sampler,
                  unit=self.unit, notes=notes)
        if not self.plan.sim:
            # on the bench a step runs for as long as its profile (hours, for a durability
            # test): the daemon's status line shows where it is
            from rig.bench.operator import StatusConsole
            return BenchDaemon(setup, log_path, realtime=self.realtime,
                               control_dir=self.control_dir, console=StatusConsole(),
                               **kw), (lambda: None)
        import can

        from rig.sim.plant_runner import LockstepClock, PlantRunner
        channel = f"rig-test-{next(_channels)}"
        # the plant and the daemon's loop take turns in one thread (the clock steps the
        # plant before each wake-up; the control socket's threads never touch the bus): the
        # lockstep bus, python-can's virtual bus without its locks, queues and logging
        plant_bus = can.Bus(interface=self.sim_bus, channel=channel, preserve_timestamps=True)
        runner = PlantRunner(setup, plant_bus)
        clock = (self.sim_clock or LockstepClock)(runner, setup.period_s)
        runner.node.publish(0.0)
        sensor_ids = {f.frame_id for f in setup.rig_rx_frames}
        can_cfg = setup.bench.can.model_copy(update={"interface": self.sim_bus,
                                                     "channel": channel})
        daemon = BenchDaemon(setup, log_path, clock=clock, realtime=False,
                             bus_factory=lambda: open_bus(can_cfg, sensor_ids), **kw)
        return daemon, plant_bus.shutdown

    def run_step(self, st):
        """One step: the operator's confirmation where one is needed, the run, the measures.
        Returns a StepRun (never raises for what the rig reports: an error is its reason)."""
        run = self._run_step(st)
        self.events.emit("step", index=st.index, state="ended", aborted=run.aborted,
                         error=run.error, final_state=run.final_state, faults=run.fault_count,
                         loop=run.loop)
        return run

    def _run_step(self, st):
        from rig.bench.calibration import (
            RestSampler,
            read_calibration,
            sensor_spans,
            tare_offsets,
            write_calibration,
        )
        from rig.logs.columns import open_log
        from rig.studies.measures import measure
        run = StepRun()
        self.runs[st.index] = run
        s = st.spec
        if st.instruction is not None and not self.operator.confirm(s.name, st.instruction):
            run.aborted = True
            return run
        if self.stop.is_set():
            run.aborted = True
            return run
        self.events.emit("step", index=st.index, state="running", duration_s=st.duration_s)
        log_path = self.out / f"{st.slug}.mcap"
        sampler = RestSampler(s.signals, s.settle_s) if s.kind == "tare" else None
        daemon, close = self._daemon(st, log_path, sampler, enable=s.kind != "tare")
        run.start_utc = now_utc()
        t0 = time.monotonic()
        self.progress(f"step {st.index + 1}/{len(self.plan.steps)} {s.name}: {s.kind}, "
                      f"{st.duration_s:g} s")
        try:
            summary = daemon.run()
        finally:
            close()
        run.end_utc = now_utc()
        run.log = log_path
        run.final_state, run.fault_count = summary.state_at_end, summary.fault_count
        run.loop = loop_health(summary)
        run.ended_on = summary.ended_on
        if daemon.log_error:
            run.error = f"the log could not be written ({daemon.log_error})"
            return run
        if summary.stopped:
            run.aborted = True
            return run
        if s.kind == "tare":
            if summary.ended_on or not summary.armed:
                run.error = f"the rig did not stay armed during the tare ({summary.verdict()})"
                return run
            try:
                offsets = tare_offsets(sampler.samples, st.setup.bench.calibration.tare_max_std)
            except RigInputError as exc:
                run.error = exc.problem
                return run
            path = self.out / "calibration.toml"
            from rig.bench.calibration import Calibration
            write_calibration(path, self.calibration or Calibration(), offsets,
                              self.operator_name, 1.0)
            self.calibration = read_calibration(path, sensor_spans(st.setup))
            run.offsets = offsets
        log = run.read = open_log(log_path)
        # the measures see the state the step ended in, before the rig was put safe
        result = StepResult(run.final_state, run.fault_count)
        for m in s.measures:
            run.values[m.key], reason = measure(m.measure, log, result, st.setup, **m.args)
            if reason is not None:
                run.reasons[m.key] = reason
            self.events.emit("measure", **measure_event(st.index, m, run.values[m.key],
                                                        reason))
        self.progress(f"step {st.index + 1}/{len(self.plan.steps)} {s.name}: done in "
                      f"{time.monotonic() - t0:.1f} s")
        return run

    # -- OpenHTF ------------------------------------------------------------------------

    def run(self):
        """Every step in order, as an OpenHTF test; returns the record (a strict-JSON
        dict)."""
        from rig.bench.openhtf_adapter import run_plan
        return run_plan(self)


