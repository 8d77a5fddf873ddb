"""The frames one node sends, as it numbers and counts them: each id's alive counter and how
many went and were dropped. FrameSender (rig.canbus.canio) sends them on a python-can bus;
the sweep mode (rig.sim.sweep_mode) hands them over without one, and so a sweep's replay
never imports python-can."""


class FrameSource:
    """Each frame id's alive counter, and how many frames went and were dropped."""

    def __init__(self, frames):
        self.counters = {f.frame_id: 0 for f in frames}
        self.sent = dict.fromkeys(self.counters, 0)
        self.dropped = dict.fromkeys(self.counters, 0)
