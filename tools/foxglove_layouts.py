"""Write each test article's Foxglove layout, config/<article>/foxglove.json, from its log's
channels and its plans (rig.logs.layout). Run after changing an article's DBC, plant or
plans; tests/test_live.py checks the shipped files are what this writes.

    .venv/bin/python tools/foxglove_layouts.py [--check]
"""
import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def layout_json(article):
    """(the path of the article's layout file, its text) as this tool makes it."""
    from rig.bench.plan import load_plan
    from rig.config import RigSetup
    from rig.config.articles import default_bench, default_scenario
    from rig.logs.channels import channels_for
    from rig.logs.layout import article_layout
    bench = default_bench(article)
    setup = RigSetup(bench, default_scenario(bench))
    plans = []
    for path in sorted((bench.parent / "plans").glob("*.toml")):
        plan = load_plan(path, sim=True)
        plans.append((plan.file.name, [(st.spec.name, list(st.spec.plot or ()))
                                       for st in plan.steps]))
    doc = json.loads(article_layout(channels_for(setup), plans).to_json())
    return bench.parent / "foxglove.json", json.dumps(doc, indent=2) + "\n"


def main(argv=None):
    from rig.config.articles import known_articles
    from rig.outputs import write_text_output
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true",
                    help="only say whether the shipped files are up to date (exit 1 if not)")
    args = ap.parse_args(argv)
    stale = []
    for article in known_articles():
        path, text = layout_json(article)
        if path.exists() and path.read_text() == text:
            print(f"{path.relative_to(ROOT)}: up to date")
            continue
        stale.append(path)
        if not args.check:
            write_text_output(path, "layout", lambda fh, text=text: fh.write(text))
            print(f"{path.relative_to(ROOT)}: written")
    if args.check and stale:
        print("stale: " + ", ".join(str(p.relative_to(ROOT)) for p in stale), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
