"""The live view: a replay sink that serves the stream to the Foxglove app through the official
``foxglove-sdk`` WebSocket server (Foxglove's WebSocket protocol, subprotocol ``foxglove.sdk.v1``
in the SDK versions of today, ``foxglove.websocket.v1`` in older ones).

Every topic becomes a channel with the schema the recording layout stores for it
(:mod:`vehicle.layout`): raw CAN as protobuf ``trasse.CanFrame``, the rest as JSON with its JSON
Schema, fixes as ``foxglove.LocationFix`` so the Map panel draws them. Each message is logged
with its host time as ``log_time``, so the app's timeline is the recording's.

Safety: the server binds 127.0.0.1 unless another host is configured; binding every interface
(``0.0.0.0``, ``::``) happens only when asked for by name, and then says so on stderr, because
the protocol has no authentication. Slow or absent clients never stall the replay: the SDK
keeps a bounded backlog per client and drops the oldest message data when it is full.

``--to`` spec: ``foxglove`` (127.0.0.1:8765, the app's default connection), ``foxglove:PORT``,
``foxglove:HOST:PORT`` (IPv6 hosts in brackets, ``foxglove:[::1]:8765``).
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass
from typing import IO, Any

import foxglove

from vehicle import layout
from vehicle.errors import TrasseError, UsageError
from vehicle.records import (
    CanFrame,
    Diagnostic,
    GnssFix,
    MatchedPosition,
    NmeaSentence,
    TruthPose,
)

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765  # the Foxglove app's default "Foxglove WebSocket" connection
_ALL_INTERFACES = {"0.0.0.0", "::"}


@dataclass(frozen=True, slots=True)
class FoxgloveAddress:
    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT


def parse_address(rest: str) -> FoxgloveAddress:
    """``""``, ``PORT``, ``HOST:PORT`` or ``[V6]:PORT`` → where to listen (see module doc)."""
    rest = rest.strip()
    if not rest:
        return FoxgloveAddress()
    host, port_text = DEFAULT_HOST, rest
    if rest.startswith("["):
        end = rest.find("]")
        if end < 0 or rest[end + 1:end + 2] != ":":
            raise UsageError(f"foxglove:{rest}: an IPv6 host goes in brackets: "
                             "foxglove:[::1]:8765")
        host, port_text = rest[1:end], rest[end + 2:]
    elif ":" in rest:
        host, _, port_text = rest.rpartition(":")
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise UsageError(f"foxglove:{rest}: the port must be a number 0..65535 (0: any free)")
    if not host:
        raise UsageError(f"foxglove:{rest}: give a host before the port, or only the port")
    return FoxgloveAddress(host, int(port_text))


class _Subscriptions:
    """Counts subscribed (client, channel) pairs, for :meth:`FoxgloveLiveSink.wait_for_subscriber`
    (the SDK's ``ServerListener`` callbacks arrive on the server's own thread)."""

    def __init__(self) -> None:
        self.count = 0
        self.changed = threading.Condition()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.changed:
            self.count += 1
            self.changed.notify_all()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self.changed:
            self.count = max(0, self.count - 1)
            self.changed.notify_all()


def _json_of(record: object) -> tuple[str, dict[str, Any]] | None:
    """(schema name, JSON object) of a layout record that travels as JSON."""
    if isinstance(record, GnssFix):
        return "foxglove.LocationFix", layout.fix_to_json(record)
    if isinstance(record, NmeaSentence):
        return "trasse.NmeaSentence", {"text": record.text}
    if isinstance(record, Diagnostic):
        return "trasse.Diagnostic", layout.diagnostic_to_json(record)
    if isinstance(record, TruthPose):
        return "trasse.TruthPose", layout.truth_pose_to_json(record)
    if isinstance(record, MatchedPosition):
        return "trasse.MatchedPosition", layout.match_to_json(record)
    return None


def record_topic(record: object) -> str | None:
    """The layout topic a record is written on (None for anything else)."""
    if isinstance(record, CanFrame):
        return layout.can_raw_topic(record.bus)
    if isinstance(record, GnssFix):
        return layout.gnss_fix_topic(record.port)
    if isinstance(record, NmeaSentence):
        return layout.nmea_raw_topic(record.port)
    return {Diagnostic: layout.DIAGNOSTICS_TOPIC, TruthPose: layout.TRUTH_POSE_TOPIC,
            MatchedPosition: layout.MATCH_POSITION_TOPIC}.get(type(record))


class FoxgloveLiveSink:
    """Serve every record sent to it on a Foxglove WebSocket server (a replay sink:
    ``send(topic, record, t_ns)`` / ``close()``, as :mod:`replay.sinks`; :meth:`write` takes a
    bare record).

    ``port=0`` picks a free port (:attr:`port` tells which). Records that are neither layout
    records nor ``(topic, dict)`` pairs are counted in :attr:`skipped`.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *,
                 name: str = "trasse", announce: IO[str] | str | None = "stderr",
                 message_backlog_size: int | None = None) -> None:
        if announce == "stderr":  # resolved now, not at import: stderr may be redirected
            announce = sys.stderr
        if host in _ALL_INTERFACES and announce is not None:
            print(f"replay: Foxglove server on every interface ({host}): anyone "
                  "who can reach this machine can watch the stream", file=announce, flush=True)
        self._context = foxglove.Context()
        self._subscriptions = _Subscriptions()
        try:
            self._server = foxglove.start_server(
                name=name, host=host, port=port, context=self._context,
                server_listener=self._subscriptions,
                message_backlog_size=message_backlog_size)
        except Exception as exc:  # the SDK raises its own error type for bind failures
            raise TrasseError(f"cannot start the Foxglove server on {host}:{port}: "
                              f"{exc}") from None
        self.host = host
        self._channels: dict[str, foxglove.Channel] = {}
        self._schemas: dict[str, foxglove.Schema] = {}
        self.sent = 0
        self.skipped = 0
        if announce is not None:
            shown = f"[{host}]" if ":" in host else host
            print(f"replay: Foxglove WebSocket on ws://{shown}:{self.port} (open it in the "
                  "Foxglove app: Open connection → Foxglove WebSocket)", file=announce,
                  flush=True)

    @classmethod
    def from_spec(cls, rest: str, **kwargs: Any) -> FoxgloveLiveSink:
        """The sink for ``--to foxglove[:HOST:PORT]`` (``rest``: the part after ``foxglove:``)."""
        address = parse_address(rest)
        return cls(address.host, address.port, **kwargs)

    @property
    def port(self) -> int:
        return self._server.port

    @property
    def subscriptions(self) -> int:
        """How many (client, channel) subscriptions are open now."""
        return self._subscriptions.count

    def wait_for_subscriber(self, timeout_s: float | None = None, at_least: int = 1) -> bool:
        """Block until clients hold ``at_least`` subscriptions (True) or the timeout (False):
        so a replay can wait for the app instead of playing to nobody."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._subscriptions.changed:
            while self._subscriptions.count < at_least:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._subscriptions.changed.wait(left)
        return True

    def _schema(self, name: str) -> foxglove.Schema:
        schema = self._schemas.get(name)
        if schema is None:
            if name == layout.CAN_FRAME_SCHEMA_NAME:
                schema = foxglove.Schema(name=name, encoding="protobuf",
                                         data=layout.can_frame_schema_data())
            else:
                schema = foxglove.Schema(name=name, encoding="jsonschema",
                                         data=layout.json_schema_data(name))
            self._schemas[name] = schema
        return schema

    def _channel(self, topic: str, schema_name: str | None) -> foxglove.Channel:
        channel = self._channels.get(topic)
        if channel is None:
            if schema_name is None:  # a JSON topic outside the layout: schemaless JSON
                channel = foxglove.Channel(topic, message_encoding="json",
                                           context=self._context)
            else:
                encoding = "protobuf" if schema_name == layout.CAN_FRAME_SCHEMA_NAME else "json"
                channel = foxglove.Channel(topic, schema=self._schema(schema_name),
                                           message_encoding=encoding, context=self._context)
            self._channels[topic] = channel
        return channel

    def send(self, topic: str, record: object, t_ns: int | None = None) -> bool:
        if isinstance(record, CanFrame):
            topic = topic if layout.topic_kind(topic) == "can" else layout.can_raw_topic(
                record.bus)
            self._channel(topic, layout.CAN_FRAME_SCHEMA_NAME).log(
                layout.encode_can_frame(record), log_time=record.t_ns)
            self.sent += 1
            return True
        converted = _json_of(record)
        if converted is not None:
            schema_name, obj = converted
            log_time = record.t_ns  # every layout record carries its host time
        elif (isinstance(record, tuple) and len(record) == 2 and isinstance(record[1], dict)
              and t_ns is not None):
            obj, log_time = record[1], t_ns
            schema_name = layout.SCHEMA_OF_KIND.get(layout.topic_kind(topic))
            if schema_name == layout.CAN_FRAME_SCHEMA_NAME:
                schema_name = None
        else:
            self.skipped += 1
            return False
        self._channel(topic, schema_name).log(layout.encode_json(obj), log_time=log_time)
        self.sent += 1
        return True

    def write(self, record: object) -> bool:
        """:meth:`send` for a caller that holds records, not topics (the daemon): the record
        goes on its layout topic. ``(topic, dict)`` pairs need :meth:`send` with their time."""
        topic = record_topic(record)
        if topic is None:
            self.skipped += 1
            return False
        return self.send(topic, record)

    def close(self) -> None:
        for channel in self._channels.values():
            channel.close()
        self._channels.clear()
        self._server.stop()
