"""Where a recording goes: one MCAP file, or a directory of files rotated by size and duration.

Rotation happens in the recorder's single writer thread between two records, so every record
lands in exactly one file: no gap and no duplicate at a boundary. A record is placed by
arrival at the writer: a frame from a slower source with a host time a few milliseconds before
the boundary may open the next file, so neighbouring files' time ranges can overlap slightly,
never miss anything. File names start with the UTC start time (fixed width), so sorting names
sorts files by start time; a sequence number breaks ties and shows the order of one run.

Disk full (``ENOSPC``/``EDQUOT``): the current file is cut back to the end of its last
complete chunk and closed with a data-end record and footer, so it stays a valid MCAP file
readable by every stock tool; then :class:`DiskFullError` tells the recorder to stop. When even
the 50-byte footer does not fit (the last chunk ended on a block boundary of a completely full
file system), the file is cut back by one more flushed chunk (never more: the chunks are the
data), and the error says how many messages and bytes were given up and how many kept.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import errno
import json
import math
import os
import struct
import sys
from array import array
from collections.abc import Callable
from itertools import accumulate, pairwise
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mcap.opcode import Opcode
from mcap.records import MessageIndex

from vehicle import layout
from vehicle.errors import RecordingError
from vehicle.mcap_walk import MCAP_MAGIC as _MAGIC
from vehicle.recording import DEFAULT_CHUNK_SIZE, RecordingMetadata, RecordingWriter
from vehicle.records import CanFrame

if TYPE_CHECKING:
    from logger.can_source import CanRow

from vehicle import _canwire  # write_can_rows' per-frame loop, compiled (pip install builds it)

#: directory mode without explicit limits
DEFAULT_ROTATE_BYTES = 256 * 1024 * 1024
DEFAULT_ROTATE_SECONDS = 600.0
FILE_SUFFIX = ".mcap"
_NO_SPACE = {errno.ENOSPC, errno.EDQUOT}
_SIZE_CHECK_EVERY = 64  # records between file size checks
#: complete chunk ends a footer may fall back to when the last has no room: the last and the
#: one before it, so that at most one complete chunk is ever given up (cutting one frees its
#: blocks or leaves room in its block; where even that does not help, `trasse recover` can
#: still read the chunks kept, rather than a seal cutting more of them for nothing)
_CHUNK_ENDS_KEPT = 2
# layout.encode_json's settings; json.dumps with options builds an encoder per call
_JSON = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode
_MESSAGE_HEAD = struct.Struct("<BQHIQQ").pack  # MCAP Message record: opcode, length, channel,
_MESSAGE_FIXED = 22  # sequence, log time, publish time; then the data (2+4+8+8 = 22 bytes)


class _PackedMessageIndex(MessageIndex):
    """A chunk's message index of one channel kept as packed (log time, offset) pairs and
    written in one piece (mcap's ``MessageIndex.write`` makes two writes per message: 6 % of
    the logger's CPU)."""

    def __init__(self, previous: MessageIndex | None, channel_id: int) -> None:
        super().__init__(channel_id=channel_id,
                         records=list(previous.records) if previous is not None else [])
        self.pairs = bytearray()  # little-endian u64 pairs

    def add(self, times: list[int], base: int, sizes: list[int]) -> None:
        pairs = array("Q", [0]) * (2 * len(times))
        pairs[0::2] = array("Q", times)
        pairs[1::2] = array("Q", accumulate(sizes[:-1], initial=base))
        if sys.byteorder != "little":
            pairs.byteswap()
        self.pairs += pairs.tobytes()

    def write(self, stream: Any) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16 + len(self.pairs))
        for timestamp, offset in self.records:
            stream.write8(timestamp)
            stream.write8(offset)
        stream.write(bytes(self.pairs))
        stream.finish_record()


class _BatchAppender:
    """Many messages of one channel into the open chunk of mcap's ``Writer`` at once.

    mcap's ``add_message`` builds a record object and makes five small writes per message,
    which was a third of the logger's per-frame CPU (``benchmarks/README.md``); the library
    has no batch form. This appends the records of a batch as one write to the same chunk
    builder and updates the same message index and statistics, so the file is exactly
    what ``add_message`` would have written. Without those internals (another mcap
    version) it falls back to ``add_message``.
    """

    def __init__(self, writer: Any) -> None:
        self._writer = writer
        self._chunk = getattr(writer, "_Writer__chunk_builder", None)
        self._stats = getattr(writer, "_Writer__statistics", None)
        self._maybe_finalize = getattr(writer, "_Writer__maybe_finalize_chunk", None)
        self.fast = (self._chunk is not None and self._stats is not None
                     and self._maybe_finalize is not None
                     and hasattr(self._chunk, "record_writer")
                     and hasattr(self._chunk, "message_indices"))

    @property
    def offset(self) -> int:
        """Where the next record starts in the open chunk."""
        return self._chunk.record_writer.count

    def append_packed(self, channel_id: int, records: bytes, pairs: bytes, t_min: int,
                      t_max: int) -> None:
        """Records encoded by ``vehicle._canwire`` with their index pairs (offsets from
        :attr:`offset`)."""
        entry = self._account(channel_id, len(pairs) // 16, t_min, t_max)
        entry.pairs += pairs
        self._chunk.record_writer.write(records)
        self._maybe_finalize()

    def append(self, channel_id: int, records: list[bytes], times: list[int],
               sizes: list[int]) -> None:
        """``records``: the Message records' bytes in order; ``times``: their log times;
        ``sizes``: their sizes in bytes."""
        entry = self._account(channel_id, len(times), min(times), max(times))
        entry.add(times, self._chunk.record_writer.count, sizes)
        self._chunk.record_writer.write(b"".join(records))
        self._maybe_finalize()

    def _account(self, channel_id: int, n: int, t_min: int, t_max: int
                 ) -> _PackedMessageIndex:
        """Statistics and chunk times as ``add_message`` keeps them; the channel's index."""
        chunk, stats = self._chunk, self._stats
        if stats.message_count == 0:
            stats.message_start_time = t_min
        else:
            stats.message_start_time = min(t_min, stats.message_start_time)
        stats.message_end_time = max(t_max, stats.message_end_time)
        stats.channel_message_counts[channel_id] += n
        stats.message_count += n
        if chunk.num_messages == 0:
            chunk.message_start_time = t_min
        else:
            chunk.message_start_time = min(chunk.message_start_time, t_min)
        chunk.message_end_time = max(chunk.message_end_time, t_max)
        entry = chunk.message_indices.get(channel_id)
        if not isinstance(entry, _PackedMessageIndex):
            entry = chunk.message_indices[channel_id] = _PackedMessageIndex(entry, channel_id)
        chunk.num_messages += n
        return entry

    def append_slow(self, channel_id: int, messages: list[tuple[int, int, bytes]]) -> None:
        add = self._writer.add_message
        for t_ns, publish_ns, data in messages:
            add(channel_id, log_time=t_ns, data=data, publish_time=publish_ns)


class DiskFullError(RecordingError):
    """The file system is full; the file named in the message was closed and is valid."""


def is_directory_target(target: str | os.PathLike[str]) -> bool:
    """``-o DIR`` rotates; ``-o FILE.mcap`` writes one file."""
    path = Path(target)
    return path.is_dir() or path.suffix != FILE_SUFFIX


def file_name(start_ns: int, sequence: int, prefix: str = "trasse") -> str:
    """``trasse-20261213T074012.345Z-0001.mcap``: sorts by start time."""
    start = dt.datetime.fromtimestamp(start_ns / 1e9, dt.UTC)
    return (f"{prefix}-{start:%Y%m%dT%H%M%S}.{start.microsecond // 1000:03d}Z-"
            f"{sequence:04d}{FILE_SUFFIX}")


class RecordingOutput:
    """Writes records to the current file and opens the next one when a limit is reached.

    ``metadata_for(index)`` gives each file's metadata (the recorder adds the file index and
    the recording id, so split files can be put back together).
    """

    def __init__(
        self,
        target: str | os.PathLike[str],
        metadata_for: Callable[[int], RecordingMetadata],
        *,
        rotate_bytes: int | None = None,
        rotate_seconds: float | None = None,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        replace: bool = False,
    ) -> None:
        self.target = Path(target)
        self.replace = replace  # single file: an existing one only with --force
        self.rotating = is_directory_target(self.target)
        if not self.rotating and (rotate_bytes or rotate_seconds):
            raise RecordingError(f"{self.target}: rotation needs a directory as output "
                                 f"(-o DIR), not a single .mcap file")
        if self.rotating and rotate_bytes is None and rotate_seconds is None:
            rotate_bytes, rotate_seconds = DEFAULT_ROTATE_BYTES, DEFAULT_ROTATE_SECONDS
        if rotate_bytes is not None and rotate_bytes <= 0:
            raise RecordingError(f"rotation size must be > 0 bytes, not {rotate_bytes}")
        if rotate_seconds is not None and rotate_seconds <= 0:
            raise RecordingError(f"rotation duration must be > 0 s, not {rotate_seconds}")
        self.rotate_bytes = rotate_bytes
        self.rotate_ns = None if rotate_seconds is None else int(rotate_seconds * 1e9)
        self.chunk_size = min(chunk_size, rotate_bytes // 4) if rotate_bytes else chunk_size
        self._metadata_for = metadata_for
        self.files: list[Path] = []
        self.writer: RecordingWriter | None = None
        self._file_start_ns = 0
        self._good_offset = 0  # end of the last complete chunk of the current file
        #: (offset, messages before it) of the last few complete chunk ends, oldest first (the
        #: header's end while it is among them); the last is ``_good_offset``
        self._chunk_ends: list[tuple[int, int]] = []
        self._bytes_closed = 0  # bytes of files already finished
        self.closed = False
        #: called before a file is finished (rotation, close): the recorder writes the
        #: signals it still holds, so they land in the file of their frames
        self.before_finish: Callable[[], None] | None = None

    # ----------------------------------------------------------------- files

    @property
    def current_path(self) -> Path | None:
        return self.files[-1] if self.writer is not None and self.files else None

    @property
    def current_bytes(self) -> int:
        return self._good_offset if self.writer is not None else 0

    @property
    def bytes_written(self) -> int:
        """Bytes handed to the OS so far, all files."""
        return self._bytes_closed + self.current_bytes

    def open_next(self, start_ns: int) -> Path:
        """Finish the current file (if any) and start the next one at host time ``start_ns``."""
        if self.writer is not None and self.before_finish is not None:
            self.before_finish()
        self._finish_current()
        replace = False
        if self.rotating:
            self.target.mkdir(parents=True, exist_ok=True)
            path = self._free_name(start_ns, len(self.files) + 1)
        else:
            replace = self.replace
            if self.files:
                raise RecordingError(f"{self.target}: a single-file output cannot start a new "
                                     f"file; give a directory to rotate")
            self.target.parent.mkdir(parents=True, exist_ok=True)
            path = self.target
        try:
            self.writer = RecordingWriter(path, self._metadata_for(len(self.files)),
                                          chunk_size=self.chunk_size,
                                          flush_interval_s=None, replace=replace)
            self.writer.flush()
        except OSError as exc:
            raise self._os_error(exc, path) from exc
        self.files.append(path)
        self._can_topics: dict[str, str] = {}  # channels are registered per file
        self._signal_topics: dict[str, str] = {}
        self._raw_channels: dict[str, int] = {}
        self._signal_channels: dict[str, int] = {}
        self._appender = _BatchAppender(self.writer._writer)
        self._file_start_ns = start_ns
        self._good_offset = self._tell()
        self._chunk_ends = [(self._good_offset, 0)]
        self._dirty = False
        self._size_check_countdown = _SIZE_CHECK_EVERY
        return path

    def _free_name(self, start_ns: int, sequence: int) -> Path:
        """The file's name in the directory; never an existing file's (another run's file
        that started in the same millisecond gets ``_2``, ``_3``… after its sequence, which
        sort after it: ``_`` sorts after ``.``)."""
        name = file_name(start_ns, sequence)
        path = self.target / name
        n = 1
        while path.exists() or path.is_symlink():
            n += 1
            path = self.target / f"{name.removesuffix(FILE_SUFFIX)}_{n}{FILE_SUFFIX}"
        return path

    def _due(self, t_ns: int, records: int = 1) -> bool:
        if self.rotate_ns is not None and t_ns - self._file_start_ns >= self.rotate_ns:
            return True
        if self.rotate_bytes is None:
            return False
        self._size_check_countdown -= records
        if self._size_check_countdown > 0:
            return False
        self._size_check_countdown = _SIZE_CHECK_EVERY  # tell() is a system call
        return self._tell() >= self.rotate_bytes

    # ----------------------------------------------------------------- writing

    def write(self, record: object, t_ns: int) -> None:
        """Write one record (host time ``t_ns``), rotating first when a limit is reached."""
        if self.writer is None or (self.rotating and self._due(t_ns)):
            self.open_next(t_ns)
        try:
            if type(record) is CanFrame:
                # the hot path (tens of thousands a second): same bytes as write_can, minus
                # its per-frame topic formatting and dispatch
                topic = self._can_topics.get(record.bus)
                if topic is None:
                    topic = self._can_topics[record.bus] = layout.can_raw_topic(record.bus)
                    self.writer.channel_id(topic, {"bus": record.bus})  # type: ignore[union-attr]
                self.writer.write_raw(topic, layout.encode_can_frame(record),  # type: ignore
                                      t_ns, record.source_ts_ns)
            else:
                self.writer.write(record)  # type: ignore[union-attr]
        except OSError as exc:
            raise self._disk_error(exc) from exc
        self._dirty = True

    def write_can_rows(self, bus: str, rows: list[CanRow]) -> None:
        """A batch of received frames of one bus to ``/can/<bus>/raw`` (the hot path).

        Per frame only the ``trasse.CanFrame`` bytes and the Message record's header, encoded
        by ``vehicle/_canwire.c``; the records go into the chunk as one write.
        """
        if not rows:
            return
        t_first = rows[0][0]
        if self.writer is None or (self.rotating and self._due(t_first, len(rows))):
            self.open_next(t_first)
        try:
            channel_id = self._raw_channels.get(bus)
            if channel_id is None:
                channel_id = self._raw_channels[bus] = self.writer.channel_id(  # type: ignore
                    layout.can_raw_topic(bus), {"bus": bus})
            fast = self._appender.fast
            records_blob, pairs, t_min, t_max = _canwire.encode_can_records(
                rows, channel_id, self._appender.offset if fast else 0)
            if fast:
                self.writer.message_count += len(rows)  # type: ignore[union-attr]
                self._appender.append_packed(channel_id, records_blob, pairs, t_min, t_max)
            else:  # mcap's writer without the internals: through add_message
                starts = struct.unpack(f"<{2 * len(rows)}Q", pairs)[1::2]
                sizes = [b - a for a, b in pairwise([*starts, len(records_blob)])]
                self._append(channel_id, [records_blob], [row[0] for row in rows], sizes)
        except OSError as exc:
            raise self._disk_error(exc) from exc
        self._dirty = True

    def write_signal_rows(self, bus: str, messages: list[tuple[int, int, bytes]]) -> None:
        """Encoded ``/can/<bus>/signals`` messages ((log time, publish time, JSON bytes)) of
        one batch, in one append like :meth:`write_can_rows`."""
        if not messages:
            return
        if self.writer is None:
            self.open_next(messages[0][0])
        try:
            channel_id = self._signal_channels.get(bus)
            if channel_id is None:
                channel_id = self._signal_channels[bus] = self.writer.channel_id(  # type: ignore
                    layout.can_signals_topic(bus), {"bus": bus})
            head_pack = _MESSAGE_HEAD
            records: list[bytes] = []
            sizes: list[int] = []
            add, size_of = records.extend, sizes.append
            for t_ns, publish_ns, data in messages:
                size = _MESSAGE_FIXED + len(data)
                add((head_pack(5, size, channel_id, 0, t_ns, publish_ns), data))
                size_of(9 + size)
            self._append(channel_id, records, [m[0] for m in messages], sizes)
        except OSError as exc:
            raise self._disk_error(exc) from exc
        self._dirty = True

    def _append(self, channel_id: int, records: list[bytes], times: list[int],
                sizes: list[int]) -> None:
        self.writer.message_count += len(times)  # type: ignore[union-attr]
        if self._appender.fast:
            self._appender.append(channel_id, records, times, sizes)
            return
        blob, offset, messages = b"".join(records), 0, []  # the slow way: split them again
        for t_ns, size in zip(times, sizes, strict=True):
            publish = struct.unpack_from("<Q", blob, offset + 23)[0]
            messages.append((t_ns, publish, blob[offset + 9 + _MESSAGE_FIXED:offset + size]))
            offset += size
        self._appender.append_slow(channel_id, messages)

    def write_signals(self, frame: CanFrame, message: str, signals: dict) -> None:
        """``/can/<bus>/signals`` as ``write_can_signals`` writes it, with a reused encoder."""
        topic = self._signal_topics.get(frame.bus)
        try:
            if topic is None:
                topic = self._signal_topics[frame.bus] = layout.can_signals_topic(frame.bus)
                self.writer.channel_id(topic, {"bus": frame.bus})  # type: ignore[union-attr]
            try:
                data = _JSON({"id": frame.arbitration_id, "message": message,
                              "signals": signals})
            except ValueError:  # a NaN/inf IEEE-float signal: JSON has no such number
                data = _JSON({"id": frame.arbitration_id, "message": message, "signals": {
                    k: v if math.isfinite(v) else None for k, v in signals.items()}})
            self.writer.write_raw(topic, data.encode(), frame.t_ns,  # type: ignore[union-attr]
                                  frame.source_ts_ns)
        except OSError as exc:
            raise self._disk_error(exc) from exc

    def flush(self) -> None:
        """Close the open chunk and hand it to the OS (bounded data at risk)."""
        if self.writer is None or not self._dirty:
            return
        try:
            self.writer.flush()
        except OSError as exc:
            raise self._disk_error(exc) from exc
        self._good_offset = self._tell()
        if self._good_offset != self._chunk_ends[-1][0]:
            self._chunk_ends.append((self._good_offset, self.writer.message_count))
            del self._chunk_ends[:-_CHUNK_ENDS_KEPT]
        self._dirty = False

    def close(self) -> None:
        if self.closed:
            return
        if self.writer is not None and self.before_finish is not None:
            self.before_finish()
        self.closed = True
        self._finish_current()

    # ----------------------------------------------------------------- internals

    def _tell(self) -> int:
        return self.writer._stream.tell() if self.writer is not None else 0

    def _finish_current(self) -> None:
        if self.writer is None:
            return
        writer, self.writer = self.writer, None
        try:
            writer.close()
        except OSError as exc:
            self.writer = writer
            raise self._disk_error(exc) from exc
        self._bytes_closed += self.files[-1].stat().st_size

    def _os_error(self, exc: OSError, path: Path) -> RecordingError:
        if exc.errno in _NO_SPACE:
            return DiskFullError(f"{path}: disk full ({exc.strerror}); no file could be started")
        return RecordingError(f"{path}: cannot write: {exc.strerror or exc}")

    def _disk_error(self, exc: OSError) -> RecordingError:
        """Leave the current file valid after a failed write, and say what happened."""
        path = self.files[-1]
        writer, self.writer = self.writer, None
        self.closed = True
        ends = [offset for offset, _ in self._chunk_ends]
        sealed_at, size = _seal_after_failure(writer, path, ends)
        if sealed_at is None and size is not None and size < self._good_offset:
            state = (f"no footer fit even after cutting it back to {size} bytes (complete "
                     f"chunks of {self._good_offset - size} bytes given up); run "
                     f"`trasse recover {path}`")
        elif sealed_at is None:
            state = f"the file could not be closed properly; run `trasse recover {path}`"
        elif sealed_at >= self._good_offset:
            state = (f"the file was cut back to its last complete chunk ({sealed_at} bytes) "
                     f"and closed as a valid MCAP file")
        else:
            kept = max(n for offset, n in self._chunk_ends if offset <= sealed_at)
            lost = self._chunk_ends[-1][1] - kept
            state = (f"its footer did not fit after the last complete chunk, so the file was "
                     f"cut back further to {sealed_at} bytes, giving up {lost} messages of "
                     f"complete chunks ({self._good_offset - sealed_at} bytes), keeping {kept} "
                     f"messages, and closed as a valid MCAP file")
        if exc.errno in _NO_SPACE:
            return DiskFullError(f"{path}: disk full ({exc.strerror}): recording stopped; "
                                 f"{state}")
        return RecordingError(f"{path}: write failed ({exc.strerror or exc}): recording "
                              f"stopped; {state}")


def _seal_after_failure(writer: RecordingWriter | None, path: Path, ends: list[int]
                        ) -> tuple[int | None, int | None]:
    """Close ``path`` as a valid MCAP file: truncate it to the last of ``ends`` (complete
    chunk ends, oldest first) and append DataEnd + Footer + magic. Returns the offset it was
    cut to (None: no footer could be written) and where the file was last cut (None: never).

    Written by hand because mcap's Writer cannot finish a file after a failed write (its
    chunk state is half-updated). A footer without summary is valid MCAP: readers then scan
    the data section, which holds only complete chunks. Truncating first frees the bytes of
    the partial chunk, so the 50-byte tail nearly always fits; when it does not (the last
    chunk ended on a block boundary and the file system is full, nothing to cut), each earlier
    end is tried in turn: cutting a complete chunk frees its blocks or leaves room in its
    block. A short write is completed; a failed one is retried from the next earlier end, and
    when none is left the file is cut back to the last one tried (no half-written tail).
    """
    stream = getattr(writer, "_stream", None)
    if stream is not None:
        # the buffered tail that failed to write is exactly what is cut off below
        with contextlib.suppress(OSError):
            stream.close()
    tail = (struct.pack("<BQI", Opcode.DATA_END, 4, 0)
            + struct.pack("<BQQQI", Opcode.FOOTER, 20, 0, 0, 0) + _MAGIC)
    try:
        fd = os.open(path, os.O_RDWR)
    except OSError:
        return None, None
    cut: int | None = None
    try:
        size = os.fstat(fd).st_size
        for end in reversed(ends):
            end = min(end, size)
            try:
                os.ftruncate(fd, end)
                size = cut = end
                written = 0
                while written < len(tail):  # a short write near a full block: the rest
                    written += os.pwrite(fd, tail[written:], end + written)
                os.fsync(fd)
                return end, cut
            except OSError as exc:
                if exc.errno not in _NO_SPACE:
                    break
        if cut is not None:  # no half-written tail for `trasse recover` to skip
            with contextlib.suppress(OSError):
                os.ftruncate(fd, cut)
        return None, cut
    finally:
        os.close(fd)
