"""The oil balance of an article's plant over a replay: each volume's mass balance error
from the plant's oil ledger (rig_plant_models.hydraulics.kept_volume_step).

    .venv/bin/python -m rig.studies.oil_balance                    # every article's default
    .venv/bin/python -m rig.studies.oil_balance BENCH [SCENARIO] [--json]

Per volume: the oil its pressure stored, the inflow the linearly implicit step did not
store (the scheme's error, first order in the substep) and the oil the cavitation clamp
created (where the pressure hit zero); each beside the oil through all the plant's ports,
the scale of the run. The volume's balance itself, ports against storage and growth, is
checked by tests/test_oil_ledger.py; this prints its figures. A plant whose ledger has
ports alone (a plant whose line nodes and cylinder are balanced from their pressures, as
the power steering's are) gets its ports' oil.
"""
import argparse
import sys
import tempfile
from pathlib import Path

from rig.config import RigSetup, default_bench, default_scenario, known_articles
from rig.errors import RigInputError
from rig.kernels import ledger_volumes
from rig.sim.replay import replay
from rig.strict_json import dumps


def balance_of(setup):
    """{article, scenario, through_m3 (the oil through all ports), volumes, ports_m3} of
    one replay; volumes and ports empty without a ledger."""
    with tempfile.TemporaryDirectory(prefix="rig-oil-") as d:
        result = replay(setup, Path(d) / "run.mcap", sweep_mode=True)
    ports, vols = ledger_volumes(result.oil_ledger)
    return {"article": setup.article.name, "scenario": setup.scenario.name,
            "through_m3": sum(abs(v) for v in ports.values()), "volumes": vols,
            "ports_m3": ports}


def print_table(b):
    print(f"{b['article']} / {b['scenario']}: oil through the ports {b['through_m3'] * 1e6:.1f} cm3")
    if not b["volumes"]:
        if not b["ports_m3"]:
            print("  (its plant keeps no oil ledger)")
        for name, v in b["ports_m3"].items():
            print(f"  {name:<24} {v * 1e6:11.4f} cm3")
        return
    print(f"  {'volume':<10} {'stored cm3':>11} {'unstored cm3':>13} {'of ports':>9} "
          f"{'cavitated cm3':>14} {'of ports':>9}")
    for name, v in b["volumes"].items():
        t = b["through_m3"]
        print(f"  {name:<10} {v['stored'] * 1e6:11.4f} {v['unstored'] * 1e6:13.4f} "
              f"{v['unstored'] / t:9.1e} {v['cavitated'] * 1e6:14.4f} {v['cavitated'] / t:9.1e}")


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m rig.studies.oil_balance",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("bench", nargs="?", type=Path, help="a bench.toml (default: every "
                    "article's, with its default scenario)")
    ap.add_argument("scenario", nargs="?", type=Path, help="a scenario (default: the bench's)")
    ap.add_argument("--json", action="store_true", help="strict JSON on stdout")
    args = ap.parse_args(argv)
    try:
        if args.bench is None:
            benches = [default_bench(a) for a in known_articles()]
        else:
            benches = [args.bench]
        out = []
        for bench in benches:
            scenario = args.scenario if args.scenario is not None else default_scenario(bench)
            b = balance_of(RigSetup(bench, scenario))
            out.append(b)
            if not args.json:
                print_table(b)
    except RigInputError as exc:
        print(f"rig: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
