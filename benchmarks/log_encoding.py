"""The log's size and its writer's cost per cycle, JSON against CDR, in one run.

    .venv/bin/python benchmarks/log_encoding.py [--seconds 6] [--rounds 3]

Replays the closed-centre default scenario (the paper's sine) in both encodings, round
after round alternating, and prints, as medians over the rounds:

- the file size, and per hour at the loop's rate (the size scaled by 3600 s over the
  run's length): the whole replay log, and the bench's topics alone (a bench log has no
  /plant/truth), measured by writing those topics' messages again in the writer's way;
- the writer's encoding cost per cycle: every record of the run through the channel's
  encoder (what the writer process does before compression), timed in this process;
- the ratio CDR / JSON of each;
- an estimate of what fewer bytes per value would buy, which the rig does not write: the
  CDR log's bench topics re-encoded with float32 for every float64 field and the CAN frames
  as packed binary records (id, length, data, accepted flag), compressed the writer's way;
- where the bytes of the CDR bench log go: its message index records (16 bytes a message,
  uncompressed, which Foxglove's indexed reader requires) and its chunks; and the numeric
  CDR payloads alone (each topic's messages back to back, zstd at the writer's level, no
  record header, index or CAN frame): what a message per cycle of float64 fields costs
  in any container;
- chunk compression: the replay logs' chunks recompressed at zstd levels 1 (the writer's)
  and 3 (mcap's default): size over raw and time;
- a lossless floor, which no MCAP reader decodes: the same samples in a columnar layout
  (each field's successive values XORed and their bytes shuffled into planes, the CAN
  frames per id and slot likewise, times as second differences), compressed with the best
  of xz -9e and zstd -22: what the samples' own entropy leaves for any lossless layout of
  this family.

No pass/fail: sizes are exact, times as noisy as the machine.
"""
import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BENCH_TOPICS = ("/rig/sensors", "/rig/commands", "/rig/controller", "/rig/loop_timing",
                "/rig/events", "/can/rx", "/can/tx")


def run(encoding, seconds, tmp):
    from benchmarks.log_handoff import replay_records
    from rig.config import RigSetup, parse_overrides
    setup = RigSetup(ROOT / "config/closed_centre_ehps/bench.toml",
                     ROOT / "config/closed_centre_ehps/scenarios/sine_25deg.toml",
                     parse_overrides([f"scenario.duration_s={seconds}",
                                      f'log.encoding="{encoding}"']))
    out = Path(tmp) / f"{encoding}.mcap"
    out.unlink(missing_ok=True)
    channels, records = replay_records(setup, out)
    encoders = [c.encoder(encoding) for c in channels]
    t0 = time.perf_counter()
    for idx, _, values in records:
        encoders[idx](values)
    encode_s = time.perf_counter() - t0
    bench = bench_size(out, Path(tmp) / f"{encoding}-bench.mcap")
    return out.stat().st_size, bench, encode_s / (seconds * setup.bench.loop.rate_hz)


def bench_size(path, out, narrow=None):
    """The size of the log's bench topics alone, written again as the rig's writer does
    (zstd chunks of 1 MiB, the same schemas and encodings); narrow(schema, channel, data)
    -> data re-encodes each message on the way (its schema then not written)."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType

    from rig.logs.writer_process import fast_writer_class
    with open(path, "rb") as fh, open(out, "wb") as oh:
        r = make_reader(fh)
        # the rig's writer class: its chunks at its zstd level
        w = fast_writer_class()(oh, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        w.start()
        ids = {}
        for schema, channel, msg in r.iter_messages(topics=list(BENCH_TOPICS)):
            if channel.id not in ids:
                sid = (w.register_schema(schema.name, schema.encoding, schema.data)
                       if narrow is None else 0)
                ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                     sid)
            data = msg.data if narrow is None else narrow(schema, channel, msg.data)
            w.add_message(ids[channel.id], msg.log_time, data, msg.publish_time,
                          msg.sequence)
        w.finish()
    return out.stat().st_size


def narrower_size(path, out):
    """The bench topics of a CDR log with float32 in place of every float64 (uint32 for the
    integers) and the CAN frames' JSON as packed binary records: (bytes, max relative
    error of a float32 value)."""
    import struct

    import orjson
    fmts = {}
    worst = [0.0]

    def narrow(schema, channel, data):
        if channel.message_encoding == "cdr":
            if channel.id not in fmts:
                types = [ln.split()[0] for ln in schema.data.decode().splitlines()
                         if ln.strip()]
                fmts[channel.id] = ("<" + "".join("d" if t == "float64" else "q"
                                                  for t in types),
                                    "<" + "".join("f" if t == "float64" else "I"
                                                  for t in types))
            wide, narrow_fmt = fmts[channel.id]
            values = struct.unpack(wide, data[4:])
            packed = struct.pack(narrow_fmt, *[v if isinstance(v, float) else v & 0xFFFFFFFF
                                               for v in values])
            for v, n in zip(values, struct.unpack(narrow_fmt, packed)):
                if isinstance(v, float) and v != 0.0:
                    worst[0] = max(worst[0], abs(n - v) / abs(v))
            return data[:4] + packed
        if channel.topic.startswith("/can/"):
            items = orjson.loads(data)["items"]
            body = [struct.pack("<I", len(items))]
            for it in items:
                frame = bytes.fromhex(it["data"])
                body.append(struct.pack("<IB", it["id"], len(frame)) + frame)
                if "accepted" in it:
                    body.append(bytes((it["accepted"],)) + it["fault"].encode())
            return b"\x00\x01\x00\x00" + b"".join(body)
        return data
    return bench_size(path, out, narrow), worst[0]


def index_bytes(path):
    """(bytes of message index records, bytes of chunk records) of an MCAP file."""
    from mcap.records import Chunk, MessageIndex
    from mcap.stream_reader import StreamReader
    index = chunks = 0
    with open(path, "rb") as fh:
        for rec in StreamReader(fh, emit_chunks=True).records:
            if isinstance(rec, MessageIndex):
                index += 9 + 6 + 16 * len(rec.records)       # opcode, length; body
            elif isinstance(rec, Chunk):
                chunks += 9 + 8 * 4 + 4 + len(rec.compression) + 8 + len(rec.data)
    return index, chunks


def bench_messages(path):
    """{(topic, message encoding): [payload]} and {topic: [log time]} of a log's bench
    topics, read once for the measures below."""
    import collections

    from mcap.reader import make_reader
    payloads, times = collections.defaultdict(list), collections.defaultdict(list)
    with open(path, "rb") as fh:
        for _, channel, msg in make_reader(fh).iter_messages(topics=list(BENCH_TOPICS)):
            payloads[(channel.topic, channel.message_encoding)].append(msg.data)
            times[channel.topic].append(msg.log_time)
    return payloads, times


def numeric_payloads(payloads):
    """Bytes of the numeric (CDR) payloads, each topic's compressed alone."""
    import zstandard

    from rig.logs.writer_process import ZSTD_LEVEL
    z = zstandard.ZstdCompressor(level=ZSTD_LEVEL)      # the writer's
    return sum(len(z.compress(b"".join(d))) for (_, enc), d in payloads.items()
               if enc == "cdr")


def chunk_compression(path, levels=(1, 3), repeats=5):
    """{level: (compressed / raw bytes, median ms)} of a log's chunks recompressed at each
    zstd level (the writer's ZSTD_LEVEL, mcap's own default 3)."""
    import zstandard
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader
    chunks = []
    with open(path, "rb") as fh:
        for rec in StreamReader(fh, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                chunks.append(zstandard.decompress(rec.data,
                                                   max_output_size=rec.uncompressed_size))
    raw = sum(map(len, chunks))
    out = {}
    for level in levels:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            size = sum(len(zstandard.compress(c, level=level)) for c in chunks)
            times.append(time.perf_counter() - t0)
        out[level] = (size / raw, statistics.median(times) * 1e3)
    return out


def columnar_floor(payloads, times):
    """Bytes of the bench topics of a CDR log in the columnar layout described above."""
    import collections
    import lzma

    import numpy as np
    import orjson
    import zstandard

    def best(b):
        return min(len(lzma.compress(b, preset=9 | lzma.PRESET_EXTREME)),
                   len(zstandard.ZstdCompressor(level=22).compress(b)))

    def planes(rows):              # (n, k) unsigned -> XOR with the previous row, byte planes
        x = rows.copy()
        x[1:] ^= rows[:-1]
        return x.view(np.uint8).reshape(len(x), -1).T.tobytes()

    total = 0
    for (topic, encoding), data in payloads.items():
        t = np.array(times[topic], dtype=np.int64)
        total += best(np.concatenate([t[:2], np.diff(t, 2)]).tobytes())
        if encoding == "cdr":
            total += best(planes(np.frombuffer(b"".join(d[4:] for d in data),
                                               dtype=np.uint64).reshape(len(data), -1)))
        elif topic.startswith("/can/"):
            slots = collections.defaultdict(list)
            for d in data:
                for i, item in enumerate(orjson.loads(d)["items"]):
                    slots[(i, item["id"])].append(bytes.fromhex(item["data"]).ljust(64, b"\0")
                                                  + bytes((int(item.get("accepted", 1)),)))
            for rows in slots.values():
                total += best(planes(np.frombuffer(b"".join(rows), dtype=np.uint8)
                                     .reshape(len(rows), -1)))
        else:
            total += best(b"".join(data))
    return total


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    rows = {"json": [], "cdr": []}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.rounds):
            for enc in ("json", "cdr"):
                rows[enc].append(run(enc, args.seconds, tmp))
        narrower, worst = narrower_size(Path(tmp) / "cdr.mcap", Path(tmp) / "narrow.mcap")
        # the last round's CDR bench log (sizes are the same every round)
        index, chunks = index_bytes(Path(tmp) / "cdr-bench.mcap")
        payloads, times = bench_messages(Path(tmp) / "cdr-bench.mcap")
        floor = columnar_floor(payloads, times)
        numeric = numeric_payloads(payloads)
        levels = {enc: chunk_compression(Path(tmp) / f"{enc}.mcap") for enc in ("json", "cdr")}
    med = {e: [statistics.median(r[i] for r in rows[e]) for i in range(3)] for e in rows}
    per_hour = 3600.0 / args.seconds
    print(f"closed-centre sine, {args.seconds:g} s at 1 kHz, {args.rounds} rounds (medians)")
    print(f"{'':24} {'JSON':>12} {'CDR':>12} {'CDR/JSON':>9}")
    for label, i, scale, _unit in (("replay log, MB/hour", 0, per_hour / 1e6, ""),
                                  ("bench topics, MB/hour", 1, per_hour / 1e6, ""),
                                  ("encode, us/cycle", 2, 1e6, "")):
        j, c = med["json"][i] * scale, med["cdr"][i] * scale
        print(f"{label:24} {j:12.2f} {c:12.2f} {c / j:9.2f}")
    j, c = med["json"][1] * per_hour * 24 / 1e9, med["cdr"][1] * per_hour * 24 / 1e9
    print(f"{'bench topics, GB/day':24} {j:12.2f} {c:12.2f}")
    n = narrower * per_hour / 1e6
    json_bench = med["json"][1]
    print(f"not written by the rig, an estimate: the bench topics with float32 values and "
          f"binary CAN frames {n:.2f} MB/hour, {narrower / json_bench:.2f} of JSON's "
          f"(float32's largest relative error here {worst:.1e})")
    print(f"the CDR bench log: message indexes {index / 1e3:.0f} kB "
          f"({index / json_bench:.2f} of JSON's bench log), chunks {chunks / 1e3:.0f} kB "
          f"({chunks / json_bench:.2f})")
    print(f"the CDR numeric payloads alone, per topic: {numeric / 1e3:.0f} kB "
          f"({numeric / json_bench:.2f} of JSON's bench log)")
    for enc, by_level in levels.items():
        print(f"chunk compression, {enc} replay log: " + "; ".join(
            f"zstd {lvl}: {ratio:.3f} of raw, {ms:.1f} ms" for lvl, (ratio, ms) in by_level.items()))
    print(f"lossless floor, columnar (no MCAP reader decodes it): {floor / 1e3:.0f} kB, "
          f"{floor * per_hour / 1e6:.2f} MB/hour, {floor / json_bench:.2f} of JSON's")


if __name__ == "__main__":
    main()
