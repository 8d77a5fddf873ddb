"""The figure of a measure's trend: its values in the order the units were tested, the
limit band (a step where the plan's limits changed), the mean, and each segment's Cpk/Ppk.
"""


def _fmt(v):
    return "n/a" if v is None else f"{v:.2f}"


def trend_figure(tr, measure, unit):
    """A matplotlib figure of rig.results.stats.trend's result."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    pts = tr["points"]
    fig, ax = plt.subplots(figsize=(10, 5.2))
    i = np.arange(1, len(pts) + 1)             # run numbers, as `rig results trend` says
    v = np.array([p["value"] for p in pts], dtype=float)
    lo = np.array([np.nan if p["lo"] is None else p["lo"] for p in pts], dtype=float)
    hi = np.array([np.nan if p["hi"] is None else p["hi"] for p in pts], dtype=float)
    if len(pts):
        # the band of each run's own limits, drawn as steps half a run either side
        edges = np.append(i - 0.5, i[-1] + 0.5)
        finite = np.concatenate([v, lo[~np.isnan(lo)], hi[~np.isnan(hi)]])
        pad = 0.1 * (np.ptp(finite) or 1.0)
        none = np.isnan(lo) & np.isnan(hi)           # a run whose measure had no limit
        band_lo = np.where(np.isnan(lo), finite.min() - pad, lo)
        band_hi = np.where(none, band_lo, np.where(np.isnan(hi), finite.max() + pad, hi))
        ax.stairs(band_hi, edges, baseline=band_lo, fill=True, color="tab:green", alpha=0.15,
                  label="limits")
        ax.stairs(hi, edges, baseline=None, color="tab:green", lw=1.2)
        ax.stairs(lo, edges, baseline=None, color="tab:green", lw=1.2)
        ax.set_ylim(finite.min() - pad, finite.max() + pad)
        bad = np.array([p["outcome"] != "pass" for p in pts])
        ax.plot(i[~bad], v[~bad], "o", ms=3.5, color="tab:blue", label="pass")
        if bad.any():
            ax.plot(i[bad], v[bad], "x", ms=6, color="tab:red", label="fail")
        for k, s in enumerate(tr["segments"]):
            a, b = s["first"] + 0.5, s["last"] + 1.5          # its runs' band, 1-based
            ax.hlines(s["mean"], a, b, color="0.3", lw=0.9, ls="--",
                      label="mean of each limit segment" if k == 0 else None)
            if s["first"]:
                ax.axvline(a, color="0.6", lw=0.6, ls=":")
            ax.text(a, 1.01, f"n {s['n']}, Cpk {_fmt(s['cpk'])}, Ppk {_fmt(s['ppk'])}"
                    + (" (few)" if s["few"] else ""),
                    transform=ax.get_xaxis_transform(), fontsize=8, va="bottom")
        from matplotlib.ticker import MaxNLocator
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        first, last = pts[0]["start_utc"], pts[-1]["start_utc"]
        ax.set_xlabel(f"run, in the order the units were tested ({first:%Y-%m-%d} to "
                      f"{last:%Y-%m-%d} UTC)")
    ax.set_ylabel(f"{measure} ({unit})" if unit else measure)
    sigma = "n/a" if tr["sigma"] is None else f"{tr['sigma']:.3g}"
    ax.set_title(f"{measure}: {tr['n']} values, sigma {sigma}"
                 + (f", {tr['missing']} runs without a value" if tr["missing"] else ""),
                 pad=18)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=4, fontsize=8,
              frameon=False)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig
