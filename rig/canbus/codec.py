"""DBC codec with a precomputed fast path, alive counters, CRC-8 and the bus-load budget.

`config/<article>/<article>.dbc` is the single source of every frame. cantools parses it once; from its
signal definitions (`describe`: what the rig reads of each message, as plain data, kept in
the user's cache by the DBC's hash so that a later process need not import cantools nor
parse again) each frame gets a `FrameCodec` that packs and unpacks the frame with
integer shifts and masks (about 1 us per frame instead of cantools' 2-7 us), converting to
and from SI units: DBC units (bar, deg, mm, %) stay at the edge, names inside carry the SI
unit (`supply_pressure_pa`). Every rig frame ends with a 4-bit alive counter and a CRC-8
(SAE J1850: poly 0x1D, init 0xFF, final xor 0xFF) over the 11-bit frame id (2 bytes, little
endian) and the data bytes before it, as in AUTOSAR E2E profile 1 with the id as data id.
"""
import contextlib
import functools
import hashlib
import json
import math
import os
import struct
from operator import itemgetter
from pathlib import Path
from types import SimpleNamespace

from fastcrc.crc8 import sae_j1850

from rig.errors import RigInputError
from rig.units import BAR, DEG

# DBC unit -> (suffix of the SI name, factor from DBC unit to SI)
UNIT_TO_SI = {
    "Nm": ("nm", 1.0),
    "N": ("n", 1.0),
    "deg": ("rad", DEG),
    "deg/s": ("rad_s", DEG),
    "mm": ("m", 1.0e-3),
    "bar": ("pa", BAR),
    "%": ("frac", 0.01),
    "": ("", 1.0),
}
COUNTER = "alive_counter"
STATUS_FRAME = "RIG_STATUS"
STATUS_FIELDS = ("rig_state", "mode", "fault_count", "overrun_count")   # what the rig reports
DBC_ENCODING = "cp1252"        # what DBC editors write (and cantools reads by default)
CRC = "crc8"
SEND_TYPE = "Cyclic"           # GenMsgSendType of every rig frame
BUS_TYPES = ("CAN", "CAN FD")  # the DBC's BusType


def _crc8_table():
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc8_table()
_BYTES = tuple(bytes((b,)) for b in range(256))      # the CRC's byte, of its value
# the CRC-8/SAE-J1850 of a frame's data with its own CRC byte appended, whatever the data:
# the catalogue's residue 0xC4 after the final xor (a receiver checks the whole frame in
# one call, without slicing the CRC byte off)
CRC_RESIDUE = 0xC4 ^ 0xFF


def _range_bounds(vmin, vmax):
    """A signal's range as decode checks it (SI): its DBC [min|max] widened by 1e-9 of
    each, so that a value the DBC's own decimals give is inside."""
    return vmin - 1e-9 * abs(vmin), vmax + 1e-9 * abs(vmax)


def _first_raw(rmin, rmax, above):
    """The lowest raw in [rmin, rmax] for which above(raw) holds (above: False, then True
    as the raw grows), or rmax + 1 where it holds for none."""
    lo, hi = rmin, rmax + 1
    while lo < hi:
        mid = (lo + hi) // 2
        if above(mid):
            hi = mid
        else:
            lo = mid + 1
    return lo


@functools.lru_cache(maxsize=256)
def _compiled(code, name):
    """A frame's generated source compiled, once a process for each text: a replay's loop
    and plant node build their codecs of one DBC apart, and the same frames compile alike
    (each codec still runs the code object into functions of its own)."""
    return compile(code, f"<codec {name}>", "exec")


def crc8_sae_j1850(data, crc=0xFF):
    """CRC-8/SAE-J1850 of a bytes-like object (check value of b'123456789' is 0x4B), from
    its definition: the reference the generated codecs' (fastcrc's) is tested against."""
    t = _CRC_TABLE
    for b in data:
        crc = t[crc ^ b]
    return crc ^ 0xFF


def frame_bits_worst_case(data_bytes):
    """Classic CAN 11-bit-id frame length in bits with worst-case stuffing, plus the 3-bit
    interframe space: 8n + 47 + floor((34 + 8n - 1)/4) (111..135 bits for 8 bytes)."""
    n = 8 * data_bytes
    return n + 47 + (34 + n - 1) // 4


FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def fd_frame_bits_worst_case(data_bytes):
    """A CAN FD frame (ISO 11898-1:2015, 11-bit id, bit-rate switch) with worst-case
    stuffing, as (bits at the nominal rate, bits at the data rate).

    Nominal phase: SOF, id (11), RRS, IDE, FDF, res, BRS = 17 bits, stuffed worst case
    (+ floor(16/4)), and CRC delimiter, ACK, ACK delimiter, EOF (7), interframe space (3)
    = 13 bits. Data phase: ESI, DLC (4) and the data, stuffed worst case, then the stuff
    count (4) and the CRC (17 bits up to 16 bytes, 21 above) with their fixed stuff bits
    (one every 4 bits, one before the first)."""
    n = 8 * data_bytes
    nominal = 17 + 16 // 4 + 13
    crc = 17 if data_bytes <= 16 else 21
    dynamic = 5 + n
    data = dynamic + (dynamic - 1) // 4 + 4 + crc + (4 + crc + 3) // 4
    return nominal, data


def frame_time_s(data_bytes, bitrate_bps, fd=False, data_bitrate_bps=None):
    """Worst-case time one frame occupies the bus: classic frames up to 8 bytes at the
    nominal bitrate; with fd, frames over 8 bytes as CAN FD with the bit-rate switch (the
    rig sends frames of 8 bytes or less as classic frames either way)."""
    if fd and data_bytes > 8:
        nominal, data = fd_frame_bits_worst_case(data_bytes)
        return nominal / bitrate_bps + data / data_bitrate_bps
    return frame_bits_worst_case(data_bytes) / bitrate_bps


def enum_attribute(db, message, name):
    """The text of a message's ENUM attribute `name` (its own value, else the definition's
    default), or None where the DBC does not define it; cantools keeps an enum's value as
    its index into the definition's choices."""
    definitions = db.dbc.attribute_definitions if db.dbc else {}
    definition = definitions.get(name)
    if definition is None:
        return None
    attrs = message.dbc.attributes if message.dbc else {}
    if name not in attrs:
        return definition.default_value
    value = attrs[name].value
    choices = definition.choices or []
    if isinstance(value, int) and 0 <= value < len(choices):
        return choices[value]
    return str(value)


SIGNAL_FIELDS = ("name", "start", "length", "byte_order", "is_float", "is_multiplexer",
                 "multiplexer_ids", "unit", "minimum", "maximum", "scale", "offset",
                 "is_signed", "raw_initial")


def describe(db, message):
    """What the rig reads of one cantools message, as plain data (JSON's types): the
    FrameCodec's input, and what the codec's cache keeps."""
    attrs = message.dbc.attributes if message.dbc else {}
    return {"name": message.name, "frame_id": message.frame_id, "length": message.length,
            "senders": list(message.senders),
            "every_cycle": attrs["RigEveryCycle"].value if "RigEveryCycle" in attrs else None,
            "cycle_time": message.cycle_time, "send_type": message.send_type,
            "is_fd": bool(message.is_fd), "brs": enum_attribute(db, message, "CANFD_BRS"),
            "is_extended_frame": bool(message.is_extended_frame),
            "signals": [{k: getattr(s, k) for k in SIGNAL_FIELDS} for s in message.signals]}


class FrameCodec:
    """Fast encoder/decoder of one rig frame, built from its description (`describe`)."""

    def __init__(self, description):
        message = SimpleNamespace(**description)
        message.signals = [SimpleNamespace(**s) for s in message.signals]
        brs = message.brs
        self.name = message.name
        self.frame_id = message.frame_id
        self.length = message.length
        self.senders = tuple(message.senders)
        self.every_cycle = bool(message.every_cycle)
        # the standard attributes bus tools read: the period (GenMsgCycleTime, ms), how the
        # frame is sent (GenMsgSendType), its format (VFrameFormat, CANFD_BRS)
        cycle_ms = message.cycle_time
        if not isinstance(cycle_ms, (int, float)) or not math.isfinite(cycle_ms) \
                or cycle_ms <= 0:
            raise ValueError(f"frame {self.name} has no GenMsgCycleTime (its period in ms, "
                             f"which bus tools read; every rig frame is periodic)")
        self.cycle_time_s = cycle_ms / 1000.0
        self.send_type = message.send_type
        if self.send_type != SEND_TYPE:
            said = "no GenMsgSendType" if self.send_type is None else \
                f"GenMsgSendType {self.send_type!r}"
            raise ValueError(f"frame {self.name} has {said}: the rig sends every frame "
                             f"{SEND_TYPE!r}, and bus tools read it there")
        self.is_fd = bool(message.is_fd)
        self.bitrate_switch = self.is_fd and brs == "1"
        if self.length > 8 and not self.is_fd:
            raise ValueError(f"frame {self.name} has {self.length} bytes but is not flagged "
                             f"CAN FD (VFrameFormat StandardCAN_FD): bus tools would read it "
                             f"as a classic frame")
        if self.is_fd and self.length <= 8:
            raise ValueError(f"frame {self.name} is flagged CAN FD with {self.length} bytes: "
                             f"the rig sends a frame of 8 bytes or fewer as a classic frame")
        if self.is_fd and brs != "1":
            said = "has no CANFD_BRS" if brs is None else f"CANFD_BRS is {brs}"
            raise ValueError(f"frame {self.name}: {said}: the rig's CAN FD frames switch to "
                             f"the data bit rate (its bus load assumes it), and say so")
        if message.is_extended_frame:
            raise ValueError(f"frame {self.name}: extended ids are not used on the rig bus")
        by_name = {s.name: s for s in message.signals}
        for required in (COUNTER, CRC):
            if required not in by_name:
                raise ValueError(f"frame {self.name} has no {required} signal")
        ctr, crc = by_name[COUNTER], by_name[CRC]
        if crc.start != 8 * (self.length - 1) or crc.length != 8:
            raise ValueError(f"frame {self.name}: {CRC} must be the last byte")
        if ctr.length != 4 or ctr.start + 4 > 8 * (self.length - 1):
            raise ValueError(f"frame {self.name}: {COUNTER} must be 4 bits before the CRC byte")
        self.counter_shift = ctr.start
        self.id_bytes = self.frame_id.to_bytes(2, "little")
        self.signals = []
        for s in message.signals:
            if s.name in (COUNTER, CRC):
                continue
            where = f"signal {self.name}.{s.name}"
            if s.byte_order != "little_endian":
                raise ValueError(f"{where}: only little-endian (@1) signals")
            if s.is_float:
                raise ValueError(f"{where}: float signals (SIG_VALTYPE_) are not used on the "
                                 f"rig bus; scale an integer signal instead")
            if s.is_multiplexer or s.multiplexer_ids:
                raise ValueError(f"{where}: multiplexed signals are not used on the rig bus")
            unit = s.unit or ""
            if unit not in UNIT_TO_SI:
                raise ValueError(f"{where}: unit {unit!r} is not one of "
                                 f"{sorted(u for u in UNIT_TO_SI if u)}")
            if s.minimum is None or s.maximum is None:
                raise ValueError(f"{where}: needs a [min|max] range")
            numbers = (s.scale, s.offset, s.minimum, s.maximum)
            if not all(math.isfinite(v) for v in numbers):
                raise ValueError(f"{where}: scale, offset and range must be finite numbers")
            if s.scale <= 0:
                raise ValueError(f"{where}: scale must be positive (got {s.scale:g})")
            if not s.minimum < s.maximum:
                raise ValueError(f"{where}: range [{s.minimum:g}|{s.maximum:g}] is empty")
            if not 1 <= s.length <= 64:
                raise ValueError(f"{where}: length {s.length} bits is not 1..64")
            suffix, factor = UNIT_TO_SI[unit]
            key = f"{s.name}_{suffix}" if suffix else s.name
            mask = (1 << s.length) - 1
            raw_min = -(1 << (s.length - 1)) if s.is_signed else 0
            raw_max = (1 << (s.length - 1)) - 1 if s.is_signed else mask
            lo_phys, hi_phys = raw_min * s.scale + s.offset, raw_max * s.scale + s.offset
            step = s.scale
            if s.minimum < lo_phys - 0.5 * step or s.maximum > hi_phys + 0.5 * step:
                raise ValueError(f"{where}: range [{s.minimum:g}|{s.maximum:g}] {unit} cannot "
                                 f"be held by {s.length} bits at scale {s.scale:g} "
                                 f"(they hold [{lo_phys:g}|{hi_phys:g}])")
            self.signals.append((
                key, s.start, s.length, mask, s.is_signed, s.scale * factor, s.offset * factor,
                s.minimum * factor, s.maximum * factor, raw_min, raw_max, s.name, unit, factor))
        keys = [sig[0] for sig in self.signals]
        dup = {k for k in keys if keys.count(k) > 1}
        if dup:
            raise ValueError(f"frame {self.name}: signals {sorted(dup)} map to the same name")
        self.keys = tuple(sig[0] for sig in self.signals)
        # GenSigStartValue (raw, as the DBC keeps it) in SI: what a tool that starts the bus
        # from the DBC sends before the rig does; config checks the commands' against their
        # safe values
        raw_starts = {s.name: s.raw_initial for s in message.signals}
        self.start_values = {}
        for key, _start, _length, _mask, _signed, scale, offset, *_r, name, _unit, _f in \
                self.signals:
            raw = raw_starts.get(name)
            if raw is None:
                continue
            if not isinstance(raw, (int, float)) or not math.isfinite(raw):
                raise ValueError(f"signal {self.name}.{name}: GenSigStartValue {raw!r} is "
                                 f"not a finite number")
            self.start_values[key] = raw * scale + offset

        self._compile()

    def _struct_layout(self):
        """The body as one little-endian struct format where every signal fills whole
        bytes (8, 16, 32 or 64 bits on a byte boundary) and the alive counter sits alone in
        its byte: (format, the counter's field index), else None. Such a frame packs and
        unpacks in one C call instead of a shift and a mask per signal."""
        n_body = self.length - 1
        shift = self.counter_shift
        if shift // 8 != (shift + 3) // 8:
            return None
        chars = {8: "b", 16: "h", 32: "i", 64: "q"}
        at = {}
        for _key, start, length, _mask, signed, *_ in self.signals:
            if start % 8 or length not in chars:
                return None
            at[start // 8] = (chars[length] if signed else chars[length].upper(), length // 8)
        fmt, fields, counter_field, i = "<", 0, None, 0
        while i < n_body:
            if i in at:
                char, size = at[i]
                fmt += char
                fields += 1
                i += size
            elif i == shift // 8:
                fmt += "B"
                counter_field = fields
                fields += 1
                i += 1
            else:
                fmt += "x"
                i += 1
        return fmt, counter_field

    def _accepted_raws(self):
        """Each signal's raws that decode inside its DBC range: (lowest, highest), or None
        where none does. decode's value r * scale (+ offset) is monotonic in the raw r, so
        they are one interval of the raw range, found here with decode's own float
        arithmetic (a raw inside it passes decode's range check to the bit, one outside
        fails it)."""
        out = []
        for _key, _start, _length, _mask, _signed, scale, offset, vmin, vmax, rmin, rmax, \
                *_rest in self.signals:
            lo, hi = _range_bounds(vmin, vmax)

            def value(r, scale=scale, offset=offset):
                return r * scale + offset if offset else r * scale
            first = _first_raw(rmin, rmax, lambda r, lo=lo: value(r) >= lo)
            last = _first_raw(rmin, rmax, lambda r, hi=hi: value(r) > hi) - 1
            out.append((first, last) if first <= last else None)
        return out

    def _compile(self):
        """Generate straight-line encode/decode functions for this frame's layout.

        The CRC in one call of fastcrc's, going on from the frame id's; the signals in one
        struct call where they fill whole bytes (`_struct_layout`), else one shift-and-mask
        per signal; range checks only evaluated in full when a value is out of range. About
        twice as fast as a loop over the signal table; tests compare it with cantools.

        The encoders first take the fast path of a frame whose every raw is one that
        decodes inside its DBC range (`_accepted_raws`, two integer comparisons a signal):
        such a raw needs no saturation and flags nothing. Any other frame is encoded by the
        general path that follows, saturating at the raw range and flagging its values.
        """
        n_body = self.length - 1
        # the CRC runs over the frame id's two bytes, then the data: fastcrc's CRC of the
        # data goes on from the id's (its `initial`), in one call of compiled code
        id_crc = crc8_sae_j1850(self.id_bytes)
        names = [f"v{i}" for i in range(len(self.signals))]
        env = {"crc": sae_j1850, "BYTE": _BYTES}
        # (a frame of its counter and CRC alone, a heartbeat, is one struct byte: "<B")
        layout = self._struct_layout()
        dec = ["def decode(data):",
               f"    if len(data) != {self.length}:",
               "        return None, 0, False, ('length',)",
               "    b = data",
               f"    crc_ok = crc(b, {id_crc}) == {CRC_RESIDUE}"]
        head = []                   # the values unpacked, each one's raw (unsaturated)
        if names:
            head.append(f"    {', '.join(names)}{',' if len(names) == 1 else ''} = values")
        raws = [f"r{i}" for i in range(len(self.signals))]
        if layout is not None:
            fmt, counter_field = layout
            fields = list(raws)
            fields.insert(counter_field, "c")
            env["unpack_from"] = struct.Struct(fmt).unpack_from
            env["pack"] = struct.Struct(fmt).pack
            dec.append(f"    {', '.join(fields)}{',' if len(fields) == 1 else ''} = "
                       f"unpack_from(b)")
            counter_expr = f"(c >> {self.counter_shift % 8}) & 15"
        else:
            dec.append(f"    raw = int.from_bytes(b[:{n_body}], 'little')")
            counter_expr = f"(raw >> {self.counter_shift}) & 15"
        checks, saturate, decoded_expr = [], [], []
        for i, (key, start, length, mask, signed, scale, offset, vmin, vmax, rmin, rmax,
                *_rest) in enumerate(self.signals):
            v, r = names[i], raws[i]
            if layout is None:
                dec.append(f"    {r} = (raw >> {start}) & {mask}")
                if signed:
                    dec.append(f"    if {r} & {1 << (length - 1)}: {r} -= {1 << length}")
            # an offset of 0 is left out: r * scale + 0.0 and (v - 0.0) are r * scale and v
            # to the bit (r * scale is never -0.0: r is an int, scale > 0)
            value = f"{r} * {scale!r}" + (f" + {offset!r}" if offset else "")
            dec.append(f"    {v} = {value}")
            decoded_expr.append(value)
            lo, hi = _range_bounds(vmin, vmax)
            checks.append((v, key, lo, hi))
            head.append(f"    {r} = round(({v} - {offset!r}) / {scale!r})" if offset else
                        f"    {r} = round({v} / {scale!r})")
            saturate.append(f"    {r} = {rmin} if {r} < {rmin} else "
                            f"({rmax} if {r} > {rmax} else {r})")
        cond = " or ".join(f"{v} < {lo!r} or {v} > {hi!r}" for v, _, lo, hi in checks) or "False"
        dec.append("    bad = ()")
        dec.append(f"    if {cond}:")
        dec.append("        bad = tuple(k for v, k, lo, hi in (" +
                   "".join(f"({v}, {key!r}, {lo!r}, {hi!r}), " for v, key, lo, hi in checks) +
                   ") if v < lo or v > hi)")
        dec.append("    return {" + ", ".join(f"{key!r}: {v}" for v, key, _, _ in checks) +
                   f"}}, {counter_expr}, crc_ok, bad")
        # the body's bytes of raws r inside their raw range
        if layout is not None:
            fields = list(raws)
            fields.insert(layout[1], f"(counter & 15) << {self.counter_shift % 8}")
            body = [f"b = pack({', '.join(fields)})"]
        else:
            parts = [f"(counter & 15) << {self.counter_shift}"] + [
                (f"({r} & {mask})" if signed else r) + (f" << {start}" if start else "")
                for r, (_key, start, _length, mask, signed, *_rest) in zip(raws, self.signals)]
            body = [f"b = ({' | '.join(parts)}).to_bytes({n_body}, 'little')"]
        accepted = self._accepted_raws()
        fast = None if not names or None in accepted else \
            " and ".join(f"{a} <= {r} <= {z}" for r, (a, z) in zip(raws, accepted))
        decoded = "{" + ", ".join(f"{key!r}: {d}" for d, (_, key, _, _)
                                  in zip(decoded_expr, checks)) + "}"
        # the CRC's byte from a table of the 256 (a third of the time of bytes((crc,)))
        data = f"b + BYTE[crc(b, {id_crc})]"
        enc = ["def encode_values(values, counter):"] + head
        both = ["def encode_decoded(values, counter):"] + head
        if fast is not None:
            fast_body = [f"    if {fast}:"] + [f"        {line}" for line in body]
            enc += fast_body + [f"        return {data}"]
            # what decode gives back of these bytes: their raws r are whole numbers the
            # frame holds exactly, so its r * scale + offset is the same float to the bit,
            # and each is inside its range (`_accepted_raws`)
            both += fast_body + [f"        return {data}, {decoded}, ()"]
        enc += saturate + [f"    {line}" for line in body] + [f"    return {data}"]
        # the general path: decode's values and range check of the saturated raws
        both += saturate + [f"    {line}" for line in body]
        for i, value in enumerate(decoded_expr):
            both.append(f"    d{i} = {value}")
        cond_d = " or ".join(f"d{i} < {lo!r} or d{i} > {hi!r}"
                             for i, (_, _, lo, hi) in enumerate(checks)) or "False"
        both.append("    bad = ()")
        both.append(f"    if {cond_d}:")
        both.append("        bad = tuple(k for v, k, lo, hi in (" +
                    "".join(f"(d{i}, {key!r}, {lo!r}, {hi!r}), "
                            for i, (_, key, lo, hi) in enumerate(checks)) +
                    ") if v < lo or v > hi)")
        both.append(f"    return {data}, {{" +
                    ", ".join(f"{key!r}: d{i}" for i, (_, key, _, _) in enumerate(checks)) +
                    "}, bad")
        code = "\n".join(dec) + "\n\n" + "\n".join(enc) + "\n\n" + "\n".join(both) + "\n"
        exec(_compiled(code, self.name), env)
        self.decode = env["decode"]
        self.encode_values = env["encode_values"]
        self.encode_decoded = env["encode_decoded"]
        self.source = code

    def picker(self, names):
        """A function seq -> tuple that picks this frame's values, in the order of `keys`,
        out of a sequence ordered as `names` (for encode_values)."""
        names = list(names)
        extra = [k for k in self.keys if k not in names]
        if extra:
            raise ValueError(f"frame {self.name}: signal {extra[0]} is not one this side of "
                             f"the rig writes (it writes {', '.join(names)})")
        idx = [names.index(k) for k in self.keys]
        if len(idx) == 1:
            i = idx[0]
            return lambda seq: (seq[i],)
        if not idx:                                  # a heartbeat: nothing to pick
            return lambda seq: ()
        return itemgetter(*idx)

    def signal_info(self):
        """(SI key, DBC signal name, DBC unit, SI-per-DBC-unit factor, min SI, max SI)."""
        return [(s[0], s[11], s[12], s[13], s[7], s[8]) for s in self.signals]

    def encode(self, values, counter):
        """Pack SI values (dict by key) with the given alive counter; returns the frame data.
        Values beyond the signal's representable range saturate (never wrap).
        `encode_values(seq, counter)` takes the values in the order of `keys` (fast path);
        `decode(data)` returns (values dict in SI, alive counter, crc_ok, out-of-range keys).
        """
        return self.encode_values([values[k] for k in self.keys], counter)


def parse(path, text):
    """cantools' reading of a DBC's text: (its BusType, [describe of each message])."""
    import cantools
    try:
        db = cantools.database.load_string(text, database_format="dbc", strict=True)
    except Exception as exc:  # cantools raises several parser error types
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RigInputError(path, f"cannot parse DBC: {msg}") from None
    attrs = db.dbc.attributes if db.dbc else {}
    bus_type = attrs["BusType"].value if "BusType" in attrs else None
    return bus_type, [describe(db, m) for m in db.messages]


def codec_cache():
    """Where the descriptions of DBCs already read are kept: the user's cache (XDG)."""
    from rig.kernels import user_cache
    return user_cache() / "dbc"


def _parser_version():
    """cantools' version as the name of its installed dist-info folder beside its package
    (cantools-VERSION.dist-info), found without importing cantools or the package metadata
    reader: the cache spares a sweep's replay both (tens of ms of its start-up). Where
    there is no such folder (another kind of install), the metadata's version."""
    import importlib.util
    spec = importlib.util.find_spec("cantools")
    if spec is None:
        return "none"
    for folder in spec.submodule_search_locations or ():
        found = list(Path(folder).parent.glob("cantools-*.dist-info"))
        if len(found) == 1:
            return found[0].name
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("cantools")
    except PackageNotFoundError:
        return "none"


@functools.lru_cache(maxsize=1)
def _reader_and_parser():
    """This module's own source and cantools' version, read once a process (a replay builds
    two codecs, a sweep's worker two a run)."""
    return Path(__file__).read_bytes() + b"\0" + _parser_version().encode()


def cache_key(text):
    """The DBC text's key in the cache: its hash with this module's own source and the
    version of cantools, so that a changed DBC, reader or parser is read again."""
    h = hashlib.sha256(text.encode("utf-8"))
    h.update(b"\0" + _reader_and_parser())
    return h.hexdigest()[:32]


_NONE = type(None)
# every field of a description and the exact types cantools gives it (bool is not an int
# here): a kept description is used only where each field has one of them
MESSAGE_TYPES = {"name": (str,), "frame_id": (int,), "length": (int,), "senders": (list,),
                 "every_cycle": (int, float, str, _NONE), "cycle_time": (int, float, _NONE),
                 "send_type": (str, _NONE), "is_fd": (bool,), "brs": (str, _NONE),
                 "is_extended_frame": (bool,), "signals": (list,)}
SIGNAL_TYPES = {"name": (str,), "start": (int,), "length": (int,), "byte_order": (str,),
                "is_float": (bool,), "is_multiplexer": (bool,),
                "multiplexer_ids": (list, _NONE), "unit": (str, _NONE),
                "minimum": (int, float, _NONE), "maximum": (int, float, _NONE),
                "scale": (int, float), "offset": (int, float), "is_signed": (bool,),
                "raw_initial": (int, float, _NONE)}


def _typed(fields, types):
    return type(fields) is dict and fields.keys() == types.keys() and \
        all(type(fields[k]) in t for k, t in types.items())


def well_formed(bus_type, messages):
    """Whether a description has every field of its exact type (a message's senders names,
    a multiplexer's ids whole numbers): what the codec's checks and its generated code
    assume of cantools' values."""
    return type(bus_type) in (str, _NONE) and type(messages) is list and all(
        _typed(m, MESSAGE_TYPES) and all(type(n) is str for n in m["senders"])
        and all(_typed(sig, SIGNAL_TYPES) and all(type(i) is int for i in
                                                    sig["multiplexer_ids"] or ())
                for sig in m["signals"])
        for m in messages)


def _digest(bus_type, messages):
    text = json.dumps({"bus_type": bus_type, "frames": messages}, sort_keys=True,
                      allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def kept_description(key):
    """(BusType, messages) kept for key, or None: not kept, unreadable, not JSON, not the
    description its digest was taken of (a file damaged since), or not well formed."""
    try:
        kept = json.loads((codec_cache() / f"{key}.json").read_text(encoding="utf-8"))
        bus_type, messages = kept["bus_type"], kept["frames"]
        if kept["key"] != key or kept["digest"] != _digest(bus_type, messages) \
                or not well_formed(bus_type, messages):
            return None
        return bus_type, messages
    except Exception:           # anything a damaged file raises (RecursionError among them)
        return None


KEPT_DESCRIPTIONS = 64     # a lab's articles and their variants; each a few kB


def keep_description(key, bus_type, messages):
    """Keep a DBC's checked description for the next process (a temporary name, then the
    rename: a reader never sees half a file), and only the KEPT_DESCRIPTIONS newest. A
    cache that cannot be written is left as it is: the next process parses again."""
    if not well_formed(bus_type, messages):     # no use keeping what would not be read
        return
    temp = None
    try:
        folder = codec_cache()
        temp = folder / f".{key}.{os.getpid()}.tmp"
        folder.mkdir(parents=True, exist_ok=True)
        temp.write_text(json.dumps({"key": key, "digest": _digest(bus_type, messages),
                                    "bus_type": bus_type, "frames": messages},
                                   allow_nan=False), encoding="utf-8")
        os.replace(temp, folder / f"{key}.json")
        kept = sorted(folder.glob("*.json"), key=lambda p: p.stat().st_mtime, reverse=True)
        for old in kept[KEPT_DESCRIPTIONS:]:
            old.unlink(missing_ok=True)
    except Exception:           # the cache is an aid: a failure to keep one costs a parse
        if temp is not None:
            with contextlib.suppress(OSError):
                temp.unlink(missing_ok=True)


class RigCodec:
    """All rig frames of a DBC file, by id and by name."""

    def __init__(self, dbc_path):
        self.path = Path(dbc_path)
        if not self.path.is_file():
            raise RigInputError(self.path, "DBC file not found (or not a regular file)")
        try:
            self.text = self.path.read_bytes().decode(DBC_ENCODING)
        except UnicodeDecodeError as exc:
            raise RigInputError(self.path, f"not a text DBC file: byte {exc.start} is not "
                                           f"{DBC_ENCODING} text") from None
        except OSError as exc:
            raise RigInputError(self.path, f"cannot read: {exc.strerror}") from None
        try:
            key = cache_key(self.text)
        except Exception:        # no cache to be had (no home, an unreadable source): parse
            key = None
        kept = None if key is None else kept_description(key)
        if kept is not None:
            try:
                self._build(*kept)
                return
            except Exception:        # a cache file not as this code wrote it: parse again
                pass
        bus_type, messages = parse(self.path, self.text)
        self._build(bus_type, messages)
        if key is not None:
            keep_description(key, bus_type, messages)

    def _build(self, bus_type, messages):
        """The frames from the DBC's description, checked (RigInputError naming the file)."""
        self.bus_type = bus_type
        try:
            self.frames = [FrameCodec(m) for m in messages]
        except ValueError as exc:
            raise RigInputError(self.path, str(exc)) from None
        if not self.frames:
            raise RigInputError(self.path, "DBC defines no frames")
        fd = [f.name for f in self.frames if f.is_fd]
        if bus_type not in BUS_TYPES:
            said = "has no BusType" if bus_type is None else f"has BusType {bus_type!r}"
            raise RigInputError(self.path, f"the DBC {said}: it says \"CAN\" or \"CAN FD\" "
                                           f"(BA_ \"BusType\" \"CAN\";), as bus tools read it")
        if fd and bus_type != "CAN FD":
            raise RigInputError(self.path, f"frame {fd[0]} is a CAN FD frame on a bus whose "
                                           f"BusType is {bus_type!r} (say \"CAN FD\")")
        ids = [f.frame_id for f in self.frames]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise RigInputError(self.path, f"frame id 0x{dup[0]:03x} is defined more than once")
        names = [f.name for f in self.frames]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise RigInputError(self.path, f"frame name {dup[0]} is defined more than once")
        self.by_id = {f.frame_id: f for f in self.frames}
        self.by_name = {f.name: f for f in self.frames}

    def frame(self, name):
        try:
            return self.by_name[name]
        except KeyError:
                raise RigInputError(self.path, f"DBC has no frame {name}") from None

    def sent_by(self, node):
        return [f for f in self.frames if node in f.senders]

    def pickers(self, node, names, every_cycle_only=False):
        """[(frame, picker)] for the frames `node` sends, each picking its values out of a
        sequence ordered as `names`; a frame signal that is not among `names` is refused."""
        out = []
        for f in self.sent_by(node):
            if every_cycle_only and not f.every_cycle:
                continue
            try:
                out.append((f, f.picker(names)))
            except ValueError as exc:
                raise RigInputError(self.path, str(exc)) from None
        return out

    def transport_delay_s(self, bitrate_bps, compute_s, fd=False, data_bitrate_bps=None):
        """Sensor sampling to command application on the bench: the PLANT's every-cycle
        frames in one burst, the loop's compute, the RIG's every-cycle frames (worst-case
        stuffing)."""
        def bus_time(node):
            return sum(frame_time_s(f.length, bitrate_bps, fd, data_bitrate_bps)
                       for f in self.sent_by(node) if f.every_cycle)
        return bus_time("PLANT") + compute_s + bus_time("RIG")

    def bus_load(self, loop_rate_hz, bitrate_bps, fd=False, data_bitrate_bps=None):
        """Worst-case bus load fraction of all frames at the loop rate and bitrate(s), and
        the per-frame contributions (name, frames/s, bits at the nominal rate equivalent,
        load)."""
        rows = []
        for f in self.frames:
            rate = loop_rate_hz if f.every_cycle else 1.0 / f.cycle_time_s
            t = frame_time_s(f.length, bitrate_bps, fd, data_bitrate_bps)
            rows.append((f.name, rate, t * bitrate_bps, rate * t))
        return sum(r[3] for r in rows), rows
