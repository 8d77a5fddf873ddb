"""The steering robot's part that every robot-driven article shares: the profile's time,
counted in periods from when the rig arms (so that every run starts from the same state),
and the robot's torque limit."""


class ProfileRobot:
    mode_code = 0

    def __init__(self, dt_s, max_torque_nm, n_internals):
        self.dt = dt_s
        self.max_torque = max_torque_nm
        self.internals = [0.0] * n_internals
        self._k = 0

    def reset(self):
        self._k = 0

    def tick(self):
        """The profile time of this period (and on to the next)."""
        t = self._k * self.dt
        self._k += 1
        return t

    def limit(self, tau):
        return max(-self.max_torque, min(self.max_torque, tau))
