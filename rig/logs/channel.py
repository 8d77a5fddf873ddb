"""A log channel: its topic, fields (SI units in the names) and JSON types, its schema in
either encoding (JSON, or a flat ROS 2 message in CDR) and the encoder of its records.
"""
import json
import re
import struct
from dataclasses import dataclass

import msgspec

ROS2_TYPES = {"number": ("float64", "d"), "integer": ("int64", "q")}


def plain(obj):
    """What msgspec's encoders write for an object they do not know: a NumPy scalar or array
    as orjson's OPT_SERIALIZE_NUMPY writes it (a float32 in its own shortest digits, 0.1
    and not the double 0.10000000149011612), any other object as float(obj) (a Fraction);
    TypeError or ValueError where it has none."""
    if type(obj).__module__ == "numpy":     # NumPy unimported: the writer's process has none
        import orjson
        return orjson.loads(orjson.dumps(obj, option=orjson.OPT_SERIALIZE_NUMPY))
    return float(obj)


# a message's JSON: a msgspec Struct a record, written in one call. Against a dict built
# per record and orjson it takes 0.55-0.6 of the time (benchmarks/log_writer.py, "message
# JSON"); the bytes are the same but for a positive exponent's sign (Channel.encoder)
_MESSAGE_JSON = msgspec.json.Encoder(enc_hook=plain, decimal_format="number")


def _record_struct(name, fields):
    """A msgspec Struct type whose instances write as the JSON object of `fields`, in their
    order. Its attributes are f0, f1, ... (a field name need not be an identifier)."""
    return msgspec.defstruct(re.sub(r"\W", "_", name) or "record",
                             [f"f{i}" for i in range(len(fields))],
                             rename={f"f{i}": f for i, f in enumerate(fields)})


SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
ENCODINGS = ("json", "cdr")
CDR_LE = b"\x00\x01\x00\x00"      # CDR encapsulation header: plain CDR, little-endian


@dataclass(frozen=True)
class Channel:
    """One MCAP topic. Values are handed over as a tuple in the order of `fields`.

    With `item_fields`, the channel has the single field `items`: a list of tuples, each
    written as an object with those fields (all CAN frames of one cycle in one message).
    """
    topic: str
    fields: tuple          # field names, in the order of the values handed over
    types: tuple = ()      # JSON types per field; "number" where not given
    description: str = ""
    item_fields: tuple = ()
    item_types: tuple = ()

    def __post_init__(self):
        for names in (self.fields, self.item_fields):
            twice = sorted({n for n in names if names.count(n) > 1})
            if twice:
                raise ValueError(f"log channel {self.topic}: field {twice[0]!r} twice")

    def schema(self):
        if self.item_fields:
            props = {"items": {"type": "array", "items": {
                "type": "object",
                "properties": {f: {"type": t} for f, t in zip(self.item_fields, self.item_types)},
                "required": list(self.item_fields)}}}
        else:
            props = {f: {"type": t} for f, t in zip(self.fields, self.field_types)}
        return {
            "title": self.topic.strip("/").replace("/", "."),
            "description": self.description,
            "type": "object",
            "properties": props,
            "required": list(props),
        }

    @property
    def field_types(self):
        """The JSON type of each field: `types`, or "number" for all where not given."""
        return self.types or ("number",) * len(self.fields)

    @property
    def binary(self):
        """Whether the CDR encoding carries this channel: flat numbers and integers only."""
        return not self.item_fields and all(t in ROS2_TYPES for t in self.field_types)

    def schema_name(self, encoding="json"):
        name = self.topic.strip("/").replace("/", ".")
        if encoding == "cdr" and self.binary:
            # a ROS 2 type name (package/msg/Type), as Foxglove and the ROS 2 tools expect
            return "ehps_rig/msg/" + "".join(p.capitalize() for p in
                                             re.split(r"[^A-Za-z0-9]+", name) if p)
        return name

    def ros2msg(self):
        """The ROS 2 message definition of a binary channel: one `TYPE NAME` line a field."""
        return "".join(f"{ROS2_TYPES[t][0]} {f}\n" for f, t in zip(self.fields,
                                                                      self.field_types))

    def encodings(self, encoding="json"):
        """(schema encoding, schema bytes, message encoding) of this channel in a log of
        `encoding`."""
        if encoding == "cdr" and self.binary:
            return "ros2msg", self.ros2msg().encode(), "cdr"
        return SCHEMA_ENCODING, json.dumps(self.schema()).encode(), MESSAGE_ENCODING

    def encoder(self, encoding="json"):
        """A function values -> message bytes for this channel in a log of `encoding`: CDR
        (see the module docstring; an integer field takes the value as the int it is, a
        NumPy scalar or a float; a non-finite float is packed as it is) where the channel is
        binary, else JSON: compact, strict JSON (a non-finite number is written as null;
        NumPy scalars as numbers), the fields in their order. Its floats are the shortest
        that read back to the same double, as Python's repr, but an exponent is neither
        padded nor signed when positive (9e-6, not 9e-06; 1e20, not 1e+20) and numbers from
        1e-5 up to 1e-4 are written in full (0.000036027, not 3.6027e-05): the same values to
        any JSON reader. Values as many as the fields: one more or fewer is a TypeError, not
        a record with a field missing."""
        if encoding == "cdr" and self.binary:
            types = self.field_types
            pack = struct.Struct("<4s" + "".join(ROS2_TYPES[t][1] for t in types)).pack
            ints = [i for i, t in enumerate(types) if t == "integer"]
            if not ints:
                return lambda values: pack(CDR_LE, *values)

            def encode_cdr(values):
                values = list(values)
                for i in ints:
                    values[i] = int(values[i])
                return pack(CDR_LE, *values)
            return encode_cdr
        encode = _MESSAGE_JSON.encode
        if self.item_fields:
            item = _record_struct(self.topic + " item", self.item_fields)
            items = _record_struct(self.topic, ("items",))
            return lambda values: encode(items([item(*it) for it in values[0]]))
        record = _record_struct(self.topic, self.fields)
        return lambda values: encode(record(*values))
