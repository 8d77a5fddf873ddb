"""The wheel loader's active-damping study (article `wheel_loader_osp`): the paper's Table 1
settings replayed on the quarter-turn-and-stop manoeuvre with the loaded bucket, the
weighted lateral acceleration at the seat (ISO 2631-1 W_d, RMS and maximum running RMS)
with and without damping; the oscillation after the stop (frequency, damping ratio) empty
and loaded; the static gain (final articulation of the slip test and the velocity steps)
with and without damping. Table 1's K is read both ways (`damping.gain_reading`: the gain
above the break, the default, and the derivative gain), and for each setting and reading
the slip test's articulation is measured beside the comfort figures, with the two measures
that compare alike: the static gain on the slow turn (articulation per wheel angle while the
pump is under 90 % of its cut-off) and the articulation the quarter turn keeps at its end in
percent of its largest; the Spearman rank
correlation of each measure with the paper's average damping says which one tracks the
paper's ranking. Prints a table (or JSON) and writes a plot.

    python tools/studies/wheel_loader_osp.py [--out-dir docs] [--json]
"""
import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from rig.config import RigSetup, parse_overrides  # noqa: E402
from rig.logs.reader import read_log  # noqa: E402
from rig.outputs import save_figure  # noqa: E402
from rig.sim.replay import replay  # noqa: E402
from rig.strict_json import dumps  # noqa: E402
from rig.units import DEG  # noqa: E402
from rig_controllers.wheel_loader_osp import TABLE1  # noqa: E402
from rig_plant_models.wheel_loader_osp.comfort import comfort, damped_sine_fit  # noqa: E402

ARTICLE = ROOT / "config" / "wheel_loader_osp"


def run(scenario, overrides, out, measures=()):
    """(setup, t, the plant's truth by column), and with `measures` (names of the article's
    measures, rig.studies.measures) their values of the run as a fourth item."""
    setup = RigSetup(ARTICLE / "bench.toml", ARTICLE / "scenarios" / f"{scenario}.toml",
                     parse_overrides(overrides))
    result = replay(setup, out)
    log = read_log(out, decode={"/plant/truth"} if not measures else None)
    tr = log.topic("/plant/truth")
    t = (np.array(tr.times_ns) - log.start_ns) * 1e-9
    cols = {f: np.array([p[f] for p in tr.payloads]) for f in tr.fields}
    if not measures:
        return setup, t, cols
    from rig.studies.measures import compute
    return setup, t, cols, compute(measures, log, result, setup)


def stop_time(setup):
    prof = setup.scenario.profile
    return prof.start_s + sum(d for d, _ in prof.segments)


GAIN_SWEEP = (5.0e-13, 1.0e-12, 2.0e-12, 5.0e-12, 5.0e-11)   # K at 3 Hz, m^3/Pa


READINGS = ("above_break", "derivative")      # damping.gain_reading, the default first


def damping_overrides(preset, reading=READINGS[0]):
    """preset: a Table 1 name (read as `reading`), a derivative gain in m^3/Pa (float, at
    3 Hz), or None (no damping)."""
    if preset is None:
        return ["damping.enabled=false"]
    if isinstance(preset, float):
        return ["damping.enabled=true", "damping.break_hz=3.0", f"damping.gain_m3_per_pa={preset!r}"]
    return ["damping.enabled=true", f'damping.preset="{preset}"',
            f'damping.gain_reading="{reading}"']


def quarter_turn(load, preset, work, reading=READINGS[0]):
    over = [f"plant.vehicle.load_case={load}"] + damping_overrides(preset, reading)
    setup, t, c, measured = run("quarter_turn_stop", over,
                                work / f"qt_{load}_{preset or 'off'}_{reading}.mcap",
                                ("articulation_retained_percent",))
    rate = setup.bench.loop.rate_hz
    m = comfort(c["seat_lateral_acceleration_m_s2"], rate)
    dp = c["right_cylinder_pressure_pa"] - c["left_cylinder_pressure_pa"]
    try:
        fit = damped_sine_fit(t, dp, stop_time(setup) + 0.05, 3.0)
    except ValueError:
        fit = {"frequency_hz": None, "damping_ratio": None}
    return {"load": load, "preset": preset, "reading": reading, **m,
            "oscillation_hz": fit["frequency_hz"],
            "damping_ratio": fit["damping_ratio"],
            "final_articulation_deg": float(c["articulation_angle_rad"][-1] / DEG),
            "articulation_retained_percent": measured["articulation_retained_percent"],
            "ehi_saturated_percent": float(100 * np.mean(np.abs(c["ehi_spool_frac"]) > 0.98)),
            "t": t, "accel": c["seat_lateral_acceleration_m_s2"], "dp": dp}


def static_gain(scenario, preset, work, reading=READINGS[0]):
    over = ["plant.vehicle.load_case=loaded"] + damping_overrides(preset, reading)
    setup, t, c = run(scenario, over,
                      work / f"sg_{scenario}_{preset or 'off'}_{reading}.mcap")
    prof = setup.scenario.profile
    # the end of the first turn and its pause (the articulation once it has settled)
    first_end = prof.start_s + sum(d for d, _ in prof.segments[:2])
    i = min(int(np.searchsorted(t, first_end)) - 1, len(t) - 1)
    return {"scenario": scenario, "preset": preset, "reading": reading,
            "articulation_after_first_segment_deg": float(c["articulation_angle_rad"][i] / DEG),
            "final_articulation_deg": float(c["articulation_angle_rad"][-1] / DEG)}


def slow_turn_gain(preset, work, reading=READINGS[0]):
    """The static gain (the article's `static_gain` measure, deg of articulation per deg
    of wheel under 90 % of the pump's cut-off) of the loaded machine's slow turn."""
    over = ["plant.vehicle.load_case=loaded"] + damping_overrides(preset, reading)
    *_, measured = run("slow_turn", over, work / f"st_{preset or 'off'}_{reading}.mcap",
                       ("static_gain",))
    return measured["static_gain"]


MEASURES = ("rms_reduction_percent", "mtvv_reduction_percent", "damping_ratio")


def study(work, progress=print):
    rows = []
    base = {}
    done = {}

    def static_gain_once(scenario, preset, reading=READINGS[0]):
        """static_gain, each (scenario, setting, reading) replayed once for the whole study"""
        key = (scenario, preset, reading)
        if key not in done:
            done[key] = static_gain(scenario, preset, work, reading)
        return done[key]
    for load in ("empty", "loaded"):
        progress(f"quarter turn, {load}, no damping")
        base[load] = quarter_turn(load, None, work)
    slip_off = static_gain_once("slip_test", None)["articulation_after_first_segment_deg"]
    base["loaded"]["static_gain"] = slow_turn_gain(None, work)
    for reading in READINGS:
        for preset in TABLE1:
            progress(f"quarter turn and slip test, loaded, {preset}, K read {reading}")
            r = quarter_turn("loaded", preset, work, reading)
            b = base["loaded"]
            r["rms_reduction_percent"] = 100 * (1 - r["weighted_rms_m_s2"]
                                                / b["weighted_rms_m_s2"])
            r["mtvv_reduction_percent"] = 100 * (1 - r["max_running_rms_m_s2"]
                                                 / b["max_running_rms_m_s2"])
            r["paper_average_damping_percent"] = TABLE1[preset][2]
            r["slip_test_articulation_deg"] = static_gain_once(
                "slip_test", preset, reading)["articulation_after_first_segment_deg"]
            r["static_gain"] = slow_turn_gain(preset, work, reading)
            r["static_gain_kept_percent"] = 100 * r["static_gain"] / base["loaded"]["static_gain"]
            rows.append(r)
    ranking = {reading: rank_correlation([r for r in rows if r["reading"] == reading])
               for reading in READINGS}
    gains = []
    for scenario in ("slip_test", "step_20rpm", "step_40rpm"):
        for preset, reading in ((None, READINGS[0]),) + tuple(("test3", rd) for rd in READINGS):
            progress(f"static gain, {scenario}, {preset or 'no damping'}")
            gains.append(static_gain_once(scenario, preset, reading))
    sweep = []
    for k in GAIN_SWEEP:
        progress(f"gain sweep, K = {k:g}")
        q = quarter_turn("loaded", k, work)
        g = static_gain("slip_test", k, work)
        sweep.append({"gain_m3_per_pa": k, "rms_reduction_percent":
                      100 * (1 - q["weighted_rms_m_s2"] / base["loaded"]["weighted_rms_m_s2"]),
                      "slip_test_articulation_deg": g["articulation_after_first_segment_deg"]})
    base["loaded"]["slip_test_articulation_deg"] = slip_off
    return base, rows, gains, sweep, ranking


def rank_correlation(rows):
    """Spearman's rank correlation of each measure with the paper's average damping over
    the Table 1 settings (ties ranked by their mean; tests 3 and 9 are one setting, so a
    replay's measure ties there while the paper's field runs differ)."""
    from scipy.stats import spearmanr
    paper = [r["paper_average_damping_percent"] for r in rows]
    out = {}
    for m in MEASURES:
        values = [r[m] for r in rows]
        out[m] = None if any(v is None for v in values) else float(
            spearmanr(paper, values).statistic)
    return out


def plot(base, all_rows, out_png):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(10, 9))
    b = base["loaded"]
    rows = [r for r in all_rows if r["reading"] == READINGS[0]]
    best = max(rows, key=lambda r: r["rms_reduction_percent"])
    test3 = next(r for r in rows if r["preset"] == "test3")
    for r, style, label in ((b, "-", "no damping"), (test3, "--", "damping, Table 1 test 3"),
                            (best, ":", f"damping, {best['preset']} (best here)")):
        axes[0].plot(r["t"], r["dp"] / 1e5, style, lw=0.9, label=label)
        axes[1].plot(r["t"], r["accel"], style, lw=0.9, label=label)
    axes[0].set_ylabel("p_R - p_L [bar]")
    axes[1].set_ylabel("seat lateral accel. [m/s²]")
    axes[1].set_xlabel("time [s]")
    for ax in axes[:2]:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    names = [r["preset"] for r in rows]
    x = np.arange(len(rows))
    axes[2].bar(x - 0.27, [r["paper_average_damping_percent"] for r in rows], 0.27,
                label="paper, Table 1 (field test, average damping)")
    axes[2].bar(x, [r["rms_reduction_percent"] for r in rows], 0.27,
                label="replay, K the gain above the break (W_d-weighted RMS reduction)")
    axes[2].bar(x + 0.27, [r["rms_reduction_percent"] for r in all_rows
                           if r["reading"] == READINGS[1]], 0.27,
                label="replay, K the derivative gain (W_d-weighted RMS reduction)")
    axes[2].set_xticks(x, names)
    axes[2].set_ylabel("reduction [%]")
    axes[2].axhspan(40, 56, color="0.9", zorder=0)
    axes[2].grid(True, axis="y", alpha=0.3)
    axes[2].legend(fontsize=8)
    fig.suptitle("wheel_loader_osp: quarter turn at 55 RPM and abrupt stop, loaded bucket",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, out_png, "--out-dir", dpi=100)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out-dir", default="docs", help="folder for wheel_loader_damping.png")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        base, rows, gains, sweep, ranking = study(Path(tmp),
                                                  progress=lambda m: print(m, file=sys.stderr))
    strip = lambda r: {k: v for k, v in r.items() if k not in ("t", "accel", "dp")}  # noqa: E731
    if args.json:
        print(dumps({"undamped": {k: strip(v) for k, v in base.items()},
                     "table1": [strip(r) for r in rows], "static_gain": gains,
                     "gain_sweep": sweep, "rank_correlation_with_paper": ranking}, indent=1))
    else:
        print("oscillation after the stop, no damping:")
        for load, r in base.items():
            print(f"  {load:<7} {r['oscillation_hz']:.2f} Hz, damping ratio "
                  f"{r['damping_ratio']:.3f}, weighted RMS {r['weighted_rms_m_s2']:.3f} m/s², "
                  f"MTVV {r['max_running_rms_m_s2']:.3f} m/s²")
        print(f"{'setting':<8} {'K':>9} {'f Hz':>5} {'paper %':>8} {'RMS -%':>7} "
              f"{'MTVV -%':>8} {'zeta':>6} {'slip deg':>8} {'EHi sat %':>9} "
              f"{'gain':>7} {'gain %':>6} {'kept %':>6}")
        b = base["loaded"]
        print(f"{'off':<8} {'':>9} {'':>5} {'':>8} {'':>7} {'':>8} "
              f"{b['damping_ratio']:6.3f} {b['slip_test_articulation_deg']:8.2f} {'':>9} "
              f"{b['static_gain']:7.4f} {100.0:6.1f} {b['articulation_retained_percent']:6.1f}")
        for reading in READINGS:
            unit = "m^3/(s Pa)" if reading == "above_break" else "m^3/Pa"
            print(f"K read as {reading} ({unit}):")
            for r in rows:
                if r["reading"] != reading:
                    continue
                k, f, paper = TABLE1[r["preset"]]
                zeta = "-" if r["damping_ratio"] is None else f"{r['damping_ratio']:.3f}"
                print(f"{r['preset']:<8} {k:9.2g} {f:5.1f} {paper:8.2f} "
                      f"{r['rms_reduction_percent']:7.1f} {r['mtvv_reduction_percent']:8.1f} "
                      f"{zeta:>6} {r['slip_test_articulation_deg']:8.2f} "
                      f"{r['ehi_saturated_percent']:9.1f} {r['static_gain']:7.4f} "
                      f"{r['static_gain_kept_percent']:6.1f} "
                      f"{r['articulation_retained_percent']:6.1f}")
            rc = ranking[reading]
            print("  Spearman rank correlation with the paper's average damping: " + ", ".join(
                f"{m} {'-' if v is None else f'{v:+.2f}'}" for m, v in rc.items()))
        print("static gain (loaded): articulation after the first segment and at the end [deg]")
        for g in gains:
            print(f"  {g['scenario']:<11} {g['preset'] or 'off':<6} {g['reading']:<11} "
                  f"{g['articulation_after_first_segment_deg']:8.2f} "
                  f"{g['final_articulation_deg']:8.2f}")
        print("gain sweep at 3 Hz (loaded): K, RMS reduction, slip-test articulation after "
              "one turn")
        for w in sweep:
            print(f"  {w['gain_m3_per_pa']:9.2g} {w['rms_reduction_percent']:7.1f} % "
                  f"{w['slip_test_articulation_deg']:8.2f} deg")
    out_dir = Path(args.out_dir)
    plot(base, rows, out_dir / "wheel_loader_damping.png")
    print(f"plot written to {out_dir / 'wheel_loader_damping.png'}", file=sys.stderr)


if __name__ == "__main__":
    main()
