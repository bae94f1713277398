"""The batch output layout: what a stranger's DuckDB or pandas reads without trasse.

::

    DIR/drives.parquet                       one row per input drive (DRIVE_SCHEMA)
    DIR/positions/drive=<name>/part-0.parquet   the drive's matched positions (POSITION_SCHEMA)
    DIR/positions/drive=<name>/_drive.json      its drive row and what it was matched with

The partition folder's value is the drive name percent-encoded (``/`` → ``%2F``), the Hive
convention that pyarrow and DuckDB decode. A partition appears whole or not at all (written in
a hidden temporary folder and renamed, :func:`vehicle.safe_output.atomic_dir`), so its
presence with a matching ``_drive.json`` is what ``--resume`` trusts. Readers skip the
``_drive.json`` (a leading underscore, and not ``*.parquet``).
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any
from urllib.parse import quote, unquote

import pyarrow as pa
import pyarrow.parquet as pq

from vehicle.records import MatchedPosition
from vehicle.safe_output import atomic_dir, atomic_path

__all__ = ["DRIVE_SCHEMA", "PART_FILE", "POSITION_SCHEMA", "RECORD_FILE", "PositionWriter",
           "completed_drives", "partition_dir", "read_drive_record", "write_drive_table",
           "write_partition"]

#: the CSV columns of ``trasse match --csv`` (full precision here), then edge and heading
POSITION_SCHEMA = pa.schema([
    ("t_ns", pa.int64()),
    ("lat", pa.float64()),
    ("lon", pa.float64()),
    ("way_id", pa.int64()),
    ("s_m", pa.float64()),
    ("along_sigma_m", pa.float64()),
    ("method", pa.string()),
    ("p", pa.float64()),
    ("confidence", pa.float64()),
    ("decided", pa.bool_()),
    ("edge_id", pa.int64()),
    ("heading_deg", pa.float64()),
])

DRIVE_SCHEMA = pa.schema([
    ("drive", pa.string()),
    ("path", pa.string()),
    ("status", pa.string()),  # ok | error
    ("error", pa.string()),  # null when ok
    ("epochs", pa.int64()),
    ("decided_fraction", pa.float64()),
    ("duration_s", pa.float64()),
    ("distance_m", pa.float64()),
    ("match_s", pa.float64()),
    ("trasse_version", pa.string()),
])

PART_FILE = "part-0.parquet"
RECORD_FILE = "_drive.json"
_COMPRESSION = "zstd"
_ROWS_PER_GROUP = 65_536  # about 2 h of 10 Hz epochs: one group for most drives


def partition_dir(positions: Path, drive: str) -> Path:
    """``positions/drive=<percent-encoded name>``."""
    return positions / f"drive={quote(drive, safe='')}"


class PositionWriter:
    """A :class:`~matcher.online.outputs.MatchSink` that streams epochs into one Parquet file
    (a row group every 65,536 epochs, so memory stays bounded however long the drive)."""

    def __init__(self, path: Path) -> None:
        self._path = path
        self._writer = pq.ParquetWriter(path, POSITION_SCHEMA, compression=_COMPRESSION)
        self._columns: dict[str, list[Any]] = {name: [] for name in POSITION_SCHEMA.names}
        self.rows = 0

    def write(self, m: MatchedPosition) -> None:
        c = self._columns
        c["t_ns"].append(m.t_ns)
        c["lat"].append(m.lat)
        c["lon"].append(m.lon)
        c["way_id"].append(m.way_id)
        c["s_m"].append(m.s_m)
        c["along_sigma_m"].append(m.along_sigma_m)
        c["method"].append(m.method)
        c["p"].append(m.p)
        c["confidence"].append(m.confidence)
        c["decided"].append(bool(m.decided))
        c["edge_id"].append(m.edge_id)
        c["heading_deg"].append(m.heading_deg)
        self.rows += 1
        if len(c["t_ns"]) >= _ROWS_PER_GROUP:
            self._flush()

    def diagnostic(self, diag: object) -> None:
        pass

    def _flush(self) -> None:
        if not self._columns["t_ns"]:
            return
        table = pa.table(self._columns, schema=POSITION_SCHEMA)
        self._writer.write_table(table)
        for values in self._columns.values():
            values.clear()

    def close(self) -> None:
        self._flush()
        self._writer.close()


@contextlib.contextmanager
def write_partition(positions: Path, drive: str, record: dict[str, Any]) -> Iterator[Path]:
    """Yield the Parquet path to write in a temporary partition folder; on success write
    ``record`` beside it and rename the folder into place (replacing an older one). On any
    exception nothing changes but the temporary folder's removal."""
    with atomic_dir(partition_dir(positions, drive), what="partition") as tmp:
        yield tmp / PART_FILE
        (tmp / RECORD_FILE).write_text(json.dumps(record, sort_keys=True), encoding="utf-8")


def read_drive_record(folder: Path) -> dict[str, Any] | None:
    """A partition's ``_drive.json`` if the partition is complete, else None."""
    try:
        record = json.loads((folder / RECORD_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or not (folder / PART_FILE).is_file():
        return None
    return record


def completed_drives(positions: Path) -> dict[str, dict[str, Any]]:
    """drive name → its record, for every complete partition under ``positions``."""
    done: dict[str, dict[str, Any]] = {}
    try:
        entries = list(os.scandir(positions))
    except OSError:
        return done
    for entry in entries:
        if not entry.is_dir() or not entry.name.startswith("drive="):
            continue
        record = read_drive_record(Path(entry.path))
        if record is not None:
            done[unquote(entry.name.removeprefix("drive="))] = record
    return done


def write_drive_table(path: Path, rows: Iterable[dict[str, Any]],
                      inputs: Iterable[str] = ()) -> None:
    """``drives.parquet``, atomically (temporary file, then rename)."""
    rows = list(rows)
    table = pa.Table.from_pylist([{k: r.get(k) for k in DRIVE_SCHEMA.names} for r in rows],
                                 schema=DRIVE_SCHEMA)
    with atomic_path(path, inputs=inputs, what="drive table") as tmp:
        pq.write_table(table, tmp, compression=_COMPRESSION)
