"""Modal analysis of the power steering's 12-DOF mechanism (article hps_variable_ratio,
paper Sec. 5, Fig. 7-10): M and K linearised about a rack position (the mesh undeflected,
so that K is the paper's appendix with N = 1/G(x_R)), eigenvalues and mode shapes, swept
over the rack's travel, for the variable ratio and the constant (centre) ratio.

    rig analyze --bench config/hps_variable_ratio/bench.toml [--json] [--plot-dir DIR]
    .venv/bin/python plant_models/hps_variable_ratio/modal.py [--patches free|held] [--json] [--plot-dir DIR]

The paper's K leaves the contact patches free (no ground term), so the mechanism has a
rigid-body mode; `--patches held` fixes them instead, as static friction does at parking
before breakaway. Mode shapes are normalised to a largest coefficient of 1 (radians and
metres as they come, like the paper's Fig. 7 and 9); the dominant coordinates are named by
their share of the mode's kinetic energy (unit-independent). The modal assurance criterion
MAC = |phi_a^T M phi_b|^2 / ((phi_a^T M phi_a)(phi_b^T M phi_b)) compares a mode at the
centre with its counterpart at the end (the end's mode of highest MAC).

Why a mode moves with the ratio (the energy analysis): seen from the pinion, everything
behind the mesh (rack, tie rods, road wheels, contact patches) enters M and K scaled by
1/G^2, G the rack gain. By Rayleigh's quotient, d ln f / d ln(1/G^2) = (U_r - T_r) / (2 T):
U_r and T_r the rack side's strain and kinetic energy in the mode, T the mode's kinetic
energy (= its strain energy). A mode whose rack side is stiffness-controlled (U_r > T_r)
rises towards the ends, where G is lower; one whose rack side is inertia-controlled falls.
"""
import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.linalg import eigh

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from rig_plant_models.hps_variable_ratio.mechanics import (  # noqa: E402
    COORDINATES,
    MECH_PARAMETERS,
    Q_C,
    Q_CPL,
    Q_CPR,
    Q_FWL,
    Q_FWR,
    Q_P,
    Q_R,
    Q_SW,
    MechParam,
    mass_diagonal,
    rack_gain,
    stiffness_matrix,
)

ARTICLE = "hps_variable_ratio"
DOMINANT_SHARE = 0.10
RIGID_HZ = 0.05
PAPER = {"mode 1": (7.18, 7.34, "steering wheel and column, pinion considerable"),
         "mode 2": (87.07, 82.31, "column and pinion, steering wheel small")}


def mechanism(setup, variable_ratio=True):
    """The kernel's mechanical parameter array of the setup (constant ratio: the centre
    gain everywhere)."""
    from rig_plant_models.hps_variable_ratio import parameters
    v = parameters(setup)
    if not variable_ratio:
        v["gain_end"] = v["gain_centre"]
    return np.array([v[n] for n in MECH_PARAMETERS])


def modes(p, x_rack, held=False):
    """(frequencies Hz, mode shapes (12 x n, max |coefficient| = 1), kinetic-energy shares,
    M) at one rack position; held: the contact patches fixed (their rows zero)."""
    keep = [i for i in range(12) if not (held and i in (Q_CPL, Q_CPR))]
    K = stiffness_matrix(p, x_rack)[np.ix_(keep, keep)]
    m = mass_diagonal(p)
    w2, V = eigh(K, np.diag(m[keep]))
    shapes = np.zeros((12, len(keep)))
    shapes[keep] = V
    shapes /= np.abs(shapes).max(axis=0)
    energy = m[:, None] * shapes ** 2
    energy /= energy.sum(axis=0)
    return np.sqrt(np.clip(w2, 0.0, None)) / (2 * np.pi), shapes, energy, m


# the coordinates reached from the pinion only through the mesh: the rack side, which the
# pinion sees scaled by 1/G^2
RACK_SIDE = (Q_R, Q_FWL, Q_FWR, Q_CPL, Q_CPR)


def ratio_sensitivity(p, x_rack, shape, freq_hz):
    """The energy analysis of one mode (its shape as `modes` gives it): the rack side's
    strain and kinetic energy as shares of the mode's energy, and d ln f / d ln(1/G^2) =
    (U_r - T_r) / (2 T), the first-order change of the mode's frequency with the square of
    the inverse rack gain."""
    p = np.asarray(p, dtype=float)
    no_mesh = p.copy()
    no_mesh[MechParam.K_P] = 0.0                 # the springs behind the mesh alone
    side = list(RACK_SIDE)
    phi = shape[side]
    strain = 0.5 * phi @ stiffness_matrix(no_mesh, x_rack)[np.ix_(side, side)] @ phi
    w2 = (2 * np.pi * freq_hz) ** 2
    m = mass_diagonal(p)
    kinetic_r = 0.5 * w2 * (m[side] * phi ** 2).sum()
    kinetic = 0.5 * w2 * (m * shape ** 2).sum()
    d = (strain - kinetic_r) / (2.0 * kinetic)
    return {"rack_strain_share": float(strain / kinetic),
            "rack_kinetic_share": float(kinetic_r / kinetic),
            "d_ln_f_d_ln_inv_gain_squared": float(d),
            "towards_the_ends": "rises" if d > 0 else ("falls" if d < 0 else "holds")}


def mac(a, b, m):
    return float((a @ (m * b)) ** 2 / ((a @ (m * a)) * (b @ (m * b))))


def dominant(energy_col):
    order = np.argsort(energy_col)[::-1]
    return [(COORDINATES[i], float(energy_col[i])) for i in order
            if energy_col[i] >= DOMINANT_SHARE]


def named_modes(freqs, energy):
    """Indices of the paper's two modes by their dominant coordinates: mode 1, the flexible
    mode with the largest steering-wheel + column share below 30 Hz; mode 2, the flexible
    mode with the largest column + pinion share above 30 Hz."""
    flexible = freqs > RIGID_HZ
    sw_c = (energy[Q_SW] + energy[Q_C]) * flexible * (freqs < 30.0)
    c_p = (energy[Q_C] + energy[Q_P]) * flexible * (freqs >= 30.0)
    return {"mode 1": int(np.argmax(sw_c)), "mode 2": int(np.argmax(c_p))}


def analysis(setup, held=False, n_positions=16):
    """Per ratio (variable, constant): the rack sweep of every mode's frequency, the paper's
    two modes at centre and end with their shapes, dominant coordinates and MAC."""
    travel = setup.plant.rack.travel_m
    xs = np.linspace(0.0, travel, n_positions)
    out = {"rack_positions_m": xs.tolist(), "patches": "held" if held else "free"}
    for label, vr in (("variable", True), ("constant", False)):
        p = mechanism(setup, vr)
        sweep = [modes(p, x, held)[0] for x in xs]
        f0, s0, e0, m = modes(p, 0.0, held)
        f1, s1, e1, _ = modes(p, travel, held)
        named = {}
        # ln(1/G^2) from centre to end: what the energy analysis multiplies
        g = [rack_gain(x, p[MechParam.GAIN_CENTRE], p[MechParam.GAIN_END], p[MechParam.GAIN_X1], p[MechParam.GAIN_X2])
             for x in (0.0, travel)]
        d_ln_inv_g2 = 2.0 * np.log(g[0] / g[1])
        for name, i in named_modes(f0, e0).items():
            macs = [mac(s0[:, i], s1[:, j], m) for j in range(s1.shape[1])]
            j = int(np.argmax(macs))
            named[name] = {"centre_hz": float(f0[i]), "end_hz": float(f1[j]),
                           "change_percent": float(100 * (f1[j] / f0[i] - 1)),
                           "mac_centre_end": macs[j],
                           "dominant_centre": dominant(e0[:, i]),
                           "shape_centre": s0[:, i].tolist(),
                           "sweep_hz": [float(f[np.argmin(abs(f - f0[i]))]) for f in sweep]}
            if vr:                 # (with a constant ratio nothing moves the mode)
                energy = ratio_sensitivity(p, 0.0, s0[:, i], f0[i])
                energy["first_order_change_percent"] = float(
                    100 * np.expm1(energy["d_ln_f_d_ln_inv_gain_squared"] * d_ln_inv_g2))
                named[name]["energy_centre"] = energy
        out[label] = {"centre_hz": f0.tolist(), "end_hz": f1.tolist(), "named": named,
                      "sweep_hz": [f.tolist() for f in sweep]}
    return out


def text(result):
    lines = [f"contact patches {result['patches']}; frequencies at the rack's centre and end"]
    for label in ("variable", "constant"):
        r = result[label]
        lines.append(f"{label} ratio: centre " + " ".join(f"{f:.2f}" for f in r["centre_hz"])
                     + " Hz")
        lines.append(f"{'':>{len(label)}}        end    " + " ".join(
            f"{f:.2f}" for f in r["end_hz"]) + " Hz")
        for name, m in r["named"].items():
            pc, pe, pdom = PAPER[name]
            dom = ", ".join(f"{c} {100 * s:.0f} %" for c, s in m["dominant_centre"])
            lines.append(f"  {name}: {m['centre_hz']:.2f} -> {m['end_hz']:.2f} Hz "
                         f"({m['change_percent']:+.1f} %), MAC centre-end "
                         f"{m['mac_centre_end']:.3f}; dominant: {dom}  [paper: {pc} -> {pe} "
                         f"Hz ({100 * (pe / pc - 1):+.1f} %), {pdom}]")
            e = m.get("energy_centre")
            if e is None:
                continue
            lines.append(f"    rack side at the centre: strain {100 * e['rack_strain_share']:.1f} "
                         f"%, kinetic {100 * e['rack_kinetic_share']:.1f} % of the mode's energy; "
                         f"d ln f / d ln(1/G^2) = {e['d_ln_f_d_ln_inv_gain_squared']:+.4f}: "
                         f"{e['towards_the_ends']} towards the ends (first order "
                         f"{e['first_order_change_percent']:+.1f} %)")
    return "\n".join(lines)


def modes_figure(result):
    """The paper's two modes against the rack position, variable and constant ratio."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    xs = np.array(result["rack_positions_m"]) * 1e3
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, name in zip(axes, ("mode 1", "mode 2")):
        for label, style in (("variable", "o-"), ("constant", "s--")):
            m = result[label]["named"][name]
            ax.plot(xs, m["sweep_hz"], style, label=f"{label} ratio")
        ax.set_title(f"{name} (paper: {PAPER[name][0]} -> {PAPER[name][1]} Hz)", fontsize=9)
        ax.set_xlabel("rack position from centre [mm]")
        ax.set_ylabel("natural frequency [Hz]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"Power steering mechanism, contact patches {result['patches']}", fontsize=10)
    fig.tight_layout()
    return fig


def shapes_figure(result):
    """The two modes' shapes at the centre (variable ratio), one bar per coordinate."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for ax, name in zip(axes, ("mode 1", "mode 2")):
        m = result["variable"]["named"][name]
        ax.bar(range(12), m["shape_centre"])
        ax.set_title(f"{name} at the centre, {m['centre_hz']:.2f} Hz", fontsize=9)
        ax.set_ylabel("mode shape\n(largest |q| = 1)")
        ax.grid(alpha=0.3)
    axes[-1].set_xticks(range(12), COORDINATES, rotation=45, fontsize=8)
    fig.tight_layout()
    return fig


def plot(result, out_dir):
    """hps_modes.png and hps_mode_shapes.png in out_dir, 100 dpi."""
    import matplotlib.pyplot as plt

    from rig.outputs import save_figure
    for name, build in (("hps_modes.png", modes_figure), ("hps_mode_shapes.png", shapes_figure)):
        fig = build(result)
        save_figure(fig, Path(out_dir) / name, "--plot-dir", dpi=100)
        plt.close(fig)


def run(setup, args, held):
    from rig.strict_json import dumps
    result = analysis(setup, held=held)
    if args.plot_dir:
        plot(result, args.plot_dir)
    if args.json:
        sys.stdout.write(dumps(result, indent=1) + "\n")
    else:
        print(text(result))
    return 0


def run_analyze(setup, args):
    """`rig analyze` for this article: the modal analysis; the closed-centre options refused."""
    from rig.errors import RigInputError
    for opt in ("compare_replays", "design_prefilter", "ideal_spring"):
        if getattr(args, opt, None):
            raise RigInputError("--" + opt.replace("_", "-"), "the closed-centre rig's; for "
                                f"{ARTICLE} rig analyze is the modal analysis (--json, "
                                f"--plot-dir, --patches)")
    return run(setup, args, held=args.patches == "held")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bench", default=str(ROOT / "config/hps_variable_ratio/bench.toml"))
    ap.add_argument("--patches", choices=("free", "held"), default="free")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--plot-dir")
    args = ap.parse_args(argv)
    from rig.config import RigSetup
    from rig.errors import RigInputError
    try:
        return run(RigSetup(args.bench, None, {}), args, held=args.patches == "held")
    except RigInputError as exc:
        print(f"rig: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
