"""Salvage a damaged or unfinished MCAP recording: keep every complete chunk, say what was lost.

A logger that is killed (power cut, ``kill -9``) leaves a file with complete chunks, perhaps a
cut-off last chunk, and no summary. This walks the data section record by record (each record
is opcode, 64-bit length, body, so a cut-off record is recognised by its length), copies every
schema, channel, message, metadata and attachment of the complete records into a new,
indexed file, skips chunks whose CRC or compression is damaged, and reports the lost tail:
its bytes and, when the cut-off chunk's header survived, the time span of its messages.

The record walk is written here because mcap's readers stop at the first damage without
saying where it was; record parsing itself is mcap's (``mcap.records``).
"""

from __future__ import annotations

import contextlib
import io
import struct
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from vehicle import layout
from vehicle.errors import RecordingError
from vehicle.input_file import check_input_file
from vehicle.mcap_walk import MCAP_MAGIC as _MAGIC
from vehicle.mcap_walk import RECORD_HEAD, count_messages

#: what mcap's record classes raise on garbage (a length field that lies, text not UTF-8)
_RECORD_ERRORS = (McapError, struct.error, UnicodeDecodeError, ValueError, OverflowError,
                  KeyError, IndexError, TypeError)


@dataclass
class RecoveryReport:
    """What :func:`recover` kept and what it could not."""

    source: Path
    output: Path
    file_bytes: int = 0
    good_bytes: int = 0  # end of the last complete record
    messages: int = 0
    chunks: int = 0
    damaged_chunks: int = 0
    orphaned_messages: int = 0  # messages whose channel record was in a damaged chunk
    first_ns: int | None = None
    last_ns: int | None = None
    complete: bool = False  # the input had its footer: nothing was missing
    lost_start_ns: int | None = None  # time span of the cut-off chunk, when readable
    lost_end_ns: int | None = None
    #: messages seen in the readable part of the cut-off chunk (it held at least these)
    cut_off_messages: int = 0
    cut_off_length: int = 0  # the cut-off chunk's record length as its header declares it
    #: messages of the damaged chunks, counted from the message indexes after them
    damaged_messages: int = 0
    damaged_spans: list[tuple[int, int]] = field(default_factory=list)  # their time spans
    #: the input's own message count (its statistics, when the summary survived)
    expected_messages: int | None = None
    file_written_ns: int | None = None  # the input's modification time
    flush_interval_s: float | None = None  # the logger's, from the recording's metadata
    problems: list[str] = field(default_factory=list)

    @property
    def lost_messages(self) -> int:
        """Messages known not to be saved: exact when the input's statistics survived,
        else a lower bound (what the damaged chunks' indexes and the cut-off chunk show)."""
        known = self.damaged_messages + self.cut_off_messages + self.orphaned_messages
        if self.expected_messages is not None:
            return max(known, self.expected_messages - self.messages)
        return known

    @property
    def lost_exactly(self) -> bool:
        """Whether :attr:`lost_messages` is the exact number (else: at least)."""
        return self.expected_messages is not None or (
            self.complete and not self.cut_off_messages and self.lost_start_ns is None)

    @property
    def nothing_lost(self) -> bool:
        return (self.complete and not self.damaged_chunks and not self.orphaned_messages
                and self.lost_messages == 0)

    @property
    def lost_bytes(self) -> int:
        return self.file_bytes - self.good_bytes

    @property
    def lost_seconds(self) -> float | None:
        """Seconds of recording after the last recovered message (cut-off chunk)."""
        if self.lost_end_ns is None:
            return None
        start = self.last_ns if self.last_ns is not None else self.lost_start_ns
        return max(0.0, (self.lost_end_ns - (start or self.lost_end_ns)) / 1e9)

    def describe(self) -> str:
        """The account for the user: what was saved, and what was not, as exactly as the
        file allows (counts from indexes and statistics; "at least" where they are gone)."""
        span = ""
        if self.first_ns is not None and self.last_ns is not None:
            span = f", {(self.last_ns - self.first_ns) / 1e9:.3f} s of data"
        lines = [f"{self.source} -> {self.output}: recovered {self.messages} messages in "
                 f"{self.chunks} chunks{span}"]
        if self.nothing_lost:
            lines.append("the input was complete (footer present): nothing was lost")
            return "\n".join(lines + self.problems)
        if self.lost_messages:
            how = "" if self.lost_exactly else "at least "
            lines.append(f"NOT saved: {how}{self.lost_messages} messages")
        if self.damaged_chunks:
            spans = ""
            if self.damaged_spans:
                lo = min(a for a, _b in self.damaged_spans)
                hi = max(b for _a, b in self.damaged_spans)
                spans = (f" spanning {sum(b - a for a, b in self.damaged_spans) / 1e9:.3f} s "
                         f"of recording (log times {lo} to {hi})")
            held = (f" holding {self.damaged_messages} messages" if self.damaged_messages
                    else " (message count unknown: their indexes are gone)")
            lines.append(f"skipped {self.damaged_chunks} damaged chunks{held}{spans}")
        if self.orphaned_messages:
            lines.append(f"dropped {self.orphaned_messages} messages whose channel definition "
                         f"was in a damaged chunk")
        if not self.complete:
            if self.lost_end_ns is not None:
                held = (f"at least {self.cut_off_messages} messages" if self.cut_off_messages
                        else "messages (how many is unknown: the readable part holds no "
                             "complete one)")
                lines.append(
                    f"lost: the cut-off last chunk ({self.lost_bytes} bytes in the file of "
                    f"{self.cut_off_length}), which held {held} up to "
                    f"{self.lost_seconds:.3f} s after the last recovered one")
            elif self.lost_bytes:
                lines.append(f"lost: the last {self.lost_bytes} bytes (an unfinished record)")
            bound = (f"this recording's logger flushed every {self.flush_interval_s:.3f} s, "
                     "so at most that much"
                     if self.flush_interval_s is not None else
                     "for `trasse record`, at most its flush interval, 0.5 s by default")
            tail = ("not closed: anything its writer had not yet written when it stopped "
                    f"({bound}) is not in the file and cannot be counted")
            if self.file_written_ns is not None and self.last_ns is not None and \
                    -1e9 <= self.file_written_ns - self.last_ns <= 3600e9:
                # a live recording (host time is the wall clock): the gap is meaningful (the
                # file system's clock is coarse, so the stamp may be a few ms early)
                gap = max(0, self.file_written_ns - self.last_ns) / 1e9
                tail += f"; the file was last written {gap:.3f} s after the last saved message"
            lines.append(tail)
        elif self.expected_messages is not None and self.lost_messages and \
                not (self.damaged_chunks or self.orphaned_messages):
            lines.append(f"the input's statistics count {self.expected_messages} messages")
        lines += self.problems
        return "\n".join(lines)


class _Copier:
    """Re-registers schemas and channels in the new file (ids may change) and copies data."""

    def __init__(self, writer: Writer, report: RecoveryReport) -> None:
        self.writer = writer
        self.report = report
        self.schemas: dict[int, int] = {0: 0}
        self.channels: dict[int, int] = {}

    def schema(self, schema: Schema) -> None:
        if schema.id not in self.schemas:
            self.schemas[schema.id] = self.writer.register_schema(schema.name, schema.encoding,
                                                                  schema.data)

    def channel(self, channel: Channel) -> None:
        if channel.id in self.channels:
            return
        schema_id = self.schemas.get(channel.schema_id)
        if schema_id is None:
            self.report.problems.append(f"channel {channel.topic!r} refers to schema "
                                        f"{channel.schema_id} that was lost; kept without it")
            schema_id = 0
        self.channels[channel.id] = self.writer.register_channel(
            channel.topic, channel.message_encoding, schema_id, dict(channel.metadata))

    def message(self, message: Message) -> None:
        channel_id = self.channels.get(message.channel_id)
        if channel_id is None:
            self.report.orphaned_messages += 1
            return
        self.writer.add_message(channel_id, log_time=message.log_time, data=message.data,
                                publish_time=message.publish_time, sequence=message.sequence)
        report = self.report
        report.messages += 1
        if report.first_ns is None or message.log_time < report.first_ns:
            report.first_ns = message.log_time
        if report.last_ns is None or message.log_time > report.last_ns:
            report.last_ns = message.log_time

    def records(self, records: list[object]) -> None:
        for record in records:
            if isinstance(record, Schema):
                self.schema(record)
            elif isinstance(record, Channel):
                self.channel(record)
            elif isinstance(record, Message):
                self.message(record)


def recover(source: str | Path, output: str | Path) -> RecoveryReport:
    """Copy every complete chunk of ``source`` into a new, complete MCAP file ``output``."""
    source, output = Path(source), Path(output)
    check_input_file(source, "recording (MCAP file)")
    if output.resolve() == source.resolve():
        raise RecordingError(f"{output}: the output must not be the damaged input itself")
    st = source.stat()
    report = RecoveryReport(source, output, file_bytes=st.st_size,
                            file_written_ns=st.st_mtime_ns)
    with open(source, "rb") as f:
        if f.read(len(_MAGIC)) != _MAGIC:
            raise RecordingError(f"{source}: not an MCAP file (no MCAP magic at the start)")
        report.good_bytes = len(_MAGIC)
        head = _read_header(f, report)
        with open(output, "wb") as out:
            writer = Writer(out, compression=CompressionType.ZSTD)
            writer.start(profile=head.profile if head else "",
                         library=head.library if head else "trasse recover")
            copier = _Copier(writer, report)
            _walk(f, copier, report)
            writer.finish()
    return report


def _read_record(f: io.BufferedReader, report: RecoveryReport) -> tuple[int, bytes] | None:
    """The next complete record (opcode, body), or None at the end or at a cut-off record."""
    head = f.read(RECORD_HEAD.size)
    if len(head) < RECORD_HEAD.size:
        return None
    opcode, length = RECORD_HEAD.unpack(head)
    body = f.read(length) if length <= report.file_bytes else b""
    if len(body) < length:
        if opcode == Opcode.CHUNK and len(body) >= 16:
            report.lost_start_ns, report.lost_end_ns = struct.unpack_from("<QQ", body)
            report.cut_off_messages = _cut_off_messages(body)
            report.cut_off_length = RECORD_HEAD.size + length
        return None
    report.good_bytes += RECORD_HEAD.size + length
    return opcode, body


def _expected_messages(f: io.BufferedReader) -> int | None:
    """The input's own message count from its statistics, if its summary is readable."""
    try:
        f.seek(0)
        summary = make_reader(f).get_summary()
    except Exception:  # a damaged summary: the losses are then counted as far as possible
        return None
    if summary is None or summary.statistics is None:
        return None
    return summary.statistics.message_count


def _cut_off_messages(body: bytes) -> int:
    """Complete message records in the readable part of a cut-off chunk's body (it held at
    least that many); 0 when its compression cannot be read incrementally."""
    try:
        _start, _end, _usize, _crc, clen = struct.unpack_from("<QQQII", body)
        compression = body[32:32 + clen].decode()
        data = body[32 + clen + 8:]
        if compression == "zstd":
            import zstandard

            data = zstandard.ZstdDecompressor().decompressobj().decompress(data)
        elif compression == "lz4":
            import lz4.frame

            data = lz4.frame.LZ4FrameDecompressor().decompress(data)
        elif compression:
            return 0
    except Exception:  # the readable part is itself unreadable: nothing can be counted
        return 0
    return count_messages(data)


def _read_header(f: io.BufferedReader, report: RecoveryReport) -> Header | None:
    record = _read_record(f, report)
    if record is None or record[0] != Opcode.HEADER:
        report.problems.append("the file has no header record; continuing without it")
        f.seek(len(_MAGIC))
        report.good_bytes = len(_MAGIC)
        return None
    try:
        return Header.read(ReadDataStream(io.BytesIO(record[1])))
    except _RECORD_ERRORS:
        report.problems.append("the header record is damaged; continuing without it")
        return None


def _copy_record(opcode: int, stream: ReadDataStream, length: int, copier: _Copier) -> None:
    if opcode == Opcode.SCHEMA:
        copier.schema(Schema.read(stream))
    elif opcode == Opcode.CHANNEL:
        copier.channel(Channel.read(stream))
    elif opcode == Opcode.MESSAGE:
        copier.message(Message.read(stream, length))
    elif opcode == Opcode.METADATA:
        meta = Metadata.read(stream)
        copier.writer.add_metadata(meta.name, dict(meta.metadata))
        if meta.name == layout.METADATA_NAME and "flush_interval_s" in meta.metadata:
            with contextlib.suppress(ValueError):  # the logger's own promise, if it made one
                copier.report.flush_interval_s = float(meta.metadata["flush_interval_s"])
    elif opcode == Opcode.ATTACHMENT:
        att = Attachment.read(stream)
        copier.writer.add_attachment(att.create_time, att.log_time, att.name,
                                     att.media_type, att.data)


def _walk(f: io.BufferedReader, copier: _Copier, report: RecoveryReport) -> None:
    after_damaged = False  # the message indexes that follow a damaged chunk count its loss
    while (record := _read_record(f, report)) is not None:
        opcode, body = record
        stream = ReadDataStream(io.BytesIO(body))
        if opcode != Opcode.MESSAGE_INDEX:
            after_damaged = False
        if opcode == Opcode.CHUNK:
            try:
                records = breakup_chunk(Chunk.read(stream), validate_crc=True)
            except Exception as exc:  # CRC mismatch, bad compression, cut inside: skip it
                report.damaged_chunks += 1
                if len(body) >= 16:  # the chunk's own time span, in its fixed header
                    report.damaged_spans.append(struct.unpack_from("<QQ", body))
                why = "cut short" if isinstance(exc, struct.error) else exc
                report.problems.append(f"chunk ending at byte {report.good_bytes} is "
                                       f"damaged ({why}); skipped")
                after_damaged = True
                continue
            try:
                copier.records(records)
            except _RECORD_ERRORS:  # a chunk whose CRC was not written: records garbage
                report.damaged_chunks += 1
                report.problems.append(f"chunk ending at byte {report.good_bytes} holds "
                                       "damaged records; kept those before the damage")
                continue
            report.chunks += 1
        elif opcode == Opcode.MESSAGE_INDEX and after_damaged and len(body) >= 6:
            # channel id u16, entries' byte length u32, then (log time, offset) u64 pairs
            (size,) = struct.unpack_from("<I", body, 2)
            report.damaged_messages += min(size, len(body) - 6) // 16
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.METADATA,
                        Opcode.ATTACHMENT):
            try:
                _copy_record(opcode, stream, len(body), copier)
            except _RECORD_ERRORS:  # a damaged record outside any chunk: skip it, go on
                if opcode == Opcode.MESSAGE:
                    report.damaged_messages += 1
                report.problems.append(f"{Opcode(opcode).name.lower()} record ending at "
                                       f"byte {report.good_bytes} is damaged; skipped")
        elif opcode == Opcode.DATA_END:
            report.complete = True  # the summary that follows is rebuilt by the writer
            report.good_bytes = report.file_bytes
            report.expected_messages = _expected_messages(f)
            return
        # message indexes, chunk indexes, statistics: rebuilt by the writer
