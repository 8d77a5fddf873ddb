"""A global search for the power steering's parameters that give the paper's modal figures
(article hps_variable_ratio, paper Sec. 5: mode 1 7.18 -> 7.34 Hz, +2.2 %, steering wheel and
column with the pinion considerable; mode 2 87.07 -> 82.31 Hz, -5.5 %, column and pinion with
the steering wheel small), over stated plausible ranges and then with one range relaxed at a
time.

    .venv/bin/python tools/studies/hps_modal_search.py [--patches free|held] [--relax all|NAME ...]
                                                       [--seed 1] [--json]

Differential evolution (scipy) over the logarithms of the inertias and stiffnesses below,
the rest of the mechanism as config/hps_variable_ratio/plant.toml has it. The objective is
the squared log errors of the four frequencies (a mode at the end is the centre's mode of
highest MAC there), plus a penalty for each mode-shape statement the paper makes that the
candidate breaks. The statements are read off the mode shapes as the paper plots them
(Fig. 7 and 9: coefficients in radians and metres, the largest 1):

- mode 1, the flexible mode below 30 Hz with the largest |steering wheel| + |column|:
  steering wheel and column at least 0.5 each, the pinion at least 0.2 ("considerable");
- mode 2, the flexible mode above 30 Hz with the largest |column| + |pinion|: column and
  pinion at least 0.3 each, the steering wheel at most 0.1 ("small").

(The thresholds are our reading of the paper's words; the kinetic-energy shares of each
mode are printed beside them.) Prints the best set of each search and its figures; --json
for the machine. Nothing here changes the plant.
"""
import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from rig_plant_models.hps_variable_ratio.mechanics import Q_C, Q_P, Q_SW, MechParam  # noqa: E402
from rig_plant_models.hps_variable_ratio.modal import PAPER, mac, mechanism, modes  # noqa: E402

# (kernel parameter, plant.toml key, plausible range, why): a mid-size car's steering
SEARCHED = (
    ("j_sw", "steering_wheel_inertia_kgm2", (0.02, 0.06),
     "steering wheels of 350-390 mm with their airbag modules"),
    ("j_c", "column_inertia_kgm2", (5e-4, 5e-3), "column, intermediate shaft, U-joints"),
    ("j_p", "pinion_inertia_kgm2", (1e-4, 1e-3), "pinion with the valve's sleeve"),
    ("m_r", "rack_mass_kg", (2.0, 6.0), "rack, piston and inner tie rods"),
    ("j_fw", "road_wheel_inertia_kgm2", (0.5, 2.0),
     "wheel, tyre, hub, brake and knuckle about the kingpin"),
    ("j_cp", "contact_patch_inertia_kgm2", (0.01, 0.2), "the tread's share that twists"),
    ("k_c", "column_stiffness_nm_per_rad", (300.0, 3000.0),
     "a rubber coupling and U-joints (300-1000) up to a stiff steel column"),
    ("k_b", "torsion_bar_stiffness_nm_per_rad", (86.0, 143.0), "valve torsion bars, 1.5-2.5 Nm/deg"),
    ("k_p", "mesh_stiffness_nm_per_rad", (3000.0, 30000.0), "teeth and the rack's yoke, at the pinion"),
    ("k_tr", "tie_rod_stiffness_n_per_m", (1e6, 1e7), "each tie rod with its ball joints"),
    ("k_tro", "tyre_torsional_stiffness_nm_per_rad", (1000.0, 10000.0),
     "a passenger tyre about its vertical axis"),
)
RELAX = 10.0            # a relaxed range: a decade wider each way
SHAPE_PENALTY = 1.0     # per broken mode-shape statement: far above a good fit's error


def figures(p, travel, held):
    """(f1 centre, f1 end, f2 centre, f2 end, mode 1's shape, mode 2's shape) or None; a
    shape: the steering wheel's, column's and pinion's coefficients (largest of the mode 1)
    and kinetic-energy shares."""
    f0, s0, e0, m = modes(p, 0.0, held)
    f1, s1, _, _ = modes(p, travel, held)
    flexible = f0 > 0.05
    a = np.abs(s0)
    sw_c = (a[Q_SW] + a[Q_C]) * flexible * (f0 < 30.0)
    c_p = (a[Q_C] + a[Q_P]) * flexible * (f0 >= 30.0)
    if sw_c.max() <= 0 or c_p.max() <= 0:
        return None
    i1, i2 = int(np.argmax(sw_c)), int(np.argmax(c_p))
    out = []
    for i in (i1, i2):
        j = int(np.argmax([mac(s0[:, i], s1[:, k], m) for k in range(s1.shape[1])]))
        out += [f0[i], f1[j]]
    shape = lambda i: {c: {"coefficient": float(a[q, i]), "energy_share": float(e0[q, i])}  # noqa: E731
                       for c, q in (("steering_wheel", Q_SW), ("column", Q_C),
                                    ("pinion", Q_P))}
    return out + [shape(i1), shape(i2)]


def broken_statements(s1, s2):
    """How many of the paper's four mode-shape statements the two shapes break."""
    c1 = {k: v["coefficient"] for k, v in s1.items()}
    c2 = {k: v["coefficient"] for k, v in s2.items()}
    return (int(min(c1["steering_wheel"], c1["column"]) < 0.5) + int(c1["pinion"] < 0.2)
            + int(min(c2["column"], c2["pinion"]) < 0.3) + int(c2["steering_wheel"] > 0.1))


def objective(x, base, names, travel, held):
    p = base.copy()
    for n, v in zip(names, x):
        p[MechParam[n.upper()]] = math.exp(v)
    fig = figures(p, travel, held)
    if fig is None:
        return 10.0
    f1c, f1e, f2c, f2e, s1, s2 = fig
    (p1c, p1e, _), (p2c, p2e, _) = PAPER["mode 1"], PAPER["mode 2"]
    err = sum(math.log(a / b) ** 2 for a, b in ((f1c, p1c), (f1e, p1e), (f2c, p2c), (f2e, p2e)))
    return err + SHAPE_PENALTY * broken_statements(s1, s2)


def search(setup, held=False, relaxed=(), seed=1, maxiter=300):
    from scipy.optimize import differential_evolution
    base = mechanism(setup)
    travel = setup.plant.rack.travel_m
    names = [n for n, *_ in SEARCHED]
    bounds = []
    for n, _, (lo, hi), _ in SEARCHED:
        if n in relaxed:
            lo, hi = lo / RELAX, hi * RELAX
        bounds.append((math.log(lo), math.log(hi)))
    r = differential_evolution(objective, bounds, args=(base, names, travel, held), seed=seed,
                               maxiter=maxiter, popsize=15, tol=1e-10, polish=True)
    values = {n: math.exp(v) for n, v in zip(names, r.x)}
    p = base.copy()
    for n, v in values.items():
        p[MechParam[n.upper()]] = v
    f1c, f1e, f2c, f2e, s1, s2 = figures(p, travel, held)
    # (a value on a bound comes back from exp(log(bound)) a rounding off it)
    outside = {key: values[n] for n, key, (lo, hi), _ in SEARCHED
               if not lo * (1 - 1e-9) <= values[n] <= hi * (1 + 1e-9)}
    return {"relaxed": list(relaxed), "patches": "held" if held else "free",
            "objective": float(r.fun), "evaluations": int(r.nfev),
            "shape_statements_broken": broken_statements(s1, s2),
            "values": {key: values[n] for n, key, *_ in SEARCHED},
            "outside_plausible": outside,
            "mode 1": {"centre_hz": f1c, "end_hz": f1e, "change_percent": 100 * (f1e / f1c - 1),
                       "shares": s1},
            "mode 2": {"centre_hz": f2c, "end_hz": f2e, "change_percent": 100 * (f2e / f2c - 1),
                       "shares": s2}}


def text(r):
    lines = [f"patches {r['patches']}, relaxed: {', '.join(r['relaxed']) or 'none'}: objective "
             f"{r['objective']:.3g}, {r['shape_statements_broken']} of 4 shape statements "
             f"broken ({r['evaluations']} evaluations)"]
    for name in ("mode 1", "mode 2"):
        m, (pc, pe, _) = r[name], PAPER[name]
        sh = ", ".join(f"{k} {v['coefficient']:.2f} ({100 * v['energy_share']:.0f} %)"
                       for k, v in m["shares"].items())
        lines.append(f"  {name}: {m['centre_hz']:.2f} -> {m['end_hz']:.2f} Hz "
                     f"({m['change_percent']:+.1f} %) [paper {pc} -> {pe} Hz "
                     f"({100 * (pe / pc - 1):+.1f} %)]; shape (kinetic share): {sh}")
    for key, v in r["values"].items():
        mark = "  OUTSIDE the plausible range" if key in r["outside_plausible"] else ""
        lines.append(f"    {key} = {v:.4g}{mark}")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bench", default=str(ROOT / "config/hps_variable_ratio/bench.toml"))
    ap.add_argument("--patches", choices=("free", "held"), default="free")
    ap.add_argument("--relax", nargs="*", default=[],
                    help="'all' (each range relaxed alone, one search each) or parameter "
                         "names relaxed together")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--maxiter", type=int, default=300)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from rig.config import RigSetup
    from rig.strict_json import dumps
    setup = RigSetup(args.bench, None, {})
    held = args.patches == "held"
    runs = [()]
    if args.relax == ["all"]:
        runs += [(n,) for n, *_ in SEARCHED]
    elif args.relax:
        runs = [tuple(args.relax)]
    results = []
    for relaxed in runs:
        results.append(search(setup, held, relaxed, args.seed, args.maxiter))
        if not args.json:
            print(text(results[-1]), flush=True)
    if args.json:
        print(dumps(results, indent=1))


if __name__ == "__main__":
    main()
