"""Live view: a Foxglove WebSocket client (the `websockets` package, subprotocol
foxglove.sdk.v1) watches a replay and gets the log's own messages."""
import asyncio
import json
import struct
import threading

import pytest

from rig.errors import RigInputError
from rig.logs.live import LiveSpec
from rig.logs.reader import read_log
from rig.sim.replay import replay
from tests.conftest import STEP, make_setup

websockets = pytest.importorskip("websockets")

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01
TOPICS = ("/rig/sensors", "/rig/commands")


def _watch_replay(out, pace, setup):
    """Run a paced, live replay in a thread; a client subscribes to TOPICS before the first
    cycle (the replay waits for it in on_live) and collects every message until the server
    goes away at the end of the run. Returns (advertised channels, {topic: [(t_ns, obj)]})."""
    url_ready, subscribed = threading.Event(), threading.Event()
    url = {}
    failure = []

    def on_live(u):
        url["url"] = u
        url_ready.set()
        if not subscribed.wait(30):
            raise AssertionError("the client never subscribed")

    def run():
        try:
            replay(setup, out, live=LiveSpec("127.0.0.1", 0), on_live=on_live, pace=pace)
        except BaseException as exc:          # reported by the test below
            failure.append(exc)
            url_ready.set()

    worker = threading.Thread(target=run)
    worker.start()

    async def client():
        assert await asyncio.to_thread(url_ready.wait, 60)
        if failure:
            raise failure[0]
        got = {t: [] for t in TOPICS}
        async with websockets.connect(url["url"], subprotocols=[SUBPROTOCOL]) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            channels = {}
            while not set(TOPICS) <= {c["topic"] for c in channels.values()}:
                msg = json.loads(await asyncio.wait_for(ws.recv(), 30))
                if msg["op"] == "advertise":
                    channels.update({c["id"]: c for c in msg["channels"]})
            by_topic = {c["topic"]: c for c in channels.values()}
            subs = {i: by_topic[t] for i, t in enumerate(TOPICS, start=1)}
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": c["id"]} for i, c in subs.items()]}))
            subscribed.set()
            try:
                while True:
                    m = await asyncio.wait_for(ws.recv(), 30)
                    if isinstance(m, bytes) and m[0] == MESSAGE_DATA:
                        _, sub, t_ns = struct.unpack_from("<BIQ", m)
                        got[subs[sub]["topic"]].append((t_ns, m[13:]))
            except websockets.ConnectionClosed:
                pass                      # the run ended: the writer closed the server
        return channels, got

    try:
        return asyncio.run(client())
    finally:
        subscribed.set()
        worker.join(120)
        if failure:
            raise failure[0]


def _decoder(c):
    """The advertised channel's own decoding: JSON, or CDR by its ros2msg definition
    (mcap-ros2-support, independent of the rig's reader)."""
    if c["encoding"] == "json":
        return json.loads
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory
    dec = DecoderFactory().decoder_for("cdr", Schema(id=1, name=c["schemaName"],
                                                     encoding="ros2msg",
                                                     data=c["schema"].encode()))
    names = [line.split()[1] for line in c["schema"].splitlines()]
    return lambda data: {n: getattr(dec(data), n) for n in names}


@pytest.mark.parametrize("encoding", ["json", "cdr"])
def test_a_websocket_client_receives_the_logs_payloads(tmp_path, encoding):
    out = tmp_path / "live.mcap"
    setup = make_setup(STEP, **{"scenario.duration_s": 0.6, "log.encoding": encoding})
    channels, got = _watch_replay(out, pace=2.0, setup=setup)
    log = read_log(out)
    # the advertised channels are the log's: same topics, its encodings and schemas
    decoders = {}
    # every channel of the log is served, the events as foxglove.Log among them
    assert {c["topic"] for c in channels.values()} == set(log.channels)
    assert {c["schemaName"] for c in channels.values() if c["topic"] == "/rig/log"} == {
        "foxglove.Log"}
    for c in channels.values():
        assert c["topic"] in log.channels
        if encoding == "cdr" and c["topic"] not in ("/rig/events", "/can/rx", "/can/tx",
                                                    "/rig/log"):
            assert c["encoding"] == "cdr" and c["schemaEncoding"] == "ros2msg"
            fields = [line.split()[1] for line in c["schema"].splitlines()]
        else:
            assert c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema"
            fields = json.loads(c["schema"])["properties"]
        assert list(fields) == list(log.channels[c["topic"]].fields)
        decoders[c["topic"]] = _decoder(c)
    got = {t: [(t_ns, decoders[t](m)) for t_ns, m in ms] for t, ms in got.items()}
    for topic in TOPICS:
        times, payloads = map(list, log.rows(topic))
        assert len(times) == 600
        received = got[topic]
        # What the design guarantees: once the server has taken the subscription, every
        # message of the log arrives, in order, as logged (a client this fast is never
        # dropped from). The subscription is sent before the first cycle, but the server
        # takes it asynchronously: the first message or two can go before it (599 seen on
        # a loaded machine). So: a gap-free run of the log's messages to its end, starting
        # within its first half (the subscription's latency is milliseconds; the paced
        # replay runs 1.2 s).
        assert received, topic
        first = times.index(received[0][0])
        assert first < 300, (topic, first)
        assert [t for t, _ in received] == list(times[first:])
        assert [obj for _, obj in received] == list(payloads[first:])


def test_a_port_in_use_is_one_line_and_no_log(tmp_path):
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        out = tmp_path / "x.mcap"
        with pytest.raises(RigInputError) as e:
            replay(make_setup(STEP, **{"scenario.duration_s": 0.1}), out,
                   live=LiveSpec("127.0.0.1", port))
    assert "Address already in use" in str(e.value) and e.value.source == "--live-port"
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("article", ["closed_centre_ehps", "hps_variable_ratio",
                                     "steering_unit_end_stop", "wheel_loader_osp"])
def test_each_article_s_foxglove_layout_is_current_and_plots_what_its_log_holds(article):
    """config/<article>/foxglove.json is what tools/foxglove_layouts.py makes of the
    article now (its DBC's channels, its plans' plots), and every series it plots or
    renders is a topic and field of the article's bench log, read off the log's own
    channels here; each plan step that names a plot has a panel."""
    import tomllib

    pytest.importorskip("foxglove.layouts")
    from rig.config import RigSetup
    from rig.config.articles import default_bench, default_scenario
    from rig.logs import channels as ch
    from rig.logs.layout import layout_paths
    from tests.conftest import ROOT
    from tools.foxglove_layouts import layout_json
    path, text = layout_json(article)
    assert path == ROOT / "config" / article / "foxglove.json"
    assert path.read_text() == text, "stale: run tools/foxglove_layouts.py"
    doc = json.loads(text)
    assert doc["version"] == 1
    bench = default_bench(article)
    fields = {c.topic: set(c.fields) for c in ch.channels_for(RigSetup(bench,
                                                                       default_scenario(bench)))}
    paths, panels = layout_paths(doc)
    assert {"Plot", "StateTransitions", "Log"} <= set(panels)
    for p in paths:
        if p == ch.FOXGLOVE_LOG_TOPIC:
            continue
        topic, field = p.rsplit(".", 1)
        assert field in fields[topic], p
    measured = {p.rsplit(".", 1)[1] for p in paths if p.startswith("/rig/sensors.")}
    assert measured == fields["/rig/sensors"] - {"cycle"}
    titles = json.dumps(doc)
    for plan in (bench.parent / "plans").glob("*.toml"):
        for step in tomllib.loads(plan.read_text())["steps"]:
            if step.get("plot"):
                assert f': {step["name"]}"' in titles, (plan.name, step["name"])


def test_the_events_are_foxglove_log_messages_too(tmp_path):
    """/rig/log holds every event again as foxglove.Log: at the event's log time, its
    timestamp that time, a trip an error and the rest information; its schema has the
    fields of Foxglove's own (foxglove-sdk's protobuf descriptor of foxglove.Log, read
    here)."""
    from foxglove.messages import Log
    from google.protobuf import descriptor_pb2
    from mcap.reader import make_reader

    from rig.logs import channels as ch
    out = tmp_path / "estop.mcap"
    replay(make_setup(STEP, **{"scenario.duration_s": 0.6, "scenario.bench.estop_at_s": 0.3}),
           out)
    log = read_log(out)
    ev, fx = log.topic("/rig/events"), log.topic(ch.FOXGLOVE_LOG_TOPIC)
    assert fx.times_ns == ev.times_ns and len(ev.payloads) >= 3
    for t, e, m in zip(ev.times_ns, ev.payloads, fx.payloads):
        assert m["timestamp"] == {"sec": t // 10**9, "nsec": t % 10**9}
        assert m["message"] == f"{e['detail']} [{e['state']}]"
        assert m["name"] == f"rig.{e['kind']}"
        trip = e["kind"] == "state" and e["detail"].startswith("safe: ") and \
            e["detail"] != "safe: shutdown"
        assert m["level"] == (4 if trip else 2 if e["kind"] in ("state", "operator") else 3)
    assert any(m["level"] == 4 for m in fx.payloads)          # the E-stop's trip
    with open(out, "rb") as fh:
        summary = make_reader(fh).get_summary()
    (schema,) = [summary.schemas[c.schema_id] for c in summary.channels.values()
                 if c.topic == ch.FOXGLOVE_LOG_TOPIC]
    assert schema.name == "foxglove.Log" and schema.encoding == "jsonschema"
    fds = descriptor_pb2.FileDescriptorSet.FromString(Log.get_schema().data)
    (theirs,) = [m for f in fds.file for m in f.message_type if m.name == "Log"]
    assert set(json.loads(schema.data)["properties"]) == {f.name for f in theirs.field}


def test_on_the_bench_the_live_view_gets_the_log_s_unix_times(tmp_path):
    """The writer hands the live view each message with its log time: on the bench the
    loop's time plus the run's offset (Unix ns), the time the MCAP file records, so that
    Foxglove shows the same dates live and from the file; the events' foxglove.Log too."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType

    from rig.logs import channels as ch
    from rig.logs.writer_process import fast_writer_class
    offset = 1_798_000_000_000_000_000
    published = []
    with open(tmp_path / "w.mcap", "wb") as fh:
        w = fast_writer_class()(fh, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        w.start(profile="", library="test")
        sid = w.register_schema(name="t", encoding="jsonschema", data=b"{}")
        ids = [w.register_channel(topic=t, message_encoding="json", schema_id=sid)
               for t in ("/rig/events", ch.FOXGLOVE_LOG_TOPIC)]
        batch = [(0, 5_000_000, ("state", "running", "running", "")),
                 (0, 7_000_000, ("rx_fault", "crc id=0x111", "running", ""))]
        w.add_batch(batch, [ids[0]], [lambda v: b"{}"], [0, 0],
                    lambda i, data, t: published.append((i, t)), offset,
                    (0, 1, ids[1], ch.foxglove_log))
        w.finish()
    assert published == [(0, offset + 5_000_000), (1, offset + 5_000_000),
                         (0, offset + 7_000_000), (1, offset + 7_000_000)]
    with open(tmp_path / "w.mcap", "rb") as fh:
        logged = [(c.topic, m.log_time, m.publish_time)
                  for _, c, m in make_reader(fh).iter_messages()]
    assert sorted(t for _, t, _ in logged) == sorted(t for _, t in published)
    assert {p for _, _, p in logged} == {5_000_000, 7_000_000}      # the loop's own time
