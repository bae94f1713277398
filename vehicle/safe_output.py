"""The one output discipline every command that writes a file goes through.

Data is sacred: no command may overwrite one of its own inputs (whatever the spelling,
symlink or hard link), replace an existing recording unless asked to, or leave a failed run's
stub where a good earlier output was. So every output is

1. checked against the inputs by identity (``os.path.samefile``: device and inode), not by
   name; an input folder (a Kubicka map, a log segment) protects every file in it;
2. refused when it exists and the caller does not allow replacing it (recordings without
   ``--force``, as rosbag2 refuses an existing output folder); a text output that may replace
   its own earlier file still refuses to replace an MCAP recording (``replace_recordings``);
3. checked against the run's other outputs (:func:`check_distinct`): two flags, one file;
4. written under a temporary name in a private ``.NAME.XXXX.part`` folder beside the target
   and renamed into place only when the run succeeded, so an interrupted or failed run leaves
   the earlier file as it was (:func:`atomic_path`, :func:`atomic_open`, and
   :class:`PendingOutput` for writers that outlive one ``with`` block).

Missing parent directories are created; where that is impossible the error names the path.
The recording writer itself (:class:`vehicle.recording.RecordingWriter`) creates its file
with ``O_EXCL`` unless told to replace, so no code path clobbers a recording by accident.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any, TypedDict, Unpack

from vehicle.errors import TrasseError, UsageError
from vehicle.mcap_walk import MCAP_MAGIC

PathLike = str | os.PathLike[str]
#: errors of a write without a file name attached: disk full, quota, size limit, I/O, read-only
_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO, errno.EROFS}


def same_file(a: PathLike, b: PathLike) -> bool:
    """Whether two paths name one file (device and inode), so no spelling gets around the check."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _in_folder(out: Path, folder: PathLike) -> bool:
    """Whether the existing file ``out`` is one of the files of the input folder ``folder``
    (a Kubicka map, a log segment): compared by identity, so a hard link is caught too."""
    try:
        st = out.stat()
    except OSError:
        return False
    for root, _dirs, files in os.walk(folder):
        for name in files:
            with contextlib.suppress(OSError):
                other = os.stat(os.path.join(root, name))
                if (other.st_dev, other.st_ino) == (st.st_dev, st.st_ino):
                    return True
    return False


def is_recording(path: PathLike) -> bool:
    """Whether ``path`` is an existing MCAP file (its magic), i.e. data no text output may
    silently replace."""
    try:
        with open(path, "rb") as f:
            return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
    except OSError:
        return False


def check_output(
    output: PathLike,
    *,
    inputs: Iterable[PathLike] = (),
    replace: bool = True,
    what: str = "output",
    flag: str = "--force",
    replace_recordings: bool = True,
) -> Path:
    """Refuse an output that is an input or (unless ``replace``) exists; create its parents.

    An input may be a folder: then none of the files in it may be the output. With
    ``replace_recordings=False`` an output that may replace an earlier file of its own kind
    (a CSV) still refuses to replace an MCAP recording without ``flag``.

    Returns the output as a ``Path``. Raises :class:`UsageError` (exit 2) with one line naming
    the file, or :class:`TrasseError` when the parent directory cannot be made.
    """
    out = Path(output)
    for source in inputs:
        if same_file(out, source):
            raise UsageError(f"{out}: the {what} is the same file as the input {source}; "
                             "choose another output path")
        if os.path.isdir(source) and _in_folder(out, source):
            raise UsageError(f"{out}: the {what} is a file of the input folder {source}; "
                             "choose another output path")
    if out.is_dir():
        raise UsageError(f"{out}: the {what} is a directory; give a file name")
    if not replace and (out.exists() or out.is_symlink()):
        raise UsageError(f"{out}: the {what} exists; pass {flag} to replace it")
    if not replace_recordings and out.is_file() and is_recording(out):
        raise UsageError(f"{out}: exists and is an MCAP recording; pass {flag} to replace it "
                         f"with the {what}")
    parent = out.parent
    if not parent.is_dir():
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise TrasseError(f"{parent}: cannot create the {what}'s directory: "
                              f"{exc.strerror or exc}") from None
    return out


def output_key(path: PathLike) -> tuple[int, int, str]:
    """Identity of the file ``path`` names, or would create: ``(device, inode, "")`` of an
    existing file, else ``(device, inode, name)`` of its directory and its name. Two outputs
    with one key are one file, whatever their spelling."""
    p = Path(path)
    try:
        st = p.stat()
        return (st.st_dev, st.st_ino, "")
    except OSError:
        pass
    try:
        st = p.parent.stat()
        return (st.st_dev, st.st_ino, p.name)
    except OSError:  # the directory does not exist yet: compare the normalised spelling
        return (-1, -1, os.path.abspath(p))


def check_distinct(outputs: Iterable[tuple[str, PathLike]]) -> None:
    """Refuse two outputs of one run that are one file (``[("--csv", a), ("-o", b)]``)."""
    seen: dict[tuple[int, int, str], tuple[str, PathLike]] = {}
    for flag, path in outputs:
        key = output_key(path)
        if key in seen:
            other_flag, other = seen[key]
            raise UsageError(f"{path}: {flag} and {other_flag} {other} are the same file; "
                             "give each output its own path")
        seen[key] = (flag, path)


def _default_mode() -> int:
    """The mode a plain ``open()`` would give a new file under the current umask."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _fsync_dir(directory: Path) -> None:
    """Make a rename durable: the directory entry is on disk, not only the data."""
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


class PendingOutput:
    """An output being written under a temporary name; :meth:`commit` puts it in place.

    The streaming form of :func:`atomic_path`, for writers that live longer than one
    ``with`` block (a sink opened before the run and closed after it). :attr:`path` is a
    name that does not exist yet, inside a private ``.NAME.XXXX.part`` directory beside the
    target, with the target's own file name (so writers that look at the suffix see the
    right one, and a writer that refuses an existing file can create it). :meth:`commit`
    renames it onto the target (a rename never writes through a link, so a hard-linked or
    symlinked earlier file is replaced, not modified); :meth:`discard` removes it and leaves
    the target as it was. An existing target that is not a regular file (``/dev/stdout``, a
    FIFO) has no earlier content to protect and cannot be renamed over: it is written directly.
    """

    def __init__(
        self,
        output: PathLike,
        *,
        inputs: Iterable[PathLike] = (),
        replace: bool = True,
        what: str = "output",
        flag: str = "--force",
        mode: int | None = None,
        replace_recordings: bool = True,
    ) -> None:
        self.target = check_output(output, inputs=inputs, replace=replace, what=what, flag=flag,
                                   replace_recordings=replace_recordings)
        self.replace, self.what, self.flag, self.mode = replace, what, flag, mode
        self.done = False
        self._dir: Path | None = None
        if self.target.exists() and not self.target.is_file():
            self.path = self.target  # a device or FIFO: nothing to rename, nothing to keep
            return
        try:
            self._dir = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.", suffix=".part",
                                              dir=self.target.parent))
        except OSError as exc:
            raise TrasseError(f"{self.target}: cannot write the {what}: "
                              f"{exc.strerror or exc}") from None
        self.path = self._dir / self.target.name

    def commit(self) -> Path:
        """Rename the finished file onto the target (an empty file if nothing was written)."""
        if self.done:
            return self.target
        if self._dir is None:
            self.done = True
            return self.target
        try:
            with open(self.path, "ab") as done:
                os.fsync(done.fileno())  # the data is on disk before the name points at it
            os.chmod(self.path, _default_mode() if self.mode is None else self.mode)
            if not self.replace and (self.target.exists() or self.target.is_symlink()):
                # appeared while we wrote: still never replace a recording without the flag
                raise UsageError(f"{self.target}: the {self.what} appeared while writing; "
                                 f"pass {self.flag} to replace it")
            os.replace(self.path, self.target)
        except BaseException:
            self.discard()
            raise
        self.done = True
        shutil.rmtree(self._dir, ignore_errors=True)
        _fsync_dir(self.target.parent)
        return self.target

    def discard(self) -> None:
        """Remove the temporary file; the target keeps its earlier content (or stays absent)."""
        self.done = True
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> PendingOutput:
        return self

    def __exit__(self, exc_type: object, exc: BaseException | None, _tb: object) -> None:
        if exc_type is None:
            self.commit()
            return
        self.discard()
        explained = self.explain(exc)
        if explained is not exc:
            raise explained from None

    def explain(self, exc: BaseException | None) -> BaseException | None:
        """A failed write of the temporary file (a full disk, a size limit) as a one-line
        error named after the target (the temporary name means nothing to a user); any other
        exception as it is. Call after :meth:`discard`."""
        if not isinstance(exc, OSError) or self._dir is None:
            return exc
        if exc.filename is not None and not str(exc.filename).startswith(str(self._dir)):
            return exc
        if exc.filename is None and exc.errno not in _WRITE_ERRNOS:
            return exc
        earlier = "the earlier file is unchanged" if self.target.exists() else \
            "nothing was written"
        return TrasseError(f"{self.target}: cannot write the {self.what}: "
                           f"{exc.strerror or exc}; {earlier}")


class OutputOptions(TypedDict, total=False):
    """The keywords of :class:`PendingOutput`, shared by :func:`atomic_path` and
    :func:`atomic_open`."""

    inputs: Iterable[PathLike]
    replace: bool
    what: str
    flag: str
    mode: int | None
    replace_recordings: bool


@contextlib.contextmanager
def atomic_path(output: PathLike, **options: Unpack[OutputOptions]) -> Iterator[Path]:
    """Yield a temporary path (not yet existing) for ``output``; rename it onto ``output``
    only on success (keywords as :class:`PendingOutput`).

    On any exception (or Ctrl-C) the temporary file is removed and ``output`` is untouched.
    The file gets the mode a plain ``open()`` would give it under the umask, or ``mode``.
    """
    with PendingOutput(output, **options) as pending:
        yield pending.path


@contextlib.contextmanager
def atomic_open(output: PathLike, file_mode: str = "w", *, encoding: str | None = None,
                newline: str | None = None, **options: Unpack[OutputOptions]
                ) -> Iterator[IO[Any]]:
    """``open()`` for writing, through :func:`atomic_path`: the file appears only on success."""
    if "r" in file_mode or "a" in file_mode or "+" in file_mode:
        raise ValueError(f"atomic_open writes a new file; mode {file_mode!r} is not one")
    with atomic_path(output, **options) as tmp, \
            open(tmp, file_mode, encoding=encoding, newline=newline) as handle:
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
        _fsync_dir(tmp)
        file_mode = _default_mode()  # a folder: searchable wherever it is readable
        os.chmod(tmp, file_mode | (file_mode & 0o444) >> 2)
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
        _fsync_dir(out.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
