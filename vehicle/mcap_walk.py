"""The one walk over a run of MCAP records in memory (a decompressed chunk, a loose message).

Replay's reader (decoding, counting, the column fast path) and recovery's loss count all step
through records by their length prefixes (opcode u8, length u64, body); they differ only in
what they do with the messages. The walk itself is C (``vehicle/_canwire.c``,
``walk_messages``): the ``mcap`` library's ``StreamReader`` builds a Python object for every
record and stops at the first damaged one, and a Python loop over the records cost more per
message than python-can spends reading BLF. It hands back, per wanted message, where it is,
its channel id and log time, as one int64 array.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from vehicle import _canwire

if TYPE_CHECKING:  # numpy loads with the first walk: MCAP_MAGIC is wanted by --help paths
    import numpy as np

#: the 8 bytes an MCAP file begins and ends with (the one definition in trasse)
MCAP_MAGIC = b"\x89MCAP0\r\n"

OP_MESSAGE = 0x05
RECORD_HEAD = struct.Struct("<BQ")  # opcode, body length
#: where a message's payload starts, from the start of its record: opcode (1), length (8),
#: channel id (2), sequence (4), log time (8), publish time (8)
MESSAGE_PAYLOAD_AT = 31
U64_MAX = (1 << 64) - 1
#: the columns of :attr:`Walk.rows`
OFFSET, END, CHANNEL, LOG_TIME, ENTRY = range(5)


@dataclass
class Walk:
    """The wanted messages of a run: ``rows`` (int64, one row per message: record offset,
    record end, channel id, log time, entry), ``entries`` (the ``kinds`` value each row was
    read with, by ``rows[:, ENTRY]``), where the walk stopped (short of the run's end if the
    last record is cut off) and how many message records were too short for their header."""

    rows: np.ndarray
    entries: list
    stopped_at: int
    short: int


def walk_messages(data: bytes, kinds: dict[int, object], resolve: Callable[[int], None],
                  on_channel: Callable[[bytes], None] = lambda body: None, start: int = 0,
                  stop: int | None = None, lo: int = 0, hi: int = U64_MAX) -> Walk:
    """The message records of ``data[start:stop]`` with ``lo <= log time <= hi`` whose
    channel is wanted: ``kinds`` maps channel id -> ``None`` (skip) or anything else (kept
    in :attr:`Walk.entries`); ``resolve(cid)`` must store an unknown channel's value there.
    Channel records go to ``on_channel(body)`` as they come (it may change ``kinds``)."""
    import numpy as np

    stop = len(data) if stop is None else stop
    rows, entries, stopped, short = _canwire.walk_messages(
        data, start, stop, max(lo, 0), min(hi, U64_MAX), kinds, resolve, on_channel)
    return Walk(np.frombuffer(rows, np.int64).reshape(-1, 5), entries, stopped, short)


def count_messages(data: bytes) -> int:
    """How many message records ``data`` holds (as far as its records are intact)."""
    kinds: dict[int, object] = {}
    walk = walk_messages(data, kinds, lambda cid: kinds.__setitem__(cid, True))
    return len(walk.rows) + walk.short
