"""The log's cost per cycle on both sides of the hand-off, this design beside the one before
it (a cycle's records as JSON through the pipe, each message's JSON a dict through orjson),
in alternating rounds of one run.

    .venv/bin/python benchmarks/log_writer.py [--seconds 10] [--rounds 5]

Replays the closed-centre default scenario once, keeps every record the loop handed to the
log, and times, per cycle, as medians over the rounds:

- seal: the loop's side packing a cycle's records for the pipe (McapLog.poll's work);
- read: the writer taking a batch back from the pipe's bytes;
- message JSON: every record through its channel's JSON encoder;
- and this tree's writer process on the byte stream a McapLog sends it for those cycles
  (`python -m rig.logs.writer_process < stream`: set-up, batches, records, indexes, zstd
  chunks, the file), its user and system CPU less that of a one-cycle stream (its start).
  For the writer of another commit, `benchmarks/replay_speed.py --baseline` (its "log
  writer CPU per cycle", start-up included).

No pass/fail: the times are as noisy as the machine; the ratios within a round hold better.
"""
import argparse
import gc
import shutil
import statistics
import sys
import tempfile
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


def captured_stream(channels, cycles, path, stream):
    """The bytes a McapLog sends its writer process for these cycles (set-up, batches at
    the daemon's batch size, the end), written to `stream`; the log itself goes to path."""
    import subprocess

    import rig.logs.writer as writer
    real = writer._spawn_writer
    writer._spawn_writer = lambda: subprocess.Popen(["sh", "-c", f"cat > '{stream}'"],
                                                    stdin=subprocess.PIPE,
                                                    stdout=subprocess.PIPE)
    try:
        with writer.McapLog(path, channels, {}) as log:
            for cycle in cycles:
                for idx, t_ns, values in cycle:
                    log.record(idx, t_ns, values)
                log.poll()
    finally:
        writer._spawn_writer = real


def writer_process_cpu(stream, path):
    """User + system CPU seconds of `python -m rig.logs.writer_process` on a stream."""
    import os
    import resource
    import subprocess
    Path(path).unlink(missing_ok=True)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with open(stream, "rb") as fh:
        subprocess.run([sys.executable, "-m", "rig.logs.writer_process"], stdin=fh,
                       stdout=subprocess.DEVNULL, check=True, cwd=ROOT,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)
    from benchmarks.log_handoff import captured_cycles
    print(f"replaying {args.seconds:g} s of the default scenario ...", file=sys.stderr)
    _, channels, cycles = captured_cycles(args.seconds)
    n = len(cycles)
    gc.collect()
    gc.freeze()          # the captured records out of the collector's sight, in both designs
    designs = {"before": previous_design(channels), "now": this_design(channels)}
    figures = {d: {k: [] for k in ("seal", "read", "message JSON")} for d in designs}
    tmp = Path(tempfile.mkdtemp())
    captured_stream(channels, cycles, tmp / "log.mcap", tmp / "stream")
    captured_stream(channels, cycles[:1], tmp / "log.mcap", tmp / "start")
    process = []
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
            records = [rec for c in cycles for rec in c]
            t0 = time.perf_counter()
            for idx, _, values in records:
                encoders[idx](values)
            figures[name]["message JSON"].append((time.perf_counter() - t0) / n)
        process.append((writer_process_cpu(tmp / "stream", tmp / "log.mcap")
                        - writer_process_cpu(tmp / "start", tmp / "log.mcap")) / (n - 1))
    print(f"\nper cycle ({len(cycles[0])} records), median of {args.rounds} rounds, "
          f"{n} cycles")
    print(f"{'':<16}{'before':>10}{'now':>10}{'now/before':>12}")
    for key in figures["now"]:
        b, a = (statistics.median(figures[d][key]) * 1e6 for d in ("before", "now"))
        print(f"{key:<16}{b:>8.2f}us{a:>8.2f}us{a / b:>12.2f}")
    print(f"the writer process, this tree, its start-up taken off: "
          f"{statistics.median(process) * 1e6:.2f} us of CPU a cycle")
    shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
