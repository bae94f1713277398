"""Raw CAN frames of one replay batch as numpy columns: the matcher's file path.

Building a :class:`~vehicle.records.CanFrame` per message costs about as much as everything the
matcher then does with it; reading a file for the matcher therefore keeps the frames of one
chunk as arrays (:class:`CanColumns`) and decodes the ``trasse.CanFrame`` protobuf of all of them
at once (:func:`parse_can_payloads`: the C decoder of :func:`vehicle.layout.decode_can_frame`
run over every message). Nothing here changes what is read: a frame rebuilt from its columns
(:meth:`CanColumns.frame`) equals the one the record reader makes, and every payload the
column decoder calls unusual goes through the record reader's decoder itself.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from vehicle import _canwire
from vehicle.records import CanFrame

__all__ = ["CanColumns", "ColumnBatch", "parse_can_payloads"]

I64 = NDArray[np.int64]
#: bit flags of :attr:`CanColumns.flags`
EXTENDED, FD, BRS, ESI, ERROR_FRAME, REMOTE = 1, 2, 4, 8, 16, 32


@dataclass
class CanColumns:
    """Frames as arrays (one row per frame). ``pos`` orders rows within their batch.

    ``data8`` holds the first 8 payload bytes zero-padded (what classic CAN signals are
    extracted from); the full payload is ``buf[data_start:data_start+length]``.
    """

    buses: list[str]
    topics: list[str]  # the raw topic of each bus (same index)
    bus: I64  # index into buses and topics
    t_ns: I64
    arbitration_id: I64
    flags: NDArray[np.uint8]
    dlc: I64  # the protobuf dlc field (0 when absent)
    length: I64  # payload bytes
    data_start: I64
    data8: NDArray[np.uint8]  # (rows, 8)
    source_ts_ns: NDArray[np.uint64]  # 0 = none
    pos: I64
    buf: bytes = b""

    def __len__(self) -> int:
        return len(self.t_ns)

    def payload(self, i: int) -> bytes:
        start = int(self.data_start[i])
        return self.buf[start:start + int(self.length[i])]

    def frame(self, i: int) -> CanFrame:
        """Row ``i`` as the record reader would have built it."""
        data = self.payload(i)
        flags = int(self.flags[i])
        dlc = int(self.dlc[i])
        src = int(self.source_ts_ns[i])
        return CanFrame(int(self.t_ns[i]), self.buses[int(self.bus[i])],
                        int(self.arbitration_id[i]), data, bool(flags & EXTENDED),
                        None if dlc == len(data) else dlc, bool(flags & FD), bool(flags & BRS),
                        bool(flags & ESI), bool(flags & ERROR_FRAME), bool(flags & REMOTE),
                        src or None)

    @classmethod
    def from_frames(cls, frames: list[CanFrame], pos: Iterable[int],
                    topics: Iterable[str] | None = None) -> CanColumns:
        """Columns of frames that exist already (live batches, merged files)."""
        buses: dict[str, int] = {}
        topic_of: dict[str, str] = {}
        for f, topic in zip(frames, topics or (None,) * len(frames), strict=True):
            buses.setdefault(f.bus, len(buses))
            topic_of.setdefault(f.bus, topic or f"/can/{f.bus}/raw")
        n = len(frames)
        data = b"".join(f.data for f in frames)
        lengths = np.fromiter((len(f.data) for f in frames), np.int64, n)
        starts = np.zeros(n, np.int64)
        if n:
            np.cumsum(lengths[:-1], out=starts[1:])
        flags = np.fromiter(
            ((EXTENDED * f.is_extended) | (FD * f.is_fd) | (BRS * f.bitrate_switch)
             | (ESI * f.error_state_indicator) | (ERROR_FRAME * f.is_error_frame)
             | (REMOTE * f.is_remote) for f in frames), np.uint8, n)
        return cls(
            buses=list(buses), topics=[topic_of[b] for b in buses],
            bus=np.fromiter((buses[f.bus] for f in frames), np.int64, n),
            t_ns=np.fromiter((f.t_ns for f in frames), np.int64, n),
            arbitration_id=np.fromiter((f.arbitration_id for f in frames), np.int64, n),
            flags=flags,
            dlc=np.fromiter((f.length for f in frames), np.int64, n),
            length=lengths, data_start=starts,
            data8=_first8(np.frombuffer(data + bytes(8), np.uint8), starts, lengths),
            source_ts_ns=np.fromiter((f.source_ts_ns or 0 for f in frames), np.uint64, n),
            pos=np.fromiter(pos, np.int64, n), buf=data)


def _first8(buf: NDArray[np.uint8], starts: I64, lengths: I64) -> NDArray[np.uint8]:
    """(rows, 8): the first 8 bytes of each payload, zero beyond its length (``buf`` must
    extend 8 bytes past the last payload)."""
    k = np.arange(8)
    out = buf[starts[:, None] + k]
    out[k >= lengths[:, None]] = 0
    return out


def parse_can_payloads(buf: bytes | NDArray[np.uint8], start: I64, end: I64
                       ) -> tuple[dict[str, I64], NDArray[np.bool_]]:
    """Decode the ``trasse.CanFrame`` payloads ``buf[start:end]`` all at once, in C (the one
    decoder, ``vehicle/_canwire.c``; a repeated field: the last wins).

    Returns the columns (``id``, ``dlc``, ``src``, ``flags``, ``data_start``, ``length``,
    ``data8``: the first 8 payload bytes zero-padded, rows × 8) and a mask of *unusual*
    payloads (unknown field, wire type or truncation) that the caller must decode one by one
    with :func:`vehicle.layout.decode_can_frame`.
    """
    start = np.ascontiguousarray(start, np.int64)
    end = np.ascontiguousarray(end, np.int64)
    n = len(start)
    # every row of every column is written by decode_columns (data8 zero-padded there)
    cols = {name: np.empty(n, np.int64) for name in ("id", "dlc", "data_start", "length")}
    cols["src"] = np.empty(n, np.uint64)
    cols["flags"] = np.empty(n, np.uint8)
    cols["data8"] = np.empty((n, 8), np.uint8)
    unusual = np.empty(n, np.uint8)
    _canwire.decode_columns(buf, start, end, cols["id"], cols["dlc"], cols["src"],
                            cols["flags"], cols["data_start"], cols["length"], unusual,
                            cols["data8"])
    return cols, unusual.view(np.bool_)


@dataclass
class ColumnBatch:
    """One replay batch for the matcher: its CAN frames as columns, everything else as
    ``(pos, (log_time, topic, record))``. Order all of it by ``pos``."""

    can: CanColumns | None
    others: list[tuple[int, tuple[int, str, object]]] = field(default_factory=list)

    def __len__(self) -> int:
        return (len(self.can) if self.can is not None else 0) + len(self.others)

    def timed(self) -> list[tuple[int, str, object]]:
        """The batch as the record reader yields it: (log_time, topic, record) in time order."""
        rows: list[tuple[int, tuple[int, str, object]]] = list(self.others)
        can = self.can
        if can is not None:
            topics = can.topics
            for i in range(len(can)):
                frame = can.frame(i)
                rows.append((int(can.pos[i]), (frame.t_ns, topics[int(can.bus[i])], frame)))
        rows.sort(key=_first)
        return [r for _p, r in rows]

    @classmethod
    def from_timed(cls, batch: Iterable[tuple[int, str, object]]) -> ColumnBatch:
        """Columns of an already decoded batch (merged files; tests)."""
        frames: list[CanFrame] = []
        pos: list[int] = []
        topics: list[str] = []
        others = []
        for k, item in enumerate(batch):
            if isinstance(item[2], CanFrame):
                frames.append(item[2])
                pos.append(k)
                topics.append(item[1])
            else:
                others.append((k, item))
        return cls(CanColumns.from_frames(frames, pos, topics) if frames else None, others)

    @classmethod
    def from_records(cls, records: Iterable[object],
                     t_of: Callable[[object], int | None] = lambda r: getattr(r, "t_ns", None)
                     ) -> ColumnBatch:
        """Columns of plain records in the given order (live batches)."""
        return cls.from_timed((t_of(r), None, r) for r in records)


def _first(row: tuple[int, object]) -> int:
    return row[0]
