"""Compare two rig logs message by message, channel by channel (metadata and schemas aside):
the check that a refactor changed no behaviour. Times are the loop's own (a bench log's
Unix offset, taken at each run's start, taken off again); wall-clock fields (compute time)
are skipped. Exit 0 when every channel's payloads are identical, 1 otherwise.

    python -m rig.logs.compare before.mcap after.mcap
    python tools/logs/compare_logs.py before.mcap after.mcap      (the same, from a checkout)
"""
import argparse
import sys

from rig.logs.channels import WALL_CLOCK_FIELDS
from rig.logs.reader import read_log


def compare(a_path, b_path):
    """{topic: (messages, differing messages, first difference)} and topics in one only."""
    a, b = read_log(a_path), read_log(b_path)
    off_a, off_b = a.loop_offset_ns, b.loop_offset_ns
    rows = {}
    for topic in sorted(set(a.channels) | set(b.channels)):
        ca, cb = a.channels.get(topic), b.channels.get(topic)
        if ca is None or cb is None:
            rows[topic] = (0, None, f"only in {'b' if ca is None else 'a'}")
            continue
        skip = WALL_CLOCK_FIELDS.get(topic, ())
        diff, first = 0, ""
        pairs = list(zip(zip(ca.times_ns, ca.payloads), zip(cb.times_ns, cb.payloads)))
        for (ta, pa), (tb, pb) in pairs:
            pa = {k: v for k, v in pa.items() if k not in skip}
            pb = {k: v for k, v in pb.items() if k not in skip}
            if ta - off_a != tb - off_b or pa != pb:
                diff += 1
                if not first:
                    keys = [k for k in set(pa) | set(pb) if pa.get(k) != pb.get(k)]
                    first = f"t={ta - off_a} vs {tb - off_b}: {sorted(keys)[:4]}"
        if ca.count != cb.count:
            first = f"{ca.count} vs {cb.count} messages; " + first
            diff += abs(ca.count - cb.count)
        rows[topic] = (ca.count, diff, first)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m rig.logs.compare", description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    args = ap.parse_args(argv)
    rows = compare(args.a, args.b)
    same = True
    for topic, (n, diff, first) in rows.items():
        ok = diff == 0
        same &= ok
        print(f"{topic:<20} {n:>7} messages  {'identical' if ok else f'{diff} differ: {first}'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
