"""Test article `steering_unit_end_stop`, the controller (paper:
asymmetric-steering-unit-end-stop): the steering robot's torque profile (constant torques,
ramps of -1 Nm/s, and 1 Nm/s counter-clockwise to 6 Nm and back).

The profile's time starts when the rig runs, so that each run starts from the same state.
Without a scenario (a bench run with no profile given) the robot holds zero torque.

The article's controller entry point (rig.config.article.ControllerModule); its other files are
listed in plant_models/steering_unit_end_stop/.
"""
from rig.config.schema import Strict, span
from rig_controllers.robot import ProfileRobot

DIRECTION = {"left": -1.0, "right": 1.0}      # counter-clockwise (left) is negative


class RobotSection(Strict):
    # the robot's torque range: a steering robot's motor gives some 20-50 Nm; 20 Nm is four
    # times the paper's largest torque
    max_torque_nm: float = span(0, 100.0, 20.0)


# the steering robot drives the scenario's profile: on the bench it runs unattended
DRIVES_PROFILE = True

BENCH_SECTIONS = {"robot": RobotSection}


def torque_at(profile, t_s, end_stop="left"):
    """The profile's torque at t_s after arming (pure)."""
    t = t_s - profile.start_s
    if t <= 0.0:
        return 0.0
    if profile.kind == "hold":
        return DIRECTION[end_stop] * profile.torque_nm * min(1.0, t / profile.rise_s)
    if profile.kind == "ramp":
        tau = profile.rate_nm_s * t
        return tau if abs(tau) < abs(profile.final_nm) else profile.final_nm
    # up_down: up at the rate to the peak, down at the same rate to zero
    t_peak = profile.peak_nm / profile.rate_nm_s
    if t <= t_peak:
        return profile.rate_nm_s * t
    if t <= 2.0 * t_peak:
        return profile.peak_nm - profile.rate_nm_s * (t - t_peak)
    return 0.0


class SteeringRobot(ProfileRobot):
    INTERNALS = ("torque_reference_nm", "profile_time_s")

    def __init__(self, profile, end_stop, dt_s, max_torque_nm):
        super().__init__(dt_s, max_torque_nm, len(self.INTERNALS))
        self.profile = profile
        self.end_stop = end_stop

    def step(self, m):
        t = self.tick()
        tau = 0.0 if self.profile is None else torque_at(self.profile, t, self.end_stop)
        tau = self.limit(tau)
        self.internals[0] = tau
        self.internals[1] = t
        return (tau,)


def check(setup):
    prof = setup.scenario.profile if setup.scenario else None
    if prof is None:
        return
    peak = {"hold": prof.torque_nm, "ramp": abs(prof.final_nm), "up_down": abs(prof.peak_nm)}
    if peak[prof.kind] > setup.bench.robot.max_torque_nm:
        setup.refuse(("robot", "max_torque_nm"), f"the scenario asks the robot for "
                     f"{peak[prof.kind]:g} Nm, above robot.max_torque_nm "
                     f"({setup.bench.robot.max_torque_nm:g} Nm)")


def make_controller(setup):
    return SteeringRobot(setup.scenario.profile if setup.scenario else None,
                         setup.plant.cylinder.end_stop, setup.period_s,
                         setup.bench.robot.max_torque_nm)
