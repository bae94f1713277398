"""Vector ASC and BLF, PEAK TRC: read with python-can's log readers (``can.LogReader``).

Timestamps come from python-can as float seconds and are rounded to whole microseconds (see
:mod:`vehicle.can_message`), which is exact for these formats (BLF offsets are ns since a start
truncated to ms; ASC and TRC write µs or coarser). ASC is read with absolute timestamps (its
``date`` header plus the relative times). Channels become bus names ``"1"``, ``"2"``… as
python-can numbers them; ``--bus`` overrides.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from pathlib import Path

import can

from replay.importers import ImportOptions, rejected
from vehicle.can_message import bus_of_channel, message_to_frame
from vehicle.records import CanFrame, Diagnostic


def _reader(source: Path, fmt: str) -> can.io.generic.MessageReader:
    if fmt == "asc":
        return can.ASCReader(source, relative_timestamp=False)
    if fmt == "blf":
        return can.BLFReader(source)
    if fmt == "trc":
        return can.TRCReader(source)
    raise ValueError(f"python-can importer does not read {fmt!r}")


def read(source: Path, options: ImportOptions) -> Iterator[CanFrame | Diagnostic]:
    count = 0
    last_t = 0
    try:
        with _reader(source, options.fmt) as reader:
            for msg in reader:
                frame = message_to_frame(msg, options.bus or bus_of_channel(msg.channel, "0"))
                last_t = frame.t_ns
                count += 1
                yield frame
            announced = getattr(reader, "file_size", None)  # BLF header: size at close
            size = source.stat().st_size
            if announced and size < announced:
                # python-can's BLF reader ends quietly at a cut-off container
                yield rejected(last_t, source, None,
                               f"BLF truncated: {size} of {announced} bytes present; "
                               f"kept the {count} frames before the cut")
    except (can.CanError, ValueError, IndexError, KeyError, EOFError, OSError, struct.error,
            zlib.error, can.io.blf.BLFParseError) as exc:
        # python-can's readers cannot resume inside a file: keep what came before
        # struct.error: the file ends inside a header (an empty or cut-off BLF)
        why = "cut short" if isinstance(exc, struct.error) else exc
        yield rejected(last_t, source, None,
                       f"{options.fmt.upper()} unreadable after {count} frames: {why}")
