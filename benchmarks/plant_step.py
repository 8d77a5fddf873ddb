"""Cost of one plant control period (10 substeps of the rig model), compiled vs interpreted.

    .venv/bin/python benchmarks/plant_step.py

The interpreted figure runs the same kernel source through CPython (numba's .py_func,
with its helpers interpreted too), which is what the plant would cost without numba.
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

from rig.config import RigSetup  # noqa: E402
import plant_models.steering_rig as sr  # noqa: E402
import plant_models.hydraulics as hy  # noqa: E402
from plant_models.closed_centre_ehps import parameters as cc_parameters  # noqa: E402


def per_call_us(fn, n):
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        times.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(times)


def main():
    setup = RigSetup(ROOT / "config/closed_centre_ehps/bench.toml", ROOT / "config/closed_centre_ehps/scenarios/sine_25deg.toml")
    plant = sr.SteeringRigPlant(cc_parameters(setup), setup.period_s)
    cmd = [0.01, 0.005, 0.005, 0.01, 0.0]
    compiled = per_call_us(lambda: plant.step(cmd, 0.1, 0.0), 20000)
    # interpreted: swap every jitted function for its Python source
    saved = {}
    for mod in (sr, hy):
        for name in dir(mod):
            obj = getattr(mod, name)
            if hasattr(obj, "py_func"):
                saved[(mod, name)] = obj
                setattr(mod, name, obj.py_func)
    x, p = plant.state.copy(), plant._p
    y = np.zeros(sr.N_OUT)
    c = np.array(cmd)
    interp = per_call_us(lambda: sr.rig_advance(x, p, c, 0.1, 0.0, plant.n_substeps, y), 200)
    for (mod, name), obj in saved.items():
        setattr(mod, name, obj)
    print(f"plant step ({plant.n_substeps} substeps): numba {compiled:.1f} us, "
          f"interpreted {interp:.0f} us, ratio {interp / compiled:.0f}x")


if __name__ == "__main__":
    main()
