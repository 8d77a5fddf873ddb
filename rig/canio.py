"""CAN I/O helpers shared by the rig loop and the plant node."""
import can


class RigFrame(can.Message):
    """A can.Message with a cheap copy.

    python-can's virtual bus deep-copies every frame for every receiver; Message's own
    __deepcopy__ goes through copy.deepcopy for its data and channel and through the full
    constructor, which is the largest single cost of a lockstep replay. The rig's frames
    are classic, data-only frames; copying their slots directly (a new bytearray for the
    data) keeps the copy semantics (no object shared between sender and receiver) at a
    fifth of the cost. Any interface accepts it as the Message it is.
    """

    __slots__ = ()

    def __deepcopy__(self, memo):
        new = RigFrame.__new__(RigFrame)
        new.timestamp = self.timestamp
        new.arbitration_id = self.arbitration_id
        new.is_extended_id = self.is_extended_id
        new.is_remote_frame = self.is_remote_frame
        new.is_error_frame = self.is_error_frame
        new.channel = self.channel
        new.dlc = self.dlc
        new.data = bytearray(self.data)
        new.is_fd = self.is_fd
        new.is_rx = self.is_rx
        new.bitrate_switch = self.bitrate_switch
        new.error_state_indicator = self.error_state_indicator
        return new


def data_frame(frame_id, data, timestamp_s):
    """A classic 11-bit data frame."""
    return RigFrame(arbitration_id=frame_id, data=data, is_extended_id=False,
                    timestamp=timestamp_s)
