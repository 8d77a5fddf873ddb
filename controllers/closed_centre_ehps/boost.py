"""Boost curves from open-centre valve geometry (eq 5) and the open-centre linearisation.

The boost curve p_L(T, q) is the static load pressure of the open-centre valve bridge
(eq 3-4) at pump flow q_p, for torsion-bar torque T and flow ratio q = q_l/q_p. It is both
what the open-centre rig produces hydromechanically and the software reference of the
closed-centre system. The linearisation (appendix: K_q1, K_q2, K_c1, K_c2 and the
coefficients of eq 8) gives the boost gain and the open-centre pressure dynamics used by
the open-centre pre-filter.
"""
import math
from dataclasses import dataclass

from rig.kernels import compiled
from rig_plant_models.hydraulics import open_centre_area, open_centre_area_gradient


@dataclass(frozen=True)
class OpenCentreValve:
    """One boost curve: valve edge geometry plus the pump and oil it works with."""
    area_centre_m2: float
    area_min_m2: float
    area_max_m2: float
    closing_torque_nm: float
    softness_m2: float
    pump_flow_m3_s: float
    oil_density_kg_m3: float
    flow_coefficient: float

    def area(self, torque_nm):
        return open_centre_area(torque_nm, self.area_centre_m2, self.area_min_m2,
                                self.area_max_m2, self.closing_torque_nm, self.softness_m2)

    def area_gradient(self, torque_nm):
        return open_centre_area_gradient(torque_nm, self.area_centre_m2, self.area_min_m2,
                                         self.area_max_m2, self.closing_torque_nm,
                                         self.softness_m2)

    @property
    def _k(self):
        return self.oil_density_kg_m3 * self.pump_flow_m3_s ** 2 / (8.0 * self.flow_coefficient ** 2)

    def load_pressure(self, torque_nm, flow_ratio=0.0):
        """Eq 5: static load pressure p_L(T, q) in Pa, q = q_l/q_p."""
        return open_centre_load_pressure(torque_nm, flow_ratio, *self.load_pressure_constants())

    def load_pressure_constants(self):
        """The constants of `open_centre_load_pressure` after its torque and flow ratio."""
        return (self._k, self.area_centre_m2, self.area_min_m2, self.area_max_m2,
                self.closing_torque_nm, self.softness_m2)

    def operating_point(self, torque_nm):
        """Static (p_s0, p_L0) at zero load flow: from eq 3-4 with q_s = q_p, q_l = 0."""
        a2 = self.area(torque_nm)
        a1 = self.area(-torque_nm)
        k = self._k
        return k * (1.0 / a2 ** 2 + 1.0 / a1 ** 2), k * (1.0 / a2 ** 2 - 1.0 / a1 ** 2)

    def linearisation(self, torque_nm):
        """Appendix coefficients at zero load flow: dict of K_q1, K_q2, K_c1, K_c2, K_q, K_c.

        Flows in m^3/s; K_q per Nm of torque, K_c per Pa. With A1 = A[-T], A2 = A[T]:
        q_s = Cq*A1*sqrt((p_s-p_L)/rho) + Cq*A2*sqrt((p_s+p_L)/rho) (eq 3),
        q_l = Cq*A1*sqrt((p_s-p_L)/rho) - Cq*A2*sqrt((p_s+p_L)/rho) (eq 4).
        """
        rho, cq = self.oil_density_kg_m3, self.flow_coefficient
        ps, pl = self.operating_point(torque_nm)
        a1, a2 = self.area(-torque_nm), self.area(torque_nm)
        da1 = -self.area_gradient(-torque_nm)   # d(A[-T])/dT
        da2 = self.area_gradient(torque_nm)
        r1 = math.sqrt((ps - pl) / rho)
        r2 = math.sqrt((ps + pl) / rho)
        kq2 = cq * (da1 * r1 + da2 * r2)                     # dq_s/dT
        kq1 = cq * (da1 * r1 - da2 * r2)                     # dq_l/dT
        c1 = cq * a1 / (2.0 * rho * r1)
        c2 = cq * a2 / (2.0 * rho * r2)
        kc1 = c1 + c2                                        # dq_s/dp_s
        kc2 = -c1 + c2                                       # dq_s/dp_L
        kc = (kc1 ** 2 - kc2 ** 2) / kc1
        kq = kq1 * (1.0 + kq2 * kc2 / (kq1 * kc1)) if kq1 != 0.0 else 0.0
        return {"kq1": kq1, "kq2": kq2, "kc1": kc1, "kc2": kc2, "kq": kq, "kc": kc,
                "supply_pressure_pa": ps, "load_pressure_pa": pl}

    def pressure_time_constant(self, torque_nm, load_volume_m3, pump_volume_m3, bulk_modulus_pa):
        """Dominant time constant of the open-centre pressure response (eq 8) in s.

        Eq 8 is G(s) = (1 + V_s/(K_c1*beta) s)/(s^2/w0^2 + 2 d0 s/w0 + 1) / K_c; matching its
        first-order term gives tau = 2 d0/w0 - V_s/(K_c1 beta)
                                   = (V_0 + V_s (K_c2/K_c1)^2)/(beta K_c).
        """
        lin = self.linearisation(torque_nm)
        ratio = lin["kc2"] / lin["kc1"]
        return (load_volume_m3 + pump_volume_m3 * ratio ** 2) / (bulk_modulus_pa * lin["kc"])


@compiled
def open_centre_load_pressure(torque_nm, flow_ratio, k, area_centre_m2, area_min_m2,
                              area_max_m2, closing_torque_nm, softness_m2):
    """Eq 5: p_L(T, q) = k ((1 - q)/A[T])^2 - k ((1 + q)/A[-T])^2, k = rho q_p^2/(8 Cq^2)."""
    a2 = open_centre_area(torque_nm, area_centre_m2, area_min_m2, area_max_m2,
                          closing_torque_nm, softness_m2)
    a1 = open_centre_area(-torque_nm, area_centre_m2, area_min_m2, area_max_m2,
                          closing_torque_nm, softness_m2)
    # the squares as products: exactly rounded, where pow(x, 2) is one unit in the last
    # place off for about 1 in 1200 values, and compiled code would square by product
    r2 = (1.0 - flow_ratio) / a2
    r1 = (1.0 + flow_ratio) / a1
    return k * (r2 * r2 - r1 * r1)
