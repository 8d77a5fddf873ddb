"""The vehicle a rig's vehicle-tyre load model drives (plant.toml [vehicle]), shared by the
articles whose rack it loads: the data sit beside the plant's other data, so that no number
is written twice; the model itself is rig_controllers.vehicle_tyre, the bench computer's.
"""
from pydantic import Field

from rig.config.schema import Strict, span, span0


class VehicleSection(Strict):
    """A named vehicle, every value with its source or reason in the plant.toml that
    holds it."""
    name: str = Field(min_length=1)
    mass_kg: float = span(100.0, 1.0e5, lo_open=False)
    yaw_inertia_kgm2: float = span(10.0, 1.0e7, lo_open=False)
    wheelbase_m: float = span(0.5, 20.0, lo_open=False)
    cg_to_front_axle_m: float = span(0, 20.0)                   # inside the wheelbase: checked
    friction_coefficient: float = span(0.05, 1.5, lo_open=False)
    front_cornering_per_rad: float = span(1.0, 50.0, lo_open=False)   # C_alpha / F_z
    rear_cornering_per_rad: float = span(1.0, 50.0, lo_open=False)
    shape_factor: float = span(1.0, 2.0, lo_open=False)           # Magic Formula C (lateral)
    curvature_factor: float = Field(ge=-10.0, le=1.0)             # E <= 1
    relaxation_length_m: float = span(0.05, 5.0, lo_open=False)
    pneumatic_trail_m: float = span0(0.5)
    caster_trail_m: float = Field(ge=-0.2, le=0.5)
    steering_arm_m: float = span(0.02, 1.0, lo_open=False)
    bore_stiffness_nm_per_rad: float = span(100.0, 1.0e7, lo_open=False)   # one tyre
    tyre_inflation_pa: float = span(5.0e4, 2.0e6, lo_open=False)
    blend_speed_m_s: float = span(0.1, 20.0, lo_open=False)
    min_speed_m_s: float = span(0.05, 20.0, lo_open=False)     # below blend_speed: checked


class VehicleRunSection(Strict):
    """The scenario's vehicle: a run with one drives plant.toml's [vehicle] at this speed,
    and the load cylinder applies its rack force; a run without one, the spring tyre."""
    speed_kmh: float = span0(200.0)


def check_vehicle(setup):
    """plant.toml's [vehicle], and a scenario that drives one only where there is one."""
    v = setup.plant.vehicle
    if v is None:
        if setup.scenario is not None and setup.scenario.vehicle is not None:
            setup.refuse((("scenario", "vehicle"),),
                         f"the scenario drives a vehicle ([vehicle] speed_kmh), and "
                         f"{setup.plant_path.name} has no [vehicle] to drive", setup.scenario_path)
        return
    if not v.cg_to_front_axle_m < v.wheelbase_m:
        setup.refuse((("plant", "vehicle", "cg_to_front_axle_m"), ("plant", "vehicle",
                                                                  "wheelbase_m")),
                     f"vehicle.cg_to_front_axle_m = {v.cg_to_front_axle_m:g} m must lie inside "
                     f"the wheelbase ({v.wheelbase_m:g} m)", setup.plant_path)
    if not v.min_speed_m_s < v.blend_speed_m_s:
        setup.refuse((("plant", "vehicle", "min_speed_m_s"), ("plant", "vehicle",
                                                             "blend_speed_m_s")),
                     f"vehicle.min_speed_m_s = {v.min_speed_m_s:g} m/s must be under "
                     f"blend_speed_m_s = {v.blend_speed_m_s:g} m/s (the rolling model takes "
                     f"over inside the blend)", setup.plant_path)
