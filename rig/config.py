"""Configuration: TOML files validated on load, `--set key=value` overrides, and the
construction of the controller, plant and codec from them.

Files: the bench setup (config/bench.toml) names the DBC, the plant parameters and the boost
curves; a scenario (config/scenarios/*.toml) gives the steering-wheel profile, duration and
driver gains. A bad file is refused with one message naming the file, the key and what was
expected. `--set` addresses keys as `can.bitrate=500000`, `controller.prefilter=lowpass`,
`plant.mechanics.column_friction_nm=0`, `boost_curves.flat.closing_torque_nm=3`,
`scenario.duration_s=2`.
"""
import csv
import math
import tomllib
from pathlib import Path

import numpy as np
from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from rig.codec import RigCodec
from rig.errors import RigInputError

BAR = 1.0e5
DEG = math.pi / 180.0
MAX_BUS_LOAD = 0.80


class _Strict(BaseModel):
    """Every config table: unknown keys refused, types strict (no "yes" for true, no true
    for 1, no 2.5 for an integer), numbers finite (TOML's nan and inf are refused: no key
    of the rig gives infinity a meaning)."""
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


def span(lo, hi, default=..., *, lo_open=True):
    """A number in (lo, hi] (or [lo, hi] with lo_open=False). Each upper bound below is far
    beyond any steering rig's value and only there to refuse typing errors and absurdities
    (1e12 for 1e2) before they reach the plant's integrator or the codec."""
    if lo_open:
        return Field(default, gt=lo, le=hi)
    return Field(default, ge=lo, le=hi)


def span0(hi, default=...):
    """A number in [0, hi]."""
    return span(0, hi, default, lo_open=False)


# --- bench -------------------------------------------------------------------------------
class CanSection(_Strict):
    interface: str = Field("virtual", min_length=1)
    channel: str = Field("rig0", min_length=1)
    bitrate: int = Field(1_000_000, ge=10_000, le=1_000_000)        # ISO 11898-2 classic range
    fd: bool = False
    data_bitrate: int = Field(5_000_000, ge=1_000_000, le=8_000_000)  # CAN FD data phase
    reconnect_max_s: float = span(0, 60.0, 5.0)


class LoopSection(_Strict):
    rate_hz: float = span(10.0, 20000.0, 1000.0, lo_open=False)


class ControllerSection(_Strict):
    mode: Literal["closed_centre", "open_centre"] = "closed_centre"
    prefilter: Literal["none", "lowpass", "open_centre"] = "open_centre"
    prefilter_break_hz: float = span(0, 10000.0, 50.0)          # below Nyquist: checked
    boost_curve: str = "original"
    mean_pressure_offset_bar: float = span0(300.0, 50.0)
    max_load_pressure_bar: float = span(0, 500.0, 135.0)
    rack_velocity_filter_hz: float = span(0, 10000.0, 100.0)     # below Nyquist: checked


class PressureLoopSection(_Strict):
    crossover_hz: float = span(0, 10000.0, 60.0)                 # below Nyquist: checked
    gamma: float = Field(0.0, ge=0, lt=1)
    alpha: float = Field(0.3, gt=0, le=1)
    valve_bias_percent: float = Field(0.5, ge=0, lt=50)


class LoadForceSection(_Strict):
    gain_per_n: float = span(0, 1.0, 1.0e-4)
    integral_time_s: float = span(0, 1000.0, 0.05)
    lead_zero_hz: float = span(0, 10000.0, 40.0)                 # below Nyquist: checked
    lead_pole_hz: float = span(0, 10000.0, 160.0)                # below Nyquist: checked


class PlausibilityCheck(_Strict):
    """A sensor whose value stays bit-identical (frozen) for `frozen_s` while the signal it
    must move with changes by more than `min_change` (SI units) is implausible: a sensor
    stuck on a live frame (its alive counter runs, its CRC is right). It trips safe."""
    signal: str = Field(min_length=1)
    moves_with: str = Field(min_length=1)
    min_change: float = span(0, 1.0e9)
    frozen_s: float = span(0, 60.0)


class LimitsSection(_Strict):
    max_chamber_pressure_bar: float = span(0, 500.0, 190.0)
    sensor_timeout_s: float = span(0, 1.0, 0.005)                # at least one period: checked
    rack_end_stop_mm: float = span(0, 1000.0, 60.0)
    max_consecutive_rejects: int = Field(3, ge=1, le=10000)
    watchdog_s: float = span(0, 10.0, 0.02)                      # at least one period: checked
    arm_cycles: int = Field(10, ge=0, le=1_000_000)
    plausibility: list[PlausibilityCheck] = Field(default_factory=list)   # [[limits.plausibility]]


class RealtimeSection(_Strict):
    priority: int = Field(0, ge=0, le=99)       # SCHED_FIFO priority; 0 = normal scheduling
    cpu: int = Field(-1, ge=-1, le=4095)        # pin to this CPU; -1 = no affinity
    lock_memory: bool = False                   # mlockall(MCL_CURRENT | MCL_FUTURE)


class LogSection(_Strict):
    directory: str = Field("runs", min_length=1)
    flush_interval_s: float = span(0, 1.0, 0.5)


class BenchConfig(_Strict):
    dbc: str = Field("rig.dbc", min_length=1)
    plant: str = Field("plant.toml", min_length=1)
    boost_curves: str = Field("boost_curves.toml", min_length=1)
    can: CanSection = CanSection()
    loop: LoopSection = LoopSection()
    controller: ControllerSection = ControllerSection()
    pressure_loop: PressureLoopSection = PressureLoopSection()
    load_force: LoadForceSection = LoadForceSection()
    limits: LimitsSection = LimitsSection()
    realtime: RealtimeSection = RealtimeSection()
    log: LogSection = LogSection()


# --- plant -------------------------------------------------------------------------------
class MechanicsSection(_Strict):
    steering_wheel_inertia_kgm2: float = span(0, 10.0)
    steering_wheel_damping_nms: float = span0(100.0)
    torsion_bar_stiffness_nm_per_rad: float = span(0, 1.0e5)
    gear_ratio_rad_per_m: float = span(0, 1.0e4)
    column_friction_nm: float = span0(100.0)
    column_friction_velocity_rad_s: float = span(0, 10.0)
    rack_mass_kg: float = span(0, 1.0e4)
    rack_damping_ns_per_m: float = span0(1.0e7)
    rack_friction_base_n: float = span0(1.0e5)
    rack_friction_per_pa: float = span0(1.0e-2)
    rack_friction_stiffness_n_per_m: float = span(0, 1.0e10)


class TyreSection(_Strict):
    stiffness_n_per_m: float = span0(1.0e9)


class HydraulicsSection(_Strict):
    piston_area_m2: float = span(0, 0.1)
    chamber_volume_m3: float = span(0, 0.1)
    bulk_modulus_pa: float = span(1.0e7, 3.0e9, lo_open=False)  # aerated oil .. stiffest oil
    oil_density_kg_m3: float = span(500.0, 1500.0, lo_open=False)
    flow_coefficient: float = Field(gt=0, le=1)
    laminar_transition_pa: float = span(0, 1.0e7)
    supply_pressure_pa: float = span(0, 5.0e7)                     # 500 bar
    tank_pressure_pa: float = span0(1.0e6)


class ServoValveSection(_Strict):
    area_gradient_m2: float = span(0, 1.0e-2)
    rated_stroke: float = span(0, 1.0)
    natural_frequency_hz: float = span(0, 2000.0)
    damping: float = span(0, 10.0)
    spool_loop_integral_gain_per_s: float = span0(1.0e4)
    spool_null_bias: float = Field(ge=-0.1, le=0.1)


class OpenCentreSection(_Strict):
    pump_flow_m3_s: float = span(0, 1.0e-2)
    pump_volume_m3: float = span(0, 0.1)
    relief_pressure_pa: float = span(0, 5.0e7)


class LoadCylinderSection(_Strict):
    piston_area_m2: float = span(0, 0.1)
    chamber_volume_m3: float = span(0, 0.1)
    valve_area_m2: float = span(0, 1.0e-3)
    valve_leak_area_m2: float = span0(1.0e-4)


class SimulationSection(_Strict):
    substep_s: float = span(1.0e-7, 0.01, lo_open=False)


class PlantConfig(_Strict):
    mechanics: MechanicsSection
    tyre: TyreSection
    hydraulics: HydraulicsSection
    servo_valve: ServoValveSection
    open_centre: OpenCentreSection
    load_cylinder: LoadCylinderSection
    simulation: SimulationSection


class BoostCurveConfig(_Strict):
    area_centre_m2: float = span(0, 1.0e-3)
    area_min_m2: float = span(0, 1.0e-3)
    area_max_m2: float = span(0, 1.0e-3)
    closing_torque_nm: float = span(0, 100.0)
    softness_m2: float = span(0, 1.0e-3)


# --- scenario ----------------------------------------------------------------------------
MAX_WHEEL_DEG = 1080.0      # three turns each way: beyond any steering gear's lock


class ProfileSection(_Strict):
    kind: Literal["sine", "ramp", "step", "table"]
    amplitude_deg: float = Field(0.0, ge=-MAX_WHEEL_DEG, le=MAX_WHEEL_DEG)
    frequency_hz: float = span0(100.0, 0.0)
    rate_limit_deg_s: Optional[float] = span(0, 1.0e5, None)
    rate_deg_s: float = span0(1.0e5, 0.0)
    final_deg: float = Field(0.0, ge=-MAX_WHEEL_DEG, le=MAX_WHEEL_DEG)
    start_s: float = span0(86400.0, 0.0)
    file: Optional[str] = Field(None, min_length=1)


class DriverSection(_Strict):
    # a human arm holding a wheel is 10-100 Nm/rad; the bounds keep the PID driver's own
    # dynamics well inside what the plant's substep integrates stably
    kp_nm_per_rad: float = span0(1.0e4)
    ki_nm_per_rad_s: float = span0(1.0e6)
    kd_nms_per_rad: float = span0(100.0)


class ScenarioConfig(_Strict):
    name: str = Field(min_length=1)
    duration_s: float = Field(gt=0, le=86400)      # at least one loop period: checked
    profile: ProfileSection
    driver: DriverSection


# --- loading -----------------------------------------------------------------------------
def parse_overrides(items):
    """['a.b=1', ...] -> {('a', 'b'): 1}; values are TOML literals, bare words are strings."""
    out = {}
    for item in items or ():
        if "=" not in item:
            raise RigInputError("--set", f"{item!r} is not key=value")
        key, raw = item.split("=", 1)
        key = key.strip()
        if not key or any(not part for part in key.split(".")):
            raise RigInputError("--set", f"{item!r} has an empty key")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        out[tuple(key.split("."))] = value
    return out


def _read_toml(path, source=None):
    """A TOML file as a dict; source names who asked for it (a --set option) in errors."""
    path = Path(path)
    where = f"{source}: {path}" if source else path
    if not path.exists():
        raise RigInputError(where, "file not found")
    if not path.is_file():
        raise RigInputError(where, "not a regular file")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise RigInputError(where, f"not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise RigInputError(where, "not valid TOML: not UTF-8 text") from None
    except OSError as exc:
        raise RigInputError(where, f"cannot read: {exc.strerror}") from None


def _apply(doc, overrides, prefix):
    """Apply the overrides whose key starts with prefix; returns the keys applied."""
    applied = {}
    for key, value in overrides.items():
        if key[:len(prefix)] != prefix:
            continue
        rest = key[len(prefix):]
        if not rest:
            continue
        node = doc
        for part in rest[:-1]:
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise RigInputError("--set", f"{'.'.join(key)}: {part} is not a table")
            node = nxt
        node[rest[-1]] = value
        applied[rest] = ".".join(key)
    return applied


def _validate(model, doc, path, applied, prefix=()):
    """Validate doc; applied: {key within doc: --set name} of the overrides in it; prefix:
    where doc sits in its file (for the message)."""
    try:
        return model.model_validate(doc)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(str(p) for p in err["loc"])
        key = ".".join(prefix + loc) or "(top level)"
        if err["type"] == "extra_forbidden":
            problem = f"unknown key {key!r}"
        elif err["type"] == "missing":
            problem = f"missing key {key!r}"
        else:
            got = repr(err.get("input"))
            problem = f"{key}: {err['msg']} (got {got if len(got) <= 60 else got[:57] + '...'})"
        source = path
        for k, name in applied.items():
            n = min(len(k), len(loc))
            if n and loc[:n] == k[:n]:
                source = f"--set {name}"
        more = len(exc.errors()) - 1
        raise RigInputError(source, problem + (f" (and {more} more)" if more else "")) from None


OWN_FILES = ("plant", "boost_curves", "scenario")  # --set prefixes addressing those files


class RigSetup:
    """Everything a run needs, validated: bench, plant, boost curves, optional scenario.

    Each `--set` key lands in the file its first part names (`plant.`, `boost_curves.`,
    `scenario.`; anything else is the bench file); `--set plant=FILE` (likewise `dbc=`,
    `boost_curves=`) names another file, relative to the working directory. An error caused
    by an override names the `--set` option, otherwise the file.
    """

    def __init__(self, bench_path, scenario_path=None, overrides=None):
        overrides = dict(overrides or {})
        self._overridden = {k: ".".join(k) for k in overrides}
        self.bench_path = Path(bench_path)
        bench_doc = _read_toml(self.bench_path)
        bench_over = {k: v for k, v in overrides.items()
                      if k[0] not in OWN_FILES or len(k) == 1}
        applied = _apply(bench_doc, bench_over, ())
        self.bench = _validate(BenchConfig, bench_doc, self.bench_path, applied)
        base = self.bench_path.parent
        self.dbc_path = self._file_ref("dbc", base)
        self.plant_path = self._file_ref("plant", base)
        self.boost_path = self._file_ref("boost_curves", base)
        plant_doc = _read_toml(self.plant_path, self._set_name(("plant",)))
        applied = _apply(plant_doc, overrides, ("plant",))
        self.plant = _validate(PlantConfig, plant_doc, self.plant_path, applied)
        boost_doc = _read_toml(self.boost_path, self._set_name(("boost_curves",)))
        applied = _apply(boost_doc, overrides, ("boost_curves",))
        self.boost_curves = {}
        for name, table in boost_doc.items():
            if not isinstance(table, dict):
                raise RigInputError(self.boost_path, f"{name!r} must be a table of valve geometry")
            sub = {k[1:]: v for k, v in applied.items() if k[0] == name}
            self.boost_curves[name] = _validate(BoostCurveConfig, table, self.boost_path, sub,
                                                prefix=(name,))
        if self.bench.controller.boost_curve not in self.boost_curves:
            self._refuse(("controller", "boost_curve"),
                         f"controller.boost_curve: {self.bench.controller.boost_curve!r} is not "
                         f"one of {sorted(self.boost_curves)} in {self.boost_path.name}")
        if "original" not in self.boost_curves:
            raise RigInputError(self.boost_path, "needs the rig valve's own curve 'original'")
        for name, c in self.boost_curves.items():
            if not c.area_min_m2 < c.area_centre_m2 < c.area_max_m2:
                self._refuse([("boost_curves", name, k) for k in
                              ("area_min_m2", "area_centre_m2", "area_max_m2")],
                             f"{name}: needs area_min_m2 < area_centre_m2 < area_max_m2 "
                             f"(got {c.area_min_m2:g}, {c.area_centre_m2:g}, {c.area_max_m2:g})",
                             self.boost_path)
        self.scenario = None
        self.scenario_path = None
        self.scenario_table = None
        if scenario_path is not None:
            self.scenario_path = Path(scenario_path)
            doc = _read_toml(self.scenario_path)
            applied = _apply(doc, overrides, ("scenario",))
            self.scenario = _validate(ScenarioConfig, doc, self.scenario_path, applied)
            if self.scenario.profile.kind == "table":
                self.scenario_table = self._read_table()
        unknown = [".".join(k) for k in overrides if k[0] in ("scenario",) and scenario_path is None]
        if unknown:
            raise RigInputError("--set", f"{unknown[0]}: no scenario in this run")
        self.overrides = {".".join(k): v for k, v in overrides.items()}
        self._check_consistency()

    # -- where a value came from -----------------------------------------------------
    def _set_name(self, key):
        name = self._overridden.get(key)
        return f"--set {name}" if name else None

    def _file_ref(self, key, base):
        """The path a bench file key names: relative to the bench file, or to the working
        directory when it comes from --set."""
        value = getattr(self.bench, key)
        path = Path(value) if self._set_name((key,)) else base / value
        return path.resolve()

    def _refuse(self, keys, problem, path=None):
        """Raise for a problem involving these keys (tuples as --set spells them; bench keys
        without prefix): the --set option if one of them was overridden, else the file."""
        if keys and isinstance(keys[0], str):
            keys = (keys,)
        for k in keys:
            name = self._set_name(tuple(k))
            if name:
                raise RigInputError(name, problem)
        raise RigInputError(path or self.bench_path, problem)

    # -- checks ----------------------------------------------------------------------
    def _check_consistency(self):
        b, p = self.bench, self.plant
        period = 1.0 / b.loop.rate_hz
        nyquist = 0.5 * b.loop.rate_hz
        rate = ("loop", "rate_hz")
        n_sub = period / p.simulation.substep_s
        if abs(n_sub - round(n_sub)) > 1e-6:
            self._refuse((rate, ("plant", "simulation", "substep_s")),
                         f"loop.rate_hz: period {period} s is not a whole number of plant "
                         f"substeps ({p.simulation.substep_s} s)")
        if b.limits.max_chamber_pressure_bar * BAR > p.hydraulics.supply_pressure_pa:
            self._refuse((("limits", "max_chamber_pressure_bar"),
                          ("plant", "hydraulics", "supply_pressure_pa")),
                         "limits.max_chamber_pressure_bar is above the supply pressure of "
                         "the plant")
        for section, key in (("controller", "prefilter_break_hz"),
                             ("controller", "rack_velocity_filter_hz"),
                             ("pressure_loop", "crossover_hz"),
                             ("load_force", "lead_zero_hz"), ("load_force", "lead_pole_hz")):
            value = getattr(getattr(b, section), key)
            if value >= nyquist:
                self._refuse(((section, key), rate),
                             f"{section}.{key} = {value:g} Hz is not below the loop's Nyquist "
                             f"frequency {nyquist:g} Hz (loop.rate_hz = {b.loop.rate_hz:g})")
        for key in ("sensor_timeout_s", "watchdog_s"):
            value = getattr(b.limits, key)
            if value < period:
                self._refuse((("limits", key), rate),
                             f"limits.{key} = {value:g} s is shorter than one loop period "
                             f"({period:g} s): it would trip on every cycle")
        for i, chk in enumerate(b.limits.plausibility):
            if chk.frozen_s < 2 * period:
                self._refuse((("limits", "plausibility"), rate),
                             f"limits.plausibility[{i}].frozen_s = {chk.frozen_s:g} s is shorter "
                             f"than two loop periods")
        if b.can.fd and b.can.data_bitrate < b.can.bitrate:
            self._refuse((("can", "data_bitrate"), ("can", "bitrate")),
                         "can.data_bitrate is below can.bitrate")
        sv = p.servo_valve
        if 2 * math.pi * sv.natural_frequency_hz * p.simulation.substep_s > 0.5:
            self._refuse((("plant", "servo_valve", "natural_frequency_hz"),
                          ("plant", "simulation", "substep_s")),
                         f"servo_valve.natural_frequency_hz = {sv.natural_frequency_hz:g} Hz is "
                         f"too fast for simulation.substep_s = {p.simulation.substep_s:g} s "
                         f"(needs 2*pi*f*substep <= 0.5)", self.plant_path)
        if self.scenario is not None and self.scenario.duration_s < period:
            self._refuse(("scenario", "duration_s"),
                         f"duration_s = {self.scenario.duration_s:g} s is shorter than one loop "
                         f"period ({period:g} s)", self.scenario_path)
        try:
            self.codec = RigCodec(self.dbc_path)
        except RigInputError as exc:
            name = self._set_name(("dbc",))
            if name:
                raise RigInputError(name, f"{exc.source}: {exc.problem}") from None
            raise
        self._check_dbc_against_config()
        load, rows = self.codec.bus_load(b.loop.rate_hz, b.can.bitrate)
        self.bus_load = load
        self.bus_load_rows = rows
        if load > MAX_BUS_LOAD:
            self._refuse((rate, ("can", "bitrate"), ("dbc",)),
                         f"bus load {100 * load:.1f} % at {b.loop.rate_hz:g} Hz and "
                         f"{b.can.bitrate} bit/s exceeds {100 * MAX_BUS_LOAD:.0f} % "
                         f"(worst-case stuffing, from {self.dbc_path.name})")

    def _check_dbc_against_config(self):
        """The DBC must carry what the limits check and what the plant can produce: a limit
        outside its signal's range never trips (the value saturates first), and a plant value
        outside the range would be clipped in the frame and read out of range."""
        b, p = self.bench, self.plant
        sensors = {info[0]: info for f in self.codec.sent_by("PLANT") for info in f.signal_info()}
        if not b.can.fd:
            for f in self.codec.frames:
                if f.length > 8:
                    self._refuse((("can", "fd"), ("dbc",)),
                                 f"frame {f.name} has {f.length} bytes: classic CAN carries 8 "
                                 f"(set can.fd = true for CAN FD)", self.dbc_path)
        needs = [("right_chamber_pressure_pa", b.limits.max_chamber_pressure_bar * BAR,
                  ("limits", "max_chamber_pressure_bar"), "limits.max_chamber_pressure_bar"),
                 ("left_chamber_pressure_pa", b.limits.max_chamber_pressure_bar * BAR,
                  ("limits", "max_chamber_pressure_bar"), "limits.max_chamber_pressure_bar"),
                 ("right_chamber_pressure_pa", p.hydraulics.supply_pressure_pa,
                  ("plant", "hydraulics", "supply_pressure_pa"), "the plant's supply pressure"),
                 ("supply_pressure_pa", p.hydraulics.supply_pressure_pa,
                  ("plant", "hydraulics", "supply_pressure_pa"), "the plant's supply pressure"),
                 ("rack_position_m", b.limits.rack_end_stop_mm * 1e-3,
                  ("limits", "rack_end_stop_mm"), "limits.rack_end_stop_mm"),
                 ("rack_position_m", -b.limits.rack_end_stop_mm * 1e-3,
                  ("limits", "rack_end_stop_mm"), "-limits.rack_end_stop_mm")]
        for key, value, cfg_key, what in needs:
            info = sensors.get(key)
            if info is None:
                continue        # a missing sensor is refused by the loop, naming the DBC
            _, name, unit, factor, lo, hi = info
            if not lo <= value <= hi:
                self._refuse((cfg_key, ("dbc",)),
                             f"{what} ({value / factor:g} {unit}) lies outside the DBC range "
                             f"[{lo / factor:g}|{hi / factor:g}] of signal {name} in "
                             f"{self.dbc_path.name}")
        known = {info[0] for f in self.codec.sent_by("PLANT") for info in f.signal_info()}
        for i, chk in enumerate(b.limits.plausibility):
            for name in (chk.signal, chk.moves_with):
                if name not in known:
                    self._refuse(("limits", "plausibility"),
                                 f"limits.plausibility[{i}]: {name!r} is not a sensor signal "
                                 f"of {self.dbc_path.name} (one of {sorted(known)})")

    def _read_table(self):
        prof = self.scenario.profile
        if not prof.file:
            raise RigInputError(self.scenario_path, "profile.file: a table profile needs a CSV file")
        path = (self.scenario_path.parent / prof.file).resolve()
        if not path.is_file():
            raise RigInputError(path, "scenario table file not found (or not a regular file)")
        ts, angles = [], []
        try:
            with path.open(newline="") as fh:
                reader = csv.DictReader(fh)
                if reader.fieldnames is None or not {"time_s", "angle_deg"} <= set(reader.fieldnames):
                    raise RigInputError(path, "needs the columns time_s and angle_deg")
                for line, row in enumerate(reader, start=2):
                    try:
                        t, a = float(row["time_s"]), float(row["angle_deg"])
                    except (TypeError, ValueError):
                        raise RigInputError(path, f"line {line}: not a number") from None
                    if not (math.isfinite(t) and math.isfinite(a)):
                        raise RigInputError(path, f"line {line}: not a finite number")
                    if not (0.0 <= t <= 86400.0 and abs(a) <= MAX_WHEEL_DEG):
                        raise RigInputError(path, f"line {line}: time_s must lie in [0, 86400] "
                                                  f"and |angle_deg| <= {MAX_WHEEL_DEG:g}")
                    ts.append(t)
                    angles.append(a * DEG)
        except UnicodeDecodeError:
            raise RigInputError(path, "not a text CSV file") from None
        except csv.Error as exc:
            raise RigInputError(path, f"not a CSV table: {exc}") from None
        except OSError as exc:
            raise RigInputError(path, f"cannot read: {exc.strerror}") from None
        if len(ts) < 2 or any(b <= a for a, b in zip(ts, ts[1:])):
            raise RigInputError(path, "needs at least two rows with increasing time_s")
        return ts, angles

    # -- construction ------------------------------------------------------------------
    @property
    def period_s(self):
        return 1.0 / self.bench.loop.rate_hz

    def valve(self, curve_name):
        from controllers.boost import OpenCentreValve
        c = self.boost_curves[curve_name]
        p = self.plant
        return OpenCentreValve(
            area_centre_m2=c.area_centre_m2, area_min_m2=c.area_min_m2,
            area_max_m2=c.area_max_m2, closing_torque_nm=c.closing_torque_nm,
            softness_m2=c.softness_m2, pump_flow_m3_s=p.open_centre.pump_flow_m3_s,
            oil_density_kg_m3=p.hydraulics.oil_density_kg_m3,
            flow_coefficient=p.hydraulics.flow_coefficient)

    def make_controller(self):
        from controllers.steering import LoadForceSettings, PressureLoopSettings, RigController
        b, p = self.bench, self.plant
        lf = b.load_force
        return RigController(
            mode=b.controller.mode, prefilter=b.controller.prefilter,
            prefilter_break_hz=b.controller.prefilter_break_hz,
            valve=self.valve(b.controller.boost_curve),
            mean_pressure_offset_pa=b.controller.mean_pressure_offset_bar * BAR,
            max_load_pressure_pa=b.controller.max_load_pressure_bar * BAR,
            rack_velocity_cutoff_hz=b.controller.rack_velocity_filter_hz,
            dt_s=self.period_s,
            pressure_loop=PressureLoopSettings(
                crossover_hz=b.pressure_loop.crossover_hz, gamma=b.pressure_loop.gamma,
                alpha=b.pressure_loop.alpha, valve_bias=b.pressure_loop.valve_bias_percent / 100),
            load_force=LoadForceSettings(
                gain_per_n=lf.gain_per_n, integral_time_s=lf.integral_time_s,
                lead_zero_time_s=1.0 / (2 * math.pi * lf.lead_zero_hz),
                lead_pole_time_s=1.0 / (2 * math.pi * lf.lead_pole_hz)),
            piston_area_m2=p.hydraulics.piston_area_m2,
            chamber_volume_m3=p.hydraulics.chamber_volume_m3,
            pump_volume_m3=p.open_centre.pump_volume_m3,
            bulk_modulus_pa=p.hydraulics.bulk_modulus_pa,
            supply_pressure_pa=p.hydraulics.supply_pressure_pa,
            flow_coefficient=p.hydraulics.flow_coefficient,
            oil_density_kg_m3=p.hydraulics.oil_density_kg_m3,
            servo_valve_area_m2=p.servo_valve.area_gradient_m2 * p.servo_valve.rated_stroke,
            valve_natural_hz=p.servo_valve.natural_frequency_hz,
            tyre_stiffness_n_per_m=p.tyre.stiffness_n_per_m)

    def plant_parameters(self):
        from plant_models.steering_rig import RigParameters
        p = self.plant
        m, h, sv, oc, lc = p.mechanics, p.hydraulics, p.servo_valve, p.open_centre, p.load_cylinder
        rig_valve = self.boost_curves["original"]
        drv = self.scenario.driver if self.scenario else DriverSection(
            kp_nm_per_rad=0.0, ki_nm_per_rad_s=0.0, kd_nms_per_rad=0.0)
        return RigParameters(
            steering_wheel_inertia_kgm2=m.steering_wheel_inertia_kgm2,
            steering_wheel_damping_nms=m.steering_wheel_damping_nms,
            torsion_bar_stiffness_nm_per_rad=m.torsion_bar_stiffness_nm_per_rad,
            gear_ratio_rad_per_m=m.gear_ratio_rad_per_m,
            column_friction_nm=m.column_friction_nm,
            column_friction_velocity_rad_s=m.column_friction_velocity_rad_s,
            rack_mass_kg=m.rack_mass_kg, rack_damping_ns_per_m=m.rack_damping_ns_per_m,
            rack_friction_base_n=m.rack_friction_base_n,
            rack_friction_per_pa=m.rack_friction_per_pa,
            rack_friction_stiffness_n_per_m=m.rack_friction_stiffness_n_per_m,
            piston_area_m2=h.piston_area_m2, chamber_volume_m3=h.chamber_volume_m3,
            bulk_modulus_pa=h.bulk_modulus_pa, oil_density_kg_m3=h.oil_density_kg_m3,
            flow_coefficient=h.flow_coefficient, laminar_transition_pa=h.laminar_transition_pa,
            supply_pressure_pa=h.supply_pressure_pa, tank_pressure_pa=h.tank_pressure_pa,
            servo_area_gradient_m2=sv.area_gradient_m2, servo_rated_stroke=sv.rated_stroke,
            valve_natural_frequency_hz=sv.natural_frequency_hz, valve_damping=sv.damping,
            spool_loop_integral_gain=sv.spool_loop_integral_gain_per_s,
            spool_null_bias=sv.spool_null_bias,
            pump_flow_m3_s=oc.pump_flow_m3_s, pump_volume_m3=oc.pump_volume_m3,
            relief_pressure_pa=oc.relief_pressure_pa,
            oc_area_centre_m2=rig_valve.area_centre_m2, oc_area_min_m2=rig_valve.area_min_m2,
            oc_area_max_m2=rig_valve.area_max_m2,
            oc_closing_torque_nm=rig_valve.closing_torque_nm,
            oc_area_softness_m2=rig_valve.softness_m2,
            load_piston_area_m2=lc.piston_area_m2, load_chamber_volume_m3=lc.chamber_volume_m3,
            load_valve_area_m2=lc.valve_area_m2, load_valve_leak_area_m2=lc.valve_leak_area_m2,
            open_centre_mode=1.0 if self.bench.controller.mode == "open_centre" else 0.0,
            driver_kp_nm_per_rad=drv.kp_nm_per_rad, driver_ki_nm_per_rad_s=drv.ki_nm_per_rad_s,
            driver_kd_nms_per_rad=drv.kd_nms_per_rad, substep_s=p.simulation.substep_s)

    def driver_reference(self):
        """(theta_ref, omega_ref) arrays, one sample per control period of the scenario."""
        from plant_models.driver_profile import profile, rate_limited, reference_trajectory
        sc = self.scenario
        dt = self.period_s
        n = int(round(sc.duration_s / dt))
        t = np.arange(n) * dt
        pr = sc.profile
        table_t = table_a = None
        if self.scenario_table:
            table_t, table_a = self.scenario_table
        shape = profile(pr.kind, t, amplitude_rad=pr.amplitude_deg * DEG,
                        frequency_hz=pr.frequency_hz, rate_rad_s=pr.rate_deg_s * DEG,
                        final_rad=pr.final_deg * DEG, start_s=pr.start_s,
                        table_t_s=table_t, table_rad=table_a)
        limit = pr.rate_limit_deg_s * DEG if pr.rate_limit_deg_s else None
        return reference_trajectory(rate_limited(shape, dt, limit), dt)

    def documents(self):
        """The run's full configuration as text, for the log's metadata."""
        docs = {"bench.toml": self.bench.model_dump_json(),
                "plant.toml": self.plant.model_dump_json(),
                "boost_curves.toml": "{" + ",".join(
                    f'"{k}":{v.model_dump_json()}' for k, v in self.boost_curves.items()) + "}",
                "overrides": repr(self.overrides),
                "dbc": self.codec.text}
        if self.scenario:
            docs["scenario.toml"] = self.scenario.model_dump_json()
        return docs
