"""The bench test on OpenHTF: each planned step an OpenHTF phase, each measure an OpenHTF
measurement with its validator, the unit's serial the test record's DUT id; OpenHTF's
verdict logic, and its record, which rig.bench.record turns into the run's own. The
runner (rig.bench.runner) does the steps; this module is all the rig says to OpenHTF.
"""
import signal

from rig.bench.plan import now_utc
from rig.bench.record import build_record


def openhtf():
    """OpenHTF, imported quietly: no banner on stdout, and the SIGINT handler it installs
    when imported replaced by whatever was there (the rig's own stop)."""
    previous = signal.getsignal(signal.SIGINT)
    import logging

    import openhtf as htf
    from openhtf.util import console_output
    signal.signal(signal.SIGINT, previous)
    console_output.CLI_QUIET = True
    logging.getLogger("openhtf").setLevel(logging.ERROR)
    return htf


class StepError(Exception):
    """A step that could not give its measures (the log, the tare, the rig): the phase's
    error, its text the record's reason."""


def step_phase(runner, htf, st):
    """The OpenHTF phase of a planned step: its measures as OpenHTF measurements with
    their validators, the runner's step as its body."""
    s = st.spec
    measurements = []
    for m in s.measures:
        meas = htf.Measurement(m.key).doc(m.measure)
        if m.equals is not None:
            meas = meas.equals(m.equals)
        else:
            lo, hi = m.bounds()
            meas = meas.in_range(minimum=lo, maximum=hi)
        measurements.append(meas)

    def phase(test):
        run = runner.run_step(st)
        if run.aborted or runner.stop.is_set():
            runner.aborted = True
            return htf.PhaseResult.STOP
        if run.error:
            raise StepError(run.error)
        for key, value in run.values.items():
            if value is not None:
                test.measurements[key] = value
        return htf.PhaseResult.CONTINUE

    phase.__name__ = f"step_{st.index + 1:02d}"
    phase = htf.measures(*measurements)(phase) if measurements else phase
    return htf.PhaseOptions(name=s.name, stop_on_measurement_fail=s.on_fail == "stop")(
        phase)


def run_plan(runner):
    """Every step of the runner's plan in order, as one OpenHTF test of the unit; returns
    the record (a strict-JSON dict)."""
    htf = openhtf()
    records = []
    test = htf.Test(*[step_phase(runner, htf, st) for st in runner.plan.steps],
                    test_name=runner.plan.file.name,
                    test_description=runner.plan.file.description)
    test.add_output_callbacks(records.append)
    from openhtf.util import configuration
    configuration.CONF.load(station_id=runner.station)
    runner.start_utc = now_utc()
    test.execute(test_start=lambda: runner.dut)
    runner.end_utc = now_utc()
    return build_record(runner, records[0])
