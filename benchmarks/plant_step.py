"""Cost of one plant control period (10 substeps of the rig model) and of one period of the
rig controller, compiled vs interpreted.

    .venv/bin/python benchmarks/plant_step.py

The interpreted figures run the same kernel source through CPython (numba's .py_func,
with its helpers interpreted too), which is what each would cost without numba.
"""
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

# the interpreted figure needs numba's dispatchers and their .py_func: the JIT, not the
# library compiled ahead of time (the same machine code, tests/test_kernels.py)
os.environ["RIG_KERNELS"] = "jit"
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import rig_plant_models.closed_centre_ehps.steering_rig as sr  # noqa: E402
import rig_plant_models.hydraulics as hy  # noqa: E402
from rig.config import RigSetup  # noqa: E402
from rig_plant_models.closed_centre_ehps import parameters as cc_parameters  # noqa: E402


def per_call_us(fn, n):
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        times.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(times)


def interpreted(modules):
    """Swap every jitted function of `modules` for its Python source; returns the undo."""
    saved = {}
    for mod in modules:
        for name in dir(mod):
            obj = getattr(mod, name)
            if hasattr(obj, "py_func"):
                saved[(mod, name)] = obj
                setattr(mod, name, obj.py_func)
    return lambda: [setattr(mod, name, obj) for (mod, name), obj in saved.items()]


def controller_period():
    """(compiled, interpreted) us of one closed-centre controller period on logged-like
    measurements (a sine of torque and rack travel)."""
    import math

    import rig_controllers.closed_centre_ehps.boost as cb
    import rig_controllers.closed_centre_ehps.load_force as cl
    import rig_controllers.closed_centre_ehps.prefilter as cp
    import rig_controllers.closed_centre_ehps.pressure as cpr
    import rig_controllers.closed_centre_ehps.rig_controller as cs
    import rig_controllers.discrete as cd
    setup = RigSetup(ROOT / "config/closed_centre_ehps/bench.toml",
                     ROOT / "config/closed_centre_ehps/scenarios/sine_25deg.toml")
    ctrl = setup.make_controller()
    ms = [{"torsion_bar_torque_nm": 3 * math.sin(k / 50), "steering_wheel_angle_rad": 0.0,
           "rack_position_m": 0.01 * math.sin(k / 50), "supply_pressure_pa": 2e7,
           "right_chamber_pressure_pa": 1e6 + 5e5 * math.sin(k / 50),
           "left_chamber_pressure_pa": 1e6, "load_cylinder_force_n": 100.0 * math.cos(k / 50)}
          for k in range(1000)]
    it = iter(range(10 ** 9))
    def step():
        return (ctrl.step(ms[next(it) % 1000]))
    compiled = per_call_us(step, 20000)
    undo = interpreted((cs, cpr, cl, cp, cd, cb, hy))
    interp = per_call_us(step, 2000)
    undo()
    return compiled, interp


def main():
    setup = RigSetup(ROOT / "config/closed_centre_ehps/bench.toml",
                     ROOT / "config/closed_centre_ehps/scenarios/sine_25deg.toml")
    plant = sr.SteeringRigPlant(cc_parameters(setup), setup.period_s)
    cmd = [0.01, 0.005, 0.005, 0.01, 0.0]
    compiled = per_call_us(lambda: plant.step(cmd, 0.1, 0.0), 20000)
    undo = interpreted((sr, hy))
    x, p = plant.state.copy(), plant._p
    y = np.zeros(sr.N_OUT)
    c = np.array(cmd)
    interp = per_call_us(lambda: sr.rig_advance(x, p, c, 0.1, 0.0, plant.n_substeps, y), 200)
    undo()
    print(f"plant step ({plant.n_substeps} substeps): numba {compiled:.1f} us, "
          f"interpreted {interp:.0f} us, ratio {interp / compiled:.0f}x")
    c, i = controller_period()
    print(f"rig controller period (its Python wrapper included): numba {c:.1f} us, "
          f"interpreted {i:.0f} us, ratio {i / c:.0f}x")


if __name__ == "__main__":
    main()
