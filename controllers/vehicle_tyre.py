"""The vehicle-tyre load model: the force the road puts on the rack, for the load cylinder
to apply (paper: closed-centre-ehps-hil-rig, Fig. 3: "a vehicle-tyre model to represent the
force exerted on the rack"; the spring of eq 2 is its parking range, see plant.toml).

The road-wheel angle is the rack's travel over the steering arm, delta = x_rw / r_arm (the
two front wheels alike), and the rack force is the kingpin moment of both wheels over it:

- parking (standstill): each front tyre's bore torque, elastic then sliding: M = k_psi*z,
  the twist z following delta until k_psi*|z| reaches M_max (Taborek's
  (mu/3)*sqrt(F_z^3/p_i)), held there while the wheel turns on (the tread slides), so that
  a reversal first unloads the tyre elastically: a hysteresis loop of height 2*M_max and
  width 2*M_max/k_psi in wheel angle;
- rolling at speed u: the linear single-track vehicle
      m (dv/dt + u r) = F_yf + F_yr,    I_z dr/dt = a F_yf - b F_yr,
      alpha_f = delta - (v + a r)/u,   alpha_r = -(v - b r)/u,
  each axle's force lagging its steady-state value (the relaxation length sigma):
      (sigma/u) dF_y/dt + F_y = F_y,ss(alpha),  F_y,ss by Pacejka's Magic Formula
      D sin(C atan(B alpha - E (B alpha - atan(B alpha)))),
  and the front axle's aligning moment about the kingpins F_yf (t_p + t_c): a pneumatic
  trail falling linearly to zero at the brush model's full-sliding slip angle
  atan(3 mu F_z / C_alpha), plus the caster trail;
- between them a blend by speed: the parking torque's weight (1 - u/u_blend)^2 below
  u_blend, the rolling model's the rest (the single-track model is not evaluated under
  u_min, where its slip angles are not defined).

Signs: a positive rack travel steers positive (left) and both the bore torque and the
aligning moment push it back, as the spring -C_rw x_rw does. The speed is constant over a
run (the scenario's [vehicle] speed_kmh). Integration at the controller's period: the
relaxation as the exact first-order hold, the vehicle's two states by semi-implicit Euler
(forces first): at 80 km/h the fastest time constant, sigma/u, is 30 periods of 1 ms.

`VehicleTyreModel` holds the design (its parameter array and state at reset),
`vehicle_model(setup)` builds it from a setup; `vehicle_tyre_step` is the per-sample law,
compiled into a controller's kernel (the closed-centre rig's: its load cylinder applies
the force). The model knows no article: an article whose rack a load actuator drives
uses it as it is.
"""
import math
from enum import auto

from rig.kernels import Layout, compiled
from rig_plant_models.hydraulics import elastic_then_sliding

G = 9.80665                  # m/s^2, standard gravity


class VehicleState(Layout):
    """The model's state, from its offset in the controller's state array."""
    WHEEL_ANGLE = auto()         # the last road-wheel angle (rad), for the twist's increment
    TWIST = auto()               # the bore torque's elastic twist z (rad)
    LATERAL_VELOCITY = auto()    # v (m/s)
    YAW_RATE = auto()            # r (rad/s)
    FRONT_FORCE = auto()         # F_yf (N), the front axle
    REAR_FORCE = auto()          # F_yr (N)
    LATERAL_ACCELERATION = auto()   # (F_yf + F_yr)/m (m/s^2)
    FRONT_SLIP = auto()          # alpha_f (rad)
    BORE_TORQUE = auto()         # both wheels' bore torque (Nm), restoring positive
    ALIGNING_MOMENT = auto()     # the front axle's aligning moment about the kingpins (Nm)


N_VEHICLE_STATE = len(VehicleState)


class VehicleParam(Layout):
    """The model's parameters, from their offset in the controller's parameter array."""
    ON = auto()                  # 1: this model gives the force reference; 0: the spring
    SPEED = auto()               # u (m/s)
    MASS = auto()
    YAW_INERTIA = auto()
    CG_TO_FRONT = auto()         # a (m)
    CG_TO_REAR = auto()          # b (m)
    FRONT_B = auto()
    FRONT_C = auto()
    FRONT_D = auto()
    FRONT_E = auto()
    REAR_B = auto()
    REAR_C = auto()
    REAR_D = auto()
    REAR_E = auto()
    RELAXATION_LENGTH = auto()   # sigma (m)
    PNEUMATIC_TRAIL = auto()     # t_p at zero slip (m)
    SLIDING_SLIP = auto()        # the slip angle where t_p reaches zero (rad)
    CASTER_TRAIL = auto()        # t_c (m)
    STEERING_ARM = auto()        # r_arm (m): rack travel per road-wheel angle
    BORE_STIFFNESS = auto()      # both wheels' k_psi (Nm/rad)
    BORE_MAX = auto()            # both wheels' M_max (Nm)
    BLEND_SPEED = auto()         # u_blend (m/s)
    MIN_SPEED = auto()           # u_min (m/s)
    DT = auto()


N_VEHICLE_PARAMETERS = len(VehicleParam)


def taborek_bore_torque_nm(mu, wheel_load_n, inflation_pa):
    """Taborek's parking torque of one tyre, (mu/3) sqrt(F_z^3 / p_i)."""
    return mu / 3.0 * math.sqrt(wheel_load_n ** 3 / inflation_pa)


class VehicleTyreModel:
    """The design from the vehicle's data (plant.toml [vehicle], SI) and the run's speed.
    Per axle: the static load from the CG, the Magic Formula's D = mu F_z, its B from the
    cornering stiffness C_alpha = B C D (the cornering coefficient times F_z)."""

    def __init__(self, *, speed_m_s, mass_kg, yaw_inertia_kgm2, wheelbase_m, cg_to_front_m,
                 mu, front_cornering_per_rad, rear_cornering_per_rad, shape_c, curvature_e,
                 relaxation_length_m, pneumatic_trail_m, caster_trail_m, steering_arm_m,
                 bore_stiffness_nm_per_rad, inflation_pa, blend_speed_m_s, min_speed_m_s,
                 dt_s):
        if not 0.0 < cg_to_front_m < wheelbase_m:
            raise ValueError("the CG must lie between the axles")
        self.speed = speed_m_s
        self.mass, self.yaw_inertia = mass_kg, yaw_inertia_kgm2
        self.a, self.b = cg_to_front_m, wheelbase_m - cg_to_front_m
        self.wheelbase = wheelbase_m
        self.front_load_n = mass_kg * G * self.b / wheelbase_m
        self.rear_load_n = mass_kg * G * self.a / wheelbase_m
        self.mu = mu
        self.front_cornering = front_cornering_per_rad * self.front_load_n   # N/rad, axle
        self.rear_cornering = rear_cornering_per_rad * self.rear_load_n
        self.c, self.e = shape_c, curvature_e
        self.front_d, self.rear_d = mu * self.front_load_n, mu * self.rear_load_n
        self.front_b = self.front_cornering / (shape_c * self.front_d)
        self.rear_b = self.rear_cornering / (shape_c * self.rear_d)
        self.sigma = relaxation_length_m
        self.pneumatic_trail = pneumatic_trail_m
        self.sliding_slip = math.atan(3.0 * self.front_d / self.front_cornering)
        self.caster_trail = caster_trail_m
        self.steering_arm = steering_arm_m
        # both wheels: twice one tyre's stiffness and sliding torque
        self.bore_stiffness = 2.0 * bore_stiffness_nm_per_rad
        self.bore_max = 2.0 * taborek_bore_torque_nm(mu, 0.5 * self.front_load_n, inflation_pa)
        self.blend_speed, self.min_speed = blend_speed_m_s, min_speed_m_s
        self.dt_s = dt_s

    def parameters(self):
        """The constants in the order of VehicleParam (ON set: this model gives the force)."""
        return [1.0, self.speed, self.mass, self.yaw_inertia, self.a, self.b,
                self.front_b, self.c, self.front_d, self.e,
                self.rear_b, self.c, self.rear_d, self.e,
                self.sigma, self.pneumatic_trail, self.sliding_slip, self.caster_trail,
                self.steering_arm, self.bore_stiffness, self.bore_max,
                self.blend_speed, self.min_speed, self.dt_s]

    @staticmethod
    def initial_state():
        """At rest, wheels straight, the tyres untwisted."""
        return [0.0] * N_VEHICLE_STATE

    def response(self, rack_positions):
        """The model alone, from rest, through a sequence of rack positions (one a
        period): (rack force, the state after each period) as arrays, for studies and
        tests of the model outside a replay."""
        import numpy as np
        s, c = np.zeros(N_VEHICLE_STATE), np.array(self.parameters())
        force, states = [], []
        for x in rack_positions:
            force.append(vehicle_tyre_step(s, 0, c, 0, x))
            states.append(s.copy())
        return np.array(force), np.array(states)


def vehicle_model(setup):
    """The vehicle-tyre load model of a scenario that drives a vehicle (its [vehicle]
    speed_kmh, plant.toml's [vehicle]: rig_plant_models.vehicle); None for a run without
    one. Any article whose plant.toml has [vehicle] and whose scenarios may have it can
    build its load from here."""
    run = setup.scenario.vehicle if setup.scenario is not None else None
    if run is None:
        return None
    v = setup.plant.vehicle
    return VehicleTyreModel(
        speed_m_s=run.speed_kmh / 3.6, mass_kg=v.mass_kg, yaw_inertia_kgm2=v.yaw_inertia_kgm2,
        wheelbase_m=v.wheelbase_m, cg_to_front_m=v.cg_to_front_axle_m,
        mu=v.friction_coefficient, front_cornering_per_rad=v.front_cornering_per_rad,
        rear_cornering_per_rad=v.rear_cornering_per_rad, shape_c=v.shape_factor,
        curvature_e=v.curvature_factor, relaxation_length_m=v.relaxation_length_m,
        pneumatic_trail_m=v.pneumatic_trail_m, caster_trail_m=v.caster_trail_m,
        steering_arm_m=v.steering_arm_m, bore_stiffness_nm_per_rad=v.bore_stiffness_nm_per_rad,
        inflation_pa=v.tyre_inflation_pa, blend_speed_m_s=v.blend_speed_m_s,
        min_speed_m_s=v.min_speed_m_s, dt_s=setup.period_s)


@compiled
def magic_formula(alpha, b, c, d, e):
    """Pacejka's Magic Formula D sin(C atan(B a - E (B a - atan(B a))))."""
    ba = b * alpha
    return d * math.sin(c * math.atan(ba - e * (ba - math.atan(ba))))


@compiled
def relaxed(force, steady, speed, sigma, dt):
    """One period of (sigma/u) dF/dt + F = F_ss with F_ss held: the exact first-order hold."""
    return steady + (force - steady) * math.exp(-speed * dt / sigma)


@compiled
def vehicle_tyre_step(s, o, c, q, rack_position_m):
    """One sample with state s[o:] and parameters c[q:]: the rack force (N) the road puts
    on the rack at this rack position."""
    delta = rack_position_m / c[q + VehicleParam.STEERING_ARM]
    k = c[q + VehicleParam.BORE_STIFFNESS]
    # the tread: elastic, then sliding at the bore torque's limit
    twist = elastic_then_sliding(s[o + VehicleState.TWIST], delta - s[o + VehicleState.WHEEL_ANGLE],
                                 k, c[q + VehicleParam.BORE_MAX])
    s[o + VehicleState.TWIST] = twist
    s[o + VehicleState.WHEEL_ANGLE] = delta
    bore = k * twist
    u = c[q + VehicleParam.SPEED]
    aligning = 0.0
    if u >= c[q + VehicleParam.MIN_SPEED]:
        dt = c[q + VehicleParam.DT]
        a = c[q + VehicleParam.CG_TO_FRONT]
        b = c[q + VehicleParam.CG_TO_REAR]
        v = s[o + VehicleState.LATERAL_VELOCITY]
        r = s[o + VehicleState.YAW_RATE]
        alpha_f = delta - (v + a * r) / u
        alpha_r = -(v - b * r) / u
        sigma = c[q + VehicleParam.RELAXATION_LENGTH]
        f_front = relaxed(s[o + VehicleState.FRONT_FORCE],
                          magic_formula(alpha_f, c[q + VehicleParam.FRONT_B],
                                        c[q + VehicleParam.FRONT_C], c[q + VehicleParam.FRONT_D],
                                        c[q + VehicleParam.FRONT_E]), u, sigma, dt)
        f_rear = relaxed(s[o + VehicleState.REAR_FORCE],
                         magic_formula(alpha_r, c[q + VehicleParam.REAR_B],
                                       c[q + VehicleParam.REAR_C], c[q + VehicleParam.REAR_D],
                                       c[q + VehicleParam.REAR_E]), u, sigma, dt)
        lateral = (f_front + f_rear) / c[q + VehicleParam.MASS]
        s[o + VehicleState.LATERAL_VELOCITY] = v + dt * (lateral - u * r)
        s[o + VehicleState.YAW_RATE] = r + dt * (a * f_front - b * f_rear) \
            / c[q + VehicleParam.YAW_INERTIA]
        s[o + VehicleState.FRONT_FORCE] = f_front
        s[o + VehicleState.REAR_FORCE] = f_rear
        s[o + VehicleState.LATERAL_ACCELERATION] = lateral
        s[o + VehicleState.FRONT_SLIP] = alpha_f
        trail = c[q + VehicleParam.PNEUMATIC_TRAIL] * \
            max(0.0, 1.0 - abs(alpha_f) / c[q + VehicleParam.SLIDING_SLIP])
        aligning = f_front * (trail + c[q + VehicleParam.CASTER_TRAIL])
    s[o + VehicleState.BORE_TORQUE] = bore
    s[o + VehicleState.ALIGNING_MOMENT] = aligning
    ub = c[q + VehicleParam.BLEND_SPEED]
    w = (1.0 - u / ub) ** 2 if u < ub else 0.0
    return -(w * bore + (1.0 - w) * aligning) / c[q + VehicleParam.STEERING_ARM]
