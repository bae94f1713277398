"""CAN exports: candump ``-l`` (written here), Vector ASC and BLF (python-can's writers).

candump is written directly because python-can's ``CanutilsLogWriter`` appends an ``R``/``T``
direction that candump ``-l`` does not write, renames numeric channels to ``canN`` and drops
the error class bits of error frames; the syntax itself is a few lines
(:func:`replay.sinks.candump_frame_text`, shared with the stdout sink).

ASC: python-can writes the header date with millisecond resolution (and without zero-padding
the milliseconds, so ``.042`` becomes ``.42``) but subtracts the exact first timestamp; a marker
event at the first frame's whole second is logged first, so the header is exact and every frame
reads back to the microsecond.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator, Sequence
from pathlib import Path

import can

from replay.exporters import ExportResult
from replay.reader import iter_batches
from replay.sinks import candump_frame_text, candump_stamp
from vehicle.can_message import frame_to_message
from vehicle.records import CanFrame


def _frame_batches(paths: str | Path | Sequence[str | Path], result: ExportResult,
                   topics: list[str] | None) -> Iterator[list[CanFrame]]:
    """The CAN frames to export, a chunk at a time (the reader's batches: frames built in C,
    no generator step per frame)."""
    for batch in iter_batches(paths, topics or ["/can/*/raw"], report=result.report):
        yield [record for _t, _topic, record in batch if isinstance(record, CanFrame)]


def export(fmt: str, paths: str | Path | Sequence[str | Path], output: Path,
           result: ExportResult, topics: list[str] | None) -> None:
    buses: Counter[str] = Counter()
    if fmt == "candump":
        with open(output, "w", encoding="ascii") as f:
            for frames in _frame_batches(paths, result, topics):
                f.write("".join(
                    f"{candump_stamp(frame.t_ns)} {frame.bus} {candump_frame_text(frame)}\n"
                    for frame in frames))
                buses.update(frame.bus for frame in frames)
                result.written += len(frames)
        result.details.extend(f"bus {bus}: {n} frames" for bus, n in sorted(buses.items()))
        return
    channels: dict[str, int] = {}
    writer: can.io.generic.MessageWriter = (
        can.ASCWriter(output) if fmt == "asc" else can.BLFWriter(output))
    try:
        for frames in _frame_batches(paths, result, topics):
            if fmt == "asc" and result.written == 0 and frames:
                writer.log_event("trasse export", float(frames[0].t_ns // 1_000_000_000))
            for frame in frames:
                channel = channels.get(frame.bus)
                if channel is None:
                    channel = channels[frame.bus] = _channel_number(frame.bus, channels)
                writer.on_message_received(
                    frame_to_message(frame, channel=channel, timestamp=frame.t_ns / 1e9))
            buses.update(frame.bus for frame in frames)
            result.written += len(frames)
    finally:
        writer.stop()
    # python-can numbers channels from 0 in memory and from 1 in the file
    result.details.extend(f"bus {bus}: {buses[bus]} frames as channel {channels[bus] + 1}"
                          for bus in sorted(buses))


def _channel_number(bus: str, taken: dict[str, int]) -> int:
    """Numeric bus names keep their number; named buses get the next free ones."""
    if bus.isdigit():
        return int(bus)
    used = set(taken.values())
    n = 0
    while n in used or str(n) in taken:
        n += 1
    return n
