"""What the log's hand-off costs the loop, cycle by cycle: the records of a 1 kHz bench run
(captured from a lockstep replay of the default scenario), handed to a McapLog as the
daemon hands them (its batch size, `poll(now)` after every cycle), each cycle's
record() + poll() timed.

    .venv/bin/python benchmarks/log_handoff.py [--cycles 20000] [--rounds 3]

Prints the per-cycle cost's p50, p99, p99.9 and max (medians over the rounds) and the
cycles over 50 us, beside the hand-off as it was (a whole batch packed in the cycle that
fills it), in alternating rounds. The worst cycle is the figure that matters: it is what the hand-off adds
to the loop's worst compute. No pass/fail: the machine stalls at random.
"""
import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def replay_records(setup, out):
    """Replay setup to out, and return (the log's channels, every record the loop handed to
    the log: (idx, t_ns, values)), captured as McapLog.record gets them."""
    import rig.logs.writer
    import rig.sim.replay as rp
    records, channels = [], []
    real = rig.logs.writer.McapLog.record

    def capture(self, idx, t_ns, values):
        channels[:] = self.channels
        records.append((idx, t_ns, values))
        real(self, idx, t_ns, values)
    rig.logs.writer.McapLog.record = capture
    try:
        rp.replay(setup, out)
    finally:
        rig.logs.writer.McapLog.record = real
    return channels, records


def captured_cycles(seconds=2.0):
    """[[(idx, t_ns, values), ...] per cycle] of a replay of the default scenario."""
    from rig.config import RigSetup, parse_overrides
    setup = RigSetup(ROOT / "config/closed_centre_ehps/bench.toml",
                     ROOT / "config/closed_centre_ehps/scenarios/sine_25deg.toml",
                     parse_overrides([f"scenario.duration_s={seconds}"]))
    with tempfile.TemporaryDirectory() as tmp:
        channels, records = replay_records(setup, Path(tmp) / "r.mcap")
    cycles, current, t = [], [], None
    for r in records:
        if r[1] != t and current:
            cycles.append(current)
            current = []
        t = r[1]
        current.append(r)
    cycles.append(current)
    return setup, channels, cycles


def whole_batch_log():
    """The hand-off as it was: records appended as they come, and a full batch packed in
    the one cycle that fills it (the reference this benchmark compares with)."""
    from rig.logs.handoff import frame
    from rig.logs.writer import McapLog

    class WholeBatchLog(McapLog):
        def record(self, idx, t_ns, values):
            self._cycle.append((idx, t_ns, values))

        def poll(self, now_s=None):
            if len(self._cycle) >= self._batch_records:
                self.flush()
            elif self._pending:
                self._drain(None)

        def flush(self):
            if self._cycle:
                batch, self._cycle = self._cycle, []
                self._queue(*frame(batch))
    return WholeBatchLog


def one_round(setup, channels, cycles, n, path, log_class):
    from rig.logs import channels as ch
    period_ns = round(setup.period_s * 1e9)
    costs = []
    clock = time.perf_counter_ns
    with log_class(path, channels, ch.run_metadata(setup, "bench"),
                 batch_records=250) as log:
        for k in range(n):
            recs = cycles[k % len(cycles)]
            t_ns = k * period_ns
            t0 = clock()
            for idx, _, values in recs:
                log.record(idx, t_ns, values)
            log.poll(t_ns * 1e-9)
            costs.append(clock() - t0)
            # a cycle's worth of time for the writer, as on the bench (not timed)
            deadline = t0 + period_ns
            while clock() < deadline:
                time.sleep(0)
    costs.sort()
    return {"p50": costs[n // 2], "p99": costs[int(0.99 * n)], "p999": costs[int(0.999 * n)],
            "max": costs[-1], "over50": sum(c > 50_000 for c in costs)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    setup, channels, cycles = captured_cycles()
    per = sum(len(c) for c in cycles) / len(cycles)
    from benchmarks.sim_daemon import alternate
    from rig.logs.writer import McapLog
    kinds = {"a cycle sealed per poll (rig.logs.writer)": McapLog,
             "a whole batch in one cycle (before)": whole_batch_log()}
    with tempfile.TemporaryDirectory() as tmp:
        res = alternate(list(kinds), args.rounds, lambda name, r, i: one_round(
            setup, channels, cycles, args.cycles, Path(tmp) / f"{r}-{i}.mcap", kinds[name]))
    print(f"log hand-off, {args.cycles} cycles of {per:.1f} records at 1 kHz x {args.rounds} "
          f"rounds per kind (medians), per cycle, us")
    print(f"{'hand-off':<38} {'p50':>6} {'p99':>6} {'p99.9':>6} {'max':>7} {'>50 us':>7}")
    for name, rounds in res.items():
        m = {k: statistics.median(x[k] for x in rounds) for k in rounds[0]}
        print(f"{name:<38} {m['p50'] / 1e3:>6.1f} {m['p99'] / 1e3:>6.1f} "
              f"{m['p999'] / 1e3:>6.1f} {m['max'] / 1e3:>7.1f} {m['over50']:>7.0f}")


if __name__ == "__main__":
    main()
