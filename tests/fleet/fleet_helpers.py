"""Checks the batch tests share: a batch's outputs against `trasse match`'s, row by row."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pyarrow.dataset as ds
import pyarrow.parquet as pq

from matcher.online.outputs import CsvSink
from vehicle.recording import read_records
from vehicle.records import MatchedPosition

REPO = Path(__file__).resolve().parents[2]

#: drive name → (seed, seconds): short, so the suite stays fast; one in a subfolder
DRIVES = {"a.mcap": (1, 40.0), "b.mcap": (2, 25.0), "sub/c.mcap": (3, 55.0)}
DAMAGED = "sub/damaged.mcap"


def run_trasse(*args: str, timeout: float = 120, env: dict[str, str] | None = None
               ) -> subprocess.CompletedProcess[str]:
    """`python -m trasse ARGS` as a separate process (what a user runs)."""
    env = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
    return subprocess.run([sys.executable, "-m", "trasse", *args], capture_output=True,
                          text=True, timeout=timeout, env=env, cwd=REPO)


def run_trasse_on_a_terminal(*args: str, timeout: float = 300
                             ) -> subprocess.CompletedProcess[str]:
    """Like :func:`run_trasse`, but stderr is a pseudo-terminal (where the progress bar
    shows); its text comes back as ``stderr``."""
    import pty
    import threading

    master, slave = pty.openpty()
    chunks: list[bytes] = []

    def drain() -> None:  # keep the pty from filling up while the command runs
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # the slave side closed: the command ended
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    try:
        done = subprocess.run([sys.executable, "-m", "trasse", *args], stdout=subprocess.PIPE,
                              stderr=slave, text=True, timeout=timeout, env=env, cwd=REPO)
    finally:
        os.close(slave)
        reader.join(timeout=10)
        os.close(master)
    return subprocess.CompletedProcess(done.args, done.returncode, done.stdout,
                                       b"".join(chunks).decode("utf-8", "replace"))


def positions_by_drive(out: Path) -> dict[str, list[dict]]:
    """The positions dataset read as a stranger would (pyarrow, hive partitioning)."""
    table = ds.dataset(out / "positions", format="parquet", partitioning="hive").to_table()
    by_drive: dict[str, list[dict]] = {}
    for row in table.to_pylist():
        by_drive.setdefault(row.pop("drive"), []).append(row)
    for rows in by_drive.values():
        rows.sort(key=lambda r: r["t_ns"])
    return by_drive


def drive_rows(out: Path) -> dict[str, dict]:
    return {r["drive"]: r for r in pq.read_table(out / "drives.parquet").to_pylist()}


def as_csv(rows: list[dict], path: Path) -> bytes:
    """The rows written by `trasse match`'s own CSV writer: equal bytes = equal positions."""
    sink = CsvSink(path)
    for r in rows:
        sink.write(MatchedPosition(r["t_ns"], r["lat"], r["lon"], r["way_id"], r["s_m"],
                                   r["along_sigma_m"], r["method"], r["p"], r["confidence"],
                                   r["decided"], r["edge_id"], r["heading_deg"]))
    sink.close()
    return path.read_bytes()


def assert_same_as_match(fleet, drive: str, rows: list[dict], tmp: Path) -> None:
    """Byte-identical CSV, and every field equal to the MCAP `trasse match -o` wrote."""
    assert as_csv(rows, tmp / "batch.csv") == fleet.csv(drive).read_bytes(), drive
    matches = [m for m in read_records(fleet.mcap(drive)) if isinstance(m, MatchedPosition)]
    assert len(matches) == len(rows) > 0
    for m, r in zip(matches, rows, strict=True):
        assert (m.t_ns, m.lat, m.lon, m.way_id, m.s_m, m.along_sigma_m, m.method, m.p,
                m.confidence, m.decided, m.edge_id, m.heading_deg) == (
            r["t_ns"], r["lat"], r["lon"], r["way_id"], r["s_m"], r["along_sigma_m"],
            r["method"], r["p"], r["confidence"], r["decided"], r["edge_id"],
            r["heading_deg"]), drive


def dying_match(drive: str, path: str, plan):
    """The real task, except that a drive named ``kill*`` ends its worker process outright
    (as the kernel's OOM killer would): Dask must retry it, then give up on it alone."""
    import os

    from fleet.task import match_drive

    if Path(drive).name.startswith("kill"):
        os._exit(17)
    return match_drive(drive, path, plan)
