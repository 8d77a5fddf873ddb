"""What the Foxglove live view costs the bench loop, in one run: the daemon at 1 kHz
against the simulated plant (as `rig run --sim-plant`), without --live, with --live and no
viewer, and with --live and a viewer subscribed to every topic (a `websockets` client in its
own process, as Foxglove would be).

    .venv/bin/python benchmarks/live_cost.py [--seconds 5] [--rounds 3]

Printed per configuration (medians over the rounds): loop compute p50/p99, overruns, the
log writer's CPU per cycle (the live server runs in the writer's process), and for the
viewer the messages it received against those logged. The configurations alternate within
each round so that a slow spell of the machine hits all of them. No pass/fail.
"""
import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CLIENT = r"""
import asyncio, json, sys, websockets
async def main(url):
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        chans = {}
        while True:
            m = json.loads(await ws.recv())
            if m["op"] == "advertise":
                chans.update({c["id"]: c for c in m["channels"]})
                break
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": c} for i, c in enumerate(chans, 1)]}))
        print("subscribed", flush=True)
        n = 0
        try:
            while True:
                if isinstance(await ws.recv(), bytes):
                    n += 1
        except websockets.ConnectionClosed:
            pass
        print(n, flush=True)
asyncio.run(main(sys.argv[1]))
"""


def one_run(setup, path, seconds, live, viewer):
    from benchmarks.sim_daemon import run_daemon
    from rig.logs.live import LiveSpec
    client = []

    def on_live(url):
        if viewer:
            p = subprocess.Popen([sys.executable, "-c", CLIENT, url], stdout=subprocess.PIPE,
                                 text=True)
            assert p.stdout.readline().strip() == "subscribed"
            client.append(p)

    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    s = run_daemon(setup, path, seconds, live=LiveSpec("127.0.0.1", 0) if live else None,
                   on_live=on_live)
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)    # the writer only: the viewer still runs
    received = None
    if client:
        received = int(client[0].stdout.readline())
        client[0].wait()
    from rig.logs.reader import read_log
    logged = read_log(path, decode=set()).message_count
    writer_cpu = (c1.ru_utime + c1.ru_stime - c0.ru_utime - c0.ru_stime) / max(s.cycles, 1)
    return {"p50": s.compute.percentile(50), "p99": s.compute.percentile(99),
            "overruns": s.overruns, "cycles": s.cycles, "writer": writer_cpu,
            "received": received, "logged": logged}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    from rig.config import RigSetup, parse_overrides
    setup = RigSetup(ROOT / "config/closed_centre_ehps/bench.toml",
                     ROOT / "config/closed_centre_ehps/scenarios/sine_25deg.toml",
                     parse_overrides(['can.channel="live-cost"']))
    from benchmarks.sim_daemon import alternate
    configs = {"no live view": (False, False), "--live, no viewer": (True, False),
               "--live, viewer on every topic": (True, True)}
    with tempfile.TemporaryDirectory() as tmp:
        results = alternate(list(configs), args.rounds, lambda name, r, i: one_run(
            setup, Path(tmp) / f"{r}-{i}.mcap", args.seconds, *configs[name]))
    print(f"daemon at {setup.bench.loop.rate_hz:g} Hz against the simulated plant, "
          f"{args.seconds:g} s x {args.rounds} rounds per configuration (medians)")
    print(f"{'configuration':<32} {'compute p50':>12} {'p99':>9} {'overruns':>9} "
          f"{'writer CPU/cycle':>17} {'viewer got':>14}")
    for name, runs in results.items():
        med = {k: statistics.median(x[k] for x in runs) for k in ("p50", "p99", "overruns",
                                                                   "writer")}
        got = "" if runs[0]["received"] is None else \
            f"{100 * statistics.median(x['received'] / x['logged'] for x in runs):.1f} %"
        print(f"{name:<32} {1e6 * med['p50']:>9.1f} us {1e6 * med['p99']:>6.1f} us "
              f"{med['overruns']:>9g} {1e6 * med['writer']:>14.1f} us {got:>14}")


if __name__ == "__main__":
    main()
