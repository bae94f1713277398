"""One batch: which drives still need matching, the tasks on the cluster, the drive table.

The outputs are those of :mod:`fleet.store`. A drive whose partition is complete for the same
recording (size, modification time) and the same settings (map file, profile, engine
configuration, trasse version) is skipped with ``resume``; every other drive is matched, and
its partition replaced only when the new match succeeded. ``drives.parquet`` is written last,
atomically, with one row per input, so it never describes a batch that did not finish.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from fleet.inputs import DriveJob
from fleet.task import (
    DriveOutcome,
    MatchPlan,
    error_row,
    input_identity,
    match_drive,
    prepare_worker,
    settings_key,
)
from matcher.online.engine import EngineConfig
from vehicle.errors import TrasseError, UsageError
from vehicle.safe_output import check_output, same_file

__all__ = ["BatchSummary", "ProgressBar", "check_out_dir", "make_plan", "plan_resume",
           "run_batch"]

DRIVES_FILE = "drives.parquet"
POSITIONS_DIR = "positions"


class ProgressBar(Protocol):
    def update(self, row: dict[str, Any]) -> None: ...
    def close(self) -> None: ...


@dataclass
class BatchSummary:
    """What a batch did; ``as_dict`` is the ``--json`` summary."""

    out: str
    rows: list[dict[str, Any]]
    matched: int = 0
    skipped: int = 0
    wall_s: float = 0.0  # from the first task to the last result, preparation included
    prepare_s: float = 0.0  # of which: every worker loading the map and checking the paths
    workers: int = 0
    map_loads: int = 0
    worker_processes: int = 0
    scheduler: str = "local"
    other_partitions: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> int:
        return sum(r["status"] == "ok" for r in self.rows)

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["status"] != "ok"]

    @property
    def drives_per_min(self) -> float | None:
        return 60.0 * self.matched / self.wall_s if self.matched and self.wall_s > 0 else None

    def as_dict(self) -> dict[str, Any]:
        ok_rows = [r for r in self.rows if r["status"] == "ok"]
        return {
            "out": self.out,
            "drives_table": str(Path(self.out) / DRIVES_FILE),
            "positions": str(Path(self.out) / POSITIONS_DIR),
            "drives": len(self.rows), "ok": self.ok, "error": len(self.failed),
            "matched": self.matched, "skipped": self.skipped,
            "epochs": sum(r["epochs"] or 0 for r in ok_rows),
            "duration_s": sum(r["duration_s"] or 0.0 for r in ok_rows),
            "distance_m": sum(r["distance_m"] or 0.0 for r in ok_rows),
            "wall_s": self.wall_s, "prepare_s": self.prepare_s,
            "drives_per_min": self.drives_per_min,
            "scheduler": self.scheduler, "workers": self.workers,
            "worker_processes": self.worker_processes, "map_loads": self.map_loads,
            "other_partitions": self.other_partitions,
            "errors": [{"drive": r["drive"], "path": r["path"], "error": r["error"]}
                       for r in self.failed],
            "notes": self.notes,
        }


def check_out_dir(out: Path, jobs: Sequence[DriveJob], inputs: Sequence[str]) -> Path:
    """Refuse an output folder that is an input (or would put outputs onto an input); create
    ``out/positions``; return it."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: --out must be a folder, and this is a file")
    for spec in inputs:
        if Path(spec).is_dir() and same_file(out, spec):
            raise UsageError(f"{out}: the output folder is the input folder {spec}; choose "
                             "another --out")
    # drives.parquet is no input either; this also creates DIR
    check_output(out / DRIVES_FILE, inputs=[j.path for j in jobs], what="drive table")
    positions = out / POSITIONS_DIR
    for job in jobs:
        if Path(job.path).is_relative_to(positions.absolute()):
            raise UsageError(f"{job.path}: an input inside the output folder {positions}, "
                             "which trasse batch rewrites; move it or choose another -o/--output")
    try:
        positions.mkdir(exist_ok=True)
    except OSError as exc:
        raise TrasseError(f"{positions}: cannot create it: {exc.strerror or exc}") from None
    return positions


def make_plan(map_path: Path, profile: Path | None, config: EngineConfig, positions: Path
              ) -> MatchPlan:
    """The batch's settings, with paths made absolute (workers may run elsewhere)."""
    from trasse import __version__

    if not map_path.exists():
        raise UsageError(f"{map_path}: no such map file or folder")
    profile_path = None
    if profile is not None:
        from vehicle.profile import load_profile

        load_profile(profile)  # a bad profile is the whole batch's problem: say so once
        profile_path = os.path.abspath(profile)
    map_abs = os.path.abspath(map_path)
    return MatchPlan(map_abs, profile_path, config, os.path.abspath(positions),
                     settings_key(map_abs, profile_path, config, __version__), __version__)


def plan_resume(jobs: Sequence[DriveJob], positions: Path, plan: MatchPlan
                ) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """(rows of the drives already complete, notes) for ``--resume``."""
    from fleet.store import completed_drives

    done = completed_drives(positions)
    skipped: dict[str, dict[str, Any]] = {}
    changed = other = 0
    for job in jobs:
        record = done.get(job.drive)
        if record is None:
            continue
        try:
            same_input = record.get("input") == input_identity(job.path)
        except OSError:
            same_input = False
        if same_input and record.get("settings") == plan.settings:
            skipped[job.drive] = {**record["row"], "path": job.path}
        else:
            changed += 1 if same_input else 0
            other += 0 if same_input else 1
    notes = []
    if changed:
        notes.append(f"{changed} drives done earlier with other settings (map, profile, "
                     "matcher options or trasse version) are matched again")
    if other:
        notes.append(f"{other} drives whose recording changed since are matched again")
    return skipped, notes


def run_batch(jobs: Sequence[DriveJob], plan: MatchPlan, client: Any, *,
              skipped: dict[str, dict[str, Any]] | None = None,
              progress: Callable[[int], ProgressBar] | None = None,
              task: Callable[..., DriveOutcome] = match_drive) -> BatchSummary:
    """Match ``jobs`` on ``client``'s cluster; return the summary with one row per job (in
    ``jobs`` order) plus the ``skipped`` rows. Writes the partitions (on the workers), not
    the drive table (:func:`write_table`)."""
    from vehicle.dask_cluster import describe_failure, on_each_worker, run_tasks, worker_count

    skipped = dict(skipped or {})
    todo = [j for j in jobs if j.drive not in skipped]
    summary = BatchSummary(out=str(Path(plan.positions_dir).parent), rows=[],
                           skipped=len(skipped),
                           workers=worker_count(client) if todo else 0)
    start = time.perf_counter()
    results: dict[str, dict[str, Any]] = {}
    pids: dict[int, int] = {}
    if todo:
        probe = sorted({plan.map_path, todo[0].path, todo[-1].path})
        prepared = on_each_worker(client, prepare_worker, plan, probe)
        problems = [f"worker {addr}: {p}" for addr, info in prepared.items()
                    for p in info["problems"]]
        if problems:
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            raise TrasseError(f"{problems[0]}{more}; with --scheduler the workers must see "
                              "the map, the inputs and --out at the same paths (a shared "
                              "file system)")
        for info in prepared.values():
            pids[info["pid"]] = info["map_loads"]
        summary.prepare_s = time.perf_counter() - start
        bar = progress(len(todo)) if progress is not None else None
        try:
            for job, outcome, exc in run_tasks(client, task, todo,
                                               lambda j: (j.drive, j.path, plan),
                                               name="trasse-match"):
                if outcome is None:
                    row = error_row(job.drive, job.path,
                                    describe_failure(exc, "matching this drive"), plan.version)
                else:
                    row = outcome.row
                    pids[outcome.worker_pid] = max(pids.get(outcome.worker_pid, 0),
                                                   outcome.map_loads)
                results[job.drive] = row
                if bar is not None:
                    bar.update(row)
        finally:
            if bar is not None:
                bar.close()
    summary.wall_s = time.perf_counter() - start
    summary.matched = len(results)
    summary.map_loads = sum(pids.values())
    summary.worker_processes = len(pids)
    summary.rows = [results.get(j.drive) or skipped[j.drive] for j in jobs]
    return summary


def write_table(summary: BatchSummary, jobs: Sequence[DriveJob]) -> Path:
    """``DIR/drives.parquet`` from the summary's rows (atomically)."""
    from fleet.store import write_drive_table

    path = Path(summary.out) / DRIVES_FILE
    write_drive_table(path, summary.rows, inputs=[j.path for j in jobs])
    return path


def count_other_partitions(positions: Path, jobs: Sequence[DriveJob]) -> int:
    """Partitions of drives that are not inputs of this batch (left as they are)."""
    from fleet.store import completed_drives

    names = {j.drive for j in jobs}
    return sum(1 for drive in completed_drives(positions) if drive not in names)
