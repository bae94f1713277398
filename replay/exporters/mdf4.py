"""ASAM MDF4 (``.mf4``) CAN bus logging through python-can's ``MF4Writer`` (asammdf), readable
by asammdf, CANedge's and Vector's tools.

The measurement start (the header's ``start_time``, UTC) is the first frame's whole second, and
each frame's time is written relative to it from the integer host time, so frames read back to
the microsecond (a float of absolute Unix seconds would lose half a microsecond first).
``MF4Writer`` takes its start from the wall clock at construction and subtracts it from every
timestamp; there is no parameter for either, so the two attributes are set after construction
(``header.start_time`` is asammdf's own public field).

``MF4Writer`` hands every frame to asammdf on its own (``MDF.extend`` with one record), and
asammdf's per-call block building is 70 % of the export's time; :class:`_BatchedExtend` collects
those one-record calls and passes them on 10,000 at a time, so python-can still fills every
field (measured with ``python -m benchmarks formats``; the log is in ``benchmarks/README.md``).

Bus names become ``BusChannel`` numbers: a numeric name keeps its number, a named bus takes the
next free number from 1 (CANedge numbers its ports from 1); the result lists the mapping.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from replay.exporters import ExportResult
from replay.reader import iter_timed
from vehicle.can_message import frame_to_message
from vehicle.mdf_support import mf4
from vehicle.records import CanFrame

_NS = 1_000_000_000


def _channel_number(bus: str, taken: dict[str, int]) -> int:
    if bus.isdigit():
        return int(bus)
    used = set(taken.values()) | {int(b) for b in taken if b.isdigit()}
    n = 1
    while n in used:
        n += 1
    return n


class _BatchedExtend:
    """Stands in for the writer's ``MDF`` object: ``extend`` calls are gathered per channel
    group and passed on concatenated; everything else goes to the ``MDF`` itself."""

    def __init__(self, mdf: object, batch: int = 10_000) -> None:
        self._mdf = mdf
        self._batch = batch
        self._pending: dict[int, tuple[list[np.ndarray], list[np.ndarray]]] = {}

    def extend(self, index: int, signals: list[tuple[np.ndarray, None]]) -> None:
        (times, _), (samples, _) = signals
        stamps, records = self._pending.setdefault(index, ([], []))
        stamps.append(times)
        records.append(samples)
        if len(stamps) >= self._batch:
            self._flush(index)

    def _flush(self, index: int) -> None:
        stamps, records = self._pending.pop(index)
        # the records' bytes joined: np.concatenate promotes structured dtypes field by field,
        # 200× slower for 10,000 one-record arrays
        samples = np.frombuffer(b"".join(r.tobytes() for r in records), dtype=records[0].dtype)
        self._mdf.extend(index, [(np.concatenate(stamps), None), (samples, None)])

    def flush(self) -> None:
        for index in sorted(self._pending):
            self._flush(index)

    def __getattr__(self, name: str) -> object:
        return getattr(self._mdf, name)


def export(fmt: str, paths: str | Path | Sequence[str | Path], output: Path,
           result: ExportResult, topics: list[str] | None) -> None:
    MF4Writer = mf4().MF4Writer

    frames = (record for _t, _topic, record in iter_timed(paths, topics or ["/can/*/raw"],
                                                          report=result.report)
              if isinstance(record, CanFrame))
    first = next(frames, None)
    writer = MF4Writer(output)
    batched = writer._mdf = _BatchedExtend(writer._mdf)
    start_ns = (first.t_ns // _NS) * _NS if first is not None else 0
    writer._mdf.header.start_time = datetime.fromtimestamp(start_ns // _NS, UTC)
    writer._start_time = writer.last_timestamp = 0.0  # timestamps below are relative already
    channels: dict[str, int] = {}
    counts: dict[str, int] = {}
    try:
        for frame in itertools.chain([first] if first is not None else [], frames):
            channel = channels.get(frame.bus)
            if channel is None:
                channel = channels[frame.bus] = _channel_number(frame.bus, channels)
            writer.on_message_received(frame_to_message(
                frame, channel=channel, timestamp=(frame.t_ns - start_ns) / _NS))
            counts[frame.bus] = counts.get(frame.bus, 0) + 1
            result.written += 1
    finally:
        batched.flush()
        writer.stop()
    result.details.extend(f"bus {bus}: {counts[bus]} frames as BusChannel {channels[bus]}"
                          for bus in sorted(counts))
    if first is not None:
        start = datetime.fromtimestamp(start_ns // _NS, UTC).isoformat()
        result.details.append(f"measurement start {start}")
