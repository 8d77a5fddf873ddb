"""What the daemon benchmarks share: the bench daemon on a real clock against the simulated
plant stepped in its own thread (as `rig run --sim-plant`), and configurations run in
alternating rounds so that a slow spell of the machine hits each of them."""
import sys


def run_daemon(setup, path, seconds, **daemon_kwargs):
    """One `rig run --sim-plant` of `seconds`; returns the daemon's summary."""
    from rig.canio import open_bus
    from rig.daemon import BenchDaemon
    from rig.plant_runner import PacedPlantClock, PlantRunner
    runner = PlantRunner(setup, open_bus(setup.bench.can))
    clock = PacedPlantClock(runner, setup.period_s)
    # the daemon runs (a benchmark measures the running loop): enabled once at start
    d = BenchDaemon(setup, path, clock=clock, duration_s=seconds, install_signals=False,
                    **{"auto_enable": True, **daemon_kwargs})
    try:
        return d.run()
    finally:
        runner.node.bus.shutdown()


def alternate(names, rounds, run):
    """{name: [run(name, round, index) for each round]}, the names taking turns."""
    out = {name: [] for name in names}
    for r in range(rounds):
        for i, name in enumerate(names):
            out[name].append(run(name, r, i))
            print(f"round {r + 1}/{rounds}: {name} done", file=sys.stderr)
    return out
