"""Cyclic retention: oldest closed files go first, the open and newest file never."""

from __future__ import annotations

import os
from pathlib import Path

from logger.daemon.config import RetentionConfig
from logger.daemon.retention import Retention, plan_deletions, recordings_oldest_first
from vehicle.recording import RecordingWriter, read_records
from vehicle.records import CanFrame


def _recordings(directory: Path, n: int, frames: int = 200) -> list[Path]:
    """n real MCAP files, oldest first (mtimes one minute apart)."""
    paths = []
    for i in range(n):
        path = directory / f"trasse-2026-01-01T00-{i:02d}-00.mcap"
        with RecordingWriter(path) as w:
            for k in range(frames):
                w.write_can(CanFrame(k, "chassis", 0x1A0, os.urandom(8)))
        os.utime(path, ns=(1_700_000_000_000_000_000 + i * 60 * 10**9,) * 2)
        paths.append(path)
    return paths


def _config(**kw) -> RetentionConfig:
    base = {"min_free_bytes": 0, "min_free_percent": 0.0, "max_total_bytes": None,
            "check_interval_s": 1.0}
    return RetentionConfig(**(base | kw))


def test_plan_deletes_oldest_until_enough_is_free():
    files = [(Path(f"/r/{i}.mcap"), 100) for i in range(5)]
    assert plan_deletions(files, free_bytes=50, need_free_bytes=220, max_total_bytes=None,
                          protected=set()) == [Path("/r/0.mcap"), Path("/r/1.mcap")]
    # a protected file is skipped, the next oldest taken instead
    assert plan_deletions(files, 50, 220, None, {Path("/r/0.mcap")}) == [
        Path("/r/1.mcap"), Path("/r/2.mcap")]
    assert plan_deletions(files, 500, 220, None, set()) == []
    # quota: 500 bytes held, at most 250 allowed
    assert plan_deletions(files, 10**9, 0, 250, set()) == [
        Path("/r/0.mcap"), Path("/r/1.mcap"), Path("/r/2.mcap")]


def test_quota_deletes_oldest_closed_files(tmp_path):
    paths = _recordings(tmp_path, 5)
    size = paths[0].stat().st_size
    retention = Retention(_config(max_total_bytes=int(2.5 * size)), tmp_path)
    report = retention.enforce(protected_files=[paths[1]])  # pretend file 1 is still being written
    # 5 files, quota 2.5 files: three must go, oldest first, skipping the open one
    assert report.deleted == [paths[0].resolve(), paths[2].resolve(), paths[3].resolve()]
    assert sorted(p.name for p in tmp_path.iterdir()) == [paths[1].name, paths[4].name]
    # what is left is intact
    assert sum(1 for _ in read_records(paths[4])) == 200
    assert retention.status()["deleted_files"] == 3


def test_free_space_threshold_never_deletes_open_or_newest_file(tmp_path):
    paths = _recordings(tmp_path, 4)
    # a threshold no disk can meet: everything closed goes, the open and newest stay
    retention = Retention(_config(min_free_bytes=1 << 62), tmp_path)
    report = retention.enforce(protected_files=[str(paths[0])])
    assert {p.name for p in tmp_path.iterdir()} == {paths[0].name, paths[3].name}
    assert report.short_bytes > 0  # and it says the disk is still short


def test_small_threshold_deletes_just_enough(tmp_path):
    paths = _recordings(tmp_path, 6)
    size = paths[0].stat().st_size
    disk = {"free": 10 * size}

    def free_bytes(_directory: Path) -> int:  # the filesystem as the real files leave it
        held = sum(p.stat().st_size for p in tmp_path.glob("*.mcap"))
        return disk["free"] - held

    # 6 files held, free = 4 sizes; want 6.5 sizes free: 3 files (oldest) must go
    retention = Retention(_config(min_free_bytes=int(6.5 * size)), tmp_path, free_bytes)
    report = retention.enforce()
    assert [p.name for p in report.deleted] == [p.name for p in paths[:3]]
    assert report.short_bytes == 0
    assert [p.name for p, _s in recordings_oldest_first(tmp_path)] == [
        p.name for p in paths[3:]]
    assert retention.enforce().deleted == []  # satisfied: nothing more
