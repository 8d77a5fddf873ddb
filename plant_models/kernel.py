"""What every compiled plant kernel's Python wrapper does alike: the substeps of a control
period, and the parameter array the kernel reads by named index."""
import numpy as np


def substeps_per_period(period_s, substep_s):
    """The whole number of plant substeps in a control period, or ValueError."""
    n_sub = period_s / substep_s
    if abs(n_sub - round(n_sub)) > 1e-9 or round(n_sub) < 1:
        raise ValueError(f"control period {period_s} s is not a whole number of plant "
                         f"substeps ({substep_s} s)")
    return int(round(n_sub))


def parameter_array(names, values, what):
    """values ({name: SI value}) as a float array in the kernel's order `names`."""
    missing = [n for n in names if n not in values]
    if missing:
        raise ValueError(f"{what} parameters missing: {missing}")
    return np.array([float(values[n]) for n in names])
