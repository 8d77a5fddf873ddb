"""The oil every hydraulic plant runs on (plant.toml [oil]): a grade's viscosity at two
temperatures and the oil's temperature, the air-free bulk modulus and the free air it
carries (the end-stop paper's eq 7, plant_models/hydraulics.py), and the atmosphere its
absolute pressures are counted from. Plants work in absolute pressures; their sensors and
their plant.toml's pressure levels are gauge, as a transducer and a data sheet give them.
"""
from pydantic import Field

from rig.config.schema import Strict, span, span0
from rig_plant_models.hydraulics import effective_bulk_modulus, walther_viscosity_m2_s


class OilGrade(Strict):
    """The oil's grade and temperature: what its viscosity follows from. A plant whose
    volumes are stated as their own effective moduli (the power steering's line elements,
    eq 3-5 of its paper) takes only this part of [oil]."""
    # the oil's temperature in the circuit: its viscosity follows (Walther, ASTM D341)
    temperature_c: float = Field(ge=-40.0, le=150.0)
    # the grade's points (ISO VG 46: 46 and 6.8 cSt); the 40 deg C one the larger
    viscosity_40c_cst: float = span(1.0, 2000.0, lo_open=False)
    viscosity_100c_cst: float = span(0.5, 200.0, lo_open=False)


class OilSection(OilGrade):
    """The grade, and the oil's compressibility: eq 7's air-free modulus, its free air and
    the atmosphere its absolute pressures are counted from."""
    bulk_modulus_pa: float = span(5.0e8, 3.0e9, lo_open=False)     # air-free: 1.5-1.8 GPa
    air_fraction: float = Field(ge=0.0, le=0.1)                    # free air at p0: 0.1-1 %
    air_exponent: float = Field(ge=1.0, le=1.4)                    # isothermal .. adiabatic
    atmospheric_pressure_pa: float = span(5.0e4, 1.2e5, lo_open=False)


class SuctionValveSection(Strict):
    """Anti-cavitation (suction) check valves, tank to a cylinder's ports, where the
    circuit has them (plant.toml [suction_valve]; area 0: none)."""
    area_m2: float = span0(1.0e-3)
    cracking_pa: float = span0(5.0e5)


def check_oil(setup, oil, key=("plant", "oil")):
    """Cross-field sense of an [oil] section: a grade thins as it warms."""
    if not oil.viscosity_100c_cst < oil.viscosity_40c_cst:
        setup.refuse((key + ("viscosity_40c_cst",), key + ("viscosity_100c_cst",)),
                     f"oil: viscosity_100c_cst = {oil.viscosity_100c_cst:g} cSt must be below "
                     f"viscosity_40c_cst = {oil.viscosity_40c_cst:g} cSt (an oil thins as it "
                     f"warms)", setup.plant_path)


def check_suction_valve(setup, oil, valve, tank_gauge_pa, tank_key):
    """A suction valve opens when its port is cracking_pa below the tank: a cracking
    pressure at or above the tank's absolute pressure would need a port below vacuum, and
    the valve could never open."""
    tank_abs = oil.atmospheric_pressure_pa + tank_gauge_pa
    if valve.area_m2 > 0.0 and not valve.cracking_pa < tank_abs:
        setup.refuse((("plant", "suction_valve", "cracking_pa"), ("plant",) + tank_key),
                     f"suction_valve.cracking_pa = {valve.cracking_pa:g} Pa must be below the "
                     f"tank's absolute pressure ({tank_abs:g} Pa): the valve could never open",
                     setup.plant_path)


def kinematic_viscosity_m2_s(oil):
    """The oil's kinematic viscosity at its temperature."""
    return walther_viscosity_m2_s(oil.temperature_c, oil.viscosity_40c_cst * 1e-6,
                                  oil.viscosity_100c_cst * 1e-6)


def viscosity_ratio(oil, reference_c=40.0):
    """nu(T) / nu(reference_c): what a laminar leakage given at reference_c divides by, and
    an oil film's damping given there multiplies by."""
    return kinematic_viscosity_m2_s(oil) / walther_viscosity_m2_s(
        reference_c, oil.viscosity_40c_cst * 1e-6, oil.viscosity_100c_cst * 1e-6)


def wall_bulk_modulus(oil, effective_pa, at_gauge_pa):
    """The lines' and hoses' modulus that, in series with the oil of eq 7 at at_gauge_pa,
    gives the effective modulus a plant.toml states for its volumes (effective_pa): the
    compliance the wall adds. Refused (ValueError) where the oil alone is softer."""
    oil_pa = effective_bulk_modulus(at_gauge_pa + oil.atmospheric_pressure_pa,
                                    oil.bulk_modulus_pa, oil.air_fraction, oil.air_exponent,
                                    oil.atmospheric_pressure_pa)
    if not effective_pa < oil_pa:
        raise ValueError(f"the volumes' effective bulk modulus {effective_pa:g} Pa is not "
                         f"below the oil's own at {at_gauge_pa / 1e5:g} bar "
                         f"({oil_pa:g} Pa): no wall can make it stiffer")
    return 1.0 / (1.0 / effective_pa - 1.0 / oil_pa)
