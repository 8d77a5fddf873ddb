"""The log's cost per cycle on both sides of the hand-off, this design beside the one before
it (a cycle's records as JSON through the pipe, each message's JSON a dict through orjson),
in alternating rounds of one run.

    .venv/bin/python benchmarks/log_writer.py [--seconds 2] [--rounds 7]

Replays the closed-centre default scenario once, keeps every record the loop handed to the
log, and times, per cycle, as medians over the rounds:

- seal: the loop's side packing a cycle's records for the pipe (McapLog.poll's work);
- read: the writer taking a batch back from the pipe's bytes;
- message JSON: every record through its channel's JSON encoder;
- writer: the writer process's whole work, read and `add_batch` into an MCAP file in memory
  (records, indexes, zstd chunks; this tree's add_batch in both), with this process's own
  heap hidden from the garbage collector (frozen), as the writer process has none of it; and
  the same with the collector off, its share of the writer's time.

No pass/fail: the times are as noisy as the machine; the ratios within a round hold better.
"""
import argparse
import gc
import io
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def previous_design(channels):
    """(seal, read, encoders) as the log did them before MessagePack and msgspec."""
    import orjson
    option = orjson.OPT_SERIALIZE_NUMPY

    def seal(cycle):
        return orjson.dumps(cycle, option=option)[1:-1]

    def batch(parts, n):
        return b"[" + b",".join(parts) + b"]"

    def encoder(ch):
        if ch.item_fields:
            fields = ch.item_fields
            return lambda values: orjson.dumps(
                {"items": [dict(zip(fields, it)) for it in values[0]]}, option=option)
        fields = ch.fields
        return lambda values: orjson.dumps(dict(zip(fields, values)), option=option,
                                           default=float)
    return seal, batch, orjson.loads, [encoder(ch) for ch in channels]


def this_design(channels):
    from rig.logs.handoff import _UNPACK, batch_frame, pack_records
    return (pack_records, lambda parts, n: batch_frame(parts, n)[1], _UNPACK.decode,
            [ch.encoder("json") for ch in channels])


def write_all(batches, read, encoders, channels, gc_off=False):
    """The writer's work on every batch: read it, add it to an MCAP file in memory."""
    from mcap.writer import CompressionType

    from rig.logs.channels import EVENTS, foxglove_log
    from rig.logs.writer_process import fast_writer_class
    fh = io.BytesIO()
    w = fast_writer_class()(fh, chunk_size=1 << 20, compression=CompressionType.ZSTD)
    w.start(profile="", library="benchmark")
    ids = [w.register_channel(topic=c.topic, message_encoding="json", schema_id=0)
           for c in channels]
    log_id = w.register_channel(topic="/rig/log", message_encoding="json", schema_id=0)
    seq = [0] * (len(channels) + 1)
    events = next((i for i, c in enumerate(channels) if c.topic == EVENTS.topic), -1)
    # this process's own heap (the captured records) out of the collector's sight, as a
    # writer process has none of it; the design's own objects stay in sight unless gc_off
    gc.collect()
    gc.freeze()
    if gc_off:
        gc.disable()
    try:
        t0 = time.perf_counter()
        for body in batches:
            w.add_batch(read(body), ids, encoders, seq, None, 0,
                        (events, len(channels), log_id, foxglove_log))
        w.finish()
        return time.perf_counter() - t0
    finally:
        gc.enable()
        gc.unfreeze()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args(argv)
    from benchmarks.log_handoff import captured_cycles
    print(f"replaying {args.seconds:g} s of the default scenario ...", file=sys.stderr)
    _, channels, cycles = captured_cycles(args.seconds)
    n = len(cycles)
    designs = {"before": previous_design(channels), "now": this_design(channels)}
    figures = {d: {k: [] for k in ("seal", "read", "message JSON", "writer")} for d in designs}
    gc_off = []
    batch_cycles = 2000 // max(1, len(cycles[0]))       # the daemon's batch_records
    for r in range(args.rounds):
        print(f"round {r + 1} of {args.rounds}", file=sys.stderr)
        for name, (seal, batch, read, encoders) in designs.items():
            t0 = time.perf_counter()
            parts = [seal(c) for c in cycles]
            figures[name]["seal"].append((time.perf_counter() - t0) / n)
            batches = [batch(parts[k:k + batch_cycles],
                             sum(map(len, cycles[k:k + batch_cycles])))
                       for k in range(0, n, batch_cycles)]
            t0 = time.perf_counter()
            for b in batches:
                read(b)
            figures[name]["read"].append((time.perf_counter() - t0) / n)
            records = [r for c in cycles for r in c]
            t0 = time.perf_counter()
            for idx, _, values in records:
                encoders[idx](values)
            figures[name]["message JSON"].append((time.perf_counter() - t0) / n)
            figures[name]["writer"].append(
                write_all(batches, read, encoders, channels) / n)
            if name == "now":           # the garbage collector's share, apart
                gc_off.append(write_all(batches, read, encoders, channels, True) / n)
    print(f"\nper cycle ({len(cycles[0])} records), median of {args.rounds} rounds, "
          f"{n} cycles")
    print(f"{'':<16}{'before':>10}{'now':>10}{'now/before':>12}")
    for key in figures["now"]:
        b, a = (statistics.median(figures[d][key]) * 1e6 for d in ("before", "now"))
        print(f"{key:<16}{b:>8.2f}us{a:>8.2f}us{a / b:>12.2f}")
    print(f"(the writer now with the garbage collector off: "
          f"{statistics.median(gc_off) * 1e6:.2f} us)")


if __name__ == "__main__":
    main()
