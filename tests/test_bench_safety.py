"""An E-stop on every bench: every shipped article's DBC has the bench's safety frame, every
simulated plant sends it, and its E-stop puts the rig safe within one period of the frame
that says so; a bench without one runs on a real bus only where its bench file says why
(`bench_io = "none: REASON"`), and then the console and the log say it too."""
import tomllib

import pytest

from rig.config import RigSetup, default_scenario, safety_controller_line
from rig.errors import RigInputError
from rig.logs.reader import read_log
from rig.sim.replay import replay
from tests.adversarial import refused
from tests.conftest import ROOT, make_setup
from tests.test_loop import without_bench_safety

BENCHES = sorted(ROOT.glob("config/*/bench*.toml"))
ESTOP_AT_S = 0.3


@pytest.mark.parametrize("bench", BENCHES, ids=lambda b: f"{b.parent.name}/{b.name}")
def test_every_shipped_bench_has_its_safety_frame_and_its_estop_trips_in_a_period(bench,
                                                                                tmp_path):
    doc = tomllib.loads(bench.read_text())
    assert doc["bench_io"]["frame"] == "BENCH_SAFETY"               # the file says it
    setup = make_setup(default_scenario(bench), bench, **{
        "scenario.duration_s": 0.4, "scenario.bench.estop_at_s": ESTOP_AT_S,
        "operator.auto_enable": True})
    frame = setup.codec.frame("BENCH_SAFETY")
    assert frame.senders == ("BENCH",)
    out = tmp_path / "run.mcap"
    replay(setup, out)
    log = read_log(out)
    period = setup.period_s
    # the plant sent it at its DBC period, from the start
    rx = log.topic("/can/rx")
    n = sum(1 for p in rx.payloads for i in p["items"] if i["id"] == frame.frame_id)
    assert n == pytest.approx(0.4 / frame.cycle_time_s, abs=2)
    states = [(t * 1e-9, e["detail"]) for t, e in zip(log.topic("/rig/events").times_ns,
                                                       log.topic("/rig/events").payloads)
              if e["kind"] == "state"]
    assert any(d == "running" for _, d in states), states
    t_safe = next(t for t, d in states if d == "safe: estop")
    # and rig inspect says so (it counted receive faults only: an E-stop read as none)
    from rig.logs.inspect import summarize
    assert [tr["reason"] for tr in summarize(log)["trips"]] == ["estop"]
    # the first safety frame at or after the press carries it; the rig is safe in the cycle
    # that frame arrives in
    interval = frame.cycle_time_s
    first_frame = ESTOP_AT_S + (-ESTOP_AT_S) % interval
    assert first_frame - 1e-9 <= t_safe <= first_frame + period + 1e-9, (t_safe, states)


def _bench_without_safety(folder, waiver=None):
    """The wheel loader's bench and DBC with no safety frame, in folder (its plant and
    scenarios by absolute path); waiver: its `bench_io = "none: REASON"`."""
    folder.mkdir(parents=True, exist_ok=True)
    src = ROOT / "config" / "wheel_loader_osp"
    text = (src / "bench.toml").read_text()
    text = text[:text.index("[bench_io]")] + text[text.index("[limits]"):]
    if waiver:                               # a top-level key: before the first table
        first_table = text.index("\n[") + 1
        text = text[:first_table] + f'bench_io = "{waiver}"\n\n' + text[first_table:]
    text = text.replace('dbc = "wheel_loader_osp.dbc"',
                        f'dbc = "{without_bench_safety(folder)}"')
    text = text.replace('plant = "plant.toml"', f'plant = "{src / "plant.toml"}"')
    text = text.replace('default_scenario = "scenarios/', f'default_scenario = "{src}/scenarios/')
    p = folder / "bench.toml"
    p.write_text(text)
    return p


def test_a_bench_without_a_safety_frame_runs_on_a_real_bus_only_with_its_reason(tmp_path,
                                                                              capsys):
    bare = _bench_without_safety(tmp_path / "bare")
    s = RigSetup(bare, None, {})
    assert s.bench.safety_io is None
    assert safety_controller_line(s, simulated=True) is None        # the simulated bus
    with pytest.raises(RigInputError, match="no safety controller frame"):
        safety_controller_line(RigSetup(bare, None, {("can", "interface"): "socketcan"}),
                               simulated=False)
    # refused before a bus is opened, in one line naming the bench file
    refused(capsys, ["run", "--config", bare, "--interface", "socketcan", "--channel", "can9",
                     "--duration", "0.1", "--log-dir", tmp_path / "logs"],
            "bench_io: this bench has no safety controller frame", source=str(bare))
    assert not (tmp_path / "logs").exists()
    waived = _bench_without_safety(tmp_path / "waived", "none: a hand-held E-stop on the "
                                                          "valve supply, no PLC")
    line = safety_controller_line(RigSetup(waived, None, {("can", "interface"): "socketcan"}),
                                  simulated=False)
    assert line == ("no bench safety controller (no E-stop the rig reads): a hand-held "
                    "E-stop on the valve supply, no PLC")


@pytest.mark.parametrize("waiver", ["none:", "none: ", "nothing", "none: \x1b[2J ok",
                                    "none: a\nb", "none: " + "x" * 300])
def test_a_waiver_is_none_colon_and_a_printable_reason(tmp_path, waiver):
    with pytest.raises(RigInputError, match='or "none: REASON": why this bench has no'):
        RigSetup(ROOT / "config/wheel_loader_osp/bench.toml", None,
                 {("bench_io",): waiver})


def test_a_waived_bench_s_log_says_so(tmp_path):
    import can

    from rig.bench.daemon import BenchDaemon
    from rig.sim.plant_runner import LockstepClock, PlantRunner
    waived = _bench_without_safety(tmp_path, "none: the bench's E-stop cuts the pump alone")
    setup = RigSetup(waived, default_scenario(waived), {("can", "channel"): "waived-1",
                                                        ("scenario", "duration_s"): 0.05})
    plant_bus = can.Bus(interface="virtual", channel="waived-1", preserve_timestamps=True)
    try:
        runner = PlantRunner(setup, plant_bus)
        clock = LockstepClock(runner, setup.period_s)
        runner.node.publish(0.0)
        BenchDaemon(setup, tmp_path / "run.mcap", clock=clock, duration_s=0.05,
                    install_signals=False, realtime=False).run()
    finally:
        plant_bus.shutdown()
    events = [(e["kind"], e["detail"]) for e in read_log(tmp_path / "run.mcap")
              .topic("/rig/events").payloads]
    assert ("bench_io", "none: the bench's E-stop cuts the pump alone") in events
