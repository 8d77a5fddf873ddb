"""The rig's MCAP log layout: channels (topic, fields with SI units in the names, JSON
types) and the run's metadata."""
import platform
from controllers.steering import COMMANDS, INTERNALS, MEASUREMENTS
from plant_models.steering_rig import TRUTH_NAMES
from rig.log import Channel

SENSORS = Channel("/rig/sensors", ("cycle",) + MEASUREMENTS + ("load_pressure_pa",),
                  description="Accepted sensor values at each cycle (last good value held); "
                              "load_pressure_pa = right - left chamber pressure")
COMMAND = Channel("/rig/commands", ("cycle",) + COMMANDS + ("rig_state",),
                  description="Valve spool references sent (fractions of rated stroke)")
CONTROLLER = Channel("/rig/controller", ("cycle",) + INTERNALS,
                     description="Controller internals: boost reference, pre-filtered "
                                 "reference, chamber references, adaptive K_q/K_c estimates")
TIMING = Channel("/rig/loop_timing",
                 ("cycle", "compute_s", "lateness_s", "period_s", "overruns"),
                 description="Per-cycle compute time (wall clock), lateness and period")
EVENTS = Channel("/rig/events", ("kind", "detail", "state"), ("string", "string", "string"),
                 description="State transitions, faults and notices")
CAN_RX = Channel("/can/rx", ("items",), ("array",),
                 item_fields=("id", "data", "accepted", "fault"),
                 item_types=("integer", "string", "boolean", "string"),
                 description="Every frame received in the cycle: id, hex data, whether the "
                             "receive checks accepted it and why not")
CAN_TX = Channel("/can/tx", ("items",), ("array",), item_fields=("id", "data"),
                 item_types=("integer", "string"),
                 description="Every frame sent in the cycle: id, hex data")
PLANT = Channel("/plant/truth", TRUTH_NAMES + ("steering_wheel_angle_reference_rad",),
                description="Simulated plant's own state (replays only)")

ALL = (SENSORS, COMMAND, CONTROLLER, TIMING, EVENTS, CAN_RX, CAN_TX, PLANT)
I_SENSORS, I_COMMAND, I_CONTROLLER, I_TIMING, I_EVENTS, I_RX, I_TX, I_PLANT = range(len(ALL))
WALL_CLOCK_FIELDS = {TIMING.topic: ("compute_s",)}   # not reproducible between runs


def versions():
    import can
    import cantools
    import numba
    import numpy
    import scipy
    from importlib.metadata import version
    return {"ehps-rig": version("ehps-rig"), "python": platform.python_version(),
            "numpy": numpy.__version__, "scipy": scipy.__version__,
            "python-can": can.__version__, "cantools": cantools.__version__,
            "mcap": version("mcap"), "numba": numba.__version__}


def run_metadata(setup, kind, **run):
    """Metadata records of a log: the full configuration, the versions, and the run."""
    return {"rig.config": setup.documents(), "rig.versions": versions(),
            "rig.run": {"kind": kind, **run, "rate_hz": setup.bench.loop.rate_hz,
                        "bus_load_percent": f"{100 * setup.bus_load:.1f}"}}
