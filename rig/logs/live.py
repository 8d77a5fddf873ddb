"""Live view: the run served to Foxglove over its WebSocket protocol (foxglove-sdk).

The server lives in the log writer's process, beside the MCAP writer: each record is
turned into JSON once, and the same bytes go into the MCAP file and to the live view, so
the loop pays nothing for it (its hand-off is the same with or without a viewer). The
topics, schemas and payloads are the log's. foxglove-sdk keeps a bounded queue per client
and drops the oldest message when a client falls behind: a slow or vanished viewer costs
messages, never the writer's progress (and the writer never blocks the loop in any case).
"""
from dataclasses import dataclass

DEFAULT_HOST = "127.0.0.1"   # loopback unless asked: the rig's data is not for the whole network
DEFAULT_PORT = 8765          # Foxglove's own default for a WebSocket connection
# per-client queue: about a second of the rig's records at 1 kHz (7-8 messages a cycle);
# beyond it the oldest messages are dropped for that client
BACKLOG_MESSAGES = 8192


@dataclass(frozen=True)
class LiveSpec:
    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT


class LiveViewError(Exception):
    """The live view could not be served (the port is taken, the host is not this
    machine's); the message says why. Raised in the writer process, which reports it to
    McapLog, which raises it as the rig's one-line input error."""


class LiveServer:
    """The Foxglove server and one channel per log channel (same index)."""

    def __init__(self, spec, channels, name="ehps-rig", encoding="json", extra=()):
        """extra: (topic, schema name, schema encoding, schema bytes, message encoding)
        of channels the writer adds (the events as foxglove.Log), after the log's."""
        import foxglove
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(name=name, host=spec.host, port=spec.port,
                                                 context=self._context,
                                                 message_backlog_size=BACKLOG_MESSAGES)
        except RuntimeError as exc:          # FoxgloveError: Failed to bind port: ...
            msg = str(exc).removeprefix("FoxgloveError: ")
            raise LiveViewError(f"cannot serve the live view on {spec.host}:{spec.port}: "
                                f"{msg}") from None
        self.host = spec.host
        self.port = self._server.port
        self.channels = []
        for c in channels:
            # the log's own schemas and encodings (JSON, or CDR for the numeric channels)
            schema_encoding, data, message_encoding = c.encodings(encoding)
            schema = foxglove.Schema(name=c.schema_name(encoding), encoding=schema_encoding,
                                     data=data)
            self.channels.append(foxglove.Channel(c.topic, schema=schema,
                                                  message_encoding=message_encoding,
                                                  context=self._context))
        for topic, name_, schema_encoding, data, message_encoding in extra:
            schema = foxglove.Schema(name=name_, encoding=schema_encoding, data=data)
            self.channels.append(foxglove.Channel(topic, schema=schema,
                                                  message_encoding=message_encoding,
                                                  context=self._context))
        self._bases = [c.base for c in self.channels]

    @property
    def url(self):
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def publisher(self):
        """publish(idx, data, t_ns): hand one encoded message to the subscribed clients;
        a channel nobody subscribed to costs one call."""
        bases = self._bases

        def publish(idx, data, t_ns):
            b = bases[idx]
            if b.has_sinks():
                b.log(data, t_ns, None)
        return publish

    def stop(self):
        self._server.stop()
