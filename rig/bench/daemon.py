"""The bench daemon: the control loop on a real clock against a real bus, for hours.

    clock.sleep_until(deadline) -> scheduler.wake(now) (lateness, skipped overruns)
    -> loop.cycle(now, lateness) -> log.poll(now) -> operator requests -> watchdog notify

Everything the loop does is the replay's ControlLoop; only the clock (monotonic) and the
bus (from config) differ. The daemon starts in init and ends up armed: it drives the valves
only when an operator asks (`rig ctl enable` over the control socket, rig.bench.operator), or
once at start with `rig run --enable` where the bench allows it; also after systemd's
watchdog restarts it. SIGINT/SIGTERM end the run: the safe commands go out, the log is
finished. SIGUSR1 is a reset request, as `rig ctl reset` is (refused while the cause
persists). A bus error (bus-off, interface gone) trips the safe state and the bus is
reopened with exponential back-off.
"""
import datetime
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import can

from rig.bench.control_socket import ControlServer
from rig.bench.requests import OperatorRequests
from rig.canbus.canio import open_bus
from rig.logs import channels as ch
from rig.logs.writer import LogWriteError, McapLog
from rig.loop.clock import CycleScheduler, MonotonicClock, VirtualClock
from rig.loop.cycle import ControlLoop
from rig.loop.realtime import SystemdNotifier, apply_realtime
from rig.loop.safety import FAULT_BUS, FAULT_LOG, SAFE, STATE_NAMES
from rig.loop.stats import Histogram
from rig.loop.stop import StopRequest
from rig.strict_json import dumps as strict_dumps


def calibration_status(calibration):
    """What a status reply says of the calibration in force: its file, the earliest
    validity of its entries (ISO UTC) and what is stale, each None where there is none."""
    if calibration is None:
        return {"file": None, "valid_until_utc": None, "stale": None}
    until = min((e.expires() for e in calibration.entries.values()), default=None)
    return {"file": str(calibration.path) if calibration.path else None,
            "valid_until_utc": until.isoformat() if until is not None else None,
            "stale": calibration.stale_text or None}


def log_file_name(now=None):
    now = now or datetime.datetime.now()
    return f"rig-{now:%Y%m%d-%H%M%S}.mcap"


def drain(bus, limit=100_000):
    """Take every frame waiting on the bus (at most `limit`); returns how many."""
    n = 0
    while n < limit and bus.recv(0.0) is not None:
        n += 1
    return n


@dataclass
class RunSummary:
    path: str
    cycles: int
    overruns: int
    lateness: Histogram
    compute: Histogram
    final_state: str
    fault_count: int
    reconnects: int
    warnings: list = field(default_factory=list)
    ended_on: str = ""          # the fault the run ended safe on ("" for a clean run)
    armed: bool = True          # whether the rig was ever armed
    never_armed_why: str = ""   # which frames never came
    stopped: bool = False       # ended by a stop request (a signal), not by its duration
    state_at_end: str = ""      # the state when the run ended, before it was put safe
    faults_by_kind: dict = field(default_factory=dict)   # fault kind: count

    @property
    def exit_status(self):
        """0 for a clean run (also one stopped by a signal before it armed), 3 for one that
        ended safe on a fault or ran its course without ever arming."""
        return 3 if self.ended_on or not (self.armed or self.stopped) else 0

    def verdict(self):
        """The run's last line: how it ended."""
        if self.ended_on:
            return f"rig run: ended safe on a fault: {self.ended_on}"
        if not self.armed and not self.stopped:
            return f"rig run: never armed: {self.never_armed_why}"
        return "rig run: ended clean"

    def text(self):
        L, C = self.lateness, self.compute
        if not L.n:
            timing = "no timing (no cycle ran)"
        else:
            timing = (f"lateness p50 {1e6 * L.percentile(50):.0f} us p99 "
                      f"{1e6 * L.percentile(99):.0f} us max {1e6 * L.max:.0f} us, compute p50 "
                      f"{1e6 * C.percentile(50):.0f} us p99 {1e6 * C.percentile(99):.0f} us")
        return (f"rig run: {self.cycles} cycles, {self.overruns} overruns (skipped), {timing}, "
                f"faults {self.fault_count}, reconnects {self.reconnects}, final state "
                f"{self.final_state}; log {self.path}")


class BenchDaemon:
    def __init__(self, setup, log_path, *, clock=None, bus_factory=None, notifier=None,
                 duration_s=None, install_signals=True, realtime=False, stop=None, live=None,
                 on_live=None, auto_enable=False, requests=None, control_dir=None,
                 reset=None, console=None, calibration=None, sampler=None, on_start=None,
                 bus_source=None, unit=None, notes=None):
        self.setup = setup
        self.auto_enable = auto_enable    # run once armed, without an operator (checked by
        #                                   the CLI against [operator] auto_enable)
        # operator requests: queued by the control socket (control_dir: the folder of its
        # rig.sock) or by whoever holds `requests`; served between cycles
        self.requests = requests if requests is not None else OperatorRequests()
        self.control_dir = control_dir
        # a reset request: a StopRequest-like flag that SIGUSR1's handler (the CLI's, or
        # ours with install_signals) and request_reset set
        self.reset_flag = reset if reset is not None else StopRequest()
        self.console = console            # rig.bench.operator.StatusConsole, or None
        self.calibration = calibration    # rig.bench.calibration.Calibration, or None
        self.sampler = sampler            # called (loop, now) after every cycle (the tare)
        self.on_start = on_start          # called once the bus, the log and the socket are up
        # what the log's rig.run says of the run besides (a test step's plan, step, its
        # changes and the run's deviation): {name: text}
        self.notes = dict(notes or {})
        self.unit = unit                  # {"dut", "operator", "station"} for the log's
        #                                   provenance (rig test), or None
        self.live = live              # a LiveSpec: serve the run to Foxglove (rig.logs.live)
        self.on_live = on_live        # called with the live view's URL once it listens
        # the bench's clock, with the busy-wait tail of [realtime] spin_us where the
        # real-time set-up is applied
        self.clock = clock or MonotonicClock(setup.bench.realtime.spin_us * 1e-6
                                             if realtime else 0.0)
        self.log_path = Path(log_path)
        self.duration_s = duration_s
        self.notifier = notifier or SystemdNotifier()
        sensor_ids = {f.frame_id for f in setup.rig_rx_frames}
        source = bus_source or setup.bench_path       # who a bus that will not open is named after
        self.bus_factory = bus_factory or (lambda: open_bus(setup.bench.can, sensor_ids,
                                                            source=source))
        # stop: a StopRequest that ends the run; the CLI sets it from its own signal
        # handlers, installed before anything slow starts (install_signals=False then)
        self.stop = stop if stop is not None else StopRequest()
        self.install_signals = install_signals
        # apply [realtime] to this process (FIFO, the pin, mlockall: process-wide and for
        # good): `rig run` asks for it; a daemon made by a library caller or a test does
        # not get it unless it asks
        self.realtime = realtime
        self.reconnects = 0
        self.log_error = None     # why the log could not be written, if it could not

    # -- signals ---------------------------------------------------------------------
    def request_stop(self, *_):
        self.stop.set()

    @property
    def stop_requested(self):
        return self.stop.is_set()

    def request_reset(self, *_):
        self.reset_flag.set()

    def _status_line(self, loop, log, t_s, window):
        """The console's line: state, faults, lateness p99 of the last interval,
        overruns, log size."""
        size = log.size_bytes()
        state = STATE_NAMES[loop.supervisor.state]
        if state == "safe" and loop.safe_reason:
            state += f" ({loop.safe_reason})"
        p99 = f"{1e6 * window.percentile(99):.0f} us" if window.n else "-"
        return (f"rig run: t {t_s:8.1f} s  {state}  faults {loop.fault_count}  "
                f"lateness p99 {p99}  overruns {loop.overruns}  log {size / 1e6:.1f} MB")

    def _reconnect(self, loop):
        """Close the bus and reopen it with exponential back-off until it opens or a stop
        is requested. Returns the new bus or None."""
        try:
            loop.bus.shutdown()
        except Exception:   # the bus is already broken; closing is best effort
            pass
        delay = 0.1
        while not self.stop_requested:
            self.clock.sleep_until(self.clock.now() + delay)
            try:
                bus = self.bus_factory()
            except Exception as exc:   # any interface's failure to open: try again later
                loop.event(int(self.clock.now() * 1e9), "bus", f"reconnect failed: {exc}")
                delay = min(2 * delay, self.setup.bench.can.reconnect_max_s)
                continue
            self.reconnects += 1
            loop.event(int(self.clock.now() * 1e9), "bus", "reconnected")
            return bus
        return None

    def check_disk_space(self):
        """Refuse to start where the log's file system has room for less than
        [log] min_free_s at the log's estimated rate (above the stop margin)."""
        from rig.errors import RigInputError
        from rig.logs.writer_process import estimated_bytes_per_cycle, free_bytes
        cfg = self.setup.bench.log
        if cfg.min_free_s <= 0:
            return
        folder = self.log_path.parent
        frames = len(self.setup.rig_rx_frames) + len(self.setup.codec.sent_by("RIG"))
        rate = estimated_bytes_per_cycle(ch.channels_for(self.setup), frames) \
            * self.setup.bench.loop.rate_hz
        room = free_bytes(folder) - cfg.stop_free_bytes
        if room < rate * cfg.min_free_s:
            lasts = f"about {max(room, 0) / rate / 60:.0f} min" if room > 0 else "nothing"
            raise RigInputError(folder, f"{max(room, 0) >> 20} MiB free above the stop margin "
                                        f"(log.stop_free_bytes) last {lasts} at this log's "
                                        f"estimated {rate * 3600 / 1e9:.2f} GB per hour; "
                                        f"log.min_free_s asks for {cfg.min_free_s / 3600:g} h")

    def run(self):
        setup = self.setup
        self.check_disk_space()           # a disk too full for the run is refused first
        bus = self.bus_factory()          # then a bus that will not open
        # then the process is changed for good (FIFO, the pin, mlockall)
        try:
            applied, warnings = (apply_realtime(setup.bench.realtime) if self.realtime
                                 else ([], []))
        except BaseException:
            bus.shutdown()
            raise
        for w in warnings:
            print(f"rig run: warning: {w}", file=sys.stderr)
        # the log's times are Unix ns (two stations' logs line up, Foxglove shows dates):
        # the loop's clock plus one offset taken now, so that they never step
        loop_now_s = self.clock.now()
        unix_ns = time.time_ns()
        offset_ns = unix_ns - int(round(loop_now_s * 1e9))
        meta = ch.run_metadata(setup, "bench", log_time_at_start_s=loop_now_s,
                               log_time_offset_ns=offset_ns, start_unix_ns=unix_ns,
                               unit=self.unit,
                               interface=setup.bench.can.interface,
                               channel=setup.bench.can.channel,
                               realtime="; ".join(applied) or "none",
                               realtime_warnings="; ".join(warnings) or "none",
                               operator_auto_enable=str(self.auto_enable).lower(),
                               calibration=strict_dumps(self.calibration.record())
                               if self.calibration is not None else "none",
                               **self.notes)
        old = {}
        if self.install_signals:
            for sig in (signal.SIGINT, signal.SIGTERM):
                old[sig] = signal.signal(sig, self.request_stop)
            old[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, self.request_reset)
        period = setup.period_s
        lateness_h, compute_h = Histogram(), Histogram()
        clock = self.clock
        try:
            # small batches: pickling one costs the cycle that hands it over ~0.1 ms, where
            # a replay's 2000 records would cost a bench cycle over a millisecond
            log = McapLog(self.log_path, ch.channels_for(setup), meta, setup.bench.log,
                          rotate=True, batch_records=250, live=self.live,
                          log_time_offset_ns=offset_ns, attachments=ch.attachments(setup))
            if self.on_live is not None and log.live_url is not None:
                self.on_live(log.live_url)
            server = None
            try:
                loop = ControlLoop(setup, bus, setup.make_controller(), log,
                                   auto_enable=self.auto_enable, calibration=self.calibration,
                                   utc_anchor=ch.utc_anchor(meta))
                if self.control_dir is not None:
                    server = ControlServer(self.control_dir, self.requests,
                                           setup.bench.operator.group)
                requests = self.requests
                # what a status reply says beside the loop's state: fixed for the run, made
                # once (a station shows them on its bench page)
                requests.status_extra = {"log": str(self.log_path),
                                         "calibration": calibration_status(self.calibration)}
                console = self.console
                window = Histogram()
                if self.on_start is not None:
                    self.on_start()
                # frames queued while the daemon started (a bus, a socket's buffer, that
                # overflowed meanwhile) are not the loop's to judge: the first frame after
                # is each stream's sync, not a jump. Drained before the start is read, so
                # that the draining is no cycle's lateness. (Not on a virtual clock: there
                # the plant's first frames are the run's.)
                queued = drain(bus) if not isinstance(clock, VirtualClock) else 0
                start = clock.now()
                for w in warnings:
                    loop.event(int(start * 1e9), "realtime", w)
                stale = getattr(self.calibration, "stale_text", "")
                if stale:
                    loop.event(int(start * 1e9), "calibration", f"stale: {stale}")
                if setup.bench.safety_io_waiver is not None:
                    loop.event(int(start * 1e9), "bench_io",
                               f"none: {setup.bench.safety_io_waiver}")
                if queued:
                    loop.event(int(start * 1e9), "rx", f"{queued} frames queued before the "
                                                       f"loop's start discarded")
                sched = CycleScheduler(period, start)
                self.notifier.notify("READY=1")
                watchdog_every = max(1, round(0.5 * self.notifier.watchdog_usec * 1e-6 / period)) \
                    if self.notifier.watchdog_usec else 0
                stop = self.stop
                while not stop.is_set():
                    clock.sleep_until(sched.deadline_s)
                    now = clock.now()
                    if self.duration_s is not None and now - start >= self.duration_s:
                        break
                    lateness, _ = sched.wake(now)
                    loop.overruns = sched.overruns
                    try:
                        compute = loop.cycle(now, lateness, period)
                        lateness_h.add(lateness)
                        compute_h.add(compute)
                        log.poll(now)
                    except LogWriteError:
                        loop.trip(now, f"{FAULT_LOG}: {log.failed}")
                        break
                    except (can.CanError, OSError) as exc:
                        loop.trip(now, f"{FAULT_BUS}: {exc}")
                        bus = self._reconnect(loop)
                        if bus is None:
                            break
                        loop.bus = bus
                        sched.resume(clock.now())
                        continue
                    if self.sampler is not None:
                        self.sampler(loop, now)
                    if requests.pending:
                        requests.serve(loop, now)
                    if self.reset_flag.requested:
                        self.reset_flag.requested = False
                        reply = loop.operator_request("reset", now)
                        if console is not None:
                            console.show(f"rig run: reset (SIGUSR1): "
                                         f"{reply.get('refused', 'done')}")
                    if console is not None:
                        window.add(lateness)
                        if console.due(now):
                            console.show(self._status_line(loop, log, now - start, window))
                            window = Histogram()
                    if watchdog_every and sched.cycles % watchdog_every == 0:
                        self.notifier.notify("WATCHDOG=1")
                # leave the rig safe: a few cycles of safe commands, then finish the log
                self.notifier.notify("STOPPING=1")
                ended_on = loop.safe_reason if loop.supervisor.state == SAFE else ""
                armed = loop.armed_ever
                never_why = ""
                if not armed:
                    missing = [fid for fid, t in loop.checker.last_ok_s.items() if t is None]
                    never_why = ("no frame " + ", ".join(f"0x{fid:03x}" for fid in
                                                         sorted(missing)) + " received")
                state_at_end = STATE_NAMES[loop.supervisor.state]
                loop.shutdown(clock.now())
                for _ in range(3):
                    try:
                        loop.cycle(clock.now(), 0.0, period)
                    except LogWriteError:
                        pass          # the log is gone; the safe commands still went out
                    except (can.CanError, OSError):
                        break
                final_state = STATE_NAMES[loop.supervisor.state]
                summary = RunSummary(str(self.log_path), sched.cycles, sched.overruns,
                                     lateness_h, compute_h, final_state, loop.fault_count,
                                     self.reconnects, warnings, ended_on, armed, never_why,
                                     self.stop_requested, state_at_end,
                                     dict(sorted(loop.faults_by_kind.items())))
                loop.event(int(clock.now() * 1e9), "summary", summary.text())
            finally:
                if server is not None:
                    server.close()
                if self.console is not None:
                    self.console.end()
                try:
                    log.close()
                except LogWriteError:
                    pass                  # its reason is log.failed, kept below
                self.log_error = log.failed
        finally:
            try:
                bus.shutdown()
            except Exception:   # best effort on the way out
                pass
            for sig, handler in old.items():
                signal.signal(sig, handler)
        return summary
