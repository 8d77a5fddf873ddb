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
    for c in channels.values():
        assert c["topic"] in log.channels
        if encoding == "cdr" and c["topic"] not in ("/rig/events", "/can/rx", "/can/tx"):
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


def test_the_shipped_foxglove_layout_plots_signals_the_rig_logs():
    """Every message path of the layout names a topic and field of the article's log."""
    from pathlib import Path

    from rig.logs import channels as ch
    root = Path(__file__).resolve().parents[1]
    layout = json.loads((root / "config/foxglove/closed_centre_ehps_layout.json").read_text())
    fields = {c.topic: set(c.fields) for c in ch.channels_for(make_setup(STEP))}
    paths = []
    for _panel, cfg in layout["configById"].items():
        paths += [p["value"] for p in cfg.get("paths", ())]
        if "topicPath" in cfg:
            assert cfg["topicPath"] in fields
    assert len(paths) >= 15

    def panels(node):
        return [node] if isinstance(node, str) else panels(node["first"]) + panels(node["second"])
    assert sorted(panels(layout["layout"])) == sorted(layout["configById"])
    for p in paths:
        topic, field = p.rsplit(".", 1)
        assert field in fields[topic], p
