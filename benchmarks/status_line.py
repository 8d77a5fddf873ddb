"""What the daemon's status line costs the loop's thread (it runs there once a second on a
terminal, every 10 s under systemd): the log's size, for one file and for a day's split
log (144 files of 10 minutes), McapLog.size_bytes against listing the folder.

    .venv/bin/python benchmarks/status_line.py [--files 144] [--rounds 2000]

Prints the median and p99 cost per call in microseconds. No pass/fail.
"""
import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def timed(fn, rounds):
    out = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    out.sort()
    return 1e6 * statistics.median(out), 1e6 * out[int(0.99 * len(out))]


def main():
    from rig.logs.writer import McapLog
    from rig.logs.writer_process import segment_path
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--files", type=int, default=144)
    ap.add_argument("--rounds", type=int, default=2000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = os.path.join(tmp, "rig-x.mcap")
        for i in range(args.files):
            Path(segment_path(base, i)).write_bytes(b"x" * 1000)
        for i in range(50):                       # other runs' logs in the same folder
            Path(tmp, f"rig-other-{i}.mcap").write_bytes(b"x")
        log = McapLog.__new__(McapLog)            # the size bookkeeping alone, no writer
        log.path, log.split, log._segment, log._done_bytes = base, True, 0, 0
        log.size_bytes()                          # catches up once, as at the first line
        split = timed(log.size_bytes, args.rounds)
        one = McapLog.__new__(McapLog)
        one.path, one.split = segment_path(base, 0), False
        single = timed(one.size_bytes, args.rounds)
        listing = timed(lambda: sum(p.stat().st_size for p in
                                    Path(tmp).glob("rig-x-[0-9][0-9][0-9][0-9].mcap")),
                        args.rounds)
    print(f"log size for the status line, us per call (median, p99), {args.files} files:")
    print(f"  one file            {single[0]:8.1f} {single[1]:8.1f}")
    print(f"  split, size_bytes   {split[0]:8.1f} {split[1]:8.1f}")
    print(f"  split, folder glob  {listing[0]:8.1f} {listing[1]:8.1f}")


if __name__ == "__main__":
    main()
