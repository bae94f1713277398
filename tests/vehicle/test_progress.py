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


def _run_on_pty(argv: list[str], env: dict[str, str]) -> tuple[int, bytes, bytes]:
    """Run ``trasse ARGV`` with stderr on a real pseudo-terminal (80 columns): (exit code,
    what the terminal showed, stdout)."""
    import subprocess
    import sys

    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    try:
        proc = subprocess.Popen([sys.executable, "-m", "trasse", *argv], stdout=subprocess.PIPE,
                                stderr=slave, env=env)
        os.close(slave)
        shown = b""
        while True:
            ready = select.select([master], [], [], 0.2)[0]
            if ready:
                try:
                    chunk = os.read(master, 65536)
                except OSError:  # the child closed the terminal (EIO on Linux)
                    break
                if not chunk:
                    break
                shown += chunk
            elif proc.poll() is not None:
                break
        out = proc.stdout.read()
        return proc.wait(timeout=60), shown, out
    finally:
        os.close(master)


def test_match_shows_its_bar_on_a_terminal_only(tmp_path):
    """`trasse match` (the bar replaced its hand-written percentage): a tqdm bar on a
    terminal, counting seconds of the drive to its length; none with -q; none on a pipe."""
    import subprocess
    import sys

    from trasse.cli import main
    from vehicle.town import write_town

    town = write_town(tmp_path / "town.osm")
    drive = tmp_path / "drive.mcap"
    assert main(["simulate", "--map", str(town), "--duration", "30", "-o", str(drive),
                 "-q"]) == 0
    env = {**os.environ, "TRASSE_PROGRESS_DELAY": "0"}  # the 2 s delay would hide a short run
    code, shown, _ = _run_on_pty(["match", str(drive), "--map", str(town)], env)
    assert code == 0, shown
    assert b"match drive.mcap" in shown and b"s/" in shown and b"%|" in shown, shown
    assert b"epochs" in shown  # the summary line after the bar
    assert b"matching" not in shown  # the old hand-written line is gone
    code, quiet, _ = _run_on_pty(["match", str(drive), "--map", str(town), "-q"], env)
    assert code == 0 and quiet == b"", quiet
    piped = subprocess.run([sys.executable, "-m", "trasse", "match", str(drive), "--map",
                            str(town)], capture_output=True, env=env, check=True)
    assert b"%|" not in piped.stderr and b"\r" not in piped.stderr
    assert b"epochs" in piped.stderr


def test_follow_polls_work_that_has_no_progress_hook():
    """follow(): a library call without a hook (an import, the live drive) moves the bar
    from a background thread; close() stops the polling."""
    import threading
    import time

    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    try:
        with open(slave, "w", closefd=False) as tty:
            done = [0]
            with Progress(None, "import x.log", unit="rec", stream=tty, delay_s=0.0) as bar:
                bar.follow(lambda: done[0], every_s=0.02)
                for n in range(1, 6):
                    done[0] = n * 100
                    time.sleep(0.1)
                reached = bar._bar.n
            assert reached == 500
            assert not [t for t in threading.enumerate() if t.name == "progress"]
            tty.flush()
            shown = _read_all(master)
            assert b"import x.log" in shown and b"00rec [" in shown, shown  # an int count
    finally:
        os.close(master)
        os.close(slave)


def test_notes_stand_above_the_bar_and_a_sizeless_terminal_still_shows_it(capsys):
    master, slave = os.openpty()  # no TIOCSWINSZ: the terminal reports 0 × 0
    try:
        with open(slave, "w", closefd=False) as tty:
            with Progress(None, "eval", unit="step", stream=tty, delay_s=0.0,
                          leave=True) as bar:
                for k in range(3):
                    bar.note(f"[eval] step {k}")
                    bar.update()
                bar.set_postfix(failed=1)
            tty.flush()
            shown = _read_all(master).decode()
        assert all(f"[eval] step {k}\r\n" in shown for k in range(3))
        assert "eval: 3step" in shown and "failed=1" in shown
    finally:
        os.close(master)
        os.close(slave)
    # no terminal: the notes are plain lines on stderr, nothing else
    with progress(None, "eval", stream=io.StringIO()) as bar:
        bar.note("[eval] plain")
    assert capsys.readouterr().err == "[eval] plain\n"
