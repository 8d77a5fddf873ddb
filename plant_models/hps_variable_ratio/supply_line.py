"""The supply line of the hydraulic power steering: tube, hose, tube from the pump to the
rotary valve (paper: hps-variable-ratio-rack-pinion, eq 3-9).

Each element (length L, inner diameter d, effective bulk modulus beta_e: the oil's, lowered
by the wall's elasticity, far lower for the hose) has the resistance, inductance and
capacitance of eq 3-5,

    R_h = 128 mu L / (pi d^4),   L_h = rho L / A,   C_h = A L / beta_e,

and the distributed-parameter chain matrix of eq 6-7 between its ends, with
gamma = sqrt(C_h s (L_h s + R_h)) and Z_c = sqrt((L_h s + R_h) / (C_h s)). (The paper prints
the lower-left term as +sinh/Z_c, which does not have determinant 1, and Z_c garbled; this
is the standard line's form, for which P(l), Q(l) follow from P(0), Q(0).)

In the time domain each element is a ladder of n pi-sections (half the section's
capacitance at each node, its R and L in the branch between): nodes integrated by the
linearly implicit step of rig_plant_models.hydraulics (the valve's orifice at the last node
is stiff), branch flows by semi-implicit Euler. The ladder converges to eq 7 as n grows;
tests/test_hps_variable_ratio.py compares the time-domain model's frequency response with eq 6-9.
"""
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LineElement:
    length_m: float
    diameter_m: float
    bulk_modulus_pa: float
    sections: int

    @property
    def area(self):
        return math.pi * self.diameter_m ** 2 / 4.0

    def rlc(self, viscosity_pa_s, density_kg_m3):
        """(R_h, L_h, C_h) of the whole element, eq 3-5."""
        r = 128.0 * viscosity_pa_s * self.length_m / (math.pi * self.diameter_m ** 4)
        ind = density_kg_m3 * self.length_m / self.area
        c = self.area * self.length_m / self.bulk_modulus_pa
        return r, ind, c


def distributed_matrix(element, w, viscosity_pa_s, density_kg_m3):
    """Eq 7: [P(l), Q(l)] = T [P(0), Q(0)] at angular frequency w."""
    r, ind, c = element.rlc(viscosity_pa_s, density_kg_m3)
    s = 1j * w
    z, y = r + ind * s, c * s
    g = np.sqrt(z * y)
    zc = np.sqrt(z / y)
    return np.array([[np.cosh(g), -zc * np.sinh(g)], [-np.sinh(g) / zc, np.cosh(g)]])


def line_matrix(elements, w, viscosity_pa_s, density_kg_m3):
    """Eq 8: T_sup = T_n ... T_1 (pump end first in `elements`)."""
    t = np.eye(2, dtype=complex)
    for e in elements:
        t = distributed_matrix(e, w, viscosity_pa_s, density_kg_m3) @ t
    return t


def ladder(elements, viscosity_pa_s, density_kg_m3, end_volume_m3=0.0, end_bulk_pa=1.6e9):
    """The time-domain ladder: (node capacitances m^3/Pa, branch R, branch L), the pump
    node first; end_volume_m3 (the valve's inlet gallery) adds to the last node."""
    caps, rs, ls = [0.0], [], []
    for e in elements:
        r, ind, c = e.rlc(viscosity_pa_s, density_kg_m3)
        n = e.sections
        for _ in range(n):
            caps[-1] += 0.5 * c / n
            rs.append(r / n)
            ls.append(ind / n)
            caps.append(0.5 * c / n)
    caps[-1] += end_volume_m3 / end_bulk_pa
    return np.array(caps), np.array(rs), np.array(ls)
