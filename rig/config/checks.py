"""The checks every article's setup gets, once its files are read: cross-field sense of the
bench (periods, limits, real time, logs), the article's declaration against its DBC, the
DBC's periods and start values, the bench's safety frame, the bus load and the transport
delay. Each refuses with setup.refuse, which names the --set option or the file."""
import hashlib
from typing import TYPE_CHECKING

from rig.canbus.codec import DBC_ENCODING, FD_LENGTHS, STATUS_FIELDS, STATUS_FRAME, RigCodec
from rig.config.tables import MAX_BUS_LOAD
from rig.errors import RigInputError

if TYPE_CHECKING:
    from rig.config.setup import RigSetup

SIMULATED_INTERFACES = ("virtual", "lockstep")


def safety_controller_line(setup, simulated):
    """A bench on a real bus runs with its safety controller's frame (the E-stop), or with
    `bench_io = "none: REASON"`: then the line a console shows (and None with one). Refused
    without either; a simulated bus needs neither."""
    if setup.bench.safety_io is not None or simulated \
            or setup.bench.can.interface in SIMULATED_INTERFACES:
        return None
    waiver = setup.bench.safety_io_waiver
    if waiver is None:
        raise RigInputError(setup.bench_path, "bench_io: this bench has no safety controller "
                            "frame (no E-stop the rig reads): on a real bus it runs with one, "
                            "or with bench_io = \"none: REASON\"")
    return f"no bench safety controller (no E-stop the rig reads): {waiver}"


def check_setup(setup: "RigSetup") -> None:
    b = setup.bench
    period = 1.0 / b.loop.rate_hz
    if 0.0 < b.log.split_every_s < 1.0:
        setup.refuse(("log", "split_every_s"), f"log.split_every_s = "
                    f"{b.log.split_every_s:g} s: a file of less than a second is no log "
                    f"(0 for one file)")
    if 0 < b.log.split_bytes < 1 << 20:
        setup.refuse(("log", "split_bytes"), f"log.split_bytes = {b.log.split_bytes}: a "
                    f"file smaller than the 1 MiB chunk is no log (0 for one file)")
    rate = ("loop", "rate_hz")
    substep = setup.article.substep_s(setup)
    n_sub = period / substep
    if abs(n_sub - round(n_sub)) > 1e-6:
        setup.refuse((rate, ("plant", "simulation", "substep_s")),
                    f"loop.rate_hz: period {period} s is not a whole number of plant "
                    f"substeps ({substep} s)")
    for key in ("sensor_timeout_s", "watchdog_s"):
        value = getattr(b.limits, key)
        if value < period:
            setup.refuse((("limits", key), rate),
                        f"limits.{key} = {value:g} s is shorter than one loop period "
                        f"({period:g} s): it would trip on every cycle")
    for i, chk in enumerate(b.limits.plausibility):
        if chk.frozen_s < 2 * period:
            setup.refuse((("limits", "plausibility"), rate),
                        f"limits.plausibility[{i}].frozen_s = {chk.frozen_s:g} s is shorter "
                        f"than two loop periods")
    if b.realtime.spin_us * 1e-6 > 0.25 * period:
        setup.refuse((("realtime", "spin_us"), rate),
                    f"realtime.spin_us = {b.realtime.spin_us:g} us is more than a quarter "
                    f"of the loop period ({1e6 * period:g} us): the loop would spin "
                    f"most of its time")
    if b.can.fd and b.can.data_bitrate < b.can.bitrate:
        setup.refuse((("can", "data_bitrate"), ("can", "bitrate")),
                    "can.data_bitrate is below can.bitrate")
    if setup.scenario is not None and setup.scenario.duration_s < period:
        setup.refuse(("scenario", "duration_s"),
                    f"duration_s = {setup.scenario.duration_s:g} s is shorter than one loop "
                    f"period ({period:g} s)", setup.scenario_path)
    check_declaration(setup)
    try:
        setup.codec = RigCodec(setup.dbc_path)
        # the codec decoded the file's bytes whole: encoding them back gives those bytes
        setup.file_sha256[str(setup.dbc_path)] = hashlib.sha256(
            setup.codec.text.encode(DBC_ENCODING)).hexdigest()
    except RigInputError as exc:
        name = setup._set_name(("dbc",))
        if name:
            raise RigInputError(name, f"{exc.source}: {exc.problem}") from None
        raise
    setup.sensor_signals = {info[0]: info for f in setup.codec.sent_by("PLANT")
                     for info in f.signal_info()}
    check_dbc_against_config(setup)
    check_bench_io(setup, period)
    ev = setup.scenario.bench if setup.scenario is not None else None
    if ev is not None:
        if setup.bench.safety_io is None:
            setup.refuse(("scenario", "bench"), "bench: this bench has no safety "
                        "controller ([bench_io]) to press", setup.scenario_path)
        if ev.estop_released_at_s is not None and (
                ev.estop_at_s is None or ev.estop_released_at_s <= ev.estop_at_s):
            setup.refuse(("scenario", "bench", "estop_released_at_s"),
                        "bench.estop_released_at_s: needs an earlier estop_at_s",
                        setup.scenario_path)
    setup.article.plant.check(setup)
    setup.article.controller.check(setup)
    load, rows = setup.codec.bus_load(b.loop.rate_hz, b.can.bitrate, b.can.fd,
                                     b.can.data_bitrate)
    setup.bus_load = load
    setup.bus_load_rows = rows
    setup.transport_delay_s = transport_delay(setup)
    if load > MAX_BUS_LOAD:
        setup.refuse((rate, ("can", "bitrate"), ("dbc",)),
                    f"bus load {100 * load:.1f} % at {b.loop.rate_hz:g} Hz and "
                    f"{b.can.bitrate} bit/s exceeds {100 * MAX_BUS_LOAD:.0f} % "
                    f"(worst-case stuffing, from {setup.dbc_path.name})")


def transport_delay(setup):
    """Sensor sampling to command application on the bench (loop.transport_delay): the
    plant's frames in one burst, the loop's compute, the rig's every-cycle frames."""
    b = setup.bench
    if b.loop.transport_delay == "none":
        return 0.0
    return setup.codec.transport_delay_s(b.can.bitrate, b.loop.compute_s, b.can.fd,
                                        b.can.data_bitrate)


# the fields the log's channels add beside the article's names (rig.logs.channels)
LOG_OWN_FIELDS = ("cycle", "rig_state")


def check_declaration(setup):
    """The article's interface in bench.toml against its modules: what the plant
    produces and takes, what the controller logs."""
    a = setup.bench.article
    for i, c in enumerate(a.commands):
        if not c.min <= c.safe <= c.max:
            setup.refuse(("article", "commands"),
                        f"article.commands[{i}] {c.name}: needs min <= safe <= max")
    names = a.measurements + [c.name for c in a.commands] + [d.name for d in a.derived]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        setup.refuse(("article",), f"article: {dup[0]} is declared twice")
    dup = sorted({n for n in a.internals if a.internals.count(n) > 1})
    if dup:
        setup.refuse(("article", "internals"), f"article.internals: {dup[0]} is declared twice")
    for n in names + list(a.internals):
        if n in LOG_OWN_FIELDS:
            setup.refuse(("article",), f"article: {n} is a name the log's records keep for "
                                       f"themselves ({', '.join(LOG_OWN_FIELDS)})")
    for d in a.derived:
        for n in (d.plus, d.minus):
            if n not in a.measurements:
                setup.refuse(("article", "derived"),
                            f"article.derived {d.name}: {n!r} is not a measurement")
    for name in setup.bench.calibration.tare_max_std:
        if name not in a.measurements:
            setup.refuse(("calibration", "tare_max_std", name),
                        f"calibration.tare_max_std.{name}: not one of the article's "
                        f"measurements")
    for name, value in setup.plant.sensor_offsets.items():
        if name not in a.measurements:
            setup.refuse(("plant", "sensor_offsets", name),
                        f"sensor_offsets.{name}: not one of the article's measurements",
                        setup.plant_path)
        if abs(value) > 1.0e9:
            setup.refuse(("plant", "sensor_offsets", name),
                        f"sensor_offsets.{name}: |{value:g}| is beyond any sensor",
                        setup.plant_path)
    for name, lim in setup.bench.limits.signal.items():
        if name not in a.measurements:
            setup.refuse(("limits", "signal", name),
                        f"limits.signal.{name}: not one of the article's measurements")
        if lim.min is None and lim.max is None:
            setup.refuse(("limits", "signal", name), f"limits.signal.{name}: needs min or max")
        if lim.min is not None and lim.max is not None and not lim.min < lim.max:
            setup.refuse(("limits", "signal", name), f"limits.signal.{name}: needs min < max")
    for i, chk in enumerate(setup.bench.limits.plausibility):
        for n in (chk.signal, chk.moves_with):
            if n not in a.measurements:
                setup.refuse(("limits", "plausibility"),
                            f"limits.plausibility[{i}]: {n!r} is not one of the article's "
                            f"measurements")


def check_dbc_against_config(setup):
    b = setup.bench
    a = b.article
    period = 1.0 / b.loop.rate_hz
    for f in setup.codec.frames:
        # the DBC's periods are what bus tools read (CANoe's simulation, CANdb++'s bus
        # load): an every-cycle frame goes at the loop's period, any other at a whole
        # number of periods
        periods = f.cycle_time_s / period
        if f.every_cycle and abs(periods - 1.0) > 1e-9:
            setup.refuse((("loop", "rate_hz"), ("dbc",)),
                        f"frame {f.name} goes every loop cycle (RigEveryCycle) but its "
                        f"GenMsgCycleTime is {1e3 * f.cycle_time_s:g} ms, and the loop's "
                        f"period at {b.loop.rate_hz:g} Hz is {1e3 * period:g} ms",
                        setup.dbc_path)
        if not f.every_cycle and (periods < 1.0 - 1e-9
                                  or abs(periods - round(periods)) > 1e-6 * periods):
            setup.refuse((("loop", "rate_hz"), ("dbc",)),
                        f"frame {f.name}: GenMsgCycleTime {1e3 * f.cycle_time_s:g} ms is "
                        f"not a whole number of loop periods ({1e3 * period:g} ms at "
                        f"{b.loop.rate_hz:g} Hz)", setup.dbc_path)
        if f.length > 8 and not b.can.fd:
            setup.refuse((("can", "fd"), ("dbc",)),
                        f"frame {f.name} has {f.length} bytes: classic CAN carries 8 "
                        f"(set can.fd = true for CAN FD)", setup.dbc_path)
        if f.length not in FD_LENGTHS:
            setup.refuse(("dbc",), f"frame {f.name} has {f.length} bytes: a CAN FD frame "
                        f"carries one of {', '.join(map(str, FD_LENGTHS[9:]))}",
                        setup.dbc_path)
    sensor_keys = set(setup.sensor_signals)
    missing = [n for n in a.measurements if n not in sensor_keys]
    if missing:
        raise RigInputError(setup.dbc_path, f"no sensor signal for {missing[0]} in frames "
                                           f"sent by PLANT")
    status = setup.codec.frame(STATUS_FRAME)
    extra = [k for k in status.keys if k not in STATUS_FIELDS]
    if extra:
        raise RigInputError(setup.dbc_path, f"frame {STATUS_FRAME}: signal {extra[0]} is not "
                                           f"one the rig writes ({', '.join(STATUS_FIELDS)})")
    command_keys = {k for f in setup.codec.sent_by("RIG") for k in f.keys}
    missing = [c.name for c in a.commands if c.name not in command_keys]
    if missing:
        raise RigInputError(setup.dbc_path, f"no command signal for {missing[0]} in frames "
                                           f"sent by RIG")
    # a tool that starts the bus from the DBC (CANoe's simulation of the RIG node) sends
    # each command's GenSigStartValue: it must be the command's safe value
    for f in setup.codec.sent_by("RIG"):
        infos = {info[0]: info for info in f.signal_info()}
        for c in a.commands:
            if c.name not in infos:
                continue
            _key, signal, unit, factor, *_range = infos[c.name]
            start = f.start_values.get(c.name)
            step = next(s[5] for s in f.signals if s[0] == c.name)
            if start is None:
                raise RigInputError(setup.dbc_path, f"signal {f.name}.{signal}: no "
                                    f"GenSigStartValue (a tool starting the bus from the "
                                    f"DBC would send 0, not the safe {c.safe / factor:g} "
                                    f"{unit})")
            if abs(start - c.safe) > 0.5 * step:
                setup.refuse((("article", "commands"), ("dbc",)),
                            f"signal {f.name}.{signal}: GenSigStartValue is "
                            f"{start / factor:g} {unit}, but the command's safe value is "
                            f"{c.safe / factor:g} {unit}", setup.dbc_path)
    for name, lim in b.limits.signal.items():
        for bound, value in (("min", lim.min), ("max", lim.max)):
            if value is not None:
                setup.require_in_signal_range(name, value, ("limits", "signal", name, bound),
                                             f"limits.signal.{name}.{bound}")


def check_bench_io(setup, period):
    """The bench's safety frame: declared in [bench_io] exactly when the DBC has a frame
    sent by BENCH; its signals one bit each; its timeout at least its interval."""
    io = setup.bench.safety_io
    bench_frames = setup.codec.sent_by("BENCH")
    setup.bench_io_frame = None
    setup.bench_io_timeout_s = None
    if io is None:
        if bench_frames:
            setup.refuse(("bench_io",), f"bench_io: the DBC has the frame "
                        f"{bench_frames[0].name} of the bench's safety controller (sender "
                        f"BENCH): declare it in [bench_io]")
        return
    try:
        f = setup.codec.frame(io.frame)
    except RigInputError:
        setup.refuse((("bench_io", "frame"), ("dbc",)),
                    f"bench_io.frame: no frame {io.frame} in {setup.dbc_path.name}")
    if f.senders != ("BENCH",):
        setup.refuse((("bench_io", "frame"), ("dbc",)),
                    f"bench_io.frame: {io.frame} must be sent by BENCH alone (it is sent "
                    f"by {', '.join(f.senders) or 'nobody'})")
    if len(bench_frames) > 1:
        setup.refuse(("dbc",), f"the DBC has {len(bench_frames)} frames sent by BENCH; "
                    f"the bench's safety controller sends one", setup.dbc_path)
    by_key = {s[0]: s for s in f.signals}
    for key, name in [("estop", io.estop), ("enable", io.enable)] + \
            [(f"interlocks[{i}]", n) for i, n in enumerate(io.interlocks)]:
        s = by_key.get(name)
        if s is None:
            setup.refuse((("bench_io", key.split("[")[0]), ("dbc",)),
                        f"bench_io.{key}: {io.frame} has no signal {name}")
        if s[2] != 1 or s[4] or s[5] != 1.0 or s[6] != 0.0:
            setup.refuse((("bench_io", key.split("[")[0]), ("dbc",)),
                        f"bench_io.{key}: {io.frame}.{name} must be one unsigned bit "
                        f"(1 = closed)")
    names = [io.estop, io.enable] + list(io.interlocks)
    if len(set(names)) != len(names):
        setup.refuse(("bench_io",), "bench_io: a signal is named twice")
    interval = period if f.every_cycle else f.cycle_time_s
    timeout = io.timeout_s if io.timeout_s is not None else 1.5 * interval
    if timeout < interval:
        setup.refuse((("bench_io", "timeout_s"), ("loop", "rate_hz")),
                    f"bench_io.timeout_s = {timeout:g} s is shorter than the frame's "
                    f"interval ({interval:g} s): it would trip between two frames")
    setup.bench_io_frame = f
    setup.bench_io_timeout_s = timeout
