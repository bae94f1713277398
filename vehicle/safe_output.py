"""The one output discipline every command that writes a file goes through.

Data is sacred: no command may overwrite one of its own inputs (whatever the spelling,
symlink or hard link), replace an existing recording unless asked to, or leave a failed run's
stub where a good earlier output was. So every output is

1. checked against the inputs by identity (``os.path.samefile``: device and inode), not by name;
2. refused when it exists and the caller does not allow replacing it (recordings without
   ``--force``, as rosbag2 refuses an existing output folder);
3. written to a temporary file in the target directory and renamed into place only when the
   run succeeded, so an interrupted or failed run leaves the earlier file as it was.

Missing parent directories are created; where that is impossible the error names the path.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any

from vehicle.errors import TrasseError, UsageError

PathLike = str | os.PathLike[str]


def same_file(a: PathLike, b: PathLike) -> bool:
    """Whether two paths name one file (device and inode), so no spelling gets around the check."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_output(
    output: PathLike,
    *,
    inputs: Iterable[PathLike] = (),
    replace: bool = True,
    what: str = "output",
    flag: str = "--force",
) -> Path:
    """Refuse an output that is an input or (unless ``replace``) exists; create its parents.

    Returns the output as a ``Path``. Raises :class:`UsageError` (exit 2) with one line naming
    the file, or :class:`TrasseError` when the parent directory cannot be made.
    """
    out = Path(output)
    for source in inputs:
        if same_file(out, source):
            raise UsageError(f"{out}: the {what} is the same file as the input {source}; "
                             "choose another output path")
    if out.is_dir():
        raise UsageError(f"{out}: the {what} is a directory; give a file name")
    if not replace and (out.exists() or out.is_symlink()):
        raise UsageError(f"{out}: the {what} exists; pass {flag} to replace it")
    parent = out.parent
    if not parent.is_dir():
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise TrasseError(f"{parent}: cannot create the {what}'s directory: "
                              f"{exc.strerror or exc}") from None
    return out


def _umask() -> int:
    """The current umask (reading it means setting it: put straight back)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _default_mode() -> int:
    """The mode a plain ``open()`` would give a new file under the current umask."""
    return 0o666 & ~_umask()


@contextlib.contextmanager
def atomic_path(
    output: PathLike,
    *,
    inputs: Iterable[PathLike] = (),
    replace: bool = True,
    what: str = "output",
    flag: str = "--force",
    mode: int | None = None,
) -> Iterator[Path]:
    """Yield a temporary path beside ``output``; rename it onto ``output`` only on success.

    On any exception (or Ctrl-C) the temporary file is removed and ``output`` is untouched.
    The file gets the mode a plain ``open()`` would give it under the umask, or ``mode``.
    """
    out = check_output(output, inputs=inputs, replace=replace, what=what, flag=flag)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent)
    except OSError as exc:
        raise TrasseError(f"{out}: cannot write the {what}: {exc.strerror or exc}") from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb") as done:
            os.fsync(done.fileno())  # the data is on disk before the name points at it
        os.chmod(tmp, _default_mode() if mode is None else mode)
        if not replace and (out.exists() or out.is_symlink()):
            # appeared while we wrote: still never replace a recording without the flag
            raise UsageError(f"{out}: the {what} appeared while writing; pass {flag} to replace it")
        os.replace(tmp, out)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_open(
    output: PathLike,
    file_mode: str = "w",
    *,
    inputs: Iterable[PathLike] = (),
    replace: bool = True,
    what: str = "output",
    flag: str = "--force",
    mode: int | None = None,
    **open_kwargs: Any,
) -> Iterator[IO[Any]]:
    """``open()`` for writing, through :func:`atomic_path`: the file appears only on success."""
    if "r" in file_mode or "a" in file_mode or "+" in file_mode:
        raise ValueError(f"atomic_open writes a new file; mode {file_mode!r} is not one")
    with atomic_path(output, inputs=inputs, replace=replace, what=what, flag=flag,
                     mode=mode) as tmp, open(tmp, file_mode, **open_kwargs) as handle:
        yield handle


@contextlib.contextmanager
def atomic_dir(
    output: PathLike,
    *,
    replace: bool = True,
    what: str = "output",
    flag: str = "--force",
) -> Iterator[Path]:
    """Yield a temporary directory beside ``output``; rename it onto ``output`` only on success.

    For outputs that are a folder of files (a Parquet partition): readers see the whole folder
    or none of it. The temporary name starts with a dot, which dataset readers (pyarrow,
    DuckDB's hive globbing of ``*.parquet``) skip. An existing ``output`` (when ``replace``) is
    moved aside first and removed after the new one is in place; if that swap fails the old
    one is put back. On any exception the temporary directory is removed, ``output`` untouched.
    """
    import shutil

    out = Path(output)
    if not replace and (out.exists() or out.is_symlink()):
        raise UsageError(f"{out}: the {what} exists; pass {flag} to replace it")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent))
    except OSError as exc:
        raise TrasseError(f"{out}: cannot write the {what}: {exc.strerror or exc}") from None
    try:
        yield tmp
        for child in tmp.iterdir():  # the data is on disk before the name points at it
            if child.is_file():
                with open(child, "rb") as done:
                    os.fsync(done.fileno())
        os.chmod(tmp, 0o777 & ~_umask())
        aside = None
        if out.exists() or out.is_symlink():
            if not replace:
                raise UsageError(f"{out}: the {what} appeared while writing; pass {flag} to "
                                 "replace it")
            aside = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
            os.replace(out, aside / out.name)
        try:
            os.replace(tmp, out)
        except BaseException:
            if aside is not None:
                os.replace(aside / out.name, out)
            raise
        if aside is not None:
            shutil.rmtree(aside, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
