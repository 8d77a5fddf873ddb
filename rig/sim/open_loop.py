"""Open-loop replay of a recorded CAN trace: `rig replay --can-log TRACE`.

The sensor frames of a trace (a bench run exported with `rig export`, or one recorded by
any tool python-can reads: BLF, ASC, candump, TRC, MF4) are fed to the control loop with
their recorded timing; the loop computes what it would command now, and the log holds that
beside what was commanded then (/trace/tx). The regression test of a controller change
against a recorded bench run: with the same controller the two are identical, frame for
frame (alive counters and CRCs included).

Which frame is which comes from the DBC, not from the trace's direction flags (a trace
taken by a third node sees every frame as received): frames the RIG sends are the
recorded commands, every other frame (sensors, unknown ids, error frames) goes to the loop
as it did on the bench.

Timing: the loop's cycle k runs at t_k = k*T after the trace's first frame, and a frame
recorded at t goes to the cycle nearest to it (k = round((t - t_first)/T)), so the loop
sees what it saw on the bench however the recording clock jittered, to within half a
period. A recorded gap stays a gap: the loop times the sensors out as the bench did.
"""
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import can

from rig.errors import RigInputError
from rig.logs import channels as ch
from rig.logs.channel import Channel
from rig.logs.writer import McapLog
from rig.loop.cycle import ControlLoop
from rig.outputs import OutputFile, progress_bar

TRACE_SUFFIXES = (".blf", ".asc", ".log", ".trc", ".mf4")
I_TRACE_TX = ch.I_PLANT          # the channel after the loop's own ones
TRACE_TX = Channel("/trace/tx", ("items",), ("array",), item_fields=("id", "data"),
                   item_types=("integer", "string"),
                   description="Command frames recorded in the trace at this cycle: what was "
                               "commanded then (beside /can/tx, what is commanded now)")
_ids = itertools.count()


@dataclass
class OpenLoopResult:
    path: str
    cycles: int
    sensor_frames: int            # frames fed to the loop
    recorded_commands: int        # command frames in the trace
    compared: int                 # command frames with a counterpart now (same cycle, id)
    identical: int                # ... of which byte-identical
    first_difference_s: float | None = None
    max_difference: dict = field(default_factory=dict)   # DBC signal -> max |now - then| (SI)


MAX_TRACE_S = 86400.0    # a day: the longest scenario; a trace longer is no recording of a run


def read_trace(path, source="--can-log"):
    """All frames of a trace file, in recorded order."""
    path = Path(path)
    if path.suffix.lower() not in TRACE_SUFFIXES:
        raise RigInputError(source, f"{path}: a trace is one of {', '.join(TRACE_SUFFIXES)} "
                                    f"(by its suffix)")
    if not path.is_file():
        raise RigInputError(source, f"{path}: trace file not found (or not a regular file)")
    try:
        msgs = list(can.LogReader(str(path)))
    except Exception as exc:       # each reader fails its own way on a damaged file
        raise RigInputError(source, f"{path}: cannot read the trace: "
                                    f"{exc or type(exc).__name__}") from None
    if not msgs:
        raise RigInputError(source, f"{path}: the trace has no frames")
    for m in msgs:
        if m.timestamp is None or not math.isfinite(m.timestamp):
            raise RigInputError(source, f"{path}: a frame without a finite timestamp")
    span = max(m.timestamp for m in msgs) - min(m.timestamp for m in msgs)
    if span > MAX_TRACE_S:
        raise RigInputError(source, f"{path}: the trace spans {span:.3g} s, more than a "
                                    f"day ({MAX_TRACE_S:g} s): its times are not a recording's")
    return msgs


def _cycles(msgs, period_s, command_ids):
    """{k: [frames to the loop]}, {k: [recorded command frames]} and the cycle count."""
    t_first = min(m.timestamp for m in msgs)
    feed, then = {}, {}
    for m in msgs:
        k = round((m.timestamp - t_first) / period_s)
        if not m.is_error_frame and m.arbitration_id in command_ids:
            then.setdefault(k, []).append(m)
        else:
            feed.setdefault(k, []).append(m)
    return feed, then, max(max(feed, default=0), max(then, default=0)) + 1


def open_loop_replay(setup, trace_path, out_path, progress=False, source="--out"):
    msgs = read_trace(trace_path)
    codec = setup.codec
    command_ids = {f.frame_id for f in codec.sent_by("RIG")}
    feed, then, n = _cycles(msgs, setup.period_s, command_ids)
    if not feed:
        raise RigInputError("--can-log", f"{trace_path}: no frame in the trace is one the loop "
                                         f"receives (all are the rig's own commands)")
    with OutputFile(out_path, source) as out:
        result = _run(setup, trace_path, out.temp, feed, then, n, progress)
        out.commit()
    result.path = str(out_path)
    return result


def _run(setup, trace_path, log_path, feed, then, n, progress):
    channel = f"open-loop-{next(_ids)}"
    loop_bus = can.Bus(interface="lockstep", channel=channel)
    player = can.Bus(interface="lockstep", channel=channel)
    meta = ch.run_metadata(setup, "open_loop", trace=str(trace_path))
    dt = setup.period_s
    decoders = {f.frame_id: f for f in setup.codec.sent_by("RIG")}
    res = OpenLoopResult(path=str(log_path), cycles=n, sensor_frames=0,
                         recorded_commands=sum(len(v) for v in then.values()), compared=0,
                         identical=0)
    bar = None
    if progress:
        bar = progress_bar(f"open loop {Path(trace_path).name}", n)
    channels = ch.channels_for(setup) + (TRACE_TX,)
    try:
        with McapLog(log_path, channels, meta, setup.bench.log,
                     attachments=ch.attachments(setup)) as log:
            loop = ControlLoop(setup, loop_bus, setup.make_controller(), log, auto_enable=True,
                               utc_anchor=ch.utc_anchor(meta))
            for k in range(n):
                t = k * dt
                for m in feed.get(k, ()):
                    res.sensor_frames += 1
                    player.send(m)
                loop.cycle(t)
                now = {}
                while (m := player.recv(0.0)) is not None:
                    now[m.arbitration_id] = bytes(m.data)
                recorded = then.get(k, ())
                if recorded:
                    log.record(I_TRACE_TX, int(round(t * 1e9)),
                               ([(m.arbitration_id, bytes(m.data).hex()) for m in recorded],))
                for m in recorded:
                    data = now.get(m.arbitration_id)
                    if data is None:
                        continue
                    if len(m.data) != len(data):       # recorded with another frame layout
                        res.compared += 1
                        if res.first_difference_s is None:
                            res.first_difference_s = t
                        continue
                    res.compared += 1
                    if data == bytes(m.data):
                        res.identical += 1
                        continue
                    if res.first_difference_s is None:
                        res.first_difference_s = t
                    f = decoders[m.arbitration_id]
                    a, b = f.decode(data)[0], f.decode(bytes(m.data))[0]
                    for key in a:
                        d = abs(a[key] - b[key])
                        if d > res.max_difference.get(key, 0.0):
                            res.max_difference[key] = d
                log.poll()                  # a full batch goes between cycles
                if bar is not None and k % 250 == 0:
                    bar.update(250 if k else 1)
    finally:
        if bar is not None:
            bar.close()
        loop_bus.shutdown()
        player.shutdown()
    return res
