"""Reading recordings for replay: several files merged in host-time order, fast, damage tolerated.

Why not :func:`vehicle.recording.read_records`: it goes through mcap's record classes and the
generated protobuf class for every message (about 60,000 CAN frames/s) and stops at the first
damaged chunk. Replay must play *everything* readable, faster than python-can reads BLF, so
this module decompresses each chunk once (zstandard, lz4) and hands it to the C walk of
``vehicle/_canwire.c``: it steps through the records by their length prefixes and decodes the
trasse ``CanFrame`` protobuf of each message into a frame object (:func:`iter_batches`) or into
numpy columns (:func:`iter_column_batches`, the matcher's file path: no object per frame).
Payloads it calls unusual go through :func:`vehicle.layout.decode_can_frame` (the protobuf
class); non-CAN topics through :func:`vehicle.recording.decode_message`, so their decoding
stays defined in one place.

The summary's chunk indexes say which chunks a time window (``--start/--end``) or a topic
filter can touch: only those are read.

Order: the chunks of one file are played by their message start time; chunks whose time ranges
overlap are decoded together and sorted (stable, so equal times keep file order). Files that
follow each other (a rotated set) are played in turn; files that overlap in time are merged
batch by batch on host time.

Damage: a file without a summary (a logger that was killed) is scanned record by record; a
chunk cut off by the end of the file is decompressed as far as its bytes go; a chunk whose CRC
or compression is broken is skipped. Everything else is played, and :class:`ReplayReport` says
afterwards what was lost, per file.
"""

from __future__ import annotations

import bisect
import errno
import fnmatch
import functools
import io
import operator
import os
import stat
import struct
import zlib
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from itertools import islice
from operator import itemgetter
from pathlib import Path

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata

from vehicle import _canwire, layout
from vehicle.can_columns import CanColumns, ColumnBatch, parse_can_payloads
from vehicle.mcap_walk import (
    CHANNEL,
    END,
    LOG_TIME,
    MESSAGE_PAYLOAD_AT,
    OFFSET,
    RECORD_HEAD,
    walk_messages,
)
from vehicle.mcap_walk import MCAP_MAGIC as MAGIC
from vehicle.recording import decode_fix_message, decode_message
from vehicle.records import Diagnostic

#: what a payload decoder raises for a foreign or corrupt message (layout.UndecodablePayload
#: is a ValueError; KeyError/TypeError from a generated class or a record's constructor)
_UNDECODABLE = (ValueError, KeyError, TypeError)
#: layout kinds that decode_message hands back as (topic, obj) without a record type
_UNCHECKED_BY_DECODE = frozenset({"can_signals", "vehicle_signals", "truth_route"})
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x03, 0x04, 0x05, 0x06
OP_FOOTER, OP_DATA_END, OP_METADATA = 0x02, 0x0F, 0x0C
#: what mcap's record classes raise on a garbage record (lengths that lie, text not UTF-8)
_RECORD_ERRORS = (McapError, struct.error, UnicodeDecodeError, ValueError, OverflowError)
_RECORD_HEAD = RECORD_HEAD
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_MAX_RECORD = 1 << 34  # anything larger is garbage, not a record

#: a timed message as the player sees it: (log_time_ns, topic, record)
Timed = tuple[int, str, object]
_RECORD = itemgetter(2)
_TIME = itemgetter(0)


# --------------------------------------------------------------------------- report


@dataclass
class FileReport:
    """What one file gave up and what it kept back."""

    path: str
    size_bytes: int = 0
    indexed: bool = False  # read through its summary (complete file) or scanned (crashed)
    messages: int = 0  # messages played (after topic and time filters)
    expected_messages: int | None = None  # from the file's statistics, when it has them
    chunks: int = 0
    chunks_lost: int = 0
    messages_lost: int = 0  # known losses (counted from indexes); unknown ones only in problems
    bytes_unreadable: int = 0
    problems: list[str] = field(default_factory=list)
    #: topic -> messages skipped because their payload is not what the layout defines
    undecodable: Counter[str] = field(default_factory=Counter)
    first_undecodable: str = ""  # what was wrong with the first of them

    @property
    def damaged(self) -> bool:
        return bool(self.problems) or bool(self.undecodable)

    def skipped_line(self) -> str:
        """One line: how many undecodable messages were skipped, per topic ("" if none)."""
        if not self.undecodable:
            return ""
        per_topic = ", ".join(f"{topic} {n}" for topic, n in sorted(self.undecodable.items()))
        return (f"{self.path}: skipped {self.undecodable.total()} undecodable messages "
                f"({per_topic}); the first: {self.first_undecodable}")


@dataclass
class ReplayReport:
    """The read's account: filled while iterating, complete when the iterator is exhausted."""

    files: list[FileReport] = field(default_factory=list)

    @property
    def messages(self) -> int:
        return sum(f.messages for f in self.files)

    @property
    def damaged(self) -> bool:
        return any(f.damaged for f in self.files)

    @property
    def undecodable(self) -> int:
        """Messages skipped in all files because their payload was foreign or corrupt."""
        return sum(f.undecodable.total() for f in self.files)

    def diagnostics(self, t_ns: int) -> list[Diagnostic]:
        """One ``/diagnostics`` record per damaged file (stamped ``t_ns``, e.g. the last time
        read), for commands that write a recording: what was skipped stays with the data."""
        out = []
        for f in self.files:
            if not f.damaged:
                continue
            message = f.skipped_line() or f"{f.path}: {'; '.join(f.problems[:3])}"
            out.append(Diagnostic(t_ns, f"input:{Path(f.path).name}", "input_damaged",
                                  message, {"file": f.path, "messages_read": f.messages,
                                            "messages_lost": f.messages_lost,
                                            "chunks_lost": f.chunks_lost,
                                            "undecodable": dict(f.undecodable),
                                            "problems": f.problems[:20]}))
        return out

    def summary(self) -> str:
        lines = []
        for f in self.files:
            if not f.damaged:
                continue
            if f.problems:
                lost = (f"{f.messages_lost} messages lost" if f.messages_lost
                        else "losses unknown")
                lines.append(f"{f.path}: played {f.messages} messages; {f.chunks_lost} of "
                             f"{f.chunks} chunks unreadable, {lost}, "
                             f"{f.bytes_unreadable} bytes unreadable")
                lines.extend(f"  {p}" for p in f.problems)
            if f.undecodable:
                lines.append(f.skipped_line())
        return "\n".join(lines) if lines else "all files read completely"


# --------------------------------------------------------------------------- CAN fast path



# --------------------------------------------------------------------------- topic filter


def topic_matcher(patterns: Iterable[str] | None) -> Callable[[str], bool]:
    """``fnmatch`` globs (``/can/*``, ``/gnss/*/fix``); a topic is wanted if any matches."""
    if patterns is None:
        return lambda topic: True
    pats = list(patterns)
    return lambda topic: any(fnmatch.fnmatchcase(topic, p) for p in pats)


# --------------------------------------------------------------------------- one file


@dataclass
class _ChunkRef:
    offset: int  # of the chunk record
    length: int  # record length available in the file (may be cut short)
    start: int
    end: int
    expected_messages: int | None = None
    truncated: bool = False
    channels: frozenset[int] | None = None  # the channels its message index names


def _decompress(compression: str, data: bytes, size: int, partial: bool) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        if partial:
            return zstandard.ZstdDecompressor().decompressobj().decompress(data)
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        if partial:
            return lz4.frame.LZ4FrameDecompressor().decompress(data)
        return lz4.frame.decompress(data)
    raise McapError(f"unsupported chunk compression {compression!r}")


class McapFile:
    """One MCAP file opened for fast, tolerant, time-ordered reading."""

    def __init__(self, path: str | os.PathLike[str], report: FileReport | None = None,
                 use_summary: bool = True) -> None:
        """``use_summary=False`` walks the records even when the file has a summary (to
        check a file against what its summary claims)."""
        self.path = Path(path)
        self.report = report if report is not None else FileReport(str(path))
        st = self.path.stat()
        if not stat.S_ISREG(st.st_mode):  # opening a FIFO would block, a directory fail later
            raise IsADirectoryError(errno.EISDIR, "is a directory", str(path)) \
                if stat.S_ISDIR(st.st_mode) else \
                OSError(errno.EINVAL, "not a regular file", str(path))
        self.report.size_bytes = st.st_size
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict[str, str]] = {}  # by name; only when scanned
        self.chunks: list[_ChunkRef] = []
        self.loose: list[tuple[int, int]] = []  # (offset, length) of messages outside chunks
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.channel_counts: dict[int, int] | None = None  # from the statistics, if any
        with open(self.path, "rb") as f:
            if not (use_summary and self._scan_summary(f)):
                self._scan_records(f)
        self.report.chunks = len(self.chunks)

    # -------------------------------------------------------------- structure

    def _scan_summary(self, f: io.BufferedReader) -> bool:
        try:
            summary = make_reader(f).get_summary()
        except (McapError, ValueError, OSError, EOFError, struct.error, AssertionError):
            return False
        if summary is None or not summary.chunk_indexes:
            return False  # no index to go by (also unchunked files): scan the records
        self.report.indexed = True
        self.channels.update(summary.channels)
        if summary.statistics is not None:
            self.report.expected_messages = summary.statistics.message_count
            if summary.statistics.message_count:
                self.start_ns = summary.statistics.message_start_time
                self.end_ns = summary.statistics.message_end_time
        for ci in summary.chunk_indexes:
            n_index = len(ci.message_index_offsets)
            expected = (ci.message_index_length - 15 * n_index) // 16 if n_index else None
            self.chunks.append(_ChunkRef(
                ci.chunk_start_offset, ci.chunk_length, ci.message_start_time,
                ci.message_end_time, expected,
                channels=frozenset(ci.message_index_offsets) if n_index else None))
        if summary.statistics is not None:
            self.channel_counts = dict(summary.statistics.channel_message_counts)
        return True

    def _scan_records(self, f: io.BufferedReader) -> None:
        """Walk top-level records by their lengths (seeking past chunk bodies)."""
        size = self.report.size_bytes
        f.seek(0)
        if f.read(8) != MAGIC:
            self._problem("not an MCAP file (bad magic)", unreadable=size)
            return
        off = 8
        while off < size:
            head = f.read(9)
            if len(head) < 9:
                self._problem(f"truncated at byte {off}: record header cut off",
                              unreadable=size - off)
                return
            op, ln = _RECORD_HEAD.unpack(head)
            body = off + 9
            if ln > _MAX_RECORD or op == 0 or op > 0x10:
                self._problem(f"unreadable from byte {off}: not a record (opcode {op:#x}, "
                              f"length {ln})", unreadable=size - off)
                return
            available = min(ln, size - body)
            if op == OP_CHUNK:
                fixed = f.read(min(available, _CHUNK_HEAD.size))
                if len(fixed) < _CHUNK_HEAD.size:
                    self._problem(f"truncated at byte {off}: chunk header cut off",
                                  unreadable=size - off)
                    return
                start, end, _usize, _crc, _clen = _CHUNK_HEAD.unpack(fixed)
                self.chunks.append(_ChunkRef(off, 9 + available, start, end,
                                             truncated=available < ln))
            elif op in (OP_CHANNEL, OP_SCHEMA, OP_MESSAGE, OP_METADATA):
                content = f.read(available)
                if available == ln:
                    try:
                        if op == OP_CHANNEL:
                            channel = Channel.read(ReadDataStream(io.BytesIO(content)))
                            self.channels[channel.id] = channel
                        elif op == OP_METADATA:
                            meta = Metadata.read(ReadDataStream(io.BytesIO(content)))
                            self.metadata[meta.name] = dict(meta.metadata)
                        elif op == OP_MESSAGE:
                            self.loose.append((off, 9 + ln))
                    except _RECORD_ERRORS:
                        self._problem(f"unreadable record (opcode {op:#x}) at byte {off}; "
                                      "skipped")
            elif op in (OP_DATA_END, OP_FOOTER):
                return
            if available < ln:
                if op != OP_CHUNK:
                    self._problem(f"truncated at byte {off}: record (opcode {op:#x}) cut off",
                                  unreadable=size - off)
                else:
                    self._problem(f"truncated at byte {off}: last chunk cut off after "
                                  f"{available} of {ln} bytes; played what it held")
                    self.report.bytes_unreadable += ln - available
                return
            off = body + ln
            f.seek(off)
        self._problem("file ends without a footer (recording was not closed)")

    def _problem(self, text: str, unreadable: int = 0) -> None:
        self.report.problems.append(text)
        self.report.bytes_unreadable += unreadable

    def _channel(self, body: bytes) -> Channel | None:
        """Register a channel record found in a chunk; None (reported) if it is garbage."""
        try:
            channel = Channel.read(ReadDataStream(io.BytesIO(body)))
        except _RECORD_ERRORS:
            self._problem("an unreadable channel record skipped (its messages are skipped as "
                          "on an unknown channel)")
            return None
        self.channels[channel.id] = channel
        return channel

    def _undecodable(self, topic: str, log_time: int, exc: Exception) -> None:
        """Skip and count a message whose payload is foreign or corrupt; only the first is
        described (a file of garbage must not make a report of a million lines)."""
        report = self.report
        if not report.undecodable:
            report.first_undecodable = f"{topic} at log time {log_time}: {exc}"
        report.undecodable[topic] += 1
        report.messages_lost += 1

    # -------------------------------------------------------------- counting

    def message_counts(self, on_chunk: Callable[[], None] | None = None
                       ) -> dict[int, list[int]]:
        """Channel id -> [messages, first log time, last log time] of every readable message,
        payloads not decoded (``trasse info --scan``); damage goes to the report.
        ``on_chunk()`` is called after each chunk (progress)."""
        out: dict[int, list[int]] = {}
        kinds: dict[int, object] = {}

        def count(data: bytes, where: str) -> None:
            walk = walk_messages(data, kinds, lambda cid: kinds.__setitem__(cid, cid),
                                 functools.partial(self._on_channel, kinds))
            rows = walk.rows
            for cid in np.unique(rows[:, CHANNEL]).tolist():
                times = rows[rows[:, CHANNEL] == cid, LOG_TIME].view(np.uint64)
                c = out.get(cid)
                lo, hi = int(times.min()), int(times.max())
                if c is None:
                    out[cid] = [len(times), lo, hi]
                else:
                    c[0] += len(times)
                    c[1] = min(c[1], lo)
                    c[2] = max(c[2], hi)
            if walk.short:
                self._problem(f"{where}: {walk.short} message records too short for a "
                              "message header")
            if walk.stopped_at != len(data):
                self._problem(f"{where}: records cut off at byte {walk.stopped_at} of "
                              f"{len(data)}")

        with open(self.path, "rb") as f:
            for off, ln in self.loose:
                f.seek(off)
                count(f.read(ln), f"message at byte {off}")
            for chunk in sorted(self.chunks, key=lambda c: c.offset):
                data = self._chunk_data(f, chunk)
                if data is not None:
                    count(data, f"chunk at byte {chunk.offset}")
                if on_chunk is not None:
                    on_chunk()
        return out

    # -------------------------------------------------------------- decoding

    def batches(self, wanted: Callable[[str], bool], start_ns: int | None = None,
                end_ns: int | None = None) -> Iterator[list[Timed]]:
        """Time-ordered lists of (log_time, topic, record), one per chunk (or overlapping
        group of chunks)."""
        lo = -1 if start_ns is None else start_ns
        hi = 1 << 64 if end_ns is None else end_ns
        kinds: dict[int, tuple | None] = {}
        with open(self.path, "rb") as f:
            if self.loose:
                out: list[Timed] = []
                for off, ln in self.loose:
                    f.seek(off)
                    self._parse_records(f.read(ln), kinds, wanted, lo, hi, out)
                yield _sorted(out)
            for group in self._chunk_groups(lo, hi, wanted):
                out = []
                for chunk in group:
                    self._read_chunk(f, chunk, kinds, wanted, lo, hi, out)
                if out:
                    yield _sorted(out)

    def _chunk_groups(self, lo: int, hi: int, wanted: Callable[[str], bool] | None = None
                      ) -> Iterator[list[_ChunkRef]]:
        """Chunks by start time, those with overlapping time ranges together, within lo..hi
        (by the summary's chunk indexes, so a window reads only its chunks); with ``wanted``
        only chunks that hold a wanted topic, as far as their message indexes say."""
        chunks = sorted(self.chunks, key=lambda c: (c.start, c.offset))
        i = 0
        while i < len(chunks):
            group = [chunks[i]]
            group_end = chunks[i].end
            i += 1
            while i < len(chunks) and chunks[i].start < group_end:
                group.append(chunks[i])
                group_end = max(group_end, chunks[i].end)
                i += 1
            if group_end < lo or group[0].start > hi:
                continue
            if wanted is not None:
                group = [c for c in group if self._may_hold(c, wanted)]
            if group:
                yield group

    def _may_hold(self, chunk: _ChunkRef, wanted: Callable[[str], bool]) -> bool:
        """Whether the chunk may hold a wanted message: False only when its index names its
        channels and none of them (all known) is wanted."""
        if chunk.channels is None:
            return True
        for cid in chunk.channels:
            channel = self.channels.get(cid)
            if channel is None or wanted(channel.topic):
                return True
        return False

    def column_batches(self, wanted: Callable[[str], bool], start_ns: int | None = None,
                       end_ns: int | None = None) -> Iterator[ColumnBatch]:
        """:meth:`batches` with the CAN frames as columns (:mod:`vehicle.can_columns`): the
        same messages, the same order (by ``pos``), the same report, no object per frame."""
        lo = -1 if start_ns is None else start_ns
        hi = 1 << 64 if end_ns is None else end_ns
        kinds: dict[int, tuple | None] = {}
        with open(self.path, "rb") as f:
            if self.loose:
                pieces = []
                for off, ln in self.loose:
                    f.seek(off)
                    pieces.append((None, f.read(ln)))
                batch = self._columns(pieces, kinds, wanted, lo, hi)
                if batch is not None:
                    yield batch
            for group in self._chunk_groups(lo, hi, wanted):
                pieces = [(chunk, self._chunk_data(f, chunk)) for chunk in group]
                batch = self._columns([p for p in pieces if p[1] is not None], kinds, wanted,
                                      lo, hi)
                if batch is not None:
                    yield batch

    def _kind(self, cid: int, wanted) -> tuple | None:
        """("can", topic, bus) or ("other", topic, decoder) of a channel; None: skip it."""
        channel = self.channels.get(cid)
        if channel is None:
            self._problem(f"messages on unknown channel id {cid} skipped")
            return None
        if not wanted(channel.topic):
            return None
        kind = layout.topic_kind(channel.topic)
        encoding = channel.message_encoding
        if kind == "can" and encoding == "protobuf":
            bus = (channel.metadata or {}).get("bus") or channel.topic.split("/")[2]
            return "can", channel.topic, str(bus)
        if kind == "fix" and encoding == "json":
            return "other", channel.topic, decode_fix_message
        if kind != "other" and encoding != ("protobuf" if kind == "can" else "json"):
            def foreign(data: bytes, t: int, encoding: str = encoding) -> object:
                raise layout.UndecodablePayload(f"encoding {encoding!r} where the layout "
                                                "defines another")

            return "other", channel.topic, foreign
        checked = kind in _UNCHECKED_BY_DECODE

        def decode_other(data: bytes, t: int, channel: Channel = channel) -> object:
            record = decode_message(channel, Message(channel_id=channel.id, log_time=t,
                                                    data=data, publish_time=t, sequence=0))
            if checked:  # decoded as (topic, obj): check obj against the layout's schema
                layout.check_payload(kind, record[1])
            return record

        return "other", channel.topic, decode_other

    def _walk(self, data: bytes, start: int, stop: int, kinds: dict, wanted, lo: int,
              hi: int) -> tuple[np.ndarray, list[tuple], int]:
        """The wanted messages of ``data[start:stop]`` (:func:`vehicle.mcap_walk.walk_messages`):
        rows of (offset, end, channel id, log time, entry), the entries (kinds tuples) and
        where the walk stopped (short of ``stop`` if the run ends mid-record)."""
        def resolve(cid: int) -> None:
            kinds[cid] = self._kind(cid, wanted)

        walk = walk_messages(data, kinds, resolve, functools.partial(self._on_channel, kinds),
                             start, stop, lo, hi)
        if walk.short:
            self._problem(f"{walk.short} message records too short for a message header "
                          "skipped")
        return walk.rows, walk.entries, walk.stopped_at

    def _on_channel(self, kinds: dict, body: bytes) -> None:
        """A channel record inside a chunk: registered, and its messages' kind looked up
        afresh."""
        channel = self._channel(body)
        if channel is not None:
            kinds.pop(channel.id, None)

    def _read_chunk(self, f: io.BufferedReader, chunk: _ChunkRef, kinds: dict, wanted,
                    lo: int, hi: int, out: list[Timed]) -> None:
        data = self._chunk_data(f, chunk)
        if data is None:
            return
        before = len(out)
        complete = self._parse_records(data, kinds, wanted, lo, hi, out)
        if not complete:
            self._problem(f"chunk at byte {chunk.offset}: records cut off after "
                          f"{len(out) - before} messages")

    def _chunk_data(self, f: io.BufferedReader, chunk: _ChunkRef) -> bytes | None:
        """The chunk's records, decompressed; ``None`` (reported) if it is unreadable."""
        f.seek(chunk.offset)
        raw = f.read(chunk.length)
        where = f"chunk at byte {chunk.offset}"
        try:
            op, _ln = _RECORD_HEAD.unpack_from(raw, 0)
            if op != OP_CHUNK:
                raise McapError(f"expected a chunk record, found opcode {op:#x}")
            _s, _e, usize, crc, clen = _CHUNK_HEAD.unpack_from(raw, 9)
            pos = 9 + _CHUNK_HEAD.size
            compression = raw[pos:pos + clen].decode()
            pos += clen
            (rlen,) = struct.unpack_from("<Q", raw, pos)
            pos += 8
            body = raw[pos:pos + rlen]
            partial = chunk.truncated or len(body) < rlen
            data = _decompress(compression, body, usize, partial)
            if not partial and crc and zlib.crc32(data) != crc:
                raise McapError("CRC mismatch")
        except (McapError, zstandard.ZstdError, struct.error, UnicodeDecodeError,
                RuntimeError, ValueError) as exc:
            self.report.chunks_lost += 1
            if chunk.expected_messages:
                self.report.messages_lost += chunk.expected_messages
            self.report.bytes_unreadable += chunk.length
            why = "cut short" if isinstance(exc, struct.error) else exc
            self._problem(f"{where} unreadable ({why}); skipped"
                          + (f" {chunk.expected_messages} messages"
                             if chunk.expected_messages else ""))
            return None
        return data

    def _parse_records(self, data: bytes, kinds: dict, wanted, lo: int, hi: int,
                       out: list[Timed]) -> bool:
        """Append the messages of a run of records; False if the run ends mid-record."""
        rows, entries, stopped = self._walk(data, 0, len(data), kinds, wanted, lo, hi)
        self.report.messages += _canwire.decode_frames(
            data, rows, entries, layout.decode_can_frame, _UNDECODABLE, self._undecodable, out)
        return stopped == len(data)

    def _columns(self, pieces: list[tuple[_ChunkRef | None, bytes]], kinds: dict, wanted,
                 lo: int, hi: int) -> ColumnBatch | None:
        """Walk the records of the pieces (chunks or loose messages) for the wanted messages,
        then decode the CAN ones as columns; None if there is nothing."""
        data = b"".join(d for _c, d in pieces)
        parts: list[np.ndarray] = []
        entries: list[tuple] = []
        base = 0
        for chunk, piece in pieces:
            stop = base + len(piece)
            rows, got, stopped = self._walk(data, base, stop, kinds, wanted, lo, hi)
            if chunk is not None and stopped != stop:
                self._problem(f"chunk at byte {chunk.offset}: records cut off after "
                              f"{len(rows)} messages")
            if len(rows):
                rows = rows.copy()
                rows[:, 4] += len(entries)
                parts.append(rows)
            entries.extend(got)
            base = stop
        if not parts:
            return None
        rows = np.concatenate(parts)
        is_can = np.array([e[0] == "can" for e in entries], bool)[rows[:, 4]]
        order = np.lexsort((rows[:, 0], rows[:, 3]))  # by log time, then file order
        pos = np.empty(len(rows), np.int64)
        pos[order] = np.arange(len(rows))
        can = None
        can_rows = np.flatnonzero(is_can)
        if len(can_rows):
            can, unusual = self._can_columns(data, rows[can_rows], pos[can_rows], entries)
            can_rows = can_rows[unusual]  # decoded one by one, with the other topics
            if not len(can):
                can = None
        others: list[tuple[int, Timed]] = []
        one_by_one = np.sort(np.concatenate([np.flatnonzero(~is_can), can_rows]))
        if len(one_by_one):  # few: the CAN frames went into columns
            timed: list[Timed | None] = []

            def skipped(topic: str, t: int, exc: Exception) -> None:
                self._undecodable(topic, t, exc)
                timed.append(None)  # keeps one item per row

            _canwire.decode_frames(data, rows[one_by_one], entries, layout.decode_can_frame,
                                   _UNDECODABLE, skipped, timed)
            others = [(p, item) for p, item in zip(pos[one_by_one].tolist(), timed, strict=True)
                      if item is not None]
        self.report.messages += (len(can) if can is not None else 0) + len(others)
        if can is None and not others:
            return None
        return ColumnBatch(can, others)

    def _can_columns(self, data: bytes, rows: np.ndarray, pos: np.ndarray, entries: list
                     ) -> tuple[CanColumns, np.ndarray]:
        """Columns of the CAN messages of ``rows`` (walk rows), and the mask of the unusual
        ones (left out of the columns)."""
        by_time = np.argsort(pos, kind="stable")  # rows in batch order
        rows, pos = rows[by_time], pos[by_time]
        cols, unusual = parse_can_payloads(data, rows[:, OFFSET] + MESSAGE_PAYLOAD_AT,
                                           rows[:, END])
        buses: list[str] = []
        topics: list[str] = []
        bus_of_entry = np.zeros(len(entries), np.int64)
        for e, (kind, topic, bus) in enumerate(entries):
            if kind != "can":
                continue
            if bus not in buses:
                buses.append(bus)
                topics.append(topic)
            bus_of_entry[e] = buses.index(bus)
        keep = np.flatnonzero(~unusual) if unusual.any() else slice(None)
        columns = CanColumns(buses, topics, bus_of_entry[rows[keep, 4]], rows[keep, 3],
                             cols["id"][keep], cols["flags"][keep], cols["dlc"][keep],
                             cols["length"][keep], cols["data_start"][keep], cols["data8"][keep],
                             cols["src"][keep], pos[keep], data)
        back = np.empty(len(by_time), bool)
        back[by_time] = unusual
        return columns, back


def _sorted(batch: list[Timed]) -> list[Timed]:
    """The batch in time order (stable); the check runs at C speed (``map``), not a Python
    step per message."""
    times = list(map(_TIME, batch))
    if not all(map(operator.le, times, islice(times, 1, None))):
        batch.sort(key=_TIME)
    return batch


# --------------------------------------------------------------------------- public API


def _as_paths(paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]) -> list[Path]:
    if isinstance(paths, (str, os.PathLike)):
        return [Path(paths)]
    return [Path(p) for p in paths]


def _merge_batches(streams: list[Iterator[list[Timed]]]) -> Iterator[list[Timed]]:
    """Merge time-ordered streams of time-ordered batches, a batch at a time.

    Everything up to the earliest batch end among the streams' current batches can be emitted:
    no stream has anything earlier left. Those pieces are concatenated and sorted, which for a
    few already sorted runs is a C-speed merge (timsort finds the runs) instead of a heap step
    per message.
    """
    key = itemgetter(0)
    heads: list[tuple[list[Timed], Iterator[list[Timed]]]] = []
    for stream in streams:
        batch = next(stream, None)
        while batch is not None and not batch:
            batch = next(stream, None)
        if batch:
            heads.append((batch, stream))
    while heads:
        cut = min(batch[-1][0] for batch, _stream in heads)
        out: list[Timed] = []
        refilled = []
        for batch, stream in heads:
            k = bisect.bisect_right(batch, cut, key=key)
            out.extend(batch[:k])
            rest = batch[k:]
            while not rest:
                nxt = next(stream, None)
                if nxt is None:
                    break
                rest = nxt
            if rest:
                refilled.append((rest, stream))
        heads = refilled
        out.sort(key=key)
        yield out


def iter_batches(paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
                 topics: Iterable[str] | None = None, start_ns: int | None = None,
                 end_ns: int | None = None, report: ReplayReport | None = None
                 ) -> Iterator[list[Timed]]:
    """Lists of (log_time_ns, topic, record) in host-time order across all files.

    One file yields one list per chunk (the fast path the player uses at ``--max``). Files whose
    time spans do not overlap (a rotated set) are played one after the other, still chunk by
    chunk; files that overlap in time (say one per device) are merged batch by batch.
    """
    wanted = topic_matcher(topics)
    for group in _overlapping_groups(_open(paths, report)):
        streams = [f.batches(wanted, start_ns, end_ns) for f in group]
        if len(streams) == 1:
            yield from streams[0]
            continue
        yield from _merge_batches(streams)


def iter_column_batches(paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
                        topics: Iterable[str] | None = None, start_ns: int | None = None,
                        end_ns: int | None = None, report: ReplayReport | None = None
                        ) -> Iterator[ColumnBatch]:
    """:func:`iter_batches` with the CAN frames as numpy columns (:class:`ColumnBatch`).

    The same messages in the same order (``ColumnBatch.timed()`` is the batch
    :func:`iter_batches` yields) and the same report, several times faster for files of mostly
    CAN, since no object is built per frame. Files that overlap in time are merged through
    :func:`iter_batches` and converted.
    """
    wanted = topic_matcher(topics)
    for group in _overlapping_groups(_open(paths, report)):
        if len(group) == 1:
            yield from group[0].column_batches(wanted, start_ns, end_ns)
            continue
        streams = [f.batches(wanted, start_ns, end_ns) for f in group]
        for batch in _merge_batches(streams):
            yield ColumnBatch.from_timed(batch)


def _open(paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
          report: ReplayReport | None) -> list[McapFile]:
    report = report if report is not None else ReplayReport()
    files = []
    for path in _as_paths(paths):
        file_report = FileReport(str(path))
        report.files.append(file_report)
        try:
            files.append(McapFile(path, file_report))
        except OSError as exc:
            file_report.problems.append(f"cannot read: {exc}")
    return files


def _file_span(f: McapFile) -> tuple[int, int]:
    if f.start_ns is not None and f.end_ns is not None:
        return f.start_ns, f.end_ns
    if f.chunks or f.loose:
        starts = [c.start for c in f.chunks]
        ends = [c.end for c in f.chunks]
        if f.loose:  # loose messages carry no index: assume they may be anywhere
            return -1, 1 << 64
        return min(starts), max(ends)
    return 1 << 64, 1 << 64  # empty: sorts last, overlaps nothing


def _overlapping_groups(files: list[McapFile]) -> list[list[McapFile]]:
    """Files ordered by start time, grouped where their time spans overlap."""
    spans = sorted(((_file_span(f), k) for k, f in enumerate(files)))
    groups: list[list[McapFile]] = []
    group_end = None
    for (start, end), k in spans:
        if groups and group_end is not None and start <= group_end:
            groups[-1].append(files[k])
            group_end = max(group_end, end)
        else:
            groups.append([files[k]])
            group_end = end
    return groups


def iter_timed(paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
               topics: Iterable[str] | None = None, start_ns: int | None = None,
               end_ns: int | None = None, report: ReplayReport | None = None
               ) -> Iterator[Timed]:
    """(log_time_ns, topic, record) in host-time order; see :func:`iter_batches`."""
    for batch in iter_batches(paths, topics, start_ns, end_ns, report):
        yield from batch


def iter_messages(paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
                  topics: Iterable[str] | None = None, start_ns: int | None = None,
                  end_ns: int | None = None, report: ReplayReport | None = None
                  ) -> Iterator[object]:
    """Decoded records (:mod:`vehicle.records` types; CAN as :class:`CanFrame`) of one file
    or a rotated set, in host-time order.

    ``topics`` are glob patterns (``/can/*``); ``start_ns``/``end_ns`` bound the host time
    (inclusive). Damage is tolerated: pass a :class:`ReplayReport` and read its ``summary()``
    after the loop to learn what could not be read. Topics outside the layout come back as
    ``(topic, payload)`` tuples, CAN signals as ``(topic, dict)``.
    """
    for batch in iter_batches(paths, topics, start_ns, end_ns, report):
        yield from map(_RECORD, batch)


@dataclass
class Span:
    """Time span and size of a set of recordings, for progress display and ``--start``."""

    start_ns: int | None
    end_ns: int | None
    messages: int | None  # None when a file has no statistics


def recording_span(paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]) -> Span:
    """Cheap (index-only where possible) span of the recordings."""
    starts, ends = [], []
    total: int | None = 0
    for path in _as_paths(paths):
        mf = McapFile(path)
        if mf.start_ns is not None and mf.end_ns is not None:
            starts.append(mf.start_ns)
            ends.append(mf.end_ns)
        elif mf.chunks:
            starts.append(min(c.start for c in mf.chunks))
            ends.append(max(c.end for c in mf.chunks))
        if mf.report.expected_messages is None:
            total = None
        elif total is not None:
            total += mf.report.expected_messages
    return Span(min(starts) if starts else None, max(ends) if ends else None, total)


__all__ = [
    "ColumnBatch", "FileReport", "McapFile", "ReplayReport", "Span", "Timed",
    "iter_batches", "iter_column_batches", "iter_messages", "iter_timed",
    "recording_span", "topic_matcher",
]
