"""A pseudo-terminal a program opens as if it were a GNSS receiver's serial port.

The one pty writer: the live bench (:mod:`vehicle.simulator.live`) and the daemon's matched
NMEA output (:mod:`logger.daemon.outputs`) both write sentences to the master side of one of
these. The slave is raw (no echo, no line editing: a byte pipe like a USB receiver) and held
open by us, so readers may come and go without the master seeing a hang-up. Writes never block:
a full pty (nobody reading) makes :meth:`RawPty.write` return False, and the caller decides
whether to drop the data or :meth:`flush_unread` and try again.
"""

from __future__ import annotations

import contextlib
import errno
import os
import termios
import tty


class RawPty:
    """Master and slave of a fresh raw pty; ``path`` is the slave's device name."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)

    def write(self, data: bytes) -> bool:
        """Write all of ``data`` now, or nothing and return False (the pty is full)."""
        try:
            os.write(self.master, data)
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EIO):
                raise
            return False
        return True

    def flush_unread(self) -> None:
        """Throw away what nobody read, so a reader that comes later gets the present."""
        termios.tcflush(self.slave, termios.TCIFLUSH)

    def close(self) -> None:
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)
