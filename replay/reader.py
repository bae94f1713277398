"""Reading recordings for replay: several files merged in host-time order, fast, damage tolerated.

Why not :func:`vehicle.recording.read_records`: it goes through mcap's record classes and the
generated protobuf class for every message (about 60,000 CAN frames/s) and stops at the first
damaged chunk. Replay must sustain 200,000 messages/s and play *everything* readable, so this
module walks the MCAP chunks itself (the record framing is simple: opcode u8, length u64,
body), decompresses each chunk once, and decodes the trasse ``CanFrame`` protobuf with a small
hand-written decoder for the handful of varint fields it has (the generated class remains the
fallback for anything unusual). Non-CAN topics go through :func:`vehicle.recording.decode_message`
so their decoding stays defined in one place.

The matcher's file path needs even less per message: :func:`iter_column_batches`
yields the same batches with the CAN frames as numpy columns (:mod:`vehicle.can_columns`),
found through the chunks' message indexes where they check out against the records, and
decoded for all frames of a chunk at once.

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
import os
import stat
import struct
import zlib
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from operator import itemgetter
from pathlib import Path

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata

from vehicle import layout
from vehicle.can_columns import CanColumns, ColumnBatch, parse_can_payloads
from vehicle.mcap_walk import MCAP_MAGIC as MAGIC
from vehicle.mcap_walk import MESSAGE_RECORD_HEAD, RECORD_HEAD, RecordWalk
from vehicle.recording import decode_fix_message, decode_message
from vehicle.records import CanFrame, Diagnostic

#: what a payload decoder raises for a foreign or corrupt message (layout.UndecodablePayload
#: is a ValueError; KeyError/TypeError from a generated class or a record's constructor)
_UNDECODABLE = (ValueError, KeyError, TypeError)
#: layout kinds that decode_message hands back as (topic, obj) without a record type
_UNCHECKED_BY_DECODE = frozenset({"can_signals", "vehicle_signals", "truth_route"})
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_FOOTER, OP_DATA_END, OP_METADATA = 0x07, 0x02, 0x0F, 0x0C
#: what mcap's record classes raise on a garbage record (lengths that lie, text not UTF-8)
_RECORD_ERRORS = (McapError, struct.error, UnicodeDecodeError, ValueError, OverflowError)
_RECORD_HEAD = RECORD_HEAD
_MESSAGE_RECORD_HEAD = MESSAGE_RECORD_HEAD  # payload at offset 9 + MESSAGE_PAYLOAD_AT = 31
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_MAX_RECORD = 1 << 34  # anything larger is garbage, not a record

#: a timed message as the player sees it: (log_time_ns, topic, record)
Timed = tuple[int, str, object]
_RECORD = itemgetter(2)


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

class _Unusual(Exception):
    """The payload has something the fast decoder does not handle; use the generated class."""


def _varint(b: bytes, i: int) -> tuple[int, int]:
    v = 0
    shift = 0
    while True:
        c = b[i]
        i += 1
        v |= (c & 0x7F) << shift
        if c < 0x80:
            return v, i
        shift += 7
        if shift > 63:
            raise _Unusual


def _can_payload_decoder() -> Callable[[bytes, int, str], CanFrame]:
    """Build :func:`decode_can_payload` with the slot setters of CanFrame in its closure."""
    setters = {name: CanFrame.__dict__[name].__set__ for name in CanFrame.__slots__}
    new = object.__new__
    set_t, set_bus, set_id = setters["t_ns"], setters["bus"], setters["arbitration_id"]
    set_data, set_ext, set_dlc = setters["data"], setters["is_extended"], setters["dlc"]
    set_fd, set_brs = setters["is_fd"], setters["bitrate_switch"]
    set_esi, set_err = setters["error_state_indicator"], setters["is_error_frame"]
    set_rtr, set_src = setters["is_remote"], setters["source_ts_ns"]

    def decode_can_payload(b: bytes, t_ns: int, bus: str) -> CanFrame:
        """Decode a ``/can/<bus>/raw`` message exactly as
        :func:`vehicle.layout.decode_can_frame`.

        The hot path of replay, so written flat: the few varint fields of ``trasse.CanFrame``
        are read by hand, and the frame is built with its slot setters instead of the frozen
        dataclass ``__init__``, which alone costs about as much as everything else; the result
        is equal in every respect to a normally built one. Anything unusual (unknown field,
        truncated payload) falls back to the generated protobuf class.
        """
        try:
            ident = dlc = src = 0
            data = b""
            ext = fd = brs = esi = err = rtr = False
            i = 0
            n = len(b)
            while i < n:
                tag = b[i]
                i += 1
                if tag == 0x22:  # field 4, data (length-delimited)
                    ln = b[i]
                    i += 1
                    if ln >= 0x80:
                        ln, i = _varint(b, i - 1)
                    data = b[i:i + ln]
                    i += ln
                    if len(data) != ln:
                        raise _Unusual
                    continue
                if tag & 7 or tag > 0x50:
                    raise _Unusual
                v = b[i]
                i += 1
                if v >= 0x80:
                    v, i = _varint(b, i - 1)
                if tag == 0x08:
                    ident = v
                elif tag == 0x18:
                    dlc = v
                elif tag == 0x50:
                    src = v
                elif tag == 0x10:
                    ext = bool(v)
                elif tag == 0x28:
                    fd = bool(v)
                elif tag == 0x30:
                    brs = bool(v)
                elif tag == 0x38:
                    esi = bool(v)
                elif tag == 0x40:
                    err = bool(v)
                elif tag == 0x48:
                    rtr = bool(v)
                else:
                    raise _Unusual
        except (_Unusual, IndexError):
            return layout.decode_can_frame(b, t_ns, bus)
        frame = new(CanFrame)
        set_t(frame, t_ns)
        set_bus(frame, bus)
        set_id(frame, ident)
        set_data(frame, data)
        set_ext(frame, ext)
        set_dlc(frame, None if dlc == len(data) else dlc)
        set_fd(frame, fd)
        set_brs(frame, brs)
        set_esi(frame, esi)
        set_err(frame, err)
        set_rtr(frame, rtr)
        set_src(frame, src or None)
        return frame

    return decode_can_payload


decode_can_payload = _can_payload_decoder()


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
    index_at: int | None = None  # file offset of its message index records
    index_length: int = 0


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
        self._indexes: dict[int, dict[int, np.ndarray]] | bool | None = False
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
                index_at=min(ci.message_index_offsets.values()) if n_index else None,
                index_length=ci.message_index_length))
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

        def count(data: bytes, where: str) -> None:
            walk = RecordWalk(data)
            for op, off, end, cid, log_time in walk:
                if op == OP_MESSAGE and end - off >= 9 + 22:
                    c = out.get(cid)
                    if c is None:
                        out[cid] = [1, log_time, log_time]
                    else:
                        c[0] += 1
                        c[1] = min(c[1], log_time)
                        c[2] = max(c[2], log_time)
                elif op == OP_CHANNEL:
                    self._channel(data[off + 9:end])
            off, n = walk.stopped_at, len(data)
            if off != n:
                self._problem(f"{where}: records cut off at byte {off} of {n}")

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
        decoders: dict[int, tuple[str, Callable[[bytes, int], object]] | None] = {}
        with open(self.path, "rb") as f:
            if self.loose:
                out: list[Timed] = []
                for off, ln in self.loose:
                    f.seek(off)
                    self._parse_records(f.read(ln), decoders, wanted, lo, hi, out)
                yield _sorted(out)
            for group in self._chunk_groups(lo, hi):
                out = []
                for chunk in group:
                    self._read_chunk(f, chunk, decoders, wanted, lo, hi, out)
                if out:
                    yield _sorted(out)

    def _chunk_groups(self, lo: int, hi: int) -> Iterator[list[_ChunkRef]]:
        """Chunks by start time, those with overlapping time ranges together, within lo..hi."""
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
            yield group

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
            indexes = self._message_indexes(f)
            for group in self._chunk_groups(lo, hi):
                pieces = [(chunk, self._chunk_data(f, chunk)) for chunk in group]
                batch = self._columns([p for p in pieces if p[1] is not None], kinds, wanted,
                                      lo, hi, indexes)
                if batch is not None:
                    yield batch

    def _message_indexes(self, f: io.BufferedReader) -> dict[int, dict[int, np.ndarray]] | None:
        """Per chunk (by offset) and channel: the (log time, offset) pairs of its message
        index, or None when the file has none to trust: they must account for every message
        the statistics count, else the records are walked."""
        if self._indexes is not False:
            return self._indexes
        self._indexes = None
        if not self.report.indexed or self.channel_counts is None or self.loose:
            return None
        out: dict[int, dict[int, np.ndarray]] = {}
        totals: dict[int, int] = {}
        try:
            for chunk in self.chunks:
                if chunk.index_at is None:
                    return None
                f.seek(chunk.index_at)
                raw = f.read(chunk.index_length)
                per_channel: dict[int, np.ndarray] = {}
                off = 0
                while off < len(raw):
                    op, ln = _RECORD_HEAD.unpack_from(raw, off)
                    if op == OP_MESSAGE_INDEX:
                        cid, size = struct.unpack_from("<HI", raw, off + 9)
                        if size % 16 or 15 + size > 9 + ln:
                            return None
                        entries = np.frombuffer(raw, "<u8", size // 8, off + 15).reshape(-1, 2)
                        per_channel[cid] = entries
                        totals[cid] = totals.get(cid, 0) + len(entries)
                    off += 9 + ln
                out[chunk.offset] = per_channel
        except (struct.error, ValueError):
            return None
        if any(totals.get(cid, 0) != n for cid, n in self.channel_counts.items() if n):
            return None
        self._indexes = out
        return out

    def _indexed(self, data: bytes, base: int, stop: int, index: dict[int, np.ndarray],
                 kinds: dict, wanted, lo: int, hi: int, can_offs: list[int],
                 other_offs: list[int]) -> int | None:
        """The wanted messages' offsets from the chunk's message index (checked against the
        records: opcode, channel, log time, length); None if the index does not fit."""
        buf = np.frombuffer(data, np.uint8)
        found = 0
        for cid, entries in index.items():
            kind = kinds.get(cid, False)
            if kind is False:
                kind = kinds[cid] = self._column_kind(cid, wanted)
            if kind is None or not len(entries):
                continue
            t = entries[:, 0]
            at = entries[:, 1][(t >= lo) & (t <= hi)].astype(np.int64) + base
            if len(at) and (at.min() < base or at.max() + _MESSAGE_RECORD_HEAD.size > stop):
                return None
            length = _u64_at(buf, at + 1).astype(np.int64)
            ok = ((buf[at] == OP_MESSAGE) & (buf[at + 9].astype(np.int64)
                                             | buf[at + 10].astype(np.int64) << 8 == cid)
                  & (_u64_at(buf, at + 15) == entries[:, 0][(t >= lo) & (t <= hi)])
                  & (length >= 22) & (at + 9 + length <= stop))
            if not ok.all():
                return None
            (can_offs if kind[0] == "can" else other_offs).extend(at.tolist())
            found += len(at)
        return found

    def _column_kind(self, cid: int, wanted) -> tuple | None:
        """("can", topic, bus index) or ("other", topic, decoder) of a channel; None: skip."""
        dec = self._decoder(cid, wanted)
        if dec is None:
            return None
        topic, fn = dec
        if isinstance(fn, functools.partial) and fn.func is decode_can_payload:
            return "can", topic, fn.keywords["bus"]
        return "other", topic, fn

    def _columns(self, pieces: list[tuple[_ChunkRef | None, bytes]], kinds: dict, wanted,
                 lo: int, hi: int, indexes: dict[int, dict[int, np.ndarray]] | None = None
                 ) -> ColumnBatch | None:
        """Walk the records of the pieces (chunks or loose messages) for the wanted messages'
        offsets, then decode the CAN ones as columns; None if there is nothing."""
        data = b"".join(d for _c, d in pieces)
        can_offs: list[int] = []
        other_offs: list[int] = []
        base = 0
        for chunk, piece in pieces:
            stop = base + len(piece)
            index = indexes.get(chunk.offset) if indexes and chunk is not None else None
            if index is not None:
                n_can, n_other = len(can_offs), len(other_offs)
                if self._indexed(data, base, stop, index, kinds, wanted, lo, hi, can_offs,
                                 other_offs) is not None:
                    base = stop
                    continue
                del can_offs[n_can:], other_offs[n_other:]
            found, off = self._scan(data, base, stop, kinds, wanted, lo, hi, can_offs,
                                    other_offs)
            if chunk is not None and off != stop:
                self._problem(f"chunk at byte {chunk.offset}: records cut off after "
                              f"{found} messages")
            base = stop
        if not can_offs and not other_offs:
            return None
        buf = np.frombuffer(data + bytes(64), np.uint8)
        can_at = np.array(can_offs, np.int64)
        other_at = np.array(other_offs, np.int64)
        every = np.concatenate([can_at, other_at])
        log_time = _u64_at(buf, every + 15).astype(np.int64)  # after op, length, channel, sequence
        order = np.lexsort((every, log_time))
        pos = np.empty(len(every), np.int64)
        pos[order] = np.arange(len(every))
        others: list[tuple[int, Timed]] = []
        decoded = 0
        for k, off in enumerate(other_offs, start=len(can_offs)):
            _op, ln, cid, _seq, t = _MESSAGE_RECORD_HEAD.unpack_from(data, off)
            _kind, topic, fn = kinds[cid]
            try:
                others.append((int(pos[k]), (t, topic, fn(data[off + 31:off + 9 + ln], t))))
                decoded += 1
            except _UNDECODABLE as exc:
                self._undecodable(topic, t, exc)
        can = None
        if can_offs:
            can, fallback = self._can_columns(data, buf, can_at, log_time[:len(can_offs)],
                                              pos[:len(can_offs)], kinds)
            decoded += len(can)
            for k in fallback:  # unusual payloads: the record decoder, one by one
                off = can_offs[k]
                _op, ln, cid, _seq, t = _MESSAGE_RECORD_HEAD.unpack_from(data, off)
                _kind, topic, bus = kinds[cid]
                try:
                    frame = decode_can_payload(data[off + 31:off + 9 + ln], t, bus)
                except _UNDECODABLE as exc:
                    self._undecodable(topic, t, exc)
                    continue
                others.append((int(pos[k]), (t, topic, frame)))
                decoded += 1
            if not len(can):
                can = None
        self.report.messages += decoded
        if can is None and not others:
            return None
        return ColumnBatch(can, others)

    def _can_columns(self, data: bytes, buf: np.ndarray, at: np.ndarray, log_time: np.ndarray,
                     pos: np.ndarray, kinds: dict) -> tuple[CanColumns, list[int]]:
        """Columns of the CAN messages whose records start at ``at``, and the indexes of the
        unusual ones (left out of the columns)."""
        by_time = np.argsort(pos, kind="stable")  # rows in batch order: the decoder's state
        at, log_time, pos = at[by_time], log_time[by_time], pos[by_time]  # needs time order
        cid = buf[at + 9].astype(np.int64) | (buf[at + 10].astype(np.int64) << 8)
        end = at + 9 + _u64_at(buf, at + 1).astype(np.int64)
        cols, unusual = parse_can_payloads(buf, at + 31, end)
        cids = sorted(set(cid.tolist()))
        buses: list[str] = []
        topics: list[str] = []
        lut = np.zeros(max(cids) + 1, np.int64)
        for c in cids:
            _kind, topic, bus = kinds[c]
            lut[c] = len(buses)
            buses.append(bus)
            topics.append(topic)
        keep = np.flatnonzero(~unusual)
        length = cols["length"][keep]
        start = cols["data_start"][keep]
        data8 = buf[start[:, None] + np.arange(8)]
        data8[np.arange(8) >= length[:, None]] = 0
        columns = CanColumns(buses, topics, lut[cid[keep]], log_time[keep], cols["id"][keep],
                             cols["flags"][keep], cols["dlc"][keep], length, start, data8,
                             cols["src"][keep], pos[keep], data)
        return columns, by_time[np.flatnonzero(unusual)].tolist()

    def _scan(self, data: bytes, off: int, stop: int, kinds: dict, wanted, lo: int, hi: int,
              can_offs: list[int], other_offs: list[int]) -> tuple[int, int]:
        """Offsets of the wanted message records in ``data[off:stop]``: (how many, where the
        walk stopped; short of ``stop`` if the run ends mid-record)."""
        can_append, other_append = can_offs.append, other_offs.append
        found = len(can_offs) + len(other_offs)
        walk = RecordWalk(data, off, stop)
        for op, off, end, cid, log_time in walk:
            if op == OP_MESSAGE:
                if lo <= log_time <= hi:
                    kind = kinds.get(cid, False)
                    if kind is False:
                        kind = kinds[cid] = self._column_kind(cid, wanted)
                    if kind is not None:
                        if kind[0] == "can":
                            can_append(off)
                        else:
                            other_append(off)
            elif op == OP_CHANNEL:
                channel = self._channel(data[off + 9:end])
                if channel is not None:
                    kinds.pop(channel.id, None)
        off = walk.stopped_at
        return len(can_offs) + len(other_offs) - found, off

    def _read_chunk(self, f: io.BufferedReader, chunk: _ChunkRef, decoders: dict, wanted,
                    lo: int, hi: int, out: list[Timed]) -> None:
        data = self._chunk_data(f, chunk)
        if data is None:
            return
        before = len(out)
        complete = self._parse_records(data, decoders, wanted, lo, hi, out)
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

    def _parse_records(self, data: bytes, decoders: dict, wanted, lo: int, hi: int,
                       out: list[Timed]) -> bool:
        """Append the messages of a run of records; False if the run ends mid-record."""
        append = out.append
        before = len(out)
        walk = RecordWalk(data)
        for op, off, end, cid, log_time in walk:
            if op == OP_MESSAGE:
                if lo <= log_time <= hi:
                    dec = decoders.get(cid, False)
                    if dec is False:
                        dec = decoders[cid] = self._decoder(cid, wanted)
                    if dec is not None:
                        topic, fn = dec
                        try:
                            append((log_time, topic, fn(data[off + 31:end], log_time)))
                        except _UNDECODABLE as exc:
                            self._undecodable(topic, log_time, exc)
            elif op == OP_CHANNEL:
                channel = self._channel(data[off + 9:end])
                if channel is not None:
                    decoders.pop(channel.id, None)
        self.report.messages += len(out) - before
        return walk.complete

    def _decoder(self, cid: int, wanted) -> tuple[str, Callable[[bytes, int], object]] | None:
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
            return channel.topic, functools.partial(decode_can_payload, bus=bus)
        if kind == "fix" and encoding == "json":
            return channel.topic, decode_fix_message
        if kind != "other" and encoding != ("protobuf" if kind == "can" else "json"):
            def foreign(data: bytes, t: int, encoding: str = encoding) -> object:
                raise layout.UndecodablePayload(f"encoding {encoding!r} where the layout "
                                                "defines another")

            return channel.topic, foreign
        checked = kind in _UNCHECKED_BY_DECODE

        def decode_other(data: bytes, t: int, channel: Channel = channel) -> object:
            record = decode_message(channel, Message(channel_id=channel.id, log_time=t,
                                                    data=data, publish_time=t, sequence=0))
            if checked:  # decoded as (topic, obj): check obj against the layout's schema
                layout.check_payload(kind, record[1])
            return record

        return channel.topic, decode_other


def _u64_at(buf: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Little-endian u64 at each (unaligned) offset of ``buf`` (uint8; must extend 7 bytes
    past the last offset): one gather through a view with a stride of one byte."""
    every_offset = np.ndarray((len(buf) - 7,), "<u8", buffer=buf, strides=(1,))
    return every_offset[at]


def _sorted(batch: list[Timed]) -> list[Timed]:
    for k in range(1, len(batch)):
        if batch[k][0] < batch[k - 1][0]:
            batch.sort(key=itemgetter(0))
            break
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
    "decode_can_payload", "iter_batches", "iter_column_batches", "iter_messages", "iter_timed",
    "recording_span", "topic_matcher",
]
