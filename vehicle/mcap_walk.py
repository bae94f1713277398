"""The one walk over a run of MCAP records in memory (a decompressed chunk, a loose message).

Replay's reader (decoding, counting, the column fast path) and recovery's loss count all step
through records by their length prefixes; they differ only in what they do with each record.
Written by hand because the ``mcap`` library's ``StreamReader`` builds a Python object for
every record and stops at the first damaged one, and the reader's fast paths need neither: they
need the opcode, where the record is, and for a message its channel id and log time, read in
one ``unpack_from`` (opcode, length, channel id, sequence, log time: 23 bytes).
"""

from __future__ import annotations

import struct
from collections.abc import Iterator

#: the 8 bytes an MCAP file begins and ends with (the one definition in trasse)
MCAP_MAGIC = b"\x89MCAP0\r\n"

OP_CHANNEL, OP_MESSAGE = 0x04, 0x05
RECORD_HEAD = struct.Struct("<BQ")  # opcode, body length
MESSAGE_RECORD_HEAD = struct.Struct("<BQHIQ")  # ... and a message's channel, sequence, log time
#: where a message's payload starts, from the start of its body: channel id (2), sequence (4),
#: log time (8), publish time (8)
MESSAGE_PAYLOAD_AT = 22


class RecordWalk:
    """Records of ``data[start:stop]`` as ``(opcode, offset, end, channel id, log time)``.

    ``offset`` is where the record starts (its body at ``offset + 9``), ``end`` where the next
    one does; channel id and log time mean something only for messages (0 when the record is
    too short to hold them). The walk stops before a record that runs past ``stop``;
    afterwards ``stopped_at`` says where (``stop`` when the run ended on a record boundary).
    """

    __slots__ = ("data", "start", "stop", "stopped_at")

    def __init__(self, data: bytes, start: int = 0, stop: int | None = None) -> None:
        self.data, self.start = data, start
        self.stop = len(data) if stop is None else stop
        self.stopped_at = start

    def __iter__(self) -> Iterator[tuple[int, int, int, int, int]]:
        data, off, stop = self.data, self.start, self.stop
        head = RECORD_HEAD.unpack_from
        message_head = MESSAGE_RECORD_HEAD.unpack_from  # one call, not two, on the hot path
        last_full = stop - MESSAGE_RECORD_HEAD.size
        while off + 9 <= stop:
            if off <= last_full:
                op, ln, cid, _seq, log_time = message_head(data, off)
            else:
                (op, ln), cid, log_time = head(data, off), 0, 0
            end = off + 9 + ln
            if end > stop:
                break
            yield op, off, end, cid, log_time
            off = end
        self.stopped_at = off

    @property
    def complete(self) -> bool:
        """The run ended on a record boundary (after the walk)."""
        return self.stopped_at == self.stop


def count_messages(data: bytes) -> int:
    """How many complete message records ``data`` holds (as far as its records are intact)."""
    return sum(op == OP_MESSAGE for op, _o, _e, _c, _t in RecordWalk(data))
