"""End to end: controller loop and plant node exchanging CAN frames on the virtual bus in
lockstep, logged to MCAP and read back."""
import json
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from rig.logs import channels as ch
from rig.logs.reader import read_log
from rig.logs.signals import OSCILLATION_THRESHOLD_BAR, load_pressure_oscillation
from rig.sim.replay import replay
from rig_controllers.closed_centre_ehps import valve as cc_valve
from tests.conftest import CONFIG, STEP, make_setup

PAPER_CASES = {
    "open_centre_prefilter": {"controller.prefilter": "open_centre"},
    "lowpass_50hz": {"controller.prefilter": "lowpass", "controller.prefilter_break_hz": 50.0},
    "lowpass_50hz_flat": {"controller.prefilter": "lowpass", "controller.prefilter_break_hz": 50.0,
                          "controller.boost_curve": "flat"},
    "open_centre_system": {"controller.mode": "open_centre"},
}


@pytest.fixture(scope="module")
def paper_cases(tmp_path_factory):
    out = {}
    d = tmp_path_factory.mktemp("cases")
    for name, over in PAPER_CASES.items():
        path = d / f"{name}.mcap"
        replay(make_setup(**over), path)
        out[name] = load_pressure_oscillation(read_log(path, decode={"/rig/sensors"}))
    return out


@pytest.mark.parametrize("case", ["open_centre_prefilter", "lowpass_50hz_flat",
                                  "open_centre_system"])
def test_paper_cases_that_stay_stable(paper_cases, case):
    t, env, level = paper_cases[case]
    after_start = t > 0.3
    assert env[after_start].max() < OSCILLATION_THRESHOLD_BAR
    assert level.max() > 60.0            # and the manoeuvre did reach high pressure


@pytest.mark.parametrize("delay", ["bench", "none"])
def test_50hz_prefilter_oscillates_at_high_pressure_and_settles_as_it_falls(paper_cases,
                                                                             tmp_path, delay):
    """In the lockstep ideal (no transport delay) the oscillation dies out whenever the
    pressure falls; with the bench's delay it still oscillates at every high-pressure phase,
    and decays slower: the settling check is for the ideal (README, fidelity)."""
    if delay == "bench":
        t, env, level = paper_cases["lowpass_50hz"]
    else:
        path = tmp_path / "ideal.mcap"
        replay(make_setup(**PAPER_CASES["lowpass_50hz"], **{"loop.transport_delay": "none"}),
               path)
        t, env, level = load_pressure_oscillation(read_log(path, decode={"/rig/sensors"}))
    high = (level > 70.0) & (t > 0.3)
    low = (level < 30.0) & (t > 0.3)
    # every high-pressure phase after the first (one per half period of the 1 Hz sine)
    # shows the oscillation
    phases = np.split(np.flatnonzero(high), np.flatnonzero(np.diff(np.flatnonzero(high)) > 1) + 1)
    assert len(phases) >= 8
    assert all(env[ph].max() > OSCILLATION_THRESHOLD_BAR for ph in phases[1:])
    if delay == "bench":
        # the flat boost curve with the same filter oscillates far less
        assert paper_cases["lowpass_50hz_flat"][1].max() < 0.5 * env[high].max()
        return
    # and it dies out whenever the pressure falls
    assert np.median(env[low]) < 0.5 * OSCILLATION_THRESHOLD_BAR


def test_constant_torque_settles_on_boost_curve_and_statics_match_eq1_2(tmp_path):
    """Hold 10 deg against the spring with friction removed: the closed-centre loop brings
    the load pressure onto the boost curve at the measured torque (integral action), and the
    resting rig is the solution of eq 1-2 with the load cylinder as the spring C_rw."""
    over = {"plant.mechanics.column_friction_nm": 0.0, "plant.mechanics.rack_friction_base_n": 0.0,
            "plant.mechanics.rack_friction_per_pa": 0.0}
    setup = make_setup(STEP, **over)
    path = tmp_path / "hold.mcap"
    replay(setup, path)
    log = read_log(path, decode={"/rig/sensors", "/plant/truth"})
    # the settled rig: the last half second's mean (the sensors' noise moves one sample's
    # torque by 0.05 Nm, the boost curve's pressure at it by 0.3 bar)
    tail = log.topic("sensors").payloads[-500:]
    last = {k: float(np.mean([s[k] for s in tail]))
            for k in ("torsion_bar_torque_nm", "load_pressure_pa", "rack_position_m",
                      "load_cylinder_force_n")}
    valve = cc_valve(setup, "original")
    torque = last["torsion_bar_torque_nm"]
    assert last["load_pressure_pa"] == pytest.approx(valve.load_pressure(torque), abs=0.3e5)
    # eq 1-2 at rest, solved by hand: T = K_t (theta - R_t x); p_L(T) A_p + T R_t = C_rw x
    m, h = setup.plant.mechanics, setup.plant.hydraulics
    kt, rt, ap = m.torsion_bar_stiffness_nm_per_rad, m.gear_ratio_rad_per_m, h.piston_area_m2
    crw = setup.plant.tyre.stiffness_n_per_m
    theta = math.radians(setup.scenario.profile.amplitude_deg)

    def residual(x):
        t = kt * (theta - rt * x)
        return valve.load_pressure(t) * ap + t * rt - crw * x
    x_eq = brentq(residual, 0.0, theta / rt)
    t_eq = kt * (theta - rt * x_eq)
    assert last["rack_position_m"] == pytest.approx(x_eq, rel=0.01)
    assert torque == pytest.approx(t_eq, rel=0.01)
    assert last["load_cylinder_force_n"] == pytest.approx(-crw * x_eq, rel=0.01)
    # at rest: over the last 0.5 s the rack dithers by less than one rack-sensor step
    # (2.5 um; the quantised pressure and position signals leave a sub-micron limit cycle)
    xs = [p["rack_position_m"] for p in log.topic("plant/truth").payloads[-500:]]
    assert np.std(xs) < 2.5e-6


def _payloads_without_wall_clock(log):
    out = {}
    for topic, c in log.channels.items():
        drop = ch.WALL_CLOCK_FIELDS.get(topic, ())
        out[topic] = [(t, {k: v for k, v in p.items() if k not in drop})
                      for t, p in zip(c.times_ns, c.payloads)]
    return out


def test_two_replays_give_identical_payloads(tmp_path, default_replay):
    path = tmp_path / "again.mcap"
    replay(make_setup(), path)
    a = _payloads_without_wall_clock(default_replay[1])
    b = _payloads_without_wall_clock(read_log(path))
    assert a.keys() == b.keys()
    for topic in a:
        assert a[topic] == b[topic], topic
    assert default_replay[1].metadata["rig.config"] == read_log(path).metadata["rig.config"]


def test_nothing_lost_every_plant_frame_is_in_the_log(default_replay):
    result, log = default_replay
    logged = {}
    for p in log.topic("/can/rx").payloads:
        for it in p["items"]:
            logged[it["id"]] = logged.get(it["id"], 0) + 1
    assert logged == result.plant_sent
    for fid, n in result.plant_sent.items():
        assert result.loop_accepted[fid] + result.loop_rejected[fid] == n
    sent = {}
    for p in log.topic("/can/tx").payloads:
        for it in p["items"]:
            sent[it["id"]] = sent.get(it["id"], 0) + 1
    assert sent == result.loop_sent
    assert result.final_state == "running"


def test_every_channel_has_a_schema_and_the_run_is_described(default_replay):
    _, log = default_replay
    assert set(log.channels) == {c.topic for c in ch.channels_for(make_setup(), ())} | {
        ch.FOXGLOVE_LOG_TOPIC}
    for c in log.channels.values():
        assert c.fields, c.topic
    assert log.finished
    cfg = log.metadata["rig.config"]
    assert json.loads(cfg["bench.toml"])["controller"]["prefilter"] == "open_centre"
    assert "VERSION" in cfg["dbc"]
    assert {"python-can", "cantools", "mcap", "ehps-rig"} <= set(log.metadata["rig.versions"])


def test_the_logged_versions_are_what_the_metadata_s_parser_reads():
    """rig.logs.channels reads a distribution's version from its metadata's header line
    (without parsing the whole file): for every installed distribution, what
    importlib.metadata's own mail-header parser gives."""
    from importlib.metadata import distributions
    checked = 0
    for dist in distributions():
        assert ch._version(dist) == dist.version, dist.metadata["Name"]
        checked += 1
    assert checked > 20
    v = ch.versions()
    assert v["numpy"] == np.__version__ and v["ehps-rig"] != "not installed"


def test_a_package_whose_metadata_cannot_be_read_leaves_the_other_versions(tmp_path,
                                                                             monkeypatch):
    broken = tmp_path / "numba-9.9.dist-info"
    broken.mkdir()
    (broken / "METADATA").write_bytes(b"Metadata-Version: 2.1\nName: numba\nVersion: \xff\n\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    v = ch.versions()
    assert v["numba"].startswith("unreadable: UnicodeDecodeError")
    assert v["numpy"] == np.__version__ and v["ehps-rig"] != "not installed"


def test_the_log_s_writer_runs_on_the_loop_s_module_path(tmp_path, monkeypatch):
    """The log's writer process imports its code and looks the versions up where the loop's
    process found its packages, not in the working directory first (as `python -m` would):
    there, another checkout's rig/ or a stale package record (a source tree's egg-info) is
    not what the run used. A sys.path entry that is not text is skipped, as imports do."""
    from pathlib import Path

    from rig.logs import writer
    stale = tmp_path / "ehps_rig-0.0.1.dist-info"
    stale.mkdir()
    (stale / "METADATA").write_text("Metadata-Version: 2.1\nName: ehps-rig\nVersion: 0.0.1\n\n")
    (tmp_path / "rig").mkdir()
    (tmp_path / "rig" / "__init__.py").write_text("raise ImportError('another checkout')\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(writer, "_SPARE", [])          # no writer started before the chdir
    monkeypatch.setattr("sys.path", [*__import__("sys").path, Path(tmp_path)])
    replay(make_setup(**{"scenario.duration_s": 0.01}), tmp_path / "r.mcap")
    found = read_log(tmp_path / "r.mcap").metadata["rig.versions"]
    assert found == ch.versions() and found["ehps-rig"] not in ("0.0.1", "not installed")


def test_corrupted_and_dropped_frames_are_rejected_counted_and_logged(tmp_path):
    def tamper(fid, data, now):
        k = int(round(now * 1000))
        if fid == 0x111 and k % 97 == 50:
            return bytes([data[0] ^ 0x01]) + data[1:]      # bit flip: CRC fails
        if fid == 0x110 and k % 89 == 40:
            return None                                     # lost frame: counter jumps
        return data
    setup = make_setup(**{"scenario.duration_s": 1.0})
    path = tmp_path / "faults.mcap"
    result = replay(setup, path, tamper=tamper)
    log = read_log(path)
    n_crc = sum(1 for k in range(1000) if k % 97 == 50)
    n_drop = sum(1 for k in range(1000) if k % 89 == 40)
    assert result.loop_rejected[0x111] == n_crc
    assert result.plant_dropped[0x110] == n_drop
    rx = [it for p in log.topic("/can/rx").payloads for it in p["items"]]
    assert sum(1 for it in rx if it["fault"] == "crc" and not it["accepted"]) == n_crc
    # a lost frame shows as a counter jump on the next one; so does the frame after a
    # rejected one (a rejected frame's counter is not trusted)
    jumps = {fid: sum(1 for it in rx if it["id"] == fid and it["fault"] == "counter_jump"
                      and it["accepted"]) for fid in (0x110, 0x111)}
    assert jumps == {0x110: n_drop, 0x111: n_crc}
    events = [e["detail"] for e in log.topic("/rig/events").payloads]
    assert sum(1 for e in events if e.startswith("crc id=0x111")) == n_crc
    assert result.final_state == "running"     # isolated faults are tolerated


def test_sensor_dropout_trips_the_safe_state(tmp_path):
    def tamper(fid, data, now):
        return None if fid == 0x111 and now >= 0.5 else data
    setup = make_setup(**{"scenario.duration_s": 0.8})
    path = tmp_path / "dropout.mcap"
    result = replay(setup, path, tamper=tamper)
    log = read_log(path)
    assert result.final_state == "safe"
    events = log.topic("/rig/events")
    trip = [(t, e) for t, e in zip(events.times_ns, events.payloads)
            if e["detail"].startswith("safe: sensor_timeout id=0x111")]
    assert len(trip) == 1
    t_trip = trip[0][0] * 1e-9
    timeout = setup.bench.limits.sensor_timeout_s
    assert 0.5 + timeout - 0.002 <= t_trip <= 0.5 + timeout + 0.002
    cmds = log.topic("/rig/commands")
    after = [p for t, p in zip(cmds.times_ns, cmds.payloads) if t * 1e-9 >= t_trip]
    # the run goes on after the trip (the replay's whole scenario), every cycle logged
    end = cmds.times_ns[-1] * 1e-9
    assert len(after) >= round((end - t_trip) / setup.period_s)
    assert all(p["right_meter_in_valve_frac"] == 0.0 and p["right_meter_out_valve_frac"] == 1.0
               and p["load_valve_frac"] == 0.0 for p in after)


def test_lockstep_bus_is_chosen_by_its_interface_string_and_keeps_frames_apart():
    """The replay's bus: python-can finds it by name (entry point); every other bus on the
    channel gets its own copy of each frame, in order, with the sender's timestamp."""
    import can

    from rig.canbus.canio import data_frame
    a = can.Bus(interface="lockstep", channel="lockstep-test")
    b = can.Bus(interface="lockstep", channel="lockstep-test")
    c = can.Bus(interface="lockstep", channel="lockstep-test")
    try:
        assert isinstance(a, can.BusABC) and type(a).__name__ == "LockstepBus"
        sent = [data_frame(0x110 + i, bytes([i] * 8), 0.001 * i) for i in range(3)]
        for m in sent:
            a.send(m)
        assert a.recv(0.0) is None                       # not its own frames
        for bus in (b, c):
            got = [bus.recv(0.0) for _ in range(3)]
            assert [(m.arbitration_id, bytes(m.data), m.timestamp) for m in got] == \
                [(m.arbitration_id, bytes(m.data), m.timestamp) for m in sent]
            assert all(g is not s and g.data is not s.data for g, s in zip(got, sent))
            assert bus.recv(0.0) is None
        got_b = b.recv(0.0)
        assert got_b is None
        b.send(sent[0])
        assert a.recv(0.0).arbitration_id == 0x110 and c.recv(0.0).arbitration_id == 0x110
    finally:
        for bus in (a, b, c):
            bus.shutdown()
    with pytest.raises(can.CanOperationError):
        a.send(sent[0])


def test_a_frame_its_sender_drops_goes_to_one_receiver_uncopied_and_to_others_copied():
    """FrameSender's frames (SentFrame: made for one send, kept by nobody) are handed to the
    first receiver as they are; a second receiver still gets its own copy, and a frame the
    sender may keep (a plain RigFrame) is copied for every receiver."""
    import can

    from rig.canbus.canio import FrameSender, SentFrame, data_frame
    from rig.canbus.codec import RigCodec
    a = can.Bus(interface="lockstep", channel="lockstep-sent")
    b = can.Bus(interface="lockstep", channel="lockstep-sent")
    try:
        codec = RigCodec(CONFIG / "closed_centre_ehps.dbc")
        frame = codec.frame("SENSOR_LOAD")
        sender = FrameSender([frame])
        spy = []
        real_send = a.send
        a.send = lambda m, timeout=None: (spy.append(m), real_send(m))
        data = sender.send(a, frame, (1234.0,), 0.25)
        got = b.recv(0.0)
        assert type(spy[0]) is SentFrame and got is spy[0] and bytes(got.data) == data
        kept = data_frame(0x112, data, 0.5)
        real_send(kept)
        assert b.recv(0.0) is not kept
        c = can.Bus(interface="lockstep", channel="lockstep-sent")
        try:
            sender.send(a, frame, (-5.0,), 0.75)
            first, second = b.recv(0.0), c.recv(0.0)
            assert first is spy[-1] and second is not first and second.data is not first.data
            assert bytes(second.data) == bytes(first.data) and second.timestamp == 0.75
        finally:
            c.shutdown()
    finally:
        a.shutdown()
        b.shutdown()


def test_a_plant_that_reuses_its_output_list_is_logged_period_by_period(tmp_path,
                                                                        monkeypatch):
    """The replay seals its records every few periods: a plant that hands back one list
    changed in place each period still logs each period's own truth, as a plant that
    gives a new list does."""
    setup = make_setup(**{"scenario.duration_s": 0.05})
    make_plant = type(setup).make_plant

    class OneList:
        def __init__(self, plant):
            self._plant, self._out = plant, list(plant.outputs())

        def __getattr__(self, name):
            return getattr(self._plant, name)

        def outputs(self):
            return self._out

        def step(self, *args):
            self._out[:] = self._plant.step(*args)
            return self._out

    fresh = replay(setup, tmp_path / "fresh.mcap")
    monkeypatch.setattr(type(setup), "make_plant", lambda self: OneList(make_plant(self)))
    reused = replay(setup, tmp_path / "reused.mcap")
    assert fresh.cycles == reused.cycles == 50
    a = read_log(tmp_path / "fresh.mcap").channels["/plant/truth"]
    b = read_log(tmp_path / "reused.mcap").channels["/plant/truth"]
    assert len({json.dumps(p, sort_keys=True) for p in a.payloads}) == 50    # they move
    assert b.payloads == a.payloads and b.times_ns == a.times_ns


def test_the_writer_compresses_its_chunks_at_its_own_level(tmp_path):
    """mcap's writer compresses a chunk at zstd's default level; the rig's writer swaps in
    its ZSTD_LEVEL for each of its chunks (and for no other writer): a replay log's chunks
    are that level's output, byte for byte, and mcap's own writer afterwards still
    writes the default's."""
    import zstandard
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    from rig.logs.writer_process import ZSTD_LEVEL

    def chunks(path):
        with open(path, "rb") as fh:
            return [r for r in StreamReader(fh, emit_chunks=True).records
                    if isinstance(r, Chunk)]
    path = tmp_path / "run.mcap"
    replay(make_setup(**{"scenario.duration_s": 0.5}), path)
    found = chunks(path)
    assert found and ZSTD_LEVEL != 3
    for c in found:
        raw = zstandard.decompress(c.data, max_output_size=c.uncompressed_size)
        assert c.data == zstandard.compress(raw, level=ZSTD_LEVEL)
    plain = tmp_path / "plain.mcap"
    with open(plain, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="", library="test")
        sid = w.register_schema(name="s", encoding="jsonschema", data=b"{}")
        cid = w.register_channel(topic="/t", message_encoding="json", schema_id=sid)
        for k in range(200):
            w.add_message(channel_id=cid, log_time=k, publish_time=k, data=b'{"x": %d}' % k)
        w.finish()
    (c,) = chunks(plain)
    raw = zstandard.decompress(c.data, max_output_size=c.uncompressed_size)
    assert c.data == zstandard.compress(raw, level=3)


def test_fast_message_path_writes_the_same_bytes_as_mcaps_own(tmp_path):
    """The log writer's add_batch reaches into mcap's Writer: the same messages written
    with mcap's add_message and with it give byte-identical files, channel 0's written a
    second time on another channel as the events are (as foxglove.Log)."""
    from mcap.writer import CompressionType

    from rig.logs.writer_process import fast_writer_class
    Writer = fast_writer_class()
    rng = np.random.default_rng(5)
    msgs = [(int(rng.integers(0, 3)), 1_000_000 * k + int(rng.integers(0, 999)),
             bytes(rng.integers(0, 256, int(rng.integers(0, 300))).astype(np.uint8)))
            for k in range(20000)]

    def again(log_ns, data):
        return b"again %d " % log_ns + data[:7]
    paths = []
    for fast in (False, True):
        path = tmp_path / f"{fast}.mcap"
        with open(path, "wb") as fh:
            w = Writer(fh, chunk_size=1 << 16, compression=CompressionType.ZSTD)
            w.start(profile="", library="test")
            sid = w.register_schema(name="s", encoding="jsonschema", data=b"{}")
            ids = [w.register_channel(topic=f"/t{i}", message_encoding="json", schema_id=sid)
                   for i in range(4)]
            if fast:
                seq = [0, 0, 0, 0]
                also = (0, 3, ids[3], again)
                for start in range(0, len(msgs), 777):      # batches across chunk ends
                    w.add_batch([(c, t, data) for c, t, data in msgs[start:start + 777]],
                                ids[:3], [bytes] * 3, seq, also=also)
                w.flush()                                   # a chunk ended by flush too
                w.add_batch([(1, 5, b"late")], ids[:3], [bytes] * 3, seq, also=also)
                assert seq[:3] == [sum(c == i for c, _, _ in msgs) + (i == 1) for i in range(3)]
                assert seq[3] == seq[0]
            else:
                seq = [0, 0, 0, 0]
                for c, t, data in msgs:
                    seq[c] += 1
                    w.add_message(channel_id=ids[c], log_time=t, publish_time=t, data=data,
                                  sequence=seq[c])
                    if c == 0:
                        seq[3] += 1
                        w.add_message(channel_id=ids[3], log_time=t, publish_time=t,
                                      data=again(t, data), sequence=seq[3])
                w.flush()
                w.add_message(channel_id=ids[1], log_time=5, publish_time=5, data=b"late",
                              sequence=seq[1] + 1)
            w.finish()
        paths.append(path)
    assert paths[0].read_bytes() == paths[1].read_bytes()
