"""What runs on a Dask worker: one drive matched by the core of ``trasse match``.

The road map is loaded once per worker process and kept (:func:`worker_map`), keyed by the
map's path and file identity (size, modification time), so a thousand drives on one worker pay
for one map load, and an edited map is loaded afresh. Any failure of one drive — a damaged or
unreadable file, a bad stored profile, an unexpected exception — becomes that drive's error
row; only a dying worker escapes, and Dask reschedules its task elsewhere.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from matcher.online.engine import EngineConfig
from vehicle.errors import TrasseError

__all__ = ["DriveOutcome", "MatchPlan", "error_row", "input_identity", "map_identity",
           "match_drive", "prepare_worker", "settings_key", "worker_map"]


@dataclass(frozen=True)
class MatchPlan:
    """Everything a worker needs besides the drive: the same for every task of a batch."""

    map_path: str
    profile_path: str | None
    config: EngineConfig
    positions_dir: str
    settings: str  # :func:`settings_key` of the above: what ``--resume`` compares
    version: str


@dataclass
class DriveOutcome:
    """A task's answer: the drive row, and which process matched it (for the summary)."""

    row: dict[str, Any]
    worker_pid: int = 0
    map_loads: int = 0  # maps this process had loaded when it finished the drive


# ----------------------------------------------------------------------------- identities

def input_identity(path: str | os.PathLike[str]) -> dict[str, int]:
    """Size and modification time: a recording that changed is matched again on resume."""
    st = os.stat(path)
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns}


def map_identity(path: str | os.PathLike[str]) -> tuple[Any, ...]:
    """Resolved path and (size, mtime) of the map file, or of every file of a map folder."""
    p = Path(path).resolve()
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if f.is_file())
        return (str(p), tuple((f.name, f.stat().st_size, f.stat().st_mtime_ns) for f in files))
    st = p.stat()
    return (str(p), st.st_size, st.st_mtime_ns)


def settings_key(map_path: str, profile_path: str | None, config: EngineConfig,
                 version: str) -> str:
    """A digest of what decides a drive's positions besides the drive itself."""
    profile = None
    if profile_path is not None:
        profile = hashlib.sha256(Path(profile_path).read_bytes()).hexdigest()
    blob = json.dumps({"map": map_identity(map_path), "profile": profile,
                       "config": asdict(config), "version": version},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


# ------------------------------------------------------------------------ the map per worker

_MAP_LOCK = threading.Lock()
_MAP: tuple[tuple[Any, ...], Any] | None = None  # (identity, network): the latest map only
_MAP_LOADS = 0


def worker_map(path: str) -> Any:
    """The road network of ``path``, loaded once per process (and again only if it changed).

    One map is kept: a worker serves one batch at a time, and a country map is large.
    The lock makes a worker with several threads load it once, not once per thread.
    """
    global _MAP, _MAP_LOADS
    from matcher.roadmap import load_map

    key = map_identity(path)
    with _MAP_LOCK:
        if _MAP is None or _MAP[0] != key:
            _MAP = None  # free the old network before the new one is built
            _MAP = (key, load_map(path))
            _MAP_LOADS += 1
        return _MAP[1]


def map_loads() -> int:
    """How many maps this process has loaded."""
    return _MAP_LOADS


def prepare_worker(plan: MatchPlan, probe: list[str]) -> dict[str, Any]:
    """Run once on each worker before the drives: load the map, and check that the worker sees
    the inputs and the output folder at the paths the client gave (a remote cluster needs a
    shared file system). Returns what it found; ``problems`` empty when all is well."""
    problems: list[str] = []
    start = time.perf_counter()
    for path in probe:
        if not os.path.exists(path):
            problems.append(f"{path}: not visible on this worker")
    positions = Path(plan.positions_dir)
    if not positions.is_dir():
        problems.append(f"{positions}: the output folder is not visible on this worker")
    elif not os.access(positions, os.W_OK):
        problems.append(f"{positions}: the output folder is not writable on this worker")
    if not problems:
        import matcher.online.pipeline  # noqa: F401  (the first drive should not pay for it)

        try:
            worker_map(plan.map_path)
        except TrasseError as exc:
            problems.append(str(exc))
        except OSError as exc:
            problems.append(_os_error(exc))
    return {"pid": os.getpid(), "host": os.uname().nodename, "problems": problems,
            "map_s": time.perf_counter() - start, "map_loads": _MAP_LOADS}


# ------------------------------------------------------------------------------ one drive

def error_row(drive: str, path: str, error: str, version: str, match_s: float | None = None
              ) -> dict[str, Any]:
    """A drive row for a drive that could not be matched (numbers unknown: null)."""
    return {"drive": drive, "path": path, "status": "error", "error": error, "epochs": None,
            "decided_fraction": None, "duration_s": None, "distance_m": None,
            "match_s": match_s, "trasse_version": version}


def _os_error(exc: OSError) -> str:
    where = f"{exc.filename}: " if exc.filename else ""
    return f"{where}{exc.strerror or exc}"


class _TrackLength:
    """A sink that keeps the matched track for its length (two floats an epoch)."""

    def __init__(self) -> None:
        self.lat: list[float] = []
        self.lon: list[float] = []

    def write(self, m: Any) -> None:
        self.lat.append(m.lat)
        self.lon.append(m.lon)

    def diagnostic(self, diag: Any) -> None:
        pass

    def length_m(self) -> float:
        """Geodesic length of the matched track on WGS84 (pyproj.Geod)."""
        if len(self.lat) < 2:
            return 0.0
        from pyproj import Geod

        return float(Geod(ellps="WGS84").line_length(self.lon, self.lat))


def match_drive(drive: str, path: str, plan: MatchPlan) -> DriveOutcome:
    """Match one recording as ``trasse match`` does and write its partition; never raises for
    a bad drive (its row says what is wrong)."""
    start = time.perf_counter()
    try:
        row = _match(drive, path, plan)
    except TrasseError as exc:
        row = error_row(drive, path, str(exc), plan.version)
    except OSError as exc:
        row = error_row(drive, path, _os_error(exc), plan.version)
    except Exception as exc:  # one drive's bug must not end the batch: its row names it
        row = error_row(drive, path, f"internal error ({type(exc).__name__}: {exc})",
                        plan.version)
    if row["status"] == "error":
        row["match_s"] = time.perf_counter() - start
    return DriveOutcome(row, os.getpid(), _MAP_LOADS)


def _raise_if_damaged(report: Any) -> None:
    if not report.damaged:
        return
    detail = "; ".join(line.strip() for line in report.summary().splitlines())
    if not report.messages:
        raise TrasseError(f"unreadable recording: {detail}")
    raise TrasseError(f"damaged recording: {detail}; salvage it with `trasse recover` and "
                      "match the copy")


def _match(drive: str, path: str, plan: MatchPlan) -> dict[str, Any]:
    from fleet.store import PositionWriter, write_partition
    from matcher.online.pipeline import match_records
    from matcher.online.source import iter_recording, profile_for
    from replay.reader import ReplayReport

    net = worker_map(plan.map_path)  # before the clock starts: match_s is the drive's own
    start = time.perf_counter()
    identity = input_identity(path)
    with open(path, "rb"):
        pass  # unreadable (permissions) → the OSError names the file, before any work
    profile = profile_for(path, plan.profile_path)
    report = ReplayReport()
    row: dict[str, Any] = {"drive": drive, "path": path, "status": "ok", "error": None,
                           "trasse_version": plan.version}
    record = {"row": row, "input": identity, "settings": plan.settings}
    positions = Path(plan.positions_dir)
    track = _TrackLength()
    with write_partition(positions, drive, record) as part:
        sink = PositionWriter(part)
        try:
            summary = match_records(iter_recording(path, report), net, profile, plan.config,
                                    [sink, track])
        except TrasseError:
            _raise_if_damaged(report)  # the cause, where the file is damaged (no fixes read)
            raise
        finally:
            sink.close()
        # trasse match exits 1 here: the positions cannot be trusted as the whole drive
        _raise_if_damaged(report)
        row.update(
            epochs=summary.epochs,
            decided_fraction=summary.decided / summary.epochs if summary.epochs else None,
            duration_s=summary.span_s,
            distance_m=track.length_m(),
            match_s=time.perf_counter() - start,
        )
    return row
