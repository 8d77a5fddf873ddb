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


# Foxglove's log message (its Log panel), in Foxglove's JSON schema for it (foxglove.Log of
# the foxglove-sdk schemas): every /rig/events record again, written by the log writer with
# the log time as its timestamp
FOXGLOVE_LOG_TOPIC = "/rig/log"
FOXGLOVE_LOG_SCHEMA = {
    "title": "foxglove.Log", "description": "A log message", "type": "object",
    "properties": {
        "timestamp": {"type": "object", "title": "time", "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
            "description": "Timestamp of log message"},
        "level": {"title": "foxglove.LogLevel", "description": "Log level", "oneOf": [
            {"title": t, "const": i} for i, t in enumerate(
                ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"))]},
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"}},
    "required": ["timestamp", "level", "message", "name", "file", "line"]}
INFO, WARNING, ERROR = 2, 3, 4


def foxglove_log_channel():
    """(topic, schema name, schema encoding, schema bytes, message encoding) of /rig/log."""
    import json
    return (FOXGLOVE_LOG_TOPIC, "foxglove.Log", "jsonschema",
            json.dumps(FOXGLOVE_LOG_SCHEMA).encode(), "json")


def log_level(kind, detail):
    """The Foxglove log level of an event: a trip to safe (the E-stop, a receive fault, a
    limit) an error, a receive fault or a bench input's change a warning, the rest (the
    states on the way, the operator's requests, a shutdown) information."""
    if kind == "state" and isinstance(detail, str) and detail.startswith("safe: ") \
            and detail != "safe: shutdown":
        return ERROR
    if kind in ("rx_fault", "bench_io", "fault"):
        return WARNING
    return INFO


def foxglove_log(log_ns, values):
    """The foxglove.Log message (bytes) of an /rig/events record at log time log_ns."""
    import orjson
    kind, detail, state = values[0], values[1], values[2]
    return orjson.dumps({"timestamp": {"sec": log_ns // 1_000_000_000,
                                       "nsec": log_ns % 1_000_000_000},
                         "level": log_level(kind, detail),
                         "message": f"{detail} [{state}]", "name": f"rig.{kind}",
                         "file": "", "line": 0})


MEDIA_TYPES = {".toml": "application/toml", ".dbc": "text/plain", ".csv": "text/csv"}


def attachments(setup):
    """The run's configuration files as the log's attachments: [(name, media type, bytes)],
    each file as it was read (its bytes checked against the SHA-256 taken when the setup
    read it; a file changed since is left out, and its digest in rig.provenance says what
    was read). Names as rig.provenance's config_sha256 gives them."""
    import hashlib
    from pathlib import Path

    from rig.provenance import config_files
    out = []
    for (path, digest), name in zip(sorted(setup.file_sha256.items()), config_files(setup)):
        try:
            raw = Path(path).read_bytes()
        except OSError:
            continue
        if hashlib.sha256(raw).hexdigest() != digest:
            continue
        out.append((name, MEDIA_TYPES.get(Path(path).suffix.lower(), "text/plain"), raw))
    return out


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
    """(the run's start as a UTC datetime, the loop's own time then, s) from a log's
    metadata (run_metadata's rig.run): what turns the loop's time into a date. On the bench
    the log's times are the loop's (monotonic) plus rig.run's log_time_offset_ns."""
    import datetime
    run = meta["rig.run"]
    offset_s = int(run.get("log_time_offset_ns", "0")) * 1e-9
    return (datetime.datetime.fromisoformat(run["start_utc"]),
            float(run["log_time_at_start_s"]) - offset_s)


def loop_time_offset_ns(meta):
    """What the writer added to the loop's clock for the log's times (a bench log's Unix
    time less its monotonic time at the start; 0 for a replay or an older log): log time -
    this = the loop's own time, which the daemon's replies (t_s) and each message's
    publish time speak."""
    run = meta.get("rig.run", {})
    try:
        return int(run.get("log_time_offset_ns", "0")) if isinstance(run, dict) else 0
    except (TypeError, ValueError):
        return 0


def date_offset_ns(log):
    """date_offset_s in integer nanoseconds, exact: start_utc (to its microsecond) less
    log_time_at_start_s rounded to the nanosecond."""
    import datetime
    import math

    from rig.errors import RigInputError
    run = log.metadata.get("rig.run", {})
    start, base = run.get("start_utc"), run.get("log_time_at_start_s")
    if start is None and base is None:
        return None
    try:
        when = datetime.datetime.fromisoformat(start)
        base = float(base)
    except (TypeError, ValueError):
        raise RigInputError(log.path, f"rig.run: start_utc {start!r} / log_time_at_start_s "
                                      f"{base!r} are not a UTC time and a number") from None
    if when.tzinfo is None or not math.isfinite(base) or abs(base) > 1.0e10:
        raise RigInputError(log.path, "rig.run: start_utc needs its time zone and "
                                      "log_time_at_start_s a finite time")
    epoch = datetime.datetime(1970, 1, 1, tzinfo=datetime.UTC)
    return (when - epoch) // datetime.timedelta(microseconds=1) * 1000 - round(base * 1e9)


def versions():
    """The versions a run used, from the installed packages' metadata (no imports). A
    package whose metadata cannot be read is recorded as such, the others still are."""
    from importlib.metadata import PackageNotFoundError, distribution
    out = {"python": platform.python_version()}
    for dist in ("ehps-rig", "numpy", "scipy", "python-can", "cantools", "mcap", "numba"):
        try:
            out[dist] = _version(distribution(dist))
        except PackageNotFoundError:
            out[dist] = "not installed"
        except Exception as exc:   # noqa: BLE001 (its metadata unreadable: no version, no stop)
            out[dist] = f"unreadable: {exc!r}"
    return {"ehps-rig": out.pop("ehps-rig"), **out}


def _version(dist):
    """A distribution's version from the Version line of its metadata's header: what
    `dist.version` gives, without parsing the whole file as a mail message (numpy's holds
    its licences: a replay's start waited 30-40 ms for the seven)."""
    for name in ("METADATA", "PKG-INFO"):
        text = dist.read_text(name)
        if text is None:
            continue
        for line in text.splitlines():
            if not line:               # the header's end
                break
            if line.startswith("Version:"):
                return line[len("Version:"):].strip()
    return dist.version


def run_metadata(setup, kind, log_time_at_start_s=0.0, unit=None, log_time_offset_ns=0,
                 start_unix_ns=None, **run):
    """Metadata records of a log: the full configuration, the versions (None: the writer
    process's `versions()`, rig.logs.writer_process), the run and its provenance
    (rig.provenance: commit, dirty tree, configuration files' SHA-256, and unit = {"dut",
    "operator", "station"} where given).

    Traceability: `start_utc` is the wall-clock (UTC) time of the run's start and
    `log_time_at_start_s` the log's own time base at that moment, taken together, so that
    any log time t is the date start_utc + (t - log_time_at_start_s). A replay's log time
    is its virtual time (from 0). A bench's is Unix time in ns, as Foxglove and other
    stations' logs read it: the loop's monotonic clock plus `log_time_offset_ns` (Unix less
    monotonic at the start, one constant for the run, so the times never step), which the
    writer adds; each message's publish time keeps the monotonic time itself.
    log_time_at_start_s: the loop's own time at the start (the offset is added here);
    start_unix_ns: the Unix time taken with it (default: now), so that the two agree to the
    microsecond start_utc keeps."""
    import datetime

    from rig.provenance import provenance
    from rig.strict_json import dumps
    start = datetime.datetime.now(datetime.UTC) if start_unix_ns is None else \
        datetime.datetime(1970, 1, 1, tzinfo=datetime.UTC) + datetime.timedelta(
            microseconds=start_unix_ns // 1000)
    prov = provenance(setup, **(unit or {}))
    # MCAP metadata holds strings: the hashes as one JSON object, a dirty flag not known
    # as "unknown", a unit, operator or station not given as "none"
    prov = {k: (dumps(v) if isinstance(v, dict) else str(v).lower() if isinstance(v, bool)
                else ("unknown" if k == "dirty" else "none") if v is None else str(v))
            for k, v in prov.items()}
    # the versions (None here) are looked up by the log's writer process: the same
    # interpreter and packages, where the package metadata's reader is loaded already (mcap
    # imports it) and the lookup waits for nothing (here it cost the start-up tens of ms)
    return {"rig.config": setup.documents(), "rig.versions": None,
            "rig.provenance": prov,
            "rig.run": {"kind": kind, "article": setup.article_name, **run,
                        "start_utc": start.isoformat(timespec="microseconds"),
                        "log_time_at_start_s": repr(
                            float(log_time_at_start_s) if not log_time_offset_ns else
                            (round(float(log_time_at_start_s) * 1e9) + log_time_offset_ns)
                            / 1e9),
                        **({"log_time_offset_ns": str(int(log_time_offset_ns))}
                           if log_time_offset_ns else {}),
                        "rate_hz": setup.bench.loop.rate_hz,
                        "bus_load_percent": f"{100 * setup.bus_load:.1f}",
                        "transport_delay_s": f"{setup.transport_delay_s:.6g}"}}
