"""Linear analysis of the power-steering loop (paper section V, eq 8, 12-20, 29; Fig. 7-10).

All transfer functions are python-control objects built from the same configuration as the
plant and the controllers (RigSetup), at an operating point given by the torsion-bar torque
with the steering wheel near centre and zero load flow, friction neglected (as the paper).

Steering loop (Fig. 7), with the driver prescribing the steering-wheel angle and the rack
position fed back through the torsion bar, T = K_t (theta - R_t x):

    M s^2 x + b_rw s x + C_rw x = R_t T + A_p P_L,     P_L = H_T(s) T - H_Q(s) A_p s x
    L(s) = K_t R_t (R_t + A_p H_T(s)) / (M s^2 + b_rw s + C_rw + A_p^2 s H_Q(s))

H_T is the pressure response to torque (the boost gain with its dynamics), H_Q the response
to load flow (hydraulic damping). Open-centre system: both from the linearised valve and
volumes, eq 21-24 (eq 8). Closed-centre system: the reference of eq 14 through the pre-filter
and the closed pressure loop G_c of eq 15-16, the load-flow term of the reference through
the rack-velocity filter, plus each chamber's own stiffness G_q (eq 16). The controller's
sample-and-hold is a half-period delay in the pressure loop, and the bench's transport
delay (loop.transport_delay: frames and compute) adds to it (Pade).
"""
import math
from dataclasses import dataclass

import control
import numpy as np
from scipy.optimize import brentq

from rig.outputs import save_figure
from rig.units import BAR
from rig_controllers.closed_centre_ehps import valve as cc_valve
from rig_controllers.closed_centre_ehps.pressure import pressure_loop_gain
from rig_plant_models.oil import viscosity_ratio


@dataclass(frozen=True)
class LoopCase:
    """One configuration: mode, pre-filter, its break frequency, boost curve."""
    name: str
    mode: str = "closed_centre"
    prefilter: str = "open_centre"
    break_hz: float = 50.0
    boost_curve: str = "original"


PAPER_CASES = (
    LoopCase("open-centre system", mode="open_centre"),
    LoopCase("closed-centre, open-centre pre-filter", prefilter="open_centre"),
    LoopCase("closed-centre, 50 Hz pre-filter", prefilter="lowpass", break_hz=50.0),
    LoopCase("closed-centre, 50 Hz pre-filter, flat curve", prefilter="lowpass", break_hz=50.0,
             boost_curve="flat"),
)

s = control.tf("s")


def vehicle_load_impedance(model):
    """Z_t(s) of the vehicle-tyre model (a VehicleTyreModel) about the straight-ahead run,
    F_rack = -Z_t x: at standstill the tread's elastic range, 2 k_psi / r_arm^2; rolling,
    the front axle's force per road-wheel angle of the linear single-track model with
    relaxing tyres (states v, r, F_yf, F_yr; cornering stiffness B C D, the Magic Formula's
    slope at zero slip) on the trails, (t_p + t_c) F_yf / delta / r_arm^2; the two weighted
    as the model blends them."""
    arm = model.steering_arm
    bore = model.bore_stiffness / arm ** 2
    u = model.speed
    w = (1.0 - u / model.blend_speed) ** 2 if u < model.blend_speed else 0.0
    if u < model.min_speed:
        return control.tf([w * bore], [1.0])
    m, iz, a, b, sigma = model.mass, model.yaw_inertia, model.a, model.b, model.sigma
    cf = model.front_b * model.c * model.front_d
    cr = model.rear_b * model.c * model.rear_d
    A = np.array([[0.0, -u, 1 / m, 1 / m],
                  [0.0, 0.0, a / iz, -b / iz],
                  [-cf / sigma, -cf * a / sigma, -u / sigma, 0.0],
                  [-cr / sigma, cr * b / sigma, 0.0, -u / sigma]])
    B = np.array([[0.0], [0.0], [cf * u / sigma], [0.0]])
    C = np.array([[0.0, 0.0, 1.0, 0.0]])
    front = control.ss2tf(control.ss(A, B, C, np.zeros((1, 1))))
    trails = model.pneumatic_trail + model.caster_trail
    return w * bore + (1.0 - w) * trails / arm ** 2 * front


class SteeringLoopModel:
    """Linear models of the rig for one RigSetup."""

    def __init__(self, setup, load="cylinder"):
        if load not in ("cylinder", "spring"):
            raise ValueError("load must be 'cylinder' or 'spring'")
        self.load = load
        self.setup = setup
        p = setup.plant
        b = setup.bench
        self.kt = p.mechanics.torsion_bar_stiffness_nm_per_rad
        self.rt = p.mechanics.gear_ratio_rad_per_m
        self.m = p.mechanics.rack_mass_kg
        # the rack's film damping at the oil's temperature, as the plant has it
        self.b_rw = p.mechanics.rack_damping_ns_per_m * viscosity_ratio(p.oil)
        self.c_rw = p.tyre.stiffness_n_per_m
        # the scenario's vehicle, where it drives one: its rack force is the load term
        from rig_controllers.closed_centre_ehps import vehicle_model
        self.vehicle = vehicle_model(setup)
        self.ap = p.hydraulics.piston_area_m2
        self.v = p.hydraulics.chamber_volume_m3
        self.beta = p.hydraulics.bulk_modulus_pa
        self.rho = p.hydraulics.oil_density_kg_m3
        self.cq = p.hydraulics.flow_coefficient
        self.ps = p.hydraulics.supply_pressure_pa
        self.vs = p.open_centre.pump_volume_m3
        self.wv = 2 * math.pi * p.servo_valve.natural_frequency_hz
        self.dv = p.servo_valve.damping
        self.valve_area = p.servo_valve.area_gradient_m2 * p.servo_valve.rated_stroke
        self.period = setup.period_s
        self.transport_delay = setup.transport_delay_s
        self.offset = b.controller.mean_pressure_offset_bar * BAR
        self.velocity_hz = b.controller.rack_velocity_filter_hz
        pl = b.pressure_loop
        self.kp0 = pressure_loop_gain(pl.crossover_hz, self.v, self.beta)
        self.gamma = pl.gamma
        self.alpha = pl.alpha
        self.bias = pl.valve_bias_percent / 100
        # the blocks that depend on the setup alone (the valve, the hold and delay, the
        # load, the passive chamber's pressure loop), built once: a margin table asks for
        # them at every torque level and case, and python-control's polynomial algebra is
        # most of its time (the setup is not changed after construction)
        self._built = {}

    def _once(self, key, build):
        """The block `key` of this model, built on its first use."""
        try:
            return self._built[key]
        except KeyError:
            self._built[key] = made = build()
            return made

    # -- building blocks ----------------------------------------------------------------
    def delay(self):
        """Half a control period (zero-order hold) plus the bench's transport delay
        (sensor frames, compute, command frames: setup.transport_delay_s), second-order
        Pade (accurate in phase to about 1/(2 delay) rad/s, 700 Hz at 1 kHz classic)."""
        def build():
            num, den = control.pade(0.5 * self.period + self.transport_delay, 2)
            return control.tf(num, den)
        return self._once("delay", build)

    def valve(self):
        """Eq 12: spool position per spool reference."""
        return self._once("valve", lambda: 1 / (s ** 2 / self.wv ** 2
                                                + 2 * self.dv / self.wv * s + 1))

    def chamber_kc(self, p_pa):
        """K_c of one chamber at rest at pressure p with meter-in/out about the bias (eq 32-35):
        the openings balance q_in = q_out, (b+u)^2 (p_s - p) = (b-u)^2 p."""
        r = math.sqrt(p_pa / (self.ps - p_pa))
        u = self.bias * (r - 1) / (r + 1)
        k = self.cq * self.valve_area * math.sqrt(2 / self.rho)
        return k * ((self.bias + u) / (2 * math.sqrt(self.ps - p_pa))
                    + (self.bias - u) / (2 * math.sqrt(p_pa)))

    def pressure_controller_path(self, kc):
        """From pressure error to valve flow: G_ctrl * K_q * valve * hold, with perfect
        K^_q, K^_c (the controller's 1/K^_q cancels the valve's K_q)."""
        tau_c = (self.v / self.beta) / kc
        ctrl = self.kp0 * (tau_c * s + 1) / (tau_c * s + self.gamma) * \
            (s / self.wv + 1) / (self.alpha / self.wv * s + 1)
        return ctrl * self.valve() * self.delay()

    def pressure_open_loop(self, kc):
        """Eq 15: G_o = G_ctrl K_q valve / (K_c + C_s s)."""
        return self.pressure_controller_path(kc) / (kc + self.v / self.beta * s)

    def pressure_closed_loop(self, kc):
        """Eq 16: G_c = G_o/(1 + G_o) (reference to chamber pressure) and
        G_q = 1/((K_c + C_s s)(1 + G_o)) (chamber pressure per load flow out of it)."""
        def build():
            chamber = 1 / (kc + self.v / self.beta * s)
            path = self.pressure_controller_path(kc)
            return control.feedback(path * chamber, 1), control.feedback(chamber, path)
        return self._once(("pressure_closed_loop", kc), build)

    def open_centre_pressure(self, valve, torque):
        """Eq 21-24 as state space: (H_T, H_Q), P_L = H_T T - H_Q Q_load."""
        lin = valve.linearisation(torque)
        kc1, kc2, kq1, kq2 = lin["kc1"], lin["kc2"], lin["kq1"], lin["kq2"]
        v0 = 0.5 * self.v
        a = [[-kc1 * self.beta / self.vs, -kc2 * self.beta / self.vs],
             [-kc2 * self.beta / v0, -kc1 * self.beta / v0]]
        b = [[-kq2 * self.beta / self.vs, 0.0], [kq1 * self.beta / v0, -self.beta / v0]]
        sys = control.ss(a, b, [[0.0, 1.0]], [[0.0, 0.0]])
        return control.ss2tf(sys[0, 0]), -control.ss2tf(sys[0, 1])

    def prefilter(self, case, valve, torque):
        if case.prefilter == "none":
            return control.tf([1.0], [1.0])
        if case.prefilter == "lowpass":
            return 1 / (s / (2 * math.pi * case.break_hz) + 1)
        tau = valve.pressure_time_constant(torque, 0.5 * self.v, self.vs, self.beta)
        return 1 / (tau * s + 1)

    def pressure_responses(self, case, torque):
        """(H_T, H_Q) of the case at the torque level, as transfer functions."""
        valve = self.valve_of(case)
        if case.mode == "open_centre":
            return self.open_centre_pressure(valve, torque)
        lin = valve.linearisation(torque)
        p_l = lin["load_pressure_pa"]
        gf = self.prefilter(case, valve, torque)
        gv = 1 / (s / (2 * math.pi * self.velocity_hz) + 1)
        active = self.offset + abs(p_l)
        gc_a, gq_a = self.pressure_closed_loop(self.chamber_kc(active))
        _, gq_p = self.pressure_closed_loop(self.chamber_kc(self.offset))
        h_t = gc_a * gf * (lin["kq"] / lin["kc"])
        return h_t, (gc_a * gf * gv / lin["kc"], gq_a, gq_p)

    def tyre_impedance(self):
        """The force reference's law, F_ref = -Z_t(s) x: the spring's C_rw (eq 2), or the
        vehicle-tyre model linearised at the straight-ahead run (vehicle_load_impedance)."""
        if self.vehicle is None:
            return control.tf([self.c_rw], [1.0])
        return vehicle_load_impedance(self.vehicle)

    def load_impedance(self):
        """Force of the load on the rack per rack displacement, F = -Z(s) x.

        spring: Z = Z_t, the force reference's law (the paper's analysis: C_rw). cylinder:
        the rig's load cylinder under its force controller K(s) (PI and lead-lag, valve
        dynamics, half-period hold), tracking F_ref = -Z_t x with the cylinder's hydraulic
        capacitance C_L = V_L/beta per chamber:
            Z = (2 A_L K_qL K(s) Z_t + 2 A_L^2 s) / (C_L s + K_cL + 2 A_L K_qL K(s))
        which is Z_t at low frequency and the hydraulic stiffness 2 A_L^2 beta/V_L above
        the force loop's bandwidth.
        """
        return self._once("load_impedance", self._load_impedance)

    def _load_impedance(self):
        zt = self.tyre_impedance()
        if self.load == "spring":
            return zt
        lc = self.setup.plant.load_cylinder
        lf = self.setup.bench.load_force
        al, cl = lc.piston_area_m2, lc.chamber_volume_m3 / self.beta
        dp = 0.5 * self.ps
        kq = self.cq * lc.valve_area_m2 * math.sqrt(2 / self.rho * dp)
        kc = 2 * self.cq * lc.valve_leak_area_m2 * math.sqrt(2 / self.rho) / (2 * math.sqrt(dp))
        tz = 1 / (2 * math.pi * lf.lead_zero_hz)
        tp = 1 / (2 * math.pi * lf.lead_pole_hz)
        k = lf.gain_per_n * (1 + 1 / (lf.integral_time_s * s)) * (tz * s + 1) / (tp * s + 1) * \
            self.valve() * self.delay()
        return (2 * al * kq * k * zt + 2 * al ** 2 * s) / (cl * s + kc + 2 * al * kq * k)

    def valve_of(self, case):
        return cc_valve(self.setup, case.boost_curve if case.mode == "closed_centre" else "original")

    def steering_loop_terms(self, case, torque, w, responses=None):
        """(N(jw), D(jw)) with L = N/D: N = K_t R_t (R_t + A_p H_T), D the rack's dynamic
        stiffness M s^2 + b_rw s + Z(s) + A_p^2 s H_Q(s). responses: the case's
        pressure_responses at the torque, where the caller has them."""
        jw = 1j * np.asarray(w, dtype=float)
        h_t, h_q = responses or self.pressure_responses(case, torque)
        fr = lambda g: np.ravel(control.frequency_response(g, w).complex)  # noqa: E731
        ht = fr(h_t)
        hq = sum(fr(g) for g in h_q) if isinstance(h_q, tuple) else fr(h_q)
        z = fr(self.load_impedance())
        num = self.kt * self.rt * (self.rt + self.ap * ht)
        den = self.m * jw ** 2 + self.b_rw * jw + z + self.ap ** 2 * jw * hq
        return num, den

    def steering_open_loop_response(self, case, torque, w):
        """L(j w) of the steering loop (Fig. 9/10), evaluated block by block.

        The blocks (pressure loop, pre-filter, valve, load) are each of low order; their
        frequency responses are multiplied as complex numbers instead of multiplying
        polynomials, which stays well conditioned over the 1e-10..1e12 coefficient range.
        """
        num, den = self.steering_loop_terms(case, torque, w)
        return num / den

    def steering_open_loop(self, case, torque):
        """L(s) as one transfer function (higher order; for export and cross-checks)."""
        h_t, h_q = self.pressure_responses(case, torque)
        if isinstance(h_q, tuple):
            h_q = h_q[0] + h_q[1] + h_q[2]
        num = self.kt * self.rt * (self.rt + self.ap * h_t)
        den = self.m * s ** 2 + self.b_rw * s + self.load_impedance() + self.ap ** 2 * s * h_q
        return num / den

    def margins(self, case, torque, w=None):
        """Amplitude margin (dB), phase margin (deg) and their frequencies (Hz)."""
        w = default_frequencies() if w is None else w
        responses = self.pressure_responses(case, torque)
        num, den = self.steering_loop_terms(case, torque, w, responses)
        out = margins_from_response(w, num / den)
        # Argument principle on F = X(s)/(M (s + a)^2), whose poles are the blocks' (stable,
        # checked) and a double pole at -a, and which tends to 1 at infinity: its zeros in the
        # right half-plane are the clockwise encirclements of 0 by F(jw) over the whole axis.
        blocks = self.open_loop_rhp_poles(case, torque, responses)
        ref = self.m * (1j * np.asarray(w) + 2 * math.pi * 100.0) ** 2
        out["open_loop_rhp_poles"] = rhp_zeros(den / ref) + blocks
        out["closed_loop_rhp_poles"] = rhp_zeros((den + num) / ref) + blocks
        out["stable"] = out["closed_loop_rhp_poles"] == 0
        out["torque_nm"] = torque
        return out

    def open_loop_rhp_poles(self, case, torque, responses=None):
        """Right-half-plane poles of the blocks L is made of (each of low order, so its
        poles are computed reliably); L's denominator M s^2 + ... is covered by Nyquist."""
        h_t, h_q = responses or self.pressure_responses(case, torque)
        blocks = [h_t] + (list(h_q) if isinstance(h_q, tuple) else [h_q]) + [self.load_impedance()]
        return sum(int(np.sum(np.real(control.poles(b)) > 1e-9)) for b in blocks)

    def torque_levels(self, case, max_pressure_pa=None, n=8):
        """Torque levels from 0.5 Nm to where the boost curve reaches the maximum reference."""
        valve = self.valve_of(case)
        p_max = max_pressure_pa or self.setup.bench.controller.max_load_pressure_bar * BAR
        p_top = min(p_max, 0.95 * valve.load_pressure(30.0))
        t_top = brentq(lambda t: valve.load_pressure(t) - p_top, 0.0, 30.0)
        return list(np.round(np.linspace(0.5, t_top, n), 3))


def default_frequencies():
    return np.logspace(-1, math.log10(2 * math.pi * 2000), 4000)


def rhp_zeros(f_jw):
    """Clockwise encirclements of the origin by f over the whole imaginary axis, from its
    values on w >= 0 (f conjugate-symmetric, real at w = 0, 1 at the end of the grid)."""
    winding = (np.unwrap(np.angle(f_jw))[-1] - np.angle(f_jw[0])) / (2 * math.pi)
    return int(round(-2 * winding))


def margins_from_response(w, resp, open_loop_rhp_poles=0):
    """Margins and the closed-loop verdict of an open loop from its frequency response.

    Amplitude margin: -|L| in dB at the phase crossover (phase through -180 deg modulo 360)
    with the largest |L|; +inf if the phase never crosses. Phase margin: 180 + phase at the
    highest gain crossover (|L| = 1), wrapped to (-180, 180]; +inf if |L| stays below 1.
    Verdict (Nyquist): closed-loop right-half-plane poles Z = N + P, N the clockwise
    encirclements of -1 by L(jw) over the whole imaginary axis (twice the winding of
    1 + L over w >= 0, L real at w = 0 and 0 at infinity), P the open loop's own.
    """
    w = np.asarray(w, dtype=float)
    mag = np.abs(resp)
    ph = np.unwrap(np.angle(resp))
    k = np.floor((ph + math.pi) / (2 * math.pi))     # which -180 + 360 k band
    am_db, wpc = float("inf"), float("nan")
    worst = 0.0
    for i in np.flatnonzero(np.diff(k) != 0):
        target = (max(k[i], k[i + 1])) * 2 * math.pi - math.pi
        f = (target - ph[i]) / (ph[i + 1] - ph[i])
        m = math.exp(math.log(mag[i]) + f * (math.log(mag[i + 1]) - math.log(mag[i])))
        if m > worst:
            worst = m
            wpc = w[i] * (w[i + 1] / w[i]) ** f
    if worst > 0:
        am_db = -20 * math.log10(worst)
    pm, wgc = float("inf"), float("nan")
    cross = np.flatnonzero(np.diff(np.sign(np.log(mag))) != 0)
    if len(cross):
        i = cross[-1]
        f = -math.log(mag[i]) / (math.log(mag[i + 1]) - math.log(mag[i]))
        p = math.degrees(ph[i] + f * (ph[i + 1] - ph[i]))
        pm = (p + 180.0) % 360.0
        pm = pm if pm <= 180.0 else pm - 360.0
        wgc = w[i] * (w[i + 1] / w[i]) ** f
    z = rhp_zeros(1.0 + resp) + open_loop_rhp_poles
    return {"amplitude_margin_db": am_db, "phase_margin_deg": pm,
            "phase_crossover_hz": wpc / (2 * math.pi), "gain_crossover_hz": wgc / (2 * math.pi),
            "closed_loop_rhp_poles": z, "stable": z == 0}


def torque_at_pressure(model, case, pressure_pa):
    valve = model.valve_of(case)
    return brentq(lambda t: valve.load_pressure(t) - pressure_pa, 0.0, 30.0)


def margin_table(model, cases=PAPER_CASES, torques=None):
    rows = []
    for case in cases:
        levels = torques or model.torque_levels(case)
        for t in levels:
            r = model.margins(case, t)
            r["case"] = case.name
            valve = model.valve_of(case)
            r["load_pressure_bar"] = valve.load_pressure(t) / BAR
            rows.append(r)
    return rows


def design_prefilter(model, boost_curve="original", min_margin_db=6.0, lo_hz=1.0, hi_hz=500.0):
    """Fastest first-order low-pass pre-filter whose steering-loop amplitude margin stays
    above min_margin_db at every torque level of the boost curve. Bisection on the break
    frequency (margin falls monotonically with it here); returns (break_hz, worst margin dB,
    torque of the worst margin) or (None, ...) if even lo_hz does not reach the margin."""
    def worst(f):
        case = LoopCase("design", prefilter="lowpass", break_hz=f, boost_curve=boost_curve)
        ms = [model.margins(case, t) for t in model.torque_levels(case, n=12)]
        # an unstable loop counts as no margin at all, whatever its phase crossings say
        w = min(ms, key=lambda m: m["amplitude_margin_db"] if m["stable"] else -math.inf)
        return (w["amplitude_margin_db"] if w["stable"] else -math.inf), w["torque_nm"]
    m_lo, t_lo = worst(lo_hz)
    if m_lo < min_margin_db:
        return None, m_lo, t_lo
    m_hi, t_hi = worst(hi_hz)
    if m_hi >= min_margin_db:
        return hi_hz, m_hi, t_hi
    for _ in range(30):
        mid = math.sqrt(lo_hz * hi_hz)
        if worst(mid)[0] >= min_margin_db:
            lo_hz = mid
        else:
            hi_hz = mid
        if hi_hz / lo_hz < 1.01:
            break
    m, t = worst(lo_hz)
    return lo_hz, m, t


def margin_text(m):
    """The amplitude margin as a person reads it."""
    if m.get("open_loop_rhp_poles"):
        return "open loop unstable"
    am = m["amplitude_margin_db"]
    return "no crossing" if math.isinf(am) else f"{am:+.1f} dB"


def bode_plot(model, cases, torque_by_case, out_png, title):
    """Steering open loop of each case at its torque level, with its margin and verdict."""
    w = np.logspace(0, np.log10(2 * math.pi * 400), 600)
    curves = []
    for case in cases:
        t = torque_by_case[case.name]
        m = model.margins(case, t)
        verdict = "stable" if m["stable"] else "unstable"
        am = margin_text(m) if m["open_loop_rhp_poles"] else f"AM {margin_text(m)}"
        curves.append((f"{case.name} (T = {t:.2f} Nm, {am}, {verdict})", w,
                       model.steering_open_loop_response(case, t, w)))
    bode_responses(curves, out_png, title, "|L| [dB]")


def margin_plot(rows, out_png, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name in dict.fromkeys(r["case"] for r in rows):
        rr = [r for r in rows if r["case"] == name]
        # a margin is a stability margin only where the open loop is stable: elsewhere the
        # line breaks (NaN) and the level is marked unstable at 0 dB instead
        ax.plot([r["torque_nm"] for r in rr],
                [r["amplitude_margin_db"] if not r.get("open_loop_rhp_poles")
                 and math.isfinite(r["amplitude_margin_db"]) else math.nan for r in rr],
                "o-", label=name)
    unstable = [r for r in rows if not r["stable"]]
    for r in unstable:
        m = r["amplitude_margin_db"]
        ax.plot(r["torque_nm"], min(m, 0.0) if math.isfinite(m)
                and not r.get("open_loop_rhp_poles") else 0.0, "kx", ms=9)
    if unstable:
        ax.plot([], [], "kx", label="closed loop unstable (open loop unstable: at 0 dB, "
                                    "no margin)")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("torsion-bar torque [Nm]")
    ax.set_ylabel("amplitude margin of the steering loop [dB]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title, fontsize=10, wrap=True)
    fig.tight_layout()
    save_figure(fig, out_png, "--plot-dir", dpi=110)
    plt.close(fig)


def bode_responses(curves, out_png, title, ylabel="|G| [dB]"):
    """Bode plot of several frequency responses: curves = [(label, w, complex response)]."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(9, 6.5))
    for label, w, resp in curves:
        f = np.asarray(w) / (2 * math.pi)
        ph = np.degrees(np.unwrap(np.angle(resp)))
        if ph[0] > 90:
            ph -= 360
        ax_m.semilogx(f, 20 * np.log10(np.abs(resp)), label=label)
        ax_p.semilogx(f, ph, label=label)
    ax_m.axhline(0, color="k", lw=0.6)
    ax_p.axhline(-180, color="k", lw=0.6)
    ax_m.set_ylabel(ylabel)
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    ax_m.legend(fontsize=7)
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, out_png, "--plot-dir", dpi=110)
    plt.close(fig)


def paper_figures(model, out_dir, torques=(1.0, 2.0, 3.0, 4.0, 4.8)):
    """Fig. 8 (open-centre pressure response per torque), Fig. 9 (open-centre steering open
    loop per torque) and the closed-centre pressure loop G_c (eq 16) as PNG files."""
    from pathlib import Path
    out = Path(out_dir)
    w = np.logspace(0, math.log10(2 * math.pi * 1000), 800)
    valve = cc_valve(model.setup, "original")
    fr = lambda g: np.ravel(control.frequency_response(g, w).complex)  # noqa: E731
    curves = []
    for t in torques:
        h_t, _ = model.open_centre_pressure(valve, t)
        curves.append((f"T = {t:g} Nm ({valve.load_pressure(t) / BAR:.0f} bar)", w,
                       fr(h_t) / BAR))
    bode_responses(curves, out / "fig8_open_centre_pressure.png",
                   "Open-centre pressure response P_L/T_sw (eq 8) at several torque levels "
                   "(cf. Fig. 8)", "|P_L / T_sw| [dB re 1 bar/Nm]")
    curves = [(f"T = {t:g} Nm", w, model.steering_open_loop_response(PAPER_CASES[0], t, w))
              for t in torques]
    bode_responses(curves, out / "fig9_open_centre_open_loop.png",
                   "Open loop of the open-centre power-steering system at several torque "
                   "levels (cf. Fig. 9)", "|L| [dB]")
    curves = []
    for p_bar in (50, 100, 150):
        gc, _ = model.pressure_closed_loop(model.chamber_kc(p_bar * BAR))
        curves.append((f"chamber at {p_bar} bar", w, fr(gc)))
    bode_responses(curves, out / "closed_centre_pressure_loop.png",
                   "Closed-centre chamber pressure loop G_c = G_o/(1+G_o) (eq 15-16): the same "
                   "at every operating point (adaptive K^q, K^c)", "|P / P_ref| [dB]")
    return ["fig8_open_centre_pressure.png", "fig9_open_centre_open_loop.png",
            "closed_centre_pressure_loop.png"]


# --- the article's measures of a run (MEASURES in the package) -----------------------------
def _run_analysis(setup):
    """The linear analysis of the run's configuration (eq 15-35): stable at every torque
    level, and the smallest amplitude margin (dB)."""
    c = setup.bench.controller
    case = LoopCase("run", mode=c.mode, prefilter=c.prefilter, break_hz=c.prefilter_break_hz,
                    boost_curve=c.boost_curve)
    model = SteeringLoopModel(setup)
    rows = [model.margins(case, t) for t in model.torque_levels(case)]
    margins = [r["amplitude_margin_db"] for r in rows if r.get("amplitude_margin_db") is not None]
    return all(r["stable"] for r in rows), (min(margins) if margins else None)


def linear_verdict(log, result, setup):
    return "stable" if _run_analysis(setup)[0] else "unstable"


def linear_min_margin_db(log, result, setup):
    return _run_analysis(setup)[1]
