"""Cyclic recording: make room by deleting the oldest closed recordings, never the open one.

An appliance that records for weeks fills any disk; the choice is between stopping (losing
the newest data, the data the user wants) and forgetting the oldest. We forget the oldest,
deliberately and with a log line per file: when free space falls below a threshold
(``min_free_bytes`` or ``min_free_percent`` of the filesystem, whichever is larger), or the
recordings exceed a quota (``max_total_bytes``), closed files are deleted oldest first until
both hold again. The daemon's current drive (the file being written and every file recorded
since the drive began, e.g. the one a full disk just sealed, and their companions) and the
newest file in the directory (the recorder may have just rotated to it) are never touched:
deleting the start of the drive to record its continuation would lose what the drive is for.
When only those are left, the disk stays short, the recorder stops on the full disk with its
files sealed, and the status says so.

Only regular files are considered: a symlink or anything else named ``*.mcap`` is skipped,
never followed (deleting a link's target would let whoever planted it delete any file), and
directories are walked without following links.
"""

from __future__ import annotations

import fnmatch
import logging
import os
import shutil
import stat
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from logger.daemon.config import RetentionConfig

log = logging.getLogger("trasse.retention")

RECORDING_GLOB = "*.mcap"


@dataclass
class RetentionReport:
    """What one pass found and did."""

    free_bytes: int
    threshold_bytes: int
    total_bytes: int  # of the recordings in the directory, before deleting
    deleted: list[Path] = field(default_factory=list)
    freed_bytes: int = 0
    short_bytes: int = 0  # still missing after deleting everything allowed (disk still full)
    protected_files: int = 0  # recordings kept whatever the need (the current drive, newest)


def recordings_oldest_first(directory: Path) -> list[tuple[Path, int]]:
    """Every recording (a regular file, not a link) below ``directory`` with its size, oldest
    (last modified) first. Symlinked directories are not entered."""
    found = []
    for root, _dirs, names in os.walk(directory):  # followlinks=False
        for name in names:
            if not fnmatch.fnmatchcase(name, RECORDING_GLOB):
                continue
            path = Path(root) / name
            try:
                st = os.lstat(path)
            except FileNotFoundError:  # deleted meanwhile
                continue
            if stat.S_ISREG(st.st_mode):
                found.append((st.st_mtime_ns, str(path), path, st.st_size))
    found.sort()
    return [(path, size) for _mtime, _name, path, size in found]


def plan_deletions(files: Iterable[tuple[Path, int]], free_bytes: int, need_free_bytes: int,
                   max_total_bytes: int | None, protected: set[Path]) -> list[Path]:
    """Oldest-first files to delete so that free space ≥ need and the total ≤ quota.

    ``files`` is oldest first; ``protected`` files are never chosen (but count in the total).
    """
    files = list(files)
    total = sum(size for _p, size in files)
    chosen: list[Path] = []
    for path, size in files:
        if free_bytes >= need_free_bytes and (max_total_bytes is None or total <= max_total_bytes):
            break
        if path in protected:
            continue
        chosen.append(path)
        free_bytes += size
        total -= size
    return chosen


def _absolute(path: Path | str) -> Path:
    return Path(os.path.abspath(path))


def threshold_bytes(config: RetentionConfig, directory: Path) -> int:
    percent = config.min_free_percent * shutil.disk_usage(directory).total / 100.0
    return max(config.min_free_bytes, int(percent))


def free_disk_bytes(directory: Path) -> int:
    """Free bytes an unprivileged writer may still use (statvfs ``f_bavail``)."""
    return shutil.disk_usage(directory).free


class Retention:
    """Applies a :class:`RetentionConfig` to one recording directory."""

    def __init__(self, config: RetentionConfig, directory: Path,
                 free_bytes: Callable[[Path], int] = free_disk_bytes) -> None:
        self.config = config
        self.directory = directory
        self._free_bytes = free_bytes
        self.deleted_total = 0
        self.freed_total = 0
        self.last: RetentionReport | None = None

    def enforce(self, protected_files: Iterable[Path | str | None] = ()) -> RetentionReport:
        """One pass: delete what must go; ``protected_files`` (the open file, the current
        drive) stay. Paths are compared as spelt, made absolute, never resolved."""
        files = [(_absolute(p), size) for p, size in recordings_oldest_first(self.directory)]
        protected = {_absolute(p) for p in protected_files if p}
        if files:
            protected.add(files[-1][0])  # newest: maybe just opened by a rotation
        free = self._free_bytes(self.directory)
        need = threshold_bytes(self.config, self.directory)
        report = RetentionReport(free_bytes=free, threshold_bytes=need,
                                 total_bytes=sum(s for _p, s in files))
        sizes = dict(files)
        for path in plan_deletions(files, free, need, self.config.max_total_bytes, protected):
            try:
                os.unlink(path)
            except FileNotFoundError:
                continue
            except OSError as exc:
                log.error("retention: cannot delete %s: %s", path, exc.strerror or exc)
                continue
            report.deleted.append(path)
            report.freed_bytes += sizes[path]
            log.warning("retention: deleted %s (%d bytes) to keep %d bytes free",
                        path, sizes[path], need)
        free_after = self._free_bytes(self.directory)
        report.short_bytes = max(0, need - free_after)
        report.protected_files = sum(1 for p, _s in files if p in protected)
        if report.short_bytes:
            log.error("retention: only %d bytes free, %d wanted, and nothing is left to "
                      "delete but the current drive (%d files, kept)", free_after, need,
                      report.protected_files)
        self.deleted_total += len(report.deleted)
        self.freed_total += report.freed_bytes
        self.last = report
        return report

    def status(self) -> dict[str, object]:
        last = self.last
        return {
            "free_bytes": self._free_bytes(self.directory),
            "threshold_bytes": last.threshold_bytes if last else None,
            "recordings_bytes": last.total_bytes if last else None,
            "max_total_bytes": self.config.max_total_bytes,
            "deleted_files": self.deleted_total,
            "short_bytes": last.short_bytes if last else None,
            "protected_files": last.protected_files if last else None,
            "freed_bytes": self.freed_total,
        }
