"""The units of every numeric field every article logs, read off its name by the one table
(rig/logs/fields.py): each gets the unit its name says, written out by hand here for
every suffix the articles use, and a plot's axis label names it."""
import math

import pytest

from rig.config import SHIPPED_CONFIG, RigSetup, default_scenario
from rig.logs import channels as ch
from rig.logs.fields import axis_label, display_unit, resolve_field, si_unit

# by hand: the SI unit each name's ending says, and what the rig shows it in
EXPECTED = {
    "_m3_s_pa": ("m^3/(s Pa)", "l/min/bar", 6.0e9), "_m3_s": ("m^3/s", "l/min", 6.0e4),
    "_m2": ("m^2", "mm^2", 1.0e6), "_rad_per_m": ("rad/m", "deg/mm", 180 / math.pi / 1e3),
    "_rad_s2": ("rad/s^2", "deg/s^2", 180 / math.pi), "_rad_s": ("rad/s", "deg/s", 180 / math.pi),
    "_rad": ("rad", "deg", 180 / math.pi), "_m_s2": ("m/s^2", "m/s^2", 1.0),
    "_m_s": ("m/s", "mm/s", 1e3), "_m": ("m", "mm", 1e3), "_pa": ("Pa", "bar", 1e-5),
    "_nm": ("N m", "Nm", 1.0), "_n": ("N", "N", 1.0), "_frac": ("1", "%", 100.0),
    "_s": ("s", "ms", 1e3),
}
UNITLESS = {"cycle", "overruns", "rig_state", "sleeve_stuck"}


def logged_numeric_fields():
    names = set()
    for bench in sorted(SHIPPED_CONFIG.glob("*/bench.toml")):
        setup = RigSetup(bench, default_scenario(bench))
        for c in ch.channels_for(setup, setup.make_plant().TRUTH):
            types = c.types or ("number",) * len(c.fields)
            names.update(f for f, ty in zip(c.fields, types) if ty in ("number", "integer"))
    return sorted(names)


FIELDS = logged_numeric_fields()


def test_the_articles_log_fields_of_every_unit_and_a_few_without():
    assert len(FIELDS) > 90
    ends = {next((s for s in sorted(EXPECTED, key=len, reverse=True) if f.endswith(s)), "")
            for f in FIELDS}
    assert ends <= set(EXPECTED) | {""}
    assert {"_m3_s_pa", "_m3_s", "_rad_per_m", "_rad_s2", "_rad_s", "_m_s2", "_pa", "_s",
            ""} <= ends


@pytest.mark.parametrize("field", FIELDS)
def test_each_logged_field_gets_the_unit_its_name_says(field):
    matches = [s for s in EXPECTED if field.endswith(s)]
    if field in UNITLESS:
        assert not matches and si_unit(field) == "" and axis_label(field) == field
        return
    assert matches, f"{field}: its name says no unit"
    suffix = max(matches, key=len)             # _m3_s_pa, not _pa; _rad_s, not _s
    si, shown, factor = EXPECTED[suffix]
    assert si_unit(field) == si
    f, label = display_unit(field)
    assert label == shown and f == pytest.approx(factor, rel=1e-12)
    assert axis_label(field) == f"{field[:-len(suffix)]} [{shown}]"


def test_display_names_find_their_si_field_and_no_other():
    fields = ["kc_hat_right_m3_s_pa", "kq_hat_right_m3_s", "load_pressure_pa",
              "steering_wheel_speed_rad_s", "compute_s"]
    assert resolve_field(fields, "load_pressure_bar") == ("load_pressure_pa", 1e-5, "bar")
    assert resolve_field(fields, "kq_hat_right_l_min")[:2] == ("kq_hat_right_m3_s", 6.0e4)
    assert resolve_field(fields, "kc_hat_right_l_min_bar")[0] == "kc_hat_right_m3_s_pa"
    assert resolve_field(fields, "steering_wheel_speed_deg_s")[2] == "deg/s"
    assert resolve_field(fields, "compute_ms")[2] == "ms"
    assert resolve_field(fields, "kc_hat_right_bar") is None     # not a pressure
