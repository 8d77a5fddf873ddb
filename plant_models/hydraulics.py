"""Hydraulic (and the few mechanical) component laws shared by the plants and by
controllers that model the plant.

Every function is pure and compiled with numba so that the plant's fixed-step kernel can
call it; they are ordinary callables from Python too. SI units throughout: Pa, m^2, m^3/s.
"""
import math

import numpy as np

from rig.kernels import compiled


@compiled
def effective_bulk_modulus(p_abs, beta0, air_fraction, exponent, p0):
    """Eq 7 of the end-stop paper (asymmetric-steering-unit-end-stop): the effective bulk
    modulus of oil (beta0) carrying a volume fraction `air_fraction` of free air at p0
    (absolute, the pressure the fraction is counted at), the air compressed polytropically
    with `exponent`; p_abs absolute, held at 1 kPa or more (the air's volume diverges at
    zero)."""
    p = p_abs if p_abs > 1.0e3 else 1.0e3
    a, n = air_fraction, exponent
    e = math.exp((p0 - p) / beta0)
    q = p0 / p
    r = q ** (1.0 / n)
    num = (1.0 - a) * e + a * r
    # (p0/p)^((n+1)/n) = r (p0/p): one power a call, not two (the plants call it per
    # volume and substep)
    den = (1.0 - a) / beta0 * e + a / (n * p0) * (r * q)
    return num / den


@compiled
def in_series(beta_oil, beta_wall):
    """The bulk modulus of oil in a compliant volume (hose, cylinder tube): the oil's and
    the wall's compliances added, 1/beta = 1/beta_oil + 1/beta_wall."""
    return 1.0 / (1.0 / beta_oil + 1.0 / beta_wall)


@compiled
def oil_volume_gain(p_abs, volume_m3, dt, beta0, air_fraction, exponent, p0, beta_wall):
    """volume_step's h = dt beta / V of a volume of oil at p_abs (eq 7, air at p0) behind a
    wall of modulus beta_wall."""
    return dt * in_series(effective_bulk_modulus(p_abs, beta0, air_fraction, exponent, p0),
                          beta_wall) / volume_m3


def walther_viscosity_m2_s(temperature_c, nu40_m2_s, nu100_m2_s):
    """Kinematic viscosity at temperature_c from the oil's grade points at 40 and 100 deg C
    by Walther's equation (ASTM D341): log10(log10(nu_cSt + 0.7)) = A - B log10(T_K), A and
    B through the two points (ISO VG 46: 46 and 6.8 cSt). Valid from the pour point to
    about 150 deg C."""
    def w(nu):
        return math.log10(math.log10(nu * 1e6 + 0.7))
    t40, t100 = math.log10(313.15), math.log10(373.15)
    b = (w(nu40_m2_s) - w(nu100_m2_s)) / (t100 - t40)
    a = w(nu40_m2_s) + b * t40
    z = a - b * math.log10(temperature_c + 273.15)
    return (10.0 ** (10.0 ** z) - 0.7) * 1e-6


@compiled
def volume_step(p, q_sum, g_sum, h):
    """Linearly implicit Euler for one hydraulic volume; h = dt*beta/V, q_sum the net inflow,
    g_sum = -d(q_sum)/dp >= 0. Unconditionally stable for the volume's own flow-pressure
    coefficient. Clamped at 0 (cavitation)."""
    p_new = p + h * q_sum / (1.0 + h * g_sum)
    return p_new if p_new > 0.0 else 0.0


@compiled
def kept_volume_step(x, pressure, ledger, q_sum, g_sum, dt, h):
    """volume_step of the volume whose pressure is x[pressure], keeping its oil ledger in
    the three slots from x[ledger] on (a kernel's layout `L`):

    - x[ledger]: the oil its pressure stored, V/beta dp = dt dp/h;
    - x[ledger + 1]: the inflow the step did not store, dt q g h/(1 + g h): the linearly
      implicit step takes the flows at the step's start, q, and lets the pressure's own
      change scale them down (the mass balance's error of the scheme, first order in dt);
    - x[ledger + 2]: the oil the cavitation clamp created, where it clamped.

    Per step, dt q = stored + unstored - cavitated: the ports' oil less the volume's growth
    is its stored and unstored oil less what cavitation made."""
    p = x[pressure]
    p_new = volume_step(p, q_sum, g_sum, h)
    kept = dt * q_sum / (1.0 + h * g_sum)           # what the unclamped step stores
    x[ledger + 1] += dt * q_sum - kept
    if p + h * kept / dt < 0.0 and h != 0.0:
        # clamped: the pressure stores the oil down to zero, and the clamp makes the rest
        stored = -p * dt / h
        x[ledger] += stored
        x[ledger + 2] += stored - kept
    else:
        # (also where a diverging plant has made h 0 or a pressure not a number: its
        # divergence check is to see that, not a division by zero here)
        x[ledger] += kept
    x[pressure] = p_new


def spool_transition(natural_hz, damping, dt_s):
    """(Phi, Gamma) of x'' = w^2 (u - x) - 2 d w x' over dt with u held: the exact
    zero-order-hold step of a valve spool's second-order stage, Phi = exp(A dt) in closed
    form (under-, critically and over-damped), Gamma = (I - Phi) [1, 0]^T since x = u,
    x' = 0 is the steady state. Tested against scipy.linalg.expm (tests/test_hydraulics.py)."""
    w = 2.0 * math.pi * natural_hz
    d = damping
    t = dt_s
    if abs(d - 1.0) < 1e-9:                       # repeated root -w
        e = math.exp(-w * t)
        phi = np.array([[e * (1.0 + w * t), e * t],
                        [-w * w * t * e, e * (1.0 - w * t)]])
    else:
        if d < 1.0:                               # roots -d w +- j wd
            wd = w * math.sqrt(1.0 - d * d)
            c, s = math.cos(wd * t), math.sin(wd * t) / wd
        else:                                     # two real roots
            wd = w * math.sqrt(d * d - 1.0)
            c, s = math.cosh(wd * t), math.sinh(wd * t) / wd
        e = math.exp(-d * w * t)
        phi = np.array([[e * (c + d * w * s), e * s],
                        [-w * w * e * s, e * (c - d * w * s)]])
    gamma = np.array([1.0 - phi[0, 0], -phi[1, 0]])
    return phi, gamma


@compiled
def check_valve_flow(area_m2, dp_pa, cq, rho, p_transition_pa):
    """A check valve: the orifice law for dp > 0, no flow back. Returns (q, dq/ddp)."""
    if dp_pa <= 0.0:
        return 0.0, 0.0
    return orifice_flow(area_m2, dp_pa, cq, rho, p_transition_pa)


@compiled
def suction_valve_flow(area_m2, p_tank, p_port, cracking_pa, cq, rho, p_transition_pa):
    """An anti-cavitation (suction) check valve from tank into a port: shut until the port
    is cracking_pa below the tank, then the orifice law on the pressure beyond it (the
    spring's). Returns (q into the port, dq/dp_port <= 0 as the port's own flow-pressure
    coefficient g >= 0 for volume_step)."""
    dp = p_tank - p_port - cracking_pa
    if dp <= 0.0:
        return 0.0, 0.0
    return orifice_flow(area_m2, dp, cq, rho, p_transition_pa)


@compiled
def with_suction_valve(x, ledger, q_port, g_port, area_m2, p_tank, p_port, cracking_pa, cq, rho,
                       p_transition_pa, dt):
    """A port's net inflow and flow-pressure coefficient (q_port, g_port) with its
    anti-cavitation valve's (suction_valve_flow) added, and the valve's oil booked in the
    kernel's ledger slot x[ledger]: a cylinder's port as the plants wire it."""
    q, g = suction_valve_flow(area_m2, p_tank, p_port, cracking_pa, cq, rho, p_transition_pa)
    x[ledger] += dt * q
    return q_port + q, g_port + g


@compiled
def ramp_area(angle, opening, full, area):
    """A metering edge against |angle| (both directions alike): closed up to `opening`,
    linear to `area` at `full`, constant beyond."""
    a = abs(angle)
    if a <= opening:
        return 0.0
    if a >= full:
        return area
    return area * (a - opening) / (full - opening)


@compiled
def elastic_then_sliding(z, increment, stiffness, limit):
    """An element that is elastic until its force (torque) stiffness*z reaches `limit`,
    then slides, z held there, so that a reversal first unloads it elastically: a tyre's
    tread, a seal's pre-sliding. Returns the deflection z after the given increment."""
    z = z + increment
    z_max = limit / stiffness
    if z > z_max:
        return z_max
    if z < -z_max:
        return -z_max
    return z


@compiled
def smooth_coulomb(force_n, velocity, velocity_scale):
    """Coulomb friction F*tanh(v/v_s): continuous through v = 0 (no stick logic)."""
    return force_n * math.tanh(velocity / velocity_scale)


@compiled
def orifice_flow(area_m2, dp_pa, cq, rho, p_transition_pa):
    """Turbulent orifice q = Cq*A*sqrt(2|dp|/rho)*sign(dp), laminar below p_transition.

    The laminar segment (q linear in dp, continuous with the turbulent law at
    |dp| = p_transition) keeps dq/ddp finite at dp = 0, which the linearly implicit
    volume update needs. Returns (q, dq/ddp).
    """
    k = cq * area_m2 * math.sqrt(2.0 / rho)
    adp = abs(dp_pa)
    if adp >= p_transition_pa:
        root = math.sqrt(adp)
        q = k * root
        if dp_pa < 0.0:
            q = -q
        return q, 0.5 * k / root
    g = k / math.sqrt(p_transition_pa)
    return g * dp_pa, g


@compiled("f8(f8, f8, f8, f8, f8, f8)")
def open_centre_area(torque_nm, area_centre_m2, area_min_m2, area_max_m2, closing_torque_nm,
                     softness_m2):
    """Opening area A[T] of one open-centre valve edge against torsion-bar torque.

    Positive torque closes the edge: A = A_min + (A_0 - A_min)*exp(-T/T_c), so the area
    approaches the leakage area A_min as the torsion bar twists (the valve's control edges
    closing with a chamfer). Negative torque opens it, bounded by A_max through a smooth
    (softplus) corner so that the boost gain dp/dT has no kink. In the bridge,
    A2 = A[T] and A1 = A[-T] (eq 5).
    """
    a = area_min_m2 + (area_centre_m2 - area_min_m2) * math.exp(-torque_nm / closing_torque_nm)
    z = (area_max_m2 - a) / softness_m2
    if z > 30.0:
        return a
    return area_max_m2 - softness_m2 * math.log1p(math.exp(z))


@compiled("f8(f8, f8, f8, f8, f8, f8)")
def open_centre_area_gradient(torque_nm, area_centre_m2, area_min_m2, area_max_m2,
                              closing_torque_nm, softness_m2):
    """dA[T]/dT of open_centre_area, analytically."""
    e = (area_centre_m2 - area_min_m2) * math.exp(-torque_nm / closing_torque_nm)
    da = -e / closing_torque_nm
    z = (area_max_m2 - (area_min_m2 + e)) / softness_m2
    if z > 30.0:
        return da
    # da / (1 + e^-z), written so that neither exponential overflows deep in the opening
    # (there e^-z exceeds a double: compiled, inf and a gradient of 0; as plain Python, an
    # OverflowError)
    return da * math.exp(min(z, 0.0)) / (1.0 + math.exp(-abs(z)))
