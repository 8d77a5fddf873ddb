"""The units of logged fields, read off their names: one table for plots, CSV headers and
exports.

A logged field's name ends in its SI unit (`load_pressure_pa`, `kc_hat_right_m3_s_pa`,
`rack_gain_rad_per_m`); the table maps each suffix to the SI unit's label and to the unit
the rig shows at its edge (bar, deg, mm, l/min, %), and is searched longest suffix first,
so that `_m3_s_pa` is found before `_pa` and `_s`, and `_rad_s` before `_s`. A name with
no unit suffix (a count, a state, a cycle index) has no unit.
"""
from rig.units import BAR, DEG

# SI suffix: (SI label, display suffix, factor SI -> display, display label)
UNITS = {
    "_m3_s_pa": ("m^3/(s Pa)", "_l_min_bar", 6.0e4 * BAR, "l/min/bar"),
    "_m3_s": ("m^3/s", "_l_min", 6.0e4, "l/min"),
    "_m3": ("m^3", "_cm3", 1.0e6, "cm^3"),
    "_m2": ("m^2", "_mm2", 1.0e6, "mm^2"),
    "_rad_per_m": ("rad/m", "_deg_per_mm", 1.0e-3 / DEG, "deg/mm"),
    "_rad_s2": ("rad/s^2", "_deg_s2", 1.0 / DEG, "deg/s^2"),
    "_rad_s": ("rad/s", "_deg_s", 1.0 / DEG, "deg/s"),
    "_rad": ("rad", "_deg", 1.0 / DEG, "deg"),
    "_m_s2": ("m/s^2", "_m_s2", 1.0, "m/s^2"),
    "_m_s": ("m/s", "_mm_s", 1.0e3, "mm/s"),
    "_m": ("m", "_mm", 1.0e3, "mm"),
    "_pa": ("Pa", "_bar", 1.0 / BAR, "bar"),
    "_nm": ("N m", "_nm", 1.0, "Nm"),
    "_n": ("N", "_n", 1.0, "N"),
    "_frac": ("1", "_percent", 100.0, "%"),
    "_hz": ("Hz", "_hz", 1.0, "Hz"),
    "_s": ("s", "_ms", 1.0e3, "ms"),
}
_BY_LENGTH = sorted(UNITS, key=len, reverse=True)


def unit_suffix(field):
    """The SI suffix a field's name ends in (longest first), or ""."""
    for suffix in _BY_LENGTH:
        if field.endswith(suffix) and len(field) > len(suffix):
            return suffix
    return ""


def si_unit(field):
    """The SI unit's label of a field ("" for none)."""
    s = unit_suffix(field)
    return UNITS[s][0] if s else ""


def display_unit(field):
    """(factor SI -> display, display label) of a field; (1.0, "") for none."""
    s = unit_suffix(field)
    return (UNITS[s][2], UNITS[s][3]) if s else (1.0, "")


def quantity(field):
    """The field's name without its unit suffix (the axis label's words)."""
    s = unit_suffix(field)
    return field[: -len(s)] if s else field


def resolve_field(fields, name):
    """A field by its SI name, or by its display name (load_pressure_bar ->
    load_pressure_pa): (field, factor, display label), or None."""
    if name in fields:
        return (name,) + display_unit(name)
    for si in _BY_LENGTH:
        _, disp, factor, label = UNITS[si]
        if name.endswith(disp):
            cand = name[: -len(disp)] + si
            if cand in fields and unit_suffix(cand) == si:
                return cand, factor, label
    return None


def axis_label(field):
    """A plot's axis label: the quantity and its display unit."""
    factor, label = display_unit(field)
    return f"{quantity(field)} [{label}]" if label else field


def seconds_text(t_ns):
    """A log time (integer ns) as seconds with nine decimals, exactly: a bench log's Unix
    times (1.8e18 ns) lose their microseconds to a float."""
    t_ns = int(t_ns)
    sign = "-" if t_ns < 0 else ""
    whole, frac = divmod(abs(t_ns), 1_000_000_000)
    return f"{sign}{whole}.{frac:09d}"
