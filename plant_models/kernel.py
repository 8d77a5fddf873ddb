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


def load_kernel(advance, state, *args):
    """Call a compiled kernel once for one substep on scratch copies of its state and
    outputs, so that loading it (a third of a second from numba's cache) happens when the
    plant is built, not in the first period of a run on a real clock. args: the kernel's
    arguments after the state, the outputs array last; the substep count is passed as 1
    where the kernel's argument list has `n_sub` (the second to last)."""
    scratch = [a.copy() if hasattr(a, "copy") else a for a in args]
    scratch[-2] = 1
    advance(state.copy(), *scratch)


def split_step(step, commands, split, n_substeps):
    """A single-command plant's period: step(command, n=None) over the whole period, or with
    split = (earlier commands, n) its first n substeps under the earlier command (the bench's
    transport delay, rig.plant_node) and the rest under the present one."""
    if split is not None and split[1] > 0:
        step(split[0][0], split[1])
        return step(commands[0], n_substeps - split[1])
    return step(commands[0])
