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

    def encode_decoded_period(self, payloads, encoders):
        """The sweep mode's send of a period's frames (its plant node's, four or five, in one
        call: a call each costs more than its bookkeeping): each encoded with its id's next
        alive counter by its encode_decoded, and counted sent, as FrameSender.send does; no
        bus, no fault injection. payloads: [(frame, values)]; encoders: {frame id: what
        stands for that frame's encode_decoded} (a memo). Returns ([(frame id, alive
        counter, data, the values its receiver decodes)], [(frame, out-of-range keys)] of
        the frames that have some)."""
        counters, sent, out, bad = self.counters, self.sent, [], []
        for frame, values in payloads:
            fid = frame.frame_id
            counter = counters[fid]
            counters[fid] = (counter + 1) & 0xF
            sent[fid] += 1
            data, decoded, out_of_range = (encoders.get(fid) or frame.encode_decoded)(
                values, counter)
            out.append((fid, counter, data, decoded))
            if out_of_range:
                bad.append((frame, out_of_range))
        return out, bad
