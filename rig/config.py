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
    model_config = ConfigDict(extra="forbid", frozen=True)


Pos = Field(gt=0)


# --- bench -------------------------------------------------------------------------------
class CanSection(_Strict):
    interface: str = "virtual"
    channel: str = "rig0"
    bitrate: int = Field(1_000_000, gt=0, le=1_000_000)
    fd: bool = False
    data_bitrate: int = Field(5_000_000, gt=0, le=8_000_000)
    reconnect_max_s: float = Field(5.0, gt=0)


class LoopSection(_Strict):
    rate_hz: float = Field(1000.0, gt=0, le=20000)


class ControllerSection(_Strict):
    mode: Literal["closed_centre", "open_centre"] = "closed_centre"
    prefilter: Literal["none", "lowpass", "open_centre"] = "open_centre"
    prefilter_break_hz: float = Field(50.0, gt=0)
    boost_curve: str = "original"
    mean_pressure_offset_bar: float = Field(50.0, ge=0)
    max_load_pressure_bar: float = Field(135.0, gt=0)
    rack_velocity_filter_hz: float = Field(100.0, gt=0)


class PressureLoopSection(_Strict):
    crossover_hz: float = Field(60.0, gt=0)
    gamma: float = Field(0.0, ge=0, lt=1)
    alpha: float = Field(0.3, gt=0, le=1)
    valve_bias_percent: float = Field(0.5, ge=0, lt=50)


class LoadForceSection(_Strict):
    gain_per_n: float = Field(1.0e-4, gt=0)
    integral_time_s: float = Field(0.05, gt=0)
    lead_zero_hz: float = Field(40.0, gt=0)
    lead_pole_hz: float = Field(160.0, gt=0)


class LimitsSection(_Strict):
    max_chamber_pressure_bar: float = Field(190.0, gt=0)
    sensor_timeout_s: float = Field(0.005, gt=0)
    rack_end_stop_mm: float = Field(60.0, gt=0)
    max_consecutive_rejects: int = Field(3, ge=1)
    watchdog_s: float = Field(0.02, gt=0)
    arm_cycles: int = Field(10, ge=0)


class RealtimeSection(_Strict):
    priority: int = Field(0, ge=0, le=99)       # SCHED_FIFO priority; 0 = normal scheduling
    cpu: int = Field(-1, ge=-1)                 # pin to this CPU; -1 = no affinity
    lock_memory: bool = False                   # mlockall(MCL_CURRENT | MCL_FUTURE)


class LogSection(_Strict):
    directory: str = "runs"
    flush_interval_s: float = Field(0.5, gt=0, le=1.0)


class BenchConfig(_Strict):
    dbc: str = "rig.dbc"
    plant: str = "plant.toml"
    boost_curves: str = "boost_curves.toml"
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
    steering_wheel_inertia_kgm2: float = Pos
    steering_wheel_damping_nms: float = Field(ge=0)
    torsion_bar_stiffness_nm_per_rad: float = Pos
    gear_ratio_rad_per_m: float = Pos
    column_friction_nm: float = Field(ge=0)
    column_friction_velocity_rad_s: float = Pos
    rack_mass_kg: float = Pos
    rack_damping_ns_per_m: float = Field(ge=0)
    rack_friction_base_n: float = Field(ge=0)
    rack_friction_per_pa: float = Field(ge=0)
    rack_friction_stiffness_n_per_m: float = Pos


class TyreSection(_Strict):
    stiffness_n_per_m: float = Field(ge=0)


class HydraulicsSection(_Strict):
    piston_area_m2: float = Pos
    chamber_volume_m3: float = Pos
    bulk_modulus_pa: float = Pos
    oil_density_kg_m3: float = Pos
    flow_coefficient: float = Field(gt=0, le=1)
    laminar_transition_pa: float = Pos
    supply_pressure_pa: float = Pos
    tank_pressure_pa: float = Field(ge=0)


class ServoValveSection(_Strict):
    area_gradient_m2: float = Pos
    rated_stroke: float = Pos
    natural_frequency_hz: float = Pos
    damping: float = Pos
    spool_loop_integral_gain_per_s: float = Field(ge=0)
    spool_null_bias: float = Field(ge=-0.1, le=0.1)


class OpenCentreSection(_Strict):
    pump_flow_m3_s: float = Pos
    pump_volume_m3: float = Pos
    relief_pressure_pa: float = Pos


class LoadCylinderSection(_Strict):
    piston_area_m2: float = Pos
    chamber_volume_m3: float = Pos
    valve_area_m2: float = Pos
    valve_leak_area_m2: float = Field(ge=0)


class SimulationSection(_Strict):
    substep_s: float = Field(gt=0, le=0.01)


class PlantConfig(_Strict):
    mechanics: MechanicsSection
    tyre: TyreSection
    hydraulics: HydraulicsSection
    servo_valve: ServoValveSection
    open_centre: OpenCentreSection
    load_cylinder: LoadCylinderSection
    simulation: SimulationSection


class BoostCurveConfig(_Strict):
    area_centre_m2: float = Pos
    area_min_m2: float = Pos
    area_max_m2: float = Pos
    closing_torque_nm: float = Pos
    softness_m2: float = Pos


# --- scenario ----------------------------------------------------------------------------
class ProfileSection(_Strict):
    kind: Literal["sine", "ramp", "step", "table"]
    amplitude_deg: float = 0.0
    frequency_hz: float = Field(0.0, ge=0)
    rate_limit_deg_s: Optional[float] = Field(None, gt=0)
    rate_deg_s: float = Field(0.0, ge=0)
    final_deg: float = 0.0
    start_s: float = Field(0.0, ge=0)
    file: Optional[str] = None


class DriverSection(_Strict):
    kp_nm_per_rad: float = Field(ge=0)
    ki_nm_per_rad_s: float = Field(ge=0)
    kd_nms_per_rad: float = Field(ge=0)


class ScenarioConfig(_Strict):
    name: str
    duration_s: float = Field(gt=0, le=86400)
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


def _read_toml(path):
    path = Path(path)
    if not path.is_file():
        raise RigInputError(path, "file not found")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise RigInputError(path, f"not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise RigInputError(path, "not valid TOML: not UTF-8 text") from None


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


def _validate(model, doc, path, applied):
    try:
        return model.model_validate(doc)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(str(p) for p in err["loc"])
        key = ".".join(loc) or "(top level)"
        if err["type"] == "extra_forbidden":
            problem = f"unknown key {key!r}"
        elif err["type"] == "missing":
            problem = f"missing key {key!r}"
        else:
            problem = f"{key}: {err['msg']} (got {err.get('input')!r})"
        source = path
        for k, name in applied.items():
            if loc[:len(k)] == k:
                source = f"--set {name}"
        more = len(exc.errors()) - 1
        raise RigInputError(source, problem + (f" (and {more} more)" if more else "")) from None


class RigSetup:
    """Everything a run needs, validated: bench, plant, boost curves, optional scenario."""

    def __init__(self, bench_path, scenario_path=None, overrides=None):
        overrides = dict(overrides or {})
        self.bench_path = Path(bench_path)
        bench_doc = _read_toml(self.bench_path)
        bench_over = {k: v for k, v in overrides.items()
                      if k[0] not in ("plant", "boost_curves", "scenario")}
        applied = _apply(bench_doc, bench_over, ())
        self.bench = _validate(BenchConfig, bench_doc, self.bench_path, applied)
        base = self.bench_path.parent
        self.dbc_path = (base / self.bench.dbc).resolve()
        self.plant_path = (base / self.bench.plant).resolve()
        self.boost_path = (base / self.bench.boost_curves).resolve()
        plant_doc = _read_toml(self.plant_path)
        applied = _apply(plant_doc, overrides, ("plant",))
        self.plant = _validate(PlantConfig, plant_doc, self.plant_path, applied)
        boost_doc = _read_toml(self.boost_path)
        applied = _apply(boost_doc, overrides, ("boost_curves",))
        self.boost_curves = {}
        for name, table in boost_doc.items():
            if not isinstance(table, dict):
                raise RigInputError(self.boost_path, f"{name!r} must be a table of valve geometry")
            sub = {k[1:]: v for k, v in applied.items() if k[0] == name}
            self.boost_curves[name] = _validate(BoostCurveConfig, table, self.boost_path,
                                                {(name,) + k: v for k, v in sub.items()})
        if self.bench.controller.boost_curve not in self.boost_curves:
            raise RigInputError(self.bench_path, f"controller.boost_curve: "
                                f"{self.bench.controller.boost_curve!r} is not one of "
                                f"{sorted(self.boost_curves)} in {self.boost_path.name}")
        if "original" not in self.boost_curves:
            raise RigInputError(self.boost_path, "needs the rig valve's own curve 'original'")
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

    # -- checks ----------------------------------------------------------------------
    def _check_consistency(self):
        b, p = self.bench, self.plant
        period = 1.0 / b.loop.rate_hz
        n_sub = period / p.simulation.substep_s
        if abs(n_sub - round(n_sub)) > 1e-6:
            raise RigInputError(self.bench_path, f"loop.rate_hz: period {period} s is not a whole "
                                f"number of plant substeps ({p.simulation.substep_s} s)")
        if b.limits.max_chamber_pressure_bar * BAR > p.hydraulics.supply_pressure_pa:
            raise RigInputError(self.bench_path, "limits.max_chamber_pressure_bar is above the "
                                "supply pressure of the plant")
        self.codec = RigCodec(self.dbc_path)
        load, rows = self.codec.bus_load(b.loop.rate_hz, b.can.bitrate)
        self.bus_load = load
        self.bus_load_rows = rows
        if load > MAX_BUS_LOAD:
            raise RigInputError(self.bench_path, f"bus load {100 * load:.1f} % at "
                                f"{b.loop.rate_hz:g} Hz and {b.can.bitrate} bit/s exceeds "
                                f"{100 * MAX_BUS_LOAD:.0f} % (worst-case stuffing, from "
                                f"{self.dbc_path.name})")

    def _read_table(self):
        prof = self.scenario.profile
        if not prof.file:
            raise RigInputError(self.scenario_path, "profile.file: a table profile needs a CSV file")
        path = (self.scenario_path.parent / prof.file).resolve()
        if not path.is_file():
            raise RigInputError(path, "scenario table file not found")
        ts, angles = [], []
        try:
            with path.open(newline="") as fh:
                reader = csv.DictReader(fh)
                if reader.fieldnames is None or not {"time_s", "angle_deg"} <= set(reader.fieldnames):
                    raise RigInputError(path, "needs the columns time_s and angle_deg")
                for line, row in enumerate(reader, start=2):
                    try:
                        ts.append(float(row["time_s"]))
                        angles.append(float(row["angle_deg"]) * DEG)
                    except (TypeError, ValueError):
                        raise RigInputError(path, f"line {line}: not a number") from None
        except UnicodeDecodeError:
            raise RigInputError(path, "not a text CSV file") from None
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
                "dbc": self.dbc_path.read_text()}
        if self.scenario:
            docs["scenario.toml"] = self.scenario.model_dump_json()
        return docs
