"""Where a recording goes: one MCAP file, or a directory of files rotated by size and duration.

Rotation happens in the recorder's single writer thread between two records, so every record
lands in exactly one file: no gap and no duplicate at a boundary. A record is placed by
arrival at the writer: a frame from a slower source with a host time a few milliseconds before
the boundary may open the next file, so neighbouring files' time ranges can overlap slightly,
never miss anything. File names start with the UTC start time (fixed width), so sorting names
sorts files by start time; a sequence number breaks ties and shows the order of one run.

Disk full (``ENOSPC``/``EDQUOT``): the current file is cut back to the end of its last
complete chunk and closed with a data-end record and footer, so it stays a valid MCAP file
readable by every stock tool; then :class:`DiskFullError` tells the recorder to stop.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import errno
import json
import math
import os
import struct
from collections.abc import Callable
from pathlib import Path

from mcap.opcode import Opcode

from vehicle import layout
from vehicle.errors import RecordingError
from vehicle.recording import DEFAULT_CHUNK_SIZE, RecordingMetadata, RecordingWriter
from vehicle.records import CanFrame

#: directory mode without explicit limits
DEFAULT_ROTATE_BYTES = 256 * 1024 * 1024
DEFAULT_ROTATE_SECONDS = 600.0
FILE_SUFFIX = ".mcap"
_MAGIC = b"\x89MCAP0\r\n"
_NO_SPACE = {errno.ENOSPC, errno.EDQUOT}
_SIZE_CHECK_EVERY = 64  # records between file size checks
# layout.encode_json's settings; json.dumps with options builds an encoder per call
_JSON = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode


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
        self._bytes_closed = 0  # bytes of files already finished
        self.closed = False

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
        self._file_start_ns = start_ns
        self._good_offset = self._tell()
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

    def _due(self, t_ns: int) -> bool:
        if self.rotate_ns is not None and t_ns - self._file_start_ns >= self.rotate_ns:
            return True
        if self.rotate_bytes is None:
            return False
        self._size_check_countdown -= 1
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
        self._dirty = False

    def close(self) -> None:
        if self.closed:
            return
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
        valid = _seal_after_failure(writer, path, self._good_offset)
        state = (f"the file was cut back to its last complete chunk ({self._good_offset} "
                 f"bytes) and closed as a valid MCAP file" if valid else
                 f"the file could not be closed properly; run `trasse recover {path}`")
        if exc.errno in _NO_SPACE:
            return DiskFullError(f"{path}: disk full ({exc.strerror}): recording stopped; "
                                 f"{state}")
        return RecordingError(f"{path}: write failed ({exc.strerror or exc}): recording "
                              f"stopped; {state}")


def _seal_after_failure(writer: RecordingWriter | None, path: Path, good_offset: int) -> bool:
    """Truncate ``path`` to ``good_offset`` and append DataEnd + Footer + magic.

    Written by hand because mcap's Writer cannot finish a file after a failed write (its
    chunk state is half-updated). A footer without summary is valid MCAP: readers then scan
    the data section, which holds only complete chunks. Truncating first frees the bytes of
    the partial chunk, so the 50-byte tail fits even on a full disk (it also fits in the
    last, partly used file-system block in nearly every case).
    """
    stream = getattr(writer, "_stream", None)
    if stream is not None:
        # the buffered tail that failed to write is exactly what is cut off below
        with contextlib.suppress(OSError):
            stream.close()
    try:
        with open(path, "r+b") as f:
            good_offset = min(good_offset, os.fstat(f.fileno()).st_size)
            f.truncate(good_offset)
            f.seek(good_offset)
            data_end = struct.pack("<BQI", Opcode.DATA_END, 4, 0)
            footer = struct.pack("<BQQQI", Opcode.FOOTER, 20, 0, 0, 0)
            f.write(data_end + footer + _MAGIC)
            f.flush()
            os.fsync(f.fileno())
        return True
    except OSError:
        return False
