"""What the daemon benchmarks share: the bench daemon on a real clock against the simulated
plant stepped in its own thread (as `rig run --sim-plant`), and configurations run in
alternating rounds so that a slow spell of the machine hits each of them."""
import shutil
import subprocess
import sys


def run_daemon(setup, path, seconds, **daemon_kwargs):
    """One `rig run --sim-plant` of `seconds`; returns the daemon's summary."""
    from rig.bench.daemon import BenchDaemon
    from rig.canbus.canio import open_bus
    from rig.sim.plant_runner import PacedPlantClock, PlantRunner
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


def reexec_in_network_namespace(script, argv):
    """Run `script --inside ARGV` in a network namespace of its own with loopback alone
    (unshare -n; multicast routed to lo), so that no frame leaves the machine. Returns its
    exit status, or None where no namespace can be made here."""
    if not shutil.which("unshare") or subprocess.run(
            ["unshare", "-n", "true"], capture_output=True).returncode != 0:
        return None
    cmd = ("ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec \"$@\"")
    return subprocess.run(["unshare", "-n", "bash", "-c", cmd, "bash", sys.executable,
                           str(script), "--inside", *argv]).returncode
