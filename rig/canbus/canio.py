"""CAN I/O helpers shared by the rig loop and the plant node."""
import can

from rig.canbus.sender import FrameSource
from rig.errors import RigInputError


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


def data_frame(frame_id, data, timestamp_s, cls=None):
    """An 11-bit data frame: classic up to 8 bytes, CAN FD with the bit-rate switch above
    (the rig's FD frames; config refuses them unless can.fd). Built slot by slot, as
    can.Message's constructor would build it from these arguments (its checks are the
    codec's business here: the frame came from a DBC frame's encoder), at a fraction of the
    cost; tests/test_codec.py compares the two. cls: RigFrame, or SentFrame for a frame its
    sender hands over and never touches again."""
    m = _new_frame(cls or RigFrame)
    m.timestamp = timestamp_s
    m.arbitration_id = frame_id
    m.is_extended_id = False
    m.is_remote_frame = False
    m.is_error_frame = False
    m.channel = None
    m.data = bytearray(data)
    m.dlc = n = len(data)
    fd = n > 8
    m.is_fd = fd
    m.is_rx = True
    m.bitrate_switch = fd
    m.error_state_indicator = False
    return m


class SentFrame(RigFrame):
    """A RigFrame made for one send and dropped by its sender (FrameSender's): nothing
    holds it but the bus it was given to, so a bus that hands frames over within the
    process (the lockstep bus) may give it, uncopied, to its one receiver: what a copy
    guards against, a sender changing a frame after sending it, cannot happen."""

    __slots__ = ()


_new_frame = object.__new__


class FrameSender(FrameSource):
    """Encodes rig frames with each id's alive counter and sends them on a python-can bus;
    counts what went (FrameSource: the counters and counts, and the sweep mode's encoding
    without a bus).

    tamper(frame_id, data, now_s) -> data, or None to drop the frame (fault injection): a
    dropped frame still uses up its counter value, as a frame lost on the wire does.
    """

    def __init__(self, frames, tamper=None):
        super().__init__(frames)
        self.tamper = tamper

    def send(self, bus, frame, values, now_s):
        """values in the order of frame.keys. Returns the data sent, or None if dropped."""
        fid = frame.frame_id
        counter = self.counters[fid]
        self.counters[fid] = (counter + 1) & 0xF
        data = frame.encode_values(values, counter)
        if self.tamper is not None:
            data = self.tamper(fid, data, now_s)
            if data is None:
                self.dropped[fid] += 1
                return None
        bus.send(data_frame(fid, data, now_s, SentFrame))
        self.sent[fid] += 1
        return data


def open_bus(can_cfg, receive_ids=None, source="bench.toml", **extra):
    """Open the python-can bus the config names. receive_ids: frame ids to let through
    (kernel filters, SocketCAN only); None: everything.
    Bad interface names and missing channels become a RigInputError naming `source`."""
    kwargs = dict(interface=can_cfg.interface, channel=can_cfg.channel, **extra)
    if can_cfg.interface not in ("virtual", "lockstep", "udp_multicast"):
        kwargs["bitrate"] = can_cfg.bitrate
    if can_cfg.fd:
        kwargs["fd"] = True
        if can_cfg.interface not in ("virtual", "lockstep", "udp_multicast", "socketcan"):
            kwargs["data_bitrate"] = can_cfg.data_bitrate
    if can_cfg.interface == "virtual":
        kwargs["preserve_timestamps"] = True
    if receive_ids is not None and can_cfg.interface == "socketcan":
        # in the kernel: unknown ids never wake the loop; error frames come through the
        # socket's error mask, not these filters. Elsewhere python-can would filter in Python,
        # which costs as much as the loop's own unknown-id check and would hide error frames.
        kwargs["can_filters"] = [{"can_id": i, "can_mask": 0x7FF, "extended": False}
                                 for i in sorted(receive_ids)]
    try:
        return can.Bus(**kwargs)
    except can.CanInterfaceNotImplementedError as exc:
        raise RigInputError(source, f"can.interface {can_cfg.interface!r}: {exc}") from None
    except (can.CanInitializationError, can.CanOperationError, OSError, ValueError) as exc:
        raise RigInputError(source, f"cannot open CAN {can_cfg.interface} channel "
                                    f"{can_cfg.channel!r}: {exc}") from None
