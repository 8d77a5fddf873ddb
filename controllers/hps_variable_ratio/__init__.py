"""Test article `hps_variable_ratio`, the controller (paper: hps-variable-ratio-rack-pinion):
what the rig computer runs is the driver. For the paper's steering-wheel rate inputs (1
and 0.5 rad/s from neutral) a position servo on the measured steering-wheel angle and
speed (the steering robot); for the torque ramps (0 to 5 Nm in 1 s and in 0.2 s) the torque
itself, open loop. The profile's time starts when the rig runs.

The article's controller entry point (rig.config.article.ControllerModule); its other files are
listed in plant_models/hps_variable_ratio/.
"""
from rig.config.schema import Strict, span, span0
from rig_controllers.robot import ProfileRobot


class DriverSection(Strict):
    # the robot's position servo: 300 Nm/rad with 5 Nm s/rad on a 0.04 kg m2 wheel is a
    # 14 Hz, 0.6-damped servo, well below the 1 kHz loop; 0.012 rad lag at 4 Nm
    kp_nm_per_rad: float = span(0, 1.0e4, 300.0)
    kd_nms_per_rad: float = span0(1.0e3, 5.0)
    max_torque_nm: float = span(0, 100.0, 20.0)


# the steering robot drives the scenario's profile: on the bench it runs unattended
DRIVES_PROFILE = True

BENCH_SECTIONS = {"driver": DriverSection}


def reference(profile, t_s):
    """(angle, speed) for `rate`, or the torque for `torque_ramp`, at t_s after arming."""
    t = t_s - profile.start_s
    if profile.kind == "rate":
        return (profile.rate_rad_s * t, profile.rate_rad_s) if t > 0.0 else (0.0, 0.0)
    if t <= 0.0:
        return 0.0
    return profile.final_nm * min(1.0, t / profile.ramp_s)


class SteeringDriver(ProfileRobot):
    INTERNALS = ("angle_reference_rad", "torque_command_nm")

    def __init__(self, profile, dt_s, kp, kd, max_torque):
        super().__init__(dt_s, max_torque, len(self.INTERNALS))
        self.profile = profile
        self.kp, self.kd = kp, kd

    def step(self, m):
        t = self.tick()
        angle = 0.0
        if self.profile is None:
            tau = 0.0
        elif self.profile.kind == "rate":
            angle, speed = reference(self.profile, t)
            tau = (self.kp * (angle - m["steering_wheel_angle_rad"])
                   + self.kd * (speed - m["steering_wheel_speed_rad_s"]))
        else:
            tau = reference(self.profile, t)
        tau = self.limit(tau)
        self.internals[0] = angle
        self.internals[1] = tau
        return (tau,)


def check(setup):
    prof = setup.scenario.profile if setup.scenario else None
    if prof is not None and prof.kind == "torque_ramp" and \
            abs(prof.final_nm) > setup.bench.driver.max_torque_nm:
        setup.refuse(("driver", "max_torque_nm"), f"the scenario asks the driver for "
                     f"{abs(prof.final_nm):g} Nm, above driver.max_torque_nm")


def make_controller(setup):
    d = setup.bench.driver
    return SteeringDriver(setup.scenario.profile if setup.scenario else None, setup.period_s,
                          d.kp_nm_per_rad, d.kd_nms_per_rad, d.max_torque_nm)
