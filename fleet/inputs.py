"""Turn the INPUT arguments (files, folders, globs) into named drives.

A drive's name is its path relative to the root of the argument that found it (the folder
given, the fixed part of a glob, or a file's own folder), with ``/`` separators, so the same
fleet folder gives the same names on any machine that mounts it elsewhere.
"""

from __future__ import annotations

import glob
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from vehicle.errors import UsageError

__all__ = ["DriveJob", "expand_inputs"]

_GLOB_CHARS = frozenset("*?[")


@dataclass(frozen=True, slots=True)
class DriveJob:
    """One input recording: its name in the outputs and its absolute path."""

    drive: str
    path: str


def _glob_root(pattern: str) -> Path:
    """The leading folders of a glob that hold no wildcard: the names are relative to it."""
    parts = Path(pattern).parts
    fixed: list[str] = []
    for part in parts[:-1]:
        if _GLOB_CHARS & set(part):
            break
        fixed.append(part)
    return Path(*fixed) if fixed else Path(".")


def _recordings_under(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*.mcap") if p.is_file())


def _found(spec: str) -> list[tuple[Path, Path]]:
    """(root, file) pairs one INPUT argument stands for; raises UsageError if none."""
    path = Path(spec)
    if path.is_dir():
        files = _recordings_under(path)
        if not files:
            raise UsageError(f"{spec}: no *.mcap recordings in this folder or below it")
        return [(path, f) for f in files]
    if path.exists():
        return [(path.parent, path)]
    if _GLOB_CHARS & set(spec):
        root = _glob_root(spec)
        pairs: list[tuple[Path, Path]] = []
        for hit in sorted(glob.glob(spec, recursive=True)):
            hit_path = Path(hit)
            if hit_path.is_dir():
                pairs += [(root, f) for f in _recordings_under(hit_path)]
            elif hit_path.is_file():
                pairs.append((root, hit_path))
        if not pairs:
            raise UsageError(f"{spec}: the pattern matches no recording")
        return pairs
    raise UsageError(f"{spec}: no such file or folder")


def expand_inputs(specs: Iterable[str]) -> list[DriveJob]:
    """Every recording the arguments name, once each (by file identity), in argument order.

    Two different files that would get the same drive name are refused with both paths: their
    outputs would collide (give their common parent folder instead).
    """
    jobs: list[DriveJob] = []
    seen_files: set[tuple[int, int]] = set()
    by_name: dict[str, str] = {}
    for spec in specs:
        for root, file in _found(spec):
            try:
                st = file.stat()
            except OSError:
                st = None  # unreadable: it becomes that drive's error row, not the run's end
            if st is not None:
                identity = (st.st_dev, st.st_ino)
                if identity in seen_files:
                    continue
                seen_files.add(identity)
            name = file.relative_to(root).as_posix() if file.is_relative_to(root) else file.name
            path = os.path.abspath(file)
            if name in by_name and by_name[name] != path:
                raise UsageError(f"two recordings would both be drive {name!r}: "
                                 f"{by_name[name]} and {path}; give their common parent folder "
                                 "as the input so their names differ")
            by_name[name] = path
            jobs.append(DriveJob(name, path))
    return jobs
