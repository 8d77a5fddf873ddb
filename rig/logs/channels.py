"""The rig's MCAP log layout: channels (topic, fields with SI units in the names, JSON
types) and the run's metadata."""
import platform

from rig.logs.channel import Channel


def _sensors(setup):
    a = setup.bench.article
    derived = "".join(f"; {d.name} = {d.plus} - {d.minus}" for d in a.derived)
    names = tuple(a.measurements) + tuple(d.name for d in a.derived)
    return Channel("/rig/sensors", ("cycle",) + names,
                   ("integer",) + ("number",) * len(names),
                   description="Accepted sensor values at each cycle (last good value held)"
                               + derived)


def _commands(setup):
    return Channel("/rig/commands", ("cycle",) + setup.command_names + ("rig_state",),
                   ("integer",) + ("number",) * len(setup.command_names) + ("integer",),
                   description=setup.bench.article.commands_description)


def _controller(setup):
    internals = tuple(setup.bench.article.internals)
    return Channel("/rig/controller", ("cycle",) + internals,
                   ("integer",) + ("number",) * len(internals),
                   description=f"Controller internals of {setup.article_name}")


TIMING = Channel("/rig/loop_timing",
                 ("cycle", "compute_s", "lateness_s", "period_s", "overruns"),
                 ("integer", "number", "number", "number", "integer"),
                 description="Per-cycle compute time (wall clock), lateness and period")
EVENTS = Channel("/rig/events", ("kind", "detail", "state", "utc"),
                 ("string", "string", "string", "string"),
                 description="State transitions, faults and notices; utc: the wall-clock time "
                             "of the event (the run's start plus its log time since)")
CAN_RX = Channel("/can/rx", ("items",), ("array",),
                 item_fields=("id", "data", "accepted", "fault"),
                 item_types=("integer", "string", "boolean", "string"),
                 description="Every frame received in the cycle: id, hex data, whether the "
                             "receive checks accepted it and why not")
CAN_TX = Channel("/can/tx", ("items",), ("array",), item_fields=("id", "data"),
                 item_types=("integer", "string"),
                 description="Every frame sent in the cycle: id, hex data")


def channels_for(setup, plant_truth=None):
    """The log's channels for this setup, in the order of the I_* indices; /plant/truth
    (the simulated plant's own state, replays only) where plant_truth names are given."""
    out = (_sensors(setup), _commands(setup), _controller(setup), TIMING, EVENTS, CAN_RX, CAN_TX)
    if plant_truth is not None:
        out += (Channel("/plant/truth", tuple(plant_truth),
                        description="Simulated plant's own state (replays only)"),)
    return out


I_SENSORS, I_COMMAND, I_CONTROLLER, I_TIMING, I_EVENTS, I_RX, I_TX, I_PLANT = range(8)
# not reproducible between runs: a cycle's compute time, an event's wall-clock date
WALL_CLOCK_FIELDS = {TIMING.topic: ("compute_s",), EVENTS.topic: ("utc",)}


def utc_anchor(meta):
    """(the run's start as a UTC datetime, the log time then, s) from a log's metadata
    (run_metadata's rig.run): what turns a log time into a date."""
    import datetime
    run = meta["rig.run"]
    return (datetime.datetime.fromisoformat(run["start_utc"]),
            float(run["log_time_at_start_s"]))


def versions():
    """The versions a run used, from the installed packages' metadata (no imports)."""
    from importlib.metadata import PackageNotFoundError, version
    out = {"python": platform.python_version()}
    for dist in ("ehps-rig", "numpy", "scipy", "python-can", "cantools", "mcap", "numba"):
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            out[dist] = "not installed"
    return {"ehps-rig": out.pop("ehps-rig"), **out}


def run_metadata(setup, kind, log_time_at_start_s=0.0, unit=None, **run):
    """Metadata records of a log: the full configuration, the versions, the run and its
    provenance (rig.provenance: commit, dirty tree, configuration files' SHA-256, and
    unit = {"dut", "operator", "station"} where given).

    Traceability: `start_utc` is the wall-clock (UTC) time of the run's start and
    `log_time_at_start_s` the log's own time base (a replay's virtual time, a bench's
    monotonic clock) at that moment, taken together, so that any log time t is the date
    start_utc + (t - log_time_at_start_s)."""
    import datetime

    from rig.provenance import provenance
    from rig.strict_json import dumps
    start = datetime.datetime.now(datetime.UTC)
    prov = provenance(setup, **(unit or {}))
    # MCAP metadata holds strings: the hashes as one JSON object, a dirty flag not known
    # as "unknown", a unit, operator or station not given as "none"
    prov = {k: (dumps(v) if isinstance(v, dict) else str(v).lower() if isinstance(v, bool)
                else ("unknown" if k == "dirty" else "none") if v is None else str(v))
            for k, v in prov.items()}
    return {"rig.config": setup.documents(), "rig.versions": versions(),
            "rig.provenance": prov,
            "rig.run": {"kind": kind, "article": setup.article_name, **run,
                        "start_utc": start.isoformat(timespec="microseconds"),
                        "log_time_at_start_s": repr(float(log_time_at_start_s)),
                        "rate_hz": setup.bench.loop.rate_hz,
                        "bus_load_percent": f"{100 * setup.bus_load:.1f}",
                        "transport_delay_s": f"{setup.transport_delay_s:.6g}"}}
