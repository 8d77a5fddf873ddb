"""The sweep mode (rig.sim.sweep_mode): the lockstep replay's periods with each frame handed
over as its receiver would take it. Its log must be the lockstep replay's, payload for
payload, on every article and the CAN FD bench; where a frame would be rejected it must run
in lockstep instead; the pieces it stands on (the codec's encode_decoded, the checker's
accept_checked) must keep what the bus path keeps."""
import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rig.canbus.codec import RigCodec
from rig.config import default_bench, default_scenario, known_articles
from rig.logs.compare import compare
from rig.loop.safety import ReceiveChecker
from rig.sim.plant_node import PlantNode
from rig.sim.replay import replay
from rig.sim.sweep_mode import NotNominal, SweepSender, take_commands
from tests.conftest import CONFIG, ROOT, built_once, make_setup

DBCS = sorted(ROOT.glob("config/*/*.dbc"))


def replay_both(setup, tmp_path):
    """The lockstep and the sweep mode's replay of one setup: (results, compare's rows)."""
    a, b = tmp_path / "lockstep.mcap", tmp_path / "sweep.mcap"
    ra = replay(setup, a)
    rb = replay(setup, b, sweep_mode=True)
    return ra, rb, compare(a, b)


def assert_same_run(ra, rb, rows):
    assert rows and all(diff == 0 for _, diff, _ in rows.values()), rows
    assert rows["/can/rx"][0] == ra.cycles and rows["/plant/truth"][0] == ra.cycles
    for name in ("cycles", "plant_sent", "plant_dropped", "loop_accepted", "loop_rejected",
                 "loop_unknown", "loop_sent", "final_state", "fault_count", "oil_ledger"):
        assert getattr(ra, name) == getattr(rb, name), name


CASES = [(a, None) for a in ("closed_centre_ehps", "hps_variable_ratio",
                             "steering_unit_end_stop", "wheel_loader_osp")] + \
    [("closed_centre_ehps", CONFIG / "bench_fd.toml")]


def test_the_cases_are_every_article():
    assert sorted({a for a, _ in CASES}) == sorted(known_articles())


@pytest.mark.parametrize("article, bench", CASES,
                         ids=[a if b is None else f"{a}-fd" for a, b in CASES])
def test_every_article_and_the_fd_bench_log_the_same_in_the_sweep_mode(article, bench,
                                                                       tmp_path):
    bench = bench or default_bench(article)
    setup = make_setup(default_scenario(default_bench(article)), bench)
    ra, rb, rows = replay_both(setup, tmp_path)
    assert (ra.mode, rb.mode, rb.fallback) == ("lockstep", "sweep", "")
    assert rb.final_state == "running"
    assert_same_run(ra, rb, rows)


@pytest.mark.parametrize("bench", ["bench.toml", "bench_fd.toml"])
def test_the_bench_s_safety_inputs_and_a_lost_safety_frame_log_the_same(bench, tmp_path):
    """The E-stop pressed mid-run trips the rig; the safety controller's frame lost times
    out: both come from the checks after the frames, which the two modes share."""
    for i, over in enumerate(({"scenario.bench.estop_at_s": 1.0},
                              {"scenario.bench.frame_lost_at_s": 1.0})):
        setup = make_setup(CONFIG / "scenarios" / "step_10deg.toml", CONFIG / bench,
                           **{"scenario.duration_s": 1.5, **over})
        d = tmp_path / str(i)
        d.mkdir()
        ra, rb, rows = replay_both(setup, d)
        assert rb.mode == "sweep" and rb.final_state == "safe" and rb.fault_count >= 1
        assert_same_run(ra, rb, rows)


def test_a_calibration_in_force_logs_the_same(tmp_path):
    """The bench's calibration between decode and the checks (rig replay --calibration)."""
    import datetime

    from rig.bench.calibration import Calibration, CalibrationEntry
    made = datetime.datetime(2026, 12, 1, tzinfo=datetime.UTC)
    cal = Calibration({"torsion_bar_torque_nm": CalibrationEntry(
        offset=0.3, gain=2.0, made_utc=made, made_by="test", valid_days=90.0)})
    setup = make_setup(**{"scenario.duration_s": 1.0})
    a, b = tmp_path / "lockstep.mcap", tmp_path / "sweep.mcap"
    ra = replay(setup, a, calibration=cal)
    rb = replay(setup, b, calibration=cal, sweep_mode=True)
    plain = replay(setup, tmp_path / "plain.mcap", sweep_mode=True)
    assert rb.mode == "sweep"
    assert_same_run(ra, rb, compare(a, b))
    differs = compare(b, tmp_path / "plain.mcap")["/rig/sensors"][1]
    assert differs > 0 and plain.mode == "sweep"      # the calibration did act


def test_a_frame_the_loop_would_reject_runs_the_replay_in_lockstep(tmp_path):
    """A supply pressure 200 bar above its sensor's: past the DBC signal's 320 bar, which
    the loop rejects frame by frame and then trips on."""
    setup = make_setup(**{"plant.sensor_offsets.supply_pressure_pa": 2.0e7,
                          "scenario.duration_s": 0.3})
    ra, rb, rows = replay_both(setup, tmp_path)
    assert rb.mode == "lockstep"
    assert "SENSOR_PRESSURE" in rb.fallback and "supply_pressure_pa" in rb.fallback
    assert sum(rb.loop_rejected.values()) > 0 and rb.final_state == "safe"
    assert_same_run(ra, rb, rows)
    assert not list(tmp_path.glob("*.partial*"))


def test_the_sweep_mode_refuses_what_needs_frames_on_a_bus(tmp_path):
    setup = make_setup(**{"scenario.duration_s": 0.05})
    for kw in ({"pace": 1.0}, {"tamper": lambda fid, data, t: data}):
        with pytest.raises(ValueError, match="sweep mode"):
            replay(setup, tmp_path / "x.mcap", sweep_mode=True, **kw)
    assert not (tmp_path / "x.mcap").exists()


def test_a_command_out_of_its_range_stops_the_sweep_mode_and_a_status_frame_does_not():
    setup = make_setup()
    node = PlantNode(setup, None)
    sender = SweepSender(setup.codec.sent_by("RIG"))
    status = setup.codec.frame("RIG_STATUS").frame_id
    command = next(iter(sorted(node.command_ids)))
    values = {k: 0.0 for k in setup.codec.by_id[command].keys}
    sender.handed = [(status, {}, ("fault_count",)), (command, values, ())]
    take_commands(node, sender, 0.0)            # the status frame's range is not the node's
    assert sender.handed == [] and not node.commands_safe
    sender.handed = [(command, values, (next(iter(values)),))]
    with pytest.raises(NotNominal, match="command frame"):
        take_commands(node, sender, 0.001)


def frame_values(frame):
    """Hypothesis values for a frame's signals: across their raw ranges and beyond (the
    encoder saturates; out of the DBC range is what decode flags)."""
    out = []
    for _key, _start, _length, _mask, _signed, scale, offset, *_r, rmin, rmax, _n, _u, \
            _f in frame.signals:
        lo, hi = rmin * scale + offset, rmax * scale + offset
        span = hi - lo
        out.append(st.floats(lo - 0.1 * span, hi + 0.1 * span, allow_nan=False))
    return st.tuples(*out)


@pytest.mark.parametrize("dbc", DBCS, ids=[p.stem for p in DBCS])
def test_encode_decoded_is_encode_then_decode(dbc):
    """The bytes are encode_values', the values and the out-of-range keys decode's of those
    bytes, to the bit (struct's 'd' packing compares the floats' bits, -0.0 included)."""
    for frame in RigCodec(dbc).frames:
        check_frame(frame)


def check_frame(frame):
    @settings(max_examples=60, deadline=None)
    @given(values=frame_values(frame), counter=st.integers(0, 31))
    def check(values, counter):
        data, decoded, bad = frame.encode_decoded(values, counter)
        assert data == frame.encode_values(values, counter)
        dec, ctr, crc_ok, dec_bad = frame.decode(data)
        assert crc_ok and ctr == counter & 15
        assert list(decoded) == list(dec) == list(frame.keys)
        bits = struct.Struct(f"<{len(dec)}d").pack
        assert bits(*decoded.values()) == bits(*dec.values())
        assert bad == dec_bad
    check()


def test_encode_decoded_flags_what_decode_flags():
    """Not only in the random draws: a value past the DBC's range, inside the raw range."""
    frame = RigCodec(CONFIG / "closed_centre_ehps.dbc").frame("SENSOR_PRESSURE")
    over = 3.25e7                                  # 325 bar: above 320, below 327.675
    data, decoded, bad = frame.encode_decoded((1.0e7, over, 0.0), 3)
    assert bad == ("right_chamber_pressure_pa",) == frame.decode(data)[3]
    assert math.isclose(decoded["right_chamber_pressure_pa"], over, rel_tol=1e-4)


def test_accept_checked_keeps_what_check_keeps_of_a_frame_in_sequence():
    codec = RigCodec(CONFIG / "closed_centre_ehps.dbc")
    frames = codec.sent_by("PLANT")
    by_check, by_accept = ReceiveChecker(frames, 0.01), ReceiveChecker(frames, 0.01)
    by_check.timed_out.add(frames[0].frame_id)
    by_accept.timed_out.add(frames[0].frame_id)
    for k in range(20):
        for f in frames:
            values = [s[7] for s in f.signals]     # each signal's DBC minimum: in range
            data = f.encode_values(values, k)
            got, fault = by_check.check(f.frame_id, data, 1e-3 * k)
            assert got is not None and fault == ""
            by_accept.accept_checked([(f.frame_id, k & 15, data, got)], 1e-3 * k)
    for name in ("last_counter", "prev_counter", "accepted", "rejected",
                 "consecutive_rejects", "last_ok_s", "timed_out", "interleaved"):
        assert getattr(by_check, name) == getattr(by_accept, name), name


def test_the_kept_bench_values_are_bench_inputs_at_every_time_and_panel():
    """The plant node keeps its safety frame's values between the scenario's bench events
    (PlantNode._bench_values): at every time around and between them, and after each
    change of the panel, they are what bench_inputs works out afresh."""
    events = {"scenario.bench.estop_at_s": 0.5, "scenario.bench.estop_released_at_s": 0.7,
              "scenario.bench.door_open_at_s": 0.9, "scenario.bench.frame_lost_at_s": 1.2}
    node = PlantNode(make_setup(**events), None)
    keys = node.bench_frame.keys
    times = sorted({round(0.001 * k, 3) for k in range(1400)}
                   | {t + d for t in events.values() for d in (-1e-9, -1e-12, 0.0, 1e-12)})
    seen = set()
    for step, t in enumerate(times):
        if step == 300:
            node.work_panel("enable", False)
        if step == 320:
            node.work_panel("enable", True)
        fresh = node.bench_inputs(t)
        want = None if fresh is None else [fresh[k] for k in keys]
        assert node._bench_values(t) == want, t
        seen.add(None if want is None else tuple(want))
    assert len(seen) >= 4 and None in seen          # the events did change them


def test_a_memo_of_an_encoder_gives_what_the_encoder_gives():
    from rig.sim import sweep_mode
    frame = RigCodec(CONFIG / "closed_centre_ehps.dbc").frame("BENCH_SAFETY")
    encode = sweep_mode.memo(frame.encode_decoded)
    inputs = [(a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1)]
    for rounds in range(3):
        for counter in range(40):
            values = list(inputs[(counter * 5 + rounds) % 8])
            assert encode(values, counter) == frame.encode_decoded(values, counter)


def test_a_memo_forgets_past_its_limit(monkeypatch):
    from rig.sim import sweep_mode
    calls = []
    monkeypatch.setattr(sweep_mode, "MEMO_LIMIT", 4)
    encode = sweep_mode.memo(lambda values, counter: calls.append(counter) or (counter,))
    for c in range(6):
        assert encode([1], c) == (c,)
    assert encode([1], 5) == (5,) and len(calls) == 6      # kept since the last clear
    assert encode([1], 0) == (0,) and len(calls) == 7      # forgotten at the clear


def test_a_sweep_replay_s_process_imports_neither_python_can_nor_cantools(tmp_path):
    """What the sweep mode's start saves (python-can's import is a tenth of a replay's
    start-up): no bus, so no python-can; the DBC's description from the cache, so no
    cantools. The versions are looked up by the log's writer process, and they are what this
    process looks up. A replay that falls back to lockstep imports python-can then, as it
    must."""
    import os
    import subprocess
    import sys

    from rig.logs.channels import versions
    from rig.logs.reader import read_log
    code = ("import sys; from rig.config import default_bench, RigSetup, default_scenario,"
            " parse_overrides; from rig.sim.replay import replay;"
            "b = default_bench('closed_centre_ehps');"
            "s = RigSetup(b, default_scenario(b), parse_overrides(['scenario.duration_s=0.05']));"
            "r = replay(s, sys.argv[1], sweep_mode=True);"
            "print(r.mode, 'can' in sys.modules, 'cantools' in sys.modules)")
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"), **built_once())
    runs = [subprocess.run([sys.executable, "-c", code, str(tmp_path / f"{i}.mcap")],
                           env=env, capture_output=True, text=True, check=True).stdout.split()
            for i in range(2)]
    # the first process parses the DBC (cantools, and python-can under it), the second not
    assert runs == [["sweep", "True", "True"], ["sweep", "False", "False"]]
    found = versions()
    for i in range(2):
        assert read_log(tmp_path / f"{i}.mcap").metadata["rig.versions"] == found
