"""Sensor calibration of a bench: a dated, signed file per bench, applied in the loop.

    calibrated = gain * (raw - offset)        (SI units, per measurement)

The file (config/<article>/calibration.toml beside bench.toml, or `--calibration FILE`):

    [signal.torsion_bar_torque_nm]
    offset = 0.0123                      # SI: what the sensor reads at zero
    gain = 1.0
    made_utc = 2026-12-17T09:30:00Z      # when it was made
    made_by = "tare by A. Operator"      # who made it
    valid_days = 90                      # how long it holds

A calibration past its validity is refused at start (one line, exit 2) unless the run is
told `--allow-stale-calibration`, which its log records. Every log carries the calibration
in force (its text and its SHA-256). `rig calibrate tare SIGNAL...` measures zero offsets
with the unit at rest (the rig armed, never enabled: the valves safe) and writes a new
file: complete under a temporary name, then renamed over the old one, which is kept as a
dated copy beside it.
"""
import datetime
import hashlib
import math
import os
import tempfile
import tomllib
from pathlib import Path

from pydantic import Field, ValidationError

from rig.config.schema import Strict
from rig.errors import RigInputError, check_text, toml_problem
from rig.loop.safety import ARMED

UTC = datetime.UTC


MADE_BY_MAX = 200
# a calibration made this far ahead of the rig's clock is refused as dated in the future
# (two clocks a few seconds apart are not: a tare written on one PC, read on another)
FUTURE_TOLERANCE = datetime.timedelta(minutes=5)


def check_made_by(text, source="--by"):
    """Who made a calibration: 1-200 printable characters, not blank (a newline, CR, DEL
    or ESC is refused, as anything a terminal or a TOML string would take as more)."""
    return check_text(text, source, MADE_BY_MAX, f"who made the calibration, 1 to "
                                                 f"{MADE_BY_MAX} printable characters")


class CalibrationEntry(Strict):
    offset: float = Field(ge=-1.0e9, le=1.0e9)
    gain: float = Field(gt=0.0, le=1.0e6)
    made_utc: datetime.datetime
    made_by: str = Field(min_length=1, max_length=MADE_BY_MAX)
    valid_days: float = Field(gt=0.0, le=3650.0)

    def expires(self):
        """When it stops holding; the calendar's last instant where that lies beyond it."""
        try:
            return self.made_utc + datetime.timedelta(days=self.valid_days)
        except OverflowError:
            return datetime.datetime.max.replace(tzinfo=UTC)


class CalibrationFile(Strict):
    signal: dict[str, CalibrationEntry] = Field(default_factory=dict)


class Calibration:
    """A bench's calibration in force: entries by measurement, the file it came from (or
    None), its text and hash."""

    def __init__(self, entries=None, path=None, text="", stale_allowed=False):
        self.entries = dict(entries or {})
        self.path = path
        self.text = text
        self.sha256 = hashlib.sha256(text.encode()).hexdigest() if text else ""
        self.stale_allowed = stale_allowed
        self.stale_text = ""            # what is past its validity, where it is in force
        self.gains = tuple((name, e.gain, e.offset) for name, e in self.entries.items()
                           if not (e.gain == 1.0 and e.offset == 0.0))

    def apply(self, values):
        """values (a frame's decoded {name: SI}) with every calibrated measurement in it
        corrected; the others as they are."""
        out = None
        for name, gain, offset in self.gains:
            if name in values:
                if out is None:
                    out = dict(values)
                out[name] = gain * (values[name] - offset)
        return values if out is None else out

    def stale(self, now):
        """[(measurement, expiry)] of the entries past their validity at now (UTC)."""
        return [(n, e.expires()) for n, e in self.entries.items() if e.expires() < now]

    def record(self):
        """What a log or a test record says of it."""
        return {"file": str(self.path) if self.path else None, "sha256": self.sha256,
                "stale_allowed": self.stale_allowed,
                "signals": {n: {"offset": e.offset, "gain": e.gain,
                                "made_utc": e.made_utc.isoformat(), "made_by": e.made_by,
                                "valid_until_utc": e.expires().isoformat()}
                            for n, e in self.entries.items()}}


def read_calibration(path, measurements, now=None):
    """The calibration file at path, validated: every entry a measurement of the article,
    finite numbers, a UTC time not in the future (of now, UTC; default the clock's), who
    made it printable, an offset the sensor's signal can read (measurements: their names,
    or {name: (min SI, max SI)} of their DBC signals)."""
    path = Path(path)
    if not path.is_file():
        raise RigInputError(path, "calibration file not found (or not a regular file)")
    try:
        text = path.read_text(encoding="utf-8")
        doc = tomllib.loads(text)
    except (OSError, UnicodeDecodeError) as exc:
        raise RigInputError(path, f"cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise RigInputError(path, f"not TOML: {exc}") from None
    except (ValueError, RecursionError) as exc:     # an integer past 4300 digits; depth
        raise RigInputError(path, f"not TOML: {toml_problem(exc)}") from None
    try:
        cal = CalibrationFile.model_validate(doc)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(x) for x in err["loc"])
        raise RigInputError(path, f"{where}: {err['msg']}") from None
    for name, e in cal.signal.items():
        if name not in measurements:
            raise RigInputError(path, f"signal.{name}: not one of the article's measurements "
                                      f"({', '.join(measurements)})")
        if e.made_utc.tzinfo is None or e.made_utc.utcoffset() != datetime.timedelta(0):
            raise RigInputError(path, f"signal.{name}.made_utc: needs a UTC time "
                                      f"(2026-12-17T09:30:00Z)")
        if e.made_utc > (now or datetime.datetime.now(UTC)) + FUTURE_TOLERANCE:
            raise RigInputError(path, f"signal.{name}.made_utc: "
                                      f"{e.made_utc:%Y-%m-%dT%H:%M:%SZ} is in the future "
                                      f"(the rig's clock, or the file, is wrong)")
        check_made_by(e.made_by, f"{path}: signal.{name}.made_by")
        span = measurements.get(name) if isinstance(measurements, dict) else None
        if span is not None and not span[0] <= e.offset <= span[1]:
            raise RigInputError(path, f"signal.{name}.offset: {e.offset:g} lies outside what "
                                      f"the sensor's signal reads ([{span[0]:g}, "
                                      f"{span[1]:g}], SI)")
    return Calibration(cal.signal, path, text)


def sensor_spans(setup):
    """{measurement: (min SI, max SI)} of its DBC signal: what an offset may be."""
    return {n: tuple(setup.signal_info(n)[4:6]) for n in setup.measurements}


def calibration_for(setup, path=None, allow_stale=False, now=None, source=None):
    """The calibration in force for a bench: `path` (from --calibration) or the bench's
    [calibration] file where it exists, else none. Refused when stale unless allowed."""
    explicit = path is not None
    if path is None:
        path = setup.bench_path.parent / setup.bench.calibration.file
        if not path.exists():
            return Calibration()
    now = now or datetime.datetime.now(UTC)
    cal = read_calibration(path, sensor_spans(setup), now)
    stale = cal.stale(now)
    if stale:
        if not allow_stale:
            name, when = stale[0]
            raise RigInputError(source or path if explicit else path,
                                f"signal.{name}: calibration expired on "
                                f"{when:%Y-%m-%d %H:%M} UTC (recalibrate, or run with "
                                f"--allow-stale-calibration)")
        cal.stale_allowed = True
        cal.stale_text = "; ".join(f"signal.{n} expired on {w:%Y-%m-%d %H:%M} UTC"
                                   for n, w in stale) + " (in force by --allow-stale-calibration)"
    return cal


def tare_offsets(samples, bounds, step_of=None):
    """Zero offsets from samples taken at rest: {name: mean}. samples: {name: [SI values]};
    bounds: {name: largest standard deviation allowed}. A signal with no bound, too few
    samples, a standard deviation over its bound or a peak-to-peak swing over eight times
    it (the unit moved) is refused with one line."""
    offsets = {}
    for name, values in samples.items():
        bound = bounds.get(name)
        if bound is None:
            raise RigInputError("rig calibrate tare", f"{name}: no tare bound "
                                f"(calibration.tare_max_std.{name} in bench.toml)")
        if len(values) < 10:
            raise RigInputError("rig calibrate tare", f"{name}: {len(values)} samples at "
                                f"rest; at least 10 are needed (the rig did not arm?)")
        n = len(values)
        mean = math.fsum(values) / n
        std = math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (n - 1))
        swing = max(values) - min(values)
        if std > bound:
            raise RigInputError("rig calibrate tare", f"{name}: noisy at rest (standard "
                                f"deviation {std:.4g}, bound {bound:.4g}): not tared")
        if swing > 8.0 * bound:
            raise RigInputError("rig calibrate tare", f"{name}: moved during the tare "
                                f"(swing {swing:.4g}, 8 x bound {8 * bound:.4g}): not tared")
        offsets[name] = mean
    return offsets


def write_calibration(path, old, offsets, made_by, valid_days, now=None):
    """A new calibration file at path: the old entries, the tared ones replaced (offset
    from the tare, gain kept). Written complete under a temporary name, then renamed; an
    old file is kept as a dated copy (calibration-YYYYmmddTHHMMSSZ.toml). Returns the path
    of the dated copy, or None."""
    import tomli_w
    path = Path(path)
    check_made_by(made_by)
    now = (now or datetime.datetime.now(UTC)).replace(microsecond=0)
    entries = dict(old.entries)
    for name, offset in offsets.items():
        gain = entries[name].gain if name in entries else 1.0
        entries[name] = CalibrationEntry(offset=offset, gain=gain, made_utc=now,
                                         made_by=made_by, valid_days=valid_days)
    doc = {"signal": {name: {"offset": e.offset, "gain": e.gain,
                             "made_utc": e.made_utc.astimezone(UTC),
                             "made_by": e.made_by, "valid_days": e.valid_days}
                      for name, e in sorted(entries.items())}}
    text = ("# Bench calibration: calibrated = gain * (raw - offset), SI units.\n"
            f"# Written by `rig calibrate tare` at {now:%Y-%m-%dT%H:%M:%SZ}.\n\n"
            + tomli_w.dumps(doc))
    # read back before it replaces anything: the text says what was meant, or nothing is
    # written
    back = CalibrationFile.model_validate(tomllib.loads(text)).signal
    if back != entries:
        raise RigInputError(path, "the calibration written does not read back as meant: "
                                  "nothing replaced")
    kept = None
    if path.exists():
        kept = path.with_name(f"{path.stem}-{now:%Y%m%dT%H%M%SZ}{path.suffix}")
        if not kept.exists():
            os.link(path, kept)            # the old file itself, under its dated name
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return kept


class RestSampler:
    """Collects the raw measurements of the named signals every cycle in which the rig is
    armed (all sensors seen, commands safe), from settle_s after it armed (the unit's own
    start-up transient, a valve's pressure equalising, is not its zero), for the tare."""

    def __init__(self, names, settle_s=1.0):
        self.names = tuple(names)
        self.settle_s = settle_s
        self.samples = {n: [] for n in self.names}
        self._armed_at = None

    def __call__(self, loop, now_s):
        if loop.supervisor.state != ARMED:
            self._armed_at = None
            return
        if self._armed_at is None:
            self._armed_at = now_s
        if now_s - self._armed_at >= self.settle_s - 1e-9:
            latest = loop.latest
            for n in self.names:
                self.samples[n].append(latest[n])
