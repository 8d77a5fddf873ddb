"""Lockstep replay: the control loop and the plant node on python-can's virtual bus in
virtual time. Each period k (t = k*T):

    plant publishes sensors(t) -> loop.cycle(t) -> plant takes commands -> plant advances to t+T

The same ControlLoop runs on the bench against SocketCAN; here only the clock (virtual)
and the interface (lockstep, a python-can bus for one thread taking turns) differ.
Deterministic: the same inputs give the same payloads.
"""
import gc
import itertools
from dataclasses import dataclass, field
from pathlib import Path

from rig.errors import RigInputError
from rig.logs import channels as ch
from rig.logs.writer import LogWriteError, McapLog
from rig.loop.clock import MonotonicClock
from rig.loop.cycle import ControlLoop
from rig.loop.safety import STATE_NAMES
from rig.outputs import OutputFile, progress_bar
from rig.sim.plant_node import PlantDiverged, PlantNode, diverged_refusal
from rig.sim.sweep_mode import NodeFrames, NotNominal, SweepSender, take_commands
from rig.strict_json import dumps as strict_dumps

_replay_ids = itertools.count()


@dataclass
class ReplayResult:
    path: str
    cycles: int
    plant_sent: dict
    plant_dropped: dict
    loop_accepted: dict
    loop_rejected: dict
    loop_unknown: int
    loop_sent: dict
    final_state: str
    fault_count: int
    compute_s: list = field(repr=False, default_factory=list)
    oil_ledger: dict = field(repr=False, default_factory=dict)   # the plant's, if it keeps one
    # how the periods ran: "lockstep", or "sweep" (rig.sim.sweep_mode); fallback: why a
    # replay asked for the sweep mode ran in lockstep ("" if it did not)
    mode: str = "lockstep"
    fallback: str = ""


def replay(setup, out_path, progress=False, keep_compute_times=False, tamper=None,
           every_1000_cycles=None, source="--out", live=None, on_live=None, pace=None,
           clock=None, calibration=None, sweep_mode=False):
    """Run the scenario of `setup` in lockstep and log it to out_path. tamper: optional
    fault injection on the plant's outgoing frames (see PlantNode).

    live: a LiveSpec to serve the run to Foxglove as it is logged; on_live(url) is called
    once the server listens, before the first cycle. pace: simulated seconds per wall
    second (1: real time, so that a person can watch), on `clock` (MonotonicClock by
    default); None runs as fast as it can. calibration: a rig.bench.calibration.Calibration the
    loop applies as the bench's daemon does (None: the sensors as they come).

    sweep_mode: run the periods without the bus between plant node and loop
    (rig.sim.sweep_mode), the log payload-identical; where a frame would be rejected there,
    the replay runs again in lockstep (result.fallback says why). Not with tamper, live or
    pace, which need the frames.

    The log is written under a temporary name and takes out_path only when complete: an
    existing file there is never replaced by a failed run's log. A run that fails (a plant
    that diverges, a disk that fills) raises RigInputError naming where the partial log is.
    """
    if setup.scenario is None:
        raise ValueError("a replay needs a scenario")
    if sweep_mode and (tamper is not None or live is not None or pace is not None):
        raise ValueError("the sweep mode hands no frames over a bus: no tamper, live or pace")
    with OutputFile(out_path, source) as out:
        try:
            args = (progress, keep_compute_times, tamper, every_1000_cycles, live, on_live,
                    pace, clock, calibration)
            fallback = ""
            if sweep_mode:
                try:
                    result = _run(setup, out.temp, *args, sweep=True)
                except NotNominal as exc:
                    fallback = str(exc)
                    Path(out.temp).unlink(missing_ok=True)
            if not sweep_mode or fallback:
                result = _run(setup, out.temp, *args)
                result.fallback = fallback
        except (PlantDiverged, LogWriteError) as exc:
            kept = out.abort(keep=True)
            where = f"; what was logged is in {kept}" if kept else ""
            after = f"{where}; {out_path} was left as it was"
            if isinstance(exc, PlantDiverged):
                raise diverged_refusal(setup, exc, after) from None
            raise RigInputError(out_path, f"{exc}{after}") from None
        out.commit()
    result.path = str(out_path)
    return result


# with a live view, records go to the writer in small batches (about 30 cycles, 30 ms at
# real time) so that the viewer's plots move smoothly
LIVE_BATCH_RECORDS = 250
PACE_EVERY_CYCLES = 10         # how often a paced replay compares its time with the clock


def _run(setup, log_path, progress, keep_compute_times, tamper, every_1000_cycles,
         live=None, on_live=None, pace=None, clock=None, calibration=None, sweep=False):
    channel = f"replay-{next(_replay_ids)}"
    if sweep:               # the frames handed over: no bus, and python-can not imported
        ctrl_bus = plant_bus = None
    else:
        import can
        ctrl_bus = can.Bus(interface="lockstep", channel=channel)
        plant_bus = can.Bus(interface="lockstep", channel=channel)
    meta = ch.run_metadata(setup, "replay", scenario=setup.scenario.name,
                           calibration=strict_dumps(calibration.record())
                           if calibration is not None else "none")
    dt = setup.period_s
    bar = None
    times = [] if keep_compute_times else None
    t = 0.0
    try:
        node = PlantNode(setup, plant_bus, tamper=tamper,
                         transport_delay_s=setup.transport_delay_s)
        n = node.plant.cycles
        if progress:
            bar = progress_bar(f"replay {setup.scenario.name}", n)
        batch = {} if live is None else {"batch_records": LIVE_BATCH_RECORDS}
        with McapLog(log_path, ch.channels_for(setup, node.truth_names), meta,
                     setup.bench.log, live=live, attachments=ch.attachments(setup),
                     **batch) as log:
            if on_live is not None and log.live_url is not None:
                on_live(log.live_url)
            loop = ControlLoop(setup, ctrl_bus, setup.make_controller(), log, auto_enable=True,
                               calibration=calibration, utc_anchor=ch.utc_anchor(meta),
                               sender_class=SweepSender if sweep else None)
            sender = loop.sender
            node_frames = NodeFrames(node) if sweep else None
            if pace is not None:
                clock = clock or MonotonicClock()
                wall0, per_cycle = clock.now(), dt / pace
            record, poll = log.record, log.poll
            # the replay's objects are few and free of cycles: the collector only costs time
            # (a collection at start-up, scans in the loop); it is back on when it ends
            gc.freeze()
            gc.disable()
            try:
                for k in range(n):
                    t = k * dt
                    if sweep:
                        c = loop.cycle_checked(t, node_frames(t))
                        take_commands(node, sender, t)
                    else:
                        node.publish(t)
                        c = loop.cycle(t)
                        node.receive(t)
                    if times is not None:
                        times.append(c)
                    record(ch.I_PLANT, int(round((t + dt) * 1e9)), node.advance(k))
                    poll()                  # a full batch goes between periods
                    if bar is not None and k % 250 == 0:
                        bar.update(250 if k else 1)
                    if every_1000_cycles is not None and k % 1000 == 999:
                        every_1000_cycles(k + 1)
                    if pace is not None and k % PACE_EVERY_CYCLES == 0:
                        clock.sleep_until(wall0 + k * per_cycle)
                        if live is not None:
                            log.flush()
            except PlantDiverged as exc:
                loop.event(int(round(t * 1e9)), "plant", f"diverged: {exc}")
                raise PlantDiverged(f"at t = {t:.4f} s {exc}") from None
    finally:
        gc.enable()
        gc.unfreeze()
        if bar is not None:
            bar.close()
        if not sweep:
            ctrl_bus.shutdown()
            plant_bus.shutdown()
    return ReplayResult(
        path=str(log_path), cycles=n, plant_sent=dict(node.sent),
        plant_dropped=dict(node.dropped),
        loop_accepted=dict(loop.checker.accepted), loop_rejected=dict(loop.checker.rejected),
        loop_unknown=loop.checker.unknown, loop_sent=dict(loop.sent),
        final_state=STATE_NAMES[loop.supervisor.state], fault_count=loop.fault_count,
        compute_s=times or [],
        oil_ledger=node.plant.oil_ledger() if hasattr(node.plant, "oil_ledger") else {},
        mode="sweep" if sweep else "lockstep")
