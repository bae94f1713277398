"""ASAM MDF4 (``.mf4``) CAN bus logging, as CANedge and Vector tools write it: python-can's
``MF4Reader`` (which reads through asammdf).

Only bus-logging channel groups (``CAN_DataFrame``, ``CAN_ErrorFrame``, ``CAN_RemoteFrame``)
are frames; python-can merges them in time order. Host time is the file's measurement start
(the header's ``start_time``, absolute UTC) plus each frame's relative time, to the
microsecond (see :mod:`vehicle.can_message`). The ``BusChannel`` number becomes the bus name
(``1``, ``2``… as CANedge numbers its ports); ``--bus`` overrides. A file with signal groups but
no bus logging imports nothing and says so.
"""

from __future__ import annotations

import contextlib
import gc
import struct
import sys
from collections.abc import Iterator
from pathlib import Path

from replay.importers import ImportOptions, rejected
from vehicle.can_message import bus_of_channel, message_to_frame
from vehicle.errors import TrasseError
from vehicle.mdf_support import mf4
from vehicle.records import CanFrame, Diagnostic


@contextlib.contextmanager
def _quiet_half_built_mdf() -> Iterator[None]:
    """asammdf's ``MDF4.__del__`` fails on an object whose constructor raised and prints a
    traceback to stderr; a user must see one line, so that one message is swallowed."""
    old = sys.unraisablehook

    def hook(unraisable: sys.UnraisableHookArgs) -> None:
        if "asammdf" not in getattr(unraisable.object, "__module__", ""):
            old(unraisable)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        gc.collect()
        sys.unraisablehook = old


def _open(source: Path):
    MF4Reader = mf4().MF4Reader

    why = None
    with _quiet_half_built_mdf():
        try:
            return MF4Reader(source)
        except NotImplementedError as exc:  # asammdf missing: python-can says how to install
            why = str(exc)
        except struct.error:
            why = "not a readable MDF4 file: truncated or damaged block"
        except Exception as exc:  # asammdf raises many kinds on a file that is not MDF
            why = f"not a readable MDF4 file: {type(exc).__name__}: {exc}"
    raise TrasseError(f"{source}: {why}")


def metadata(source: Path, options: ImportOptions) -> dict[str, str]:
    _open(source).stop()  # one clear error for a file that is not MDF4
    from asammdf import MDF  # loaded by mf4() in _open

    with MDF(source) as mdf:
        return {"clock": "MDF4 header start_time + relative frame times",
                "mdf_start_time": mdf.header.start_time.isoformat(),
                "mdf_version": str(mdf.version)}


def read(source: Path, options: ImportOptions) -> Iterator[CanFrame | Diagnostic]:
    reader = _open(source)
    count = 0
    last_t = 0
    try:
        for msg in reader:
            frame = message_to_frame(msg, options.bus or bus_of_channel(msg.channel, "0"))
            last_t = frame.t_ns
            count += 1
            yield frame
    except Exception as exc:  # a damaged data block: keep what came before it
        yield rejected(last_t, source, None,
                       f"MDF4 unreadable after {count} frames: {type(exc).__name__}: {exc}")
    finally:
        reader.stop()
    if count == 0:
        yield Diagnostic(last_t, f"import:{source.name}", "import_skipped",
                         f"{source}: no CAN bus logging (CAN_DataFrame groups) in this MDF "
                         "file; signal-only measurements are not imported", {})
