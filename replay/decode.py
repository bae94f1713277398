"""Add ``/can/<bus>/signals`` to any recording: every raw CAN frame the profile's DBC knows,
decoded by cantools exactly as the logger decodes while recording (:mod:`vehicle.can_signals`).

The output is a new recording: every message of the input is copied byte for byte (same
topic, times, channel metadata), each decoded frame's signals follow it on
``/can/<bus>/signals``, and signals the input already had are replaced, not doubled. The
metadata keeps the input's and records the profile used (its TOML and DBC with SHA-256), so
``trasse match`` on the output decodes CAN with that profile by default.

Undecodable frames are reported once per message id (a ``/diagnostics`` record) and then only
counted; a damaged input is copied up to the damage and the result says what was lost.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vehicle import layout
from vehicle.can_signals import SignalDecoder
from vehicle.errors import TrasseError
from vehicle.profile import VehicleProfile
from vehicle.progress import progress
from vehicle.recording import (
    ReadReport,
    RecordingMetadata,
    RecordingWriter,
    iter_raw,
    read_metadata,
)
from vehicle.records import Diagnostic
from vehicle.safe_output import atomic_path


@dataclass
class DecodeResult:
    source: Path
    output: Path
    profile: str
    copied: int = 0  # input messages written to the output unchanged
    can_frames: int = 0
    signals: int = 0  # /can/<bus>/signals messages written
    replaced: int = 0  # the input's own /can/*/signals messages, not copied
    by_message: Counter[str] = field(default_factory=Counter)
    undecodable: dict[str, int] = field(default_factory=dict)  # "bus 0x1A0" -> frames
    buses: list[str] = field(default_factory=list)
    damaged: str | None = None

    def summary(self, verbose: bool = False) -> str:
        lines = [f"decoded {self.source} with {self.profile} -> {self.output}: "
                 f"{self.signals} signal messages from {self.can_frames} CAN frames "
                 f"({len(self.by_message)} DBC messages), {self.copied} messages copied"]
        if self.replaced:
            lines.append(f"note: {self.replaced} /can/*/signals messages of the input were "
                         "replaced by this decode")
        if self.can_frames and not self.signals:
            lines.append("note: no frame of the recording is in the profile's DBC "
                         f"(buses {', '.join(self.buses) or 'none'})")
        for where, n in sorted(self.undecodable.items()):
            lines.append(f"undecodable: {where}: {n} frames (first one in /diagnostics)")
        if verbose:
            lines.extend(f"  {name}: {n}" for name, n in sorted(self.by_message.items()))
        if self.damaged:
            lines.append(f"input damaged: {self.damaged}; everything before it was copied")
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        return {"input": str(self.source), "output": str(self.output), "profile": self.profile,
                "copied": self.copied, "can_frames": self.can_frames, "signals": self.signals,
                "replaced": self.replaced, "messages": dict(sorted(self.by_message.items())),
                "undecodable": self.undecodable, "buses": self.buses,
                "damaged": self.damaged}


def _summary_of(path: Path) -> tuple[int | None, list[str]]:
    """(message count, recorded CAN buses) from the file's summary; (None, []) without one."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:  # no or damaged summary: the copy streams the file and decodes all buses
        return None, []
    if summary is None:
        return None, []
    buses = sorted({(ch.metadata or {}).get("bus") or ch.topic.split("/")[2]
                    for ch in summary.channels.values()
                    if layout.topic_kind(ch.topic) == "can"})
    count = summary.statistics.message_count if summary.statistics is not None else None
    return count, buses


def _metadata(source: Path, profile: VehicleProfile) -> RecordingMetadata:
    meta = read_metadata(source) or RecordingMetadata(source="unknown")
    extra = dict(meta.extra)
    if meta.vehicle_profile_name and meta.vehicle_profile_name != profile.name:
        extra["previous_vehicle_profile_name"] = meta.vehicle_profile_name
    extra.update({"decoded_from": source.name, "decoded_with_profile": profile.name})
    dbc = [RecordingMetadata.dbc_entry(profile.can.dbc_path)] if profile.can else []
    return RecordingMetadata(vehicle_profile=profile.text, vehicle_profile_name=profile.name,
                             dbc_files=dbc, source=meta.source, anchor_wall_ns=meta.anchor_wall_ns,
                             extra=extra)


class _ForeignChannels:
    """Channels outside the trasse layout, copied with their own schema: ``RecordingWriter``
    registers only layout topics, and data must not be dropped, so these go to its MCAP writer
    directly (the one place that reaches inside it)."""

    def __init__(self, writer: RecordingWriter) -> None:
        self._mcap = writer._writer
        self._ids: dict[int, int] = {}

    def write(self, schema: Any, channel: Any, message: Any) -> None:
        cid = self._ids.get(channel.id)
        if cid is None:
            sid = 0 if schema is None else self._mcap.register_schema(
                schema.name, schema.encoding, schema.data)
            cid = self._ids[channel.id] = self._mcap.register_channel(
                channel.topic, channel.message_encoding, sid, dict(channel.metadata or {}))
        self._mcap.add_message(cid, log_time=message.log_time, data=message.data,
                               publish_time=message.publish_time, sequence=message.sequence)


def _iter_with_schema(source: Path, report: ReadReport):
    """(schema, channel, message) in time order, damage tolerated (see ``iter_raw``)."""
    schemas: dict[int, Any] = {}
    from mcap.reader import make_reader

    try:
        with open(source, "rb") as f:
            summary = make_reader(f).get_summary()
            if summary is not None:
                schemas = dict(summary.schemas)
    except Exception:
        schemas = {}
    for channel, message in iter_raw(source, report):
        yield schemas.get(channel.schema_id), channel, message


def decode_recording(source: str | Path, output: str | Path, profile: VehicleProfile, *,
                     force: bool = False, quiet: bool = False) -> DecodeResult:
    """Write ``output``: ``source`` with ``/can/<bus>/signals`` decoded through ``profile``."""
    source, output = Path(source), Path(output)
    if not source.is_file():
        raise TrasseError(f"{source}: no such file")
    if profile.can is None:
        raise TrasseError(f"{profile.path or profile.name}: the profile has no [can] section, "
                          "so there is no DBC to decode with")
    total, buses = _summary_of(source)
    result = DecodeResult(source, output, profile.name, buses=buses)
    decoder = SignalDecoder(profile, buses)
    report = ReadReport(str(source))
    with atomic_path(output, inputs=[source], replace=force, what="recording") as tmp, \
            RecordingWriter(tmp, _metadata(source, profile), flush_interval_s=None) as writer, \
            progress(total, f"decode {source.name}", unit="msg", quiet=quiet,
                     unit_scale=True) as bar:
        foreign = _ForeignChannels(writer)
        for schema, channel, message in _iter_with_schema(source, report):
            bar.update()
            kind = layout.topic_kind(channel.topic)
            if kind == "can_signals":
                result.replaced += 1
                continue
            if kind in layout.SCHEMA_OF_KIND:
                writer.write_raw(channel.topic, message.data, message.log_time,
                                 message.publish_time, message.sequence,
                                 channel_metadata=dict(channel.metadata or {}))
            else:
                foreign.write(schema, channel, message)
            result.copied += 1
            if kind != "can" or channel.message_encoding != "protobuf":
                continue
            bus = (channel.metadata or {}).get("bus") or channel.topic.split("/")[2]
            frame = layout.decode_can_frame(message.data, message.log_time, bus)
            result.can_frames += 1
            decoded = decoder.decode(frame)
            if decoded is None:
                continue
            if isinstance(decoded, Diagnostic):
                writer.write_diagnostic(decoded)
                continue
            name, values = decoded
            writer.write_can_signals(frame, name, values)
            result.signals += 1
            result.by_message[name] += 1
        if result.copied == 0:  # nothing readable: no file, an earlier output stays as it was
            why = f": {report.error}" if report.error else ""
            raise TrasseError(f"{source}: no message could be read, nothing to decode{why}")
    result.undecodable = {f"bus {bus} 0x{ident:X}": n
                          for (bus, ident), n in sorted(decoder.failures.items())}
    result.damaged = report.error
    return result
