"""The boost curve seen in a log (the article's plot `rig inspect --boost-curve PNG`): the
curve the run used, rebuilt from the configuration in the log's metadata, and load
pressure against torsion-bar torque over it."""
import numpy as np

from rig.errors import RigInputError
from rig.logs.inspect import case_title, signal
from rig.outputs import save_figure


def valve_from_log(log, curve=None):
    """The boost curve a log's run used, rebuilt from the configuration in its metadata
    and validated by the article's own schemas (a forged or partial one is refused)."""
    from pydantic import ValidationError

    from rig.config.articles import article
    from rig_controllers.closed_centre_ehps import valve_of
    from rig_plant_models.closed_centre_ehps import BoostCurveConfig
    plant_model = article("closed_centre_ehps", str(log.path)).plant_model
    bench, plant, curves = (log.config(n) for n in ("bench.toml", "plant.toml",
                                                    "boost_curves.toml"))
    if bench is None or plant is None or curves is None:
        raise RigInputError(log.path, "the boost-curve plot is for closed_centre_ehps logs; this "
                                      "log has no boost curves in its configuration")
    ctrl = bench.get("controller")
    name = curve or (ctrl.get("boost_curve") if isinstance(ctrl, dict) else None)
    if not isinstance(name, str):
        raise RigInputError(log.path, "metadata rig.config bench.toml: no controller.boost_curve")
    if name not in curves:
        raise RigInputError(log.path, f"boost curve {name!r} not in the log's configuration")
    try:
        c = BoostCurveConfig.model_validate(curves[name])
        p = plant_model.model_validate(plant)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(x) for x in err["loc"])
        raise RigInputError(log.path, f"metadata rig.config: {where}: {err['msg']}") from None
    return name, valve_of(c, p)


def plot_boost_curve(log, out_png):
    """Load pressure against torsion-bar torque as logged, over the configured boost curve."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    _, tq, _ = signal(log, "sensors.torsion_bar_torque_nm")
    _, pl, _ = signal(log, "sensors.load_pressure_bar")
    name, valve = valve_from_log(log)
    tt = np.linspace(min(tq.min(), -1.0), max(tq.max(), 1.0), 400)
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.plot(tq, pl, ".", ms=1.5, alpha=0.4, label="logged (p_R - p_L against torsion-bar torque)")
    ax.plot(tt, [valve.load_pressure(x) / 1e5 for x in tt], "k-", lw=1.2,
            label=f"configured boost curve '{name}' (eq 5, zero load flow)")
    ax.set_xlabel("torsion-bar torque [Nm]")
    ax.set_ylabel("load pressure [bar]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Boost curve seen in {log.path.name}\n{case_title(log)}", fontsize=9)
    fig.tight_layout()
    save_figure(fig, out_png, "--boost-curve", dpi=110)
    plt.close(fig)


