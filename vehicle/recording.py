"""Writing and reading trasse recordings (MCAP in the layout of :mod:`vehicle.layout`).

The writer only appends (mcap's ``Writer``), registers a channel the first time a bus or
port appears, and bounds data at risk with ``flush_interval_s``: a chunk is closed and flushed
to the OS at least that often, so a killed process loses at most that much (issue: crash
safety). The reader turns messages back into record types and keeps going past damage,
reporting what it could not read instead of failing (mcap's streaming reader underneath).
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import struct
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import orjson
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from vehicle import layout
from vehicle.errors import RecordingError, UsageError
from vehicle.records import (
    CanFrame,
    Diagnostic,
    GnssFix,
    MatchedPosition,
    NmeaSentence,
    TruthPose,
)
from vehicle.version import software_version

DEFAULT_CHUNK_SIZE = 1 << 20
# What the mcap readers raise on damaged or truncated input (struct.error: a record cut short).
_READ_ERRORS = (McapError, ValueError, OSError, EOFError, AssertionError, struct.error)
DEFAULT_FLUSH_INTERVAL_S = 0.5


def sha256_file(path: str | os.PathLike[str]) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@dataclass
class RecordingMetadata:
    """File-level facts stored as the MCAP metadata record ``trasse.recording``."""

    vehicle_profile: str = ""  # the profile's TOML text, verbatim
    vehicle_profile_name: str = ""
    dbc_files: list[dict[str, str]] = field(default_factory=list)  # [{"name", "sha256"}]
    source: str = "logger"  # logger | simulator | import:<format> | matcher
    host: str = field(default_factory=socket.gethostname)
    software_version: str = field(default_factory=software_version)
    anchor_wall_ns: int = 0
    extra: dict[str, str] = field(default_factory=dict)

    @staticmethod
    def dbc_entry(path: str | os.PathLike[str]) -> dict[str, str]:
        return {"name": Path(path).name, "sha256": sha256_file(path)}

    def to_mcap(self) -> dict[str, str]:
        return {
            "layout_version": layout.LAYOUT_VERSION,
            "vehicle_profile": self.vehicle_profile,
            "vehicle_profile_name": self.vehicle_profile_name,
            "dbc_files": json.dumps(self.dbc_files),
            "source": self.source,
            "host": self.host,
            "software_version": self.software_version,
            "anchor_wall_ns": str(self.anchor_wall_ns),
            **self.extra,
        }

    @classmethod
    def from_mcap(cls, data: dict[str, str]) -> RecordingMetadata:
        known = {"layout_version", "vehicle_profile", "vehicle_profile_name", "dbc_files",
                 "source", "host", "software_version", "anchor_wall_ns"}
        return cls(
            vehicle_profile=data.get("vehicle_profile", ""),
            vehicle_profile_name=data.get("vehicle_profile_name", ""),
            dbc_files=json.loads(data.get("dbc_files", "[]")),
            source=data.get("source", ""),
            host=data.get("host", ""),
            software_version=data.get("software_version", ""),
            anchor_wall_ns=int(data.get("anchor_wall_ns", "0") or 0),
            extra={k: v for k, v in data.items() if k not in known},
        )


def _open_new(path: Path, replace: bool) -> IO[bytes]:
    """Create ``path`` exclusively (``O_EXCL``: no race, no writing through a link).

    With ``replace`` an existing file or symlink is unlinked first, so the new recording takes
    the name and never writes through a hard link or symlink into another file; a device or
    FIFO (``/dev/null``) is opened as it is.
    """
    if replace and (path.is_symlink() or path.is_file()):
        path.unlink()
    elif replace and path.exists():
        return open(path, "wb")  # closed in RecordingWriter.close()
    try:
        return open(path, "xb")  # closed in RecordingWriter.close()
    except FileExistsError:
        raise UsageError(f"{path}: the recording exists; pass --force to replace it") from None


class RecordingWriter:
    """Append records to one MCAP file in the trasse layout.

    Use as a context manager, or call :meth:`close`. ``close`` writes the summary and indexes;
    until then every chunk already flushed is recoverable (``trasse recover``).

    An existing file is never replaced unless ``replace`` is given, so no code path can
    silently clobber a recording; a command that replaces one also goes through
    :mod:`vehicle.safe_output` first (refusing its inputs, ``--force``).
    """

    def __init__(
        self,
        target: str | os.PathLike[str] | IO[bytes],
        metadata: RecordingMetadata | None = None,
        *,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval_s: float | None = DEFAULT_FLUSH_INTERVAL_S,
        compression: str = "zstd",
        replace: bool = False,
    ) -> None:
        if isinstance(target, (str, os.PathLike)):
            self.path: Path | None = Path(target)
            self._stream: IO[bytes] = _open_new(self.path, replace)
            self._owns_stream = True
        else:
            self.path = None
            self._stream = target
            self._owns_stream = False
        # (here, not at the top: mcap.writer imports importlib.metadata, ~20 ms that every
        # reader of recordings, ``trasse match`` among them, would pay without writing)
        from mcap.writer import CompressionType, Writer

        self._writer = Writer(
            self._stream,
            chunk_size=chunk_size,
            compression=CompressionType[compression.upper()] if compression else
            CompressionType.NONE,
        )
        self._writer.start(profile=layout.PROFILE, library=f"trasse {software_version()}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._can_topics: dict[str, str] = {}
        self._flush_interval_ns = None if flush_interval_s is None else int(flush_interval_s * 1e9)
        self._last_flush = time.monotonic_ns()
        self.message_count = 0
        self.closed = False
        if metadata is not None:
            self._writer.add_metadata(layout.METADATA_NAME, metadata.to_mcap())

    # ----------------------------------------------------------------- channels

    def _schema_id(self, name: str) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            if name == layout.CAN_FRAME_SCHEMA_NAME:
                encoding, data = "protobuf", layout.can_frame_schema_data()
            else:
                encoding, data = "jsonschema", layout.json_schema_data(name)
            sid = self._writer.register_schema(name, encoding, data)
            self._schemas[name] = sid
        return sid

    def channel_id(self, topic: str, metadata: dict[str, str] | None = None) -> int:
        """Channel of ``topic``, registered on first use with its layout schema."""
        cid = self._channels.get(topic)
        if cid is None:
            kind = layout.topic_kind(topic)
            schema = layout.SCHEMA_OF_KIND.get(kind)
            if schema is None:
                raise RecordingError(f"topic {topic!r} is not part of the trasse layout")
            encoding = "protobuf" if kind == "can" else "json"
            cid = self._writer.register_channel(
                topic, encoding, self._schema_id(schema), metadata or {}
            )
            self._channels[topic] = cid
        return cid

    # ----------------------------------------------------------------- writing

    def write_raw(self, topic: str, data: bytes, log_time: int, publish_time: int | None = None,
                  sequence: int = 0, channel_metadata: dict[str, str] | None = None) -> None:
        cid = self._channels.get(topic)
        if cid is None:
            cid = self.channel_id(topic, channel_metadata)
        self._writer.add_message(
            cid, log_time=log_time, data=data,
            publish_time=log_time if publish_time is None else publish_time, sequence=sequence,
        )
        self.message_count += 1
        if self._flush_interval_ns is not None:
            now = time.monotonic_ns()
            if now - self._last_flush >= self._flush_interval_ns:
                self.flush()

    def write_json(self, topic: str, obj: dict[str, Any], log_time: int,
                   publish_time: int | None = None,
                   channel_metadata: dict[str, str] | None = None) -> None:
        self.write_raw(topic, layout.encode_json(obj), log_time, publish_time,
                       channel_metadata=channel_metadata)

    def write_can(self, frame: CanFrame) -> None:
        # the topic is cached per bus: building it (a regex) cost a third of the write time
        topic = self._can_topics.get(frame.bus)
        if topic is None:
            topic = self._can_topics[frame.bus] = layout.can_raw_topic(frame.bus)
        self.write_raw(topic, layout.encode_can_frame(frame), frame.t_ns, frame.source_ts_ns,
                       channel_metadata={"bus": frame.bus})

    def write_can_signals(self, frame: CanFrame, message: str, signals: dict[str, Any]) -> None:
        self.write_json(layout.can_signals_topic(frame.bus),
                        {"id": frame.arbitration_id, "message": message, "signals": signals},
                        frame.t_ns, frame.source_ts_ns, channel_metadata={"bus": frame.bus})

    def write_nmea(self, sentence: NmeaSentence) -> None:
        self.write_json(layout.nmea_raw_topic(sentence.port), {"text": sentence.text},
                        sentence.t_ns, channel_metadata={"port": sentence.port})

    def write_fix(self, fix: GnssFix) -> None:
        publish = fix.utc_ns if fix.utc_ns is not None and fix.utc_has_date else None
        self.write_json(layout.gnss_fix_topic(fix.port), layout.fix_to_json(fix), fix.t_ns,
                        publish, channel_metadata={"port": fix.port})

    def write_diagnostic(self, diag: Diagnostic) -> None:
        self.write_json(layout.DIAGNOSTICS_TOPIC, layout.diagnostic_to_json(diag), diag.t_ns)

    def write_truth_pose(self, pose: TruthPose) -> None:
        self.write_json(layout.TRUTH_POSE_TOPIC, layout.truth_pose_to_json(pose), pose.t_ns)

    def write_truth_route(self, t_ns: int, edges: list[int], ways: list[int], map_name: str
                          ) -> None:
        self.write_json(layout.TRUTH_ROUTE_TOPIC,
                        {"edges": edges, "ways": ways, "map": map_name}, t_ns)

    def write_match(self, match: MatchedPosition) -> None:
        self.write_json(layout.MATCH_POSITION_TOPIC, layout.match_to_json(match), match.t_ns)

    def write(self, record: object) -> None:
        """Write any record type of :mod:`vehicle.records`."""
        if isinstance(record, CanFrame):
            self.write_can(record)
        elif isinstance(record, NmeaSentence):
            self.write_nmea(record)
        elif isinstance(record, GnssFix):
            self.write_fix(record)
        elif isinstance(record, Diagnostic):
            self.write_diagnostic(record)
        elif isinstance(record, TruthPose):
            self.write_truth_pose(record)
        elif isinstance(record, MatchedPosition):
            self.write_match(record)
        else:
            raise TypeError(f"not a trasse record: {type(record).__name__}")

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS (not fsync)."""
        self._writer.flush()
        self._last_flush = time.monotonic_ns()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._writer.finish()
        self._stream.flush()
        if self._owns_stream:
            self._stream.close()

    def abandon(self) -> None:
        """Close the file without finishing it (a failed run whose output is discarded)."""
        if self.closed:
            return
        self.closed = True
        if self._owns_stream:
            self._stream.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------- reading


@dataclass
class ReadReport:
    """What a read got through and what it could not (damaged or truncated files)."""

    path: str
    messages: int = 0
    error: str | None = None
    truncated: bool = False


def _channel_source(channel: Channel) -> str:
    meta = channel.metadata or {}
    return meta.get("bus") or meta.get("port") or channel.topic.split("/")[2]


def _loads(data: bytes) -> Any:
    """JSON through orjson (the fix topic is most of the replay's per-message cost), falling
    back to the standard library for what orjson refuses and our writers never write
    (NaN/Infinity literals, integers beyond 64 bits) from other tools' files."""
    try:
        return orjson.loads(data)
    except orjson.JSONDecodeError:
        return json.loads(data)


def decode_fix_message(data: bytes, t_ns: int) -> GnssFix:
    """:func:`decode_message` for a JSON message on a fix topic, without the message object
    and the dispatch (the replay's column reader: one fix every 0.1 s at 10 Hz)."""
    return layout.fix_from_json(_loads(data), t_ns)


def decode_message(channel: Channel, message: Message) -> object:
    """Turn one MCAP message of the trasse layout into its record type.

    Unknown topics come back as ``(topic, bytes)`` so nothing is silently dropped.
    """
    kind = layout.topic_kind(channel.topic)
    t = message.log_time
    if kind == "can":
        return layout.decode_can_frame(message.data, t, _channel_source(channel))
    if kind == "other" or channel.message_encoding != "json":
        return (channel.topic, message.data)
    if kind == "fix":
        return decode_fix_message(message.data, t)
    obj = _loads(message.data)
    if kind == "nmea":
        return layout.nmea_from_json(obj, t, (channel.metadata or {}).get("port")
                                     or _channel_source(channel))
    if kind == "diagnostic":
        return layout.diagnostic_from_json(obj, t)
    if kind == "truth_pose":
        return layout.truth_pose_from_json(obj, t)
    if kind == "match":
        return layout.match_from_json(obj, t)
    return (channel.topic, obj)


def iter_raw(path: str | os.PathLike[str], report: ReadReport | None = None,
             topics: Iterable[str] | None = None
             ) -> Iterator[tuple[Channel, Message]]:
    """Every readable message of one file in file order, damage tolerated.

    A complete file is read through its index (fast, time order); a file without a summary
    (crashed logger) or with a damaged one is streamed record by record until the damage.
    """
    report = report if report is not None else ReadReport(str(path))
    wanted = set(topics) if topics is not None else None
    with open(path, "rb") as f:
        try:
            reader = make_reader(f)
            summary = reader.get_summary()
        except _READ_ERRORS:
            summary = None
        if summary is not None and summary.chunk_indexes:
            try:
                for _schema, channel, message in reader.iter_messages(
                        topics=list(wanted) if wanted is not None else None):
                    report.messages += 1
                    yield channel, message
                return
            except _READ_ERRORS as exc:
                report.error = f"{path}: {exc}"
                return
        f.seek(0)
        yield from _stream_messages(f, report, wanted)


def _stream_messages(f: IO[bytes], report: ReadReport, wanted: set[str] | None
                     ) -> Iterator[tuple[Channel, Message]]:
    channels: dict[int, Channel] = {}
    try:
        for record in StreamReader(f, skip_magic=False, emit_chunks=False).records:
            if isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    continue
                if wanted is None or channel.topic in wanted:
                    report.messages += 1
                    yield channel, record
    except _READ_ERRORS as exc:
        report.truncated = True
        report.error = f"{report.path}: stopped after {report.messages} messages: {exc}"


def read_records(path: str | os.PathLike[str], report: ReadReport | None = None,
                 topics: Iterable[str] | None = None) -> Iterator[object]:
    for channel, message in iter_raw(path, report, topics):
        yield decode_message(channel, message)


def read_metadata(path: str | os.PathLike[str]) -> RecordingMetadata | None:
    with open(path, "rb") as f:
        try:
            for record in make_reader(f).iter_metadata():
                if isinstance(record, Metadata) and record.name == layout.METADATA_NAME:
                    return RecordingMetadata.from_mcap(record.metadata)
        except _READ_ERRORS:
            pass
        f.seek(0)
        try:
            for record in StreamReader(f, emit_chunks=False).records:
                if isinstance(record, Metadata) and record.name == layout.METADATA_NAME:
                    return RecordingMetadata.from_mcap(record.metadata)
        except _READ_ERRORS:
            pass
    return None


__all__ = [
    "Channel", "Message", "ReadReport", "RecordingMetadata", "RecordingWriter", "Schema",
    "decode_message", "iter_raw", "read_metadata", "read_records",
]
