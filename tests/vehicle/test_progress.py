"""The one progress helper: a bar on a terminal (a real pseudo-terminal here), nothing on a pipe
or a file, nothing with -q, nothing before the delay."""

from __future__ import annotations

import fcntl
import io
import os
import select
import struct
import termios

from vehicle.progress import Progress, progress, wanted


def _read_all(fd: int) -> bytes:
    out = b""
    while select.select([fd], [], [], 0.2)[0]:
        chunk = os.read(fd, 65536)
        if not chunk:
            break
        out += chunk
    return out


def test_a_terminal_gets_a_bar_and_quiet_gets_nothing():
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))  # a real size
    try:
        with open(slave, "w", closefd=False) as tty:
            assert wanted(stream=tty) and not wanted(quiet=True, stream=tty)
            with Progress(10, "decode x.mcap", unit="msg", stream=tty, delay_s=0.0) as bar:
                for _ in range(10):
                    bar.update()
            tty.flush()
            shown = _read_all(master)
            assert b"decode x.mcap" in shown and b"/10" in shown
            with Progress(10, "quiet", stream=tty, quiet=True, delay_s=0.0) as bar:
                bar.update(10)
            with Progress(10, "late", stream=tty) as bar:  # finishes before the 2 s delay
                bar.advance_to(10)
            tty.flush()
            assert _read_all(master) == b""
    finally:
        os.close(master)
        os.close(slave)


def test_a_pipe_or_file_gets_nothing(tmp_path):
    buffer = io.StringIO()
    assert not wanted(stream=buffer)
    with progress(5, "x", stream=buffer) as bar:
        bar.update(5)
    assert buffer.getvalue() == "" and not bar.enabled
    with open(tmp_path / "log.txt", "w") as f, progress(None, "y", stream=f) as bar:
        bar.update(3)
    assert (tmp_path / "log.txt").read_text() == ""
