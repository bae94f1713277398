"""The one progress display every long-running command uses (tqdm, on stderr).

Progress is for a person watching a terminal: it goes to stderr (stdout stays the command's
output or ``--json`` summary), it is silent when stderr is not a terminal (a pipe, a log
file, systemd's journal) or with ``-q``, and it appears only once the work has taken
:data:`DELAY_S`, so quick runs print nothing at all.
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Callable
from types import TracebackType
from typing import IO, TYPE_CHECKING

if TYPE_CHECKING:  # tqdm loads with the first bar shown: a pipe, a log or -q never needs it
    from tqdm import tqdm

#: seconds of work before a bar appears (commands that finish sooner show none); the
#: environment's TRASSE_PROGRESS_DELAY overrides it (0: at once, e.g. to see a short run's bar)
DELAY_S = 2.0


def _delay_s() -> float:
    try:
        return float(os.environ.get("TRASSE_PROGRESS_DELAY", DELAY_S))
    except ValueError:
        return DELAY_S


def wanted(quiet: bool = False, stream: IO[str] | None = None) -> bool:
    """Whether progress should be shown: not ``quiet`` and the stream is a terminal."""
    stream = sys.stderr if stream is None else stream
    if quiet:
        return False
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # closed or a stream without isatty
        return False


class Progress:
    """A progress bar over ``total`` units (``None``: a counter without an end).

    Use as a context manager; :meth:`update` adds, :meth:`advance_to` sets the position (e.g.
    bytes read so far). When not :func:`wanted` every call is a no-op.
    """

    def __init__(self, total: float | None, desc: str, *, unit: str = "it",
                 quiet: bool = False, stream: IO[str] | None = None,
                 unit_scale: bool = False, delay_s: float | None = None,
                 leave: bool = False) -> None:
        stream = sys.stderr if stream is None else stream
        self.enabled = wanted(quiet, stream)
        self._bar: tqdm | None = None
        self._stop: Callable[[], None] | None = None
        self._n: float = 0  # an int while the updates are (tqdm then shows no .0)
        if self.enabled:
            from tqdm import tqdm

            try:  # a terminal that reports no size (a bare pseudo-terminal) gets 80 × 24: tqdm
                # would otherwise take 0 rows and hide the bar
                size = os.get_terminal_size(stream.fileno())
                sized = size.columns > 0 and size.lines > 0
            except (OSError, ValueError, AttributeError):
                sized = False
            self._bar = tqdm(total=total, desc=desc, unit=unit, file=stream, leave=leave,
                             delay=_delay_s() if delay_s is None else delay_s,
                             unit_scale=unit_scale, dynamic_ncols=sized,
                             ncols=None if sized else 80, nrows=None if sized else 24,
                             mininterval=0.2)

    def update(self, n: float = 1) -> None:
        if self._bar is not None:
            self._bar.update(n)
            self._n += n

    def note(self, message: str) -> None:
        """A line of text above the bar (tqdm keeps the bar below it), or on stderr as it is
        when no bar is shown."""
        if self._bar is not None:
            self._bar.write(message, file=self._bar.fp)
        else:
            print(message, file=sys.stderr, flush=True)

    def set_postfix(self, **values: object) -> None:
        """Numbers shown after the bar (e.g. ``failed=2``)."""
        if self._bar is not None:
            self._bar.set_postfix(values, refresh=False)

    def advance_to(self, position: float) -> None:
        """Move the bar to ``position`` (never backwards)."""
        if self._bar is not None and position > self._n:
            self._bar.update(position - self._n)
            self._n = position

    def follow(self, position: Callable[[], float], every_s: float = 0.25
               ) -> Callable[[], None]:
        """Poll ``position()`` from a background thread and move the bar there, for work
        that runs inside a library call with no progress hook (a live replay, an import);
        returns the function that stops the polling (:meth:`close` stops it too)."""
        if self._bar is None:
            return lambda: None
        done = threading.Event()

        def poll() -> None:
            while not done.wait(every_s):
                try:
                    self.advance_to(position())
                except Exception:  # a value read mid-update (a dict resized): try again later
                    continue

        thread = threading.Thread(target=poll, name="progress", daemon=True)
        thread.start()

        def stop() -> None:
            done.set()
            thread.join()

        self._stop = stop
        return stop

    def close(self) -> None:
        if self._stop is not None:
            stop, self._stop = self._stop, None
            stop()
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def progress(total: float | None, desc: str, *, unit: str = "it", quiet: bool = False,
             stream: IO[str] | None = None, unit_scale: bool = False) -> Progress:
    """A :class:`Progress` (the usual way to make one)."""
    return Progress(total, desc, unit=unit, quiet=quiet, stream=stream, unit_scale=unit_scale)


def working(desc: str, *, quiet: bool = False) -> Progress:
    """A counter of the seconds a step without a progress hook has run (loading a map,
    estimating clocks): after the usual delay the user sees that it is working and for how
    long. Use as a context manager."""
    import time

    bar = Progress(None, desc, unit="s", quiet=quiet)
    start = time.monotonic()
    bar.follow(lambda: int(time.monotonic() - start))
    return bar
