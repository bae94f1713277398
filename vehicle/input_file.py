"""The one check every command makes of a file it is given to read.

A missing file is bad data (exit 1); a directory, a pipe or a device where a file belongs is
bad usage (exit 2). Checked before opening, because opening a FIFO for reading blocks until
someone writes to it, and a directory gives a different error on every platform.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from vehicle.errors import TrasseError, UsageError


def check_input_file(path: str | os.PathLike[str], what: str = "file") -> int:
    """The size of ``path`` if it is a regular file that exists; else a one-line error naming
    it (:class:`TrasseError` when missing or unreadable, :class:`UsageError` when it is a
    directory or not a regular file)."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise TrasseError(f"{path}: no such file") from None
    except OSError as exc:
        raise TrasseError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise UsageError(f"{path}: is a directory; give a {what}")
    if not stat.S_ISREG(st.st_mode):
        raise UsageError(f"{path}: not a regular file (a pipe, device or socket); give a "
                         f"{what}")
    if not os.access(path, os.R_OK):
        raise TrasseError(f"{path}: cannot read: permission denied")
    return st.st_size
