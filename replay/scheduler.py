"""When each message goes out: real time scaled by a rate, or as fast as possible; pause/step.

Real time means: message with host time ``t`` is released at ``wall0 + (t - t0) / rate``.
``time.sleep`` alone overshoots (about 0.1 ms on an idle machine, more under load), so the
scheduler sleeps until ``spin_s`` before the due time and then spins on ``perf_counter_ns``.
The spin is kept short (0.1 ms, enough for the overshoot of an idle machine): a longer spin makes
the process look CPU-bound to the kernel, which on a loaded machine then preempts it for whole
time slices, while 0.1 ms keeps p99 at what sleeping alone gives and p50 far below it (measured
values: benchmarks/README.md, ``benchmarks/bench_replay.py``).

Pausing shifts the schedule by the time spent paused, so a resumed replay continues where it
stopped instead of rushing to catch up.

On a loaded machine any process is preempted by the CPU-hungry ones (a whole CFS time slice,
several ms), so p99 ≤ 2 ms needs either an idle machine or ``realtime=True`` (``trasse replay
--realtime``): the replay thread then runs with ``SCHED_FIFO`` priority 10 while it plays,
where the system permits (measured: benchmarks/README.md); the kernel's RT throttling
still leaves other processes 5 % of each second. Off by default: it is a privilege a bench
replay should ask for, not take.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

_BIN_NS = 10_000  # error histogram resolution: 10 µs
_BINS = 10_000  # up to 100 ms; later releases land in the last bin


@contextlib.contextmanager
def realtime_priority(enabled: bool = True) -> Iterator[bool]:
    """Run the calling thread with SCHED_FIFO (priority 10) inside the block, if permitted;
    yields whether it took effect. The previous policy is restored afterwards."""
    if not enabled or not hasattr(os, "sched_setscheduler"):
        yield False
        return
    try:
        old_policy = os.sched_getscheduler(0)
        old_param = os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except (PermissionError, OSError):
        yield False
        return
    try:
        yield True
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, old_policy, old_param)


class Controls:
    """Pause, resume, single-step and quit, safe to call from another thread (keyboard)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.paused = False
        self.quitting = False
        self._steps = 0

    def pause(self) -> None:
        with self._cond:
            self.paused = True
            self._cond.notify_all()

    def resume(self) -> None:
        with self._cond:
            self.paused = False
            self._cond.notify_all()

    def toggle(self) -> None:
        with self._cond:
            self.paused = not self.paused
            self._cond.notify_all()

    def step(self, n: int = 1) -> None:
        """Release ``n`` more messages while paused (pauses first if running)."""
        with self._cond:
            self.paused = True
            self._steps += n
            self._cond.notify_all()

    def quit(self) -> None:
        with self._cond:
            self.quitting = True
            self._cond.notify_all()

    def wait_while_paused(self) -> bool:
        """Block while paused; True if one step was consumed (the caller releases exactly one
        message and stays paused), False when resumed or quitting."""
        with self._cond:
            while self.paused and not self.quitting and self._steps == 0:
                self._cond.wait(0.1)
            if self.paused and self._steps and not self.quitting:
                self._steps -= 1
                return True
            return False


@dataclass
class ScheduleStats:
    """Release error (actual minus due time) of every message scheduled in real time."""

    count: int
    p50_ms: float
    p99_ms: float
    max_ms: float
    late_over_2ms: int  # messages released more than 2 ms after their due time

    def __str__(self) -> str:
        return (f"schedule error over {self.count} messages: p50 {self.p50_ms:.3f} ms, "
                f"p99 {self.p99_ms:.3f} ms, max {self.max_ms:.3f} ms, "
                f"{self.late_over_2ms} later than 2 ms")


class Scheduler:
    """Releases messages at their (scaled) host time; ``rate=None`` releases immediately."""

    def __init__(self, rate: float | None = 1.0, controls: Controls | None = None,
                 spin_s: float = 0.0001) -> None:
        if rate is not None and rate <= 0:
            raise ValueError(f"rate must be positive, got {rate}")
        self.rate = rate
        self.controls = controls or Controls()
        self.spin_ns = int(spin_s * 1e9)
        self._anchor_wall: int | None = None
        self._anchor_t = 0
        self._hist = [0] * _BINS
        self._count = 0
        self._max_ns = 0
        self._late = 0

    def restart(self) -> None:
        """Forget the anchor: the next message is due immediately (start of a loop)."""
        self._anchor_wall = None

    def wait(self, t_ns: int) -> None:
        """Block until the message at host time ``t_ns`` is due, honouring pause and step."""
        controls = self.controls
        if controls.paused and not controls.quitting:
            paused_at = time.perf_counter_ns()
            if controls.wait_while_paused():  # a single step: due now, schedule continues here
                self._anchor_wall = time.perf_counter_ns()
                self._anchor_t = t_ns
                return
            if self._anchor_wall is not None:
                self._anchor_wall += time.perf_counter_ns() - paused_at
        if self.rate is None or controls.quitting:
            return
        now = time.perf_counter_ns()
        if self._anchor_wall is None:
            self._anchor_wall, self._anchor_t = now, t_ns
        target = self._anchor_wall + int((t_ns - self._anchor_t) / self.rate)
        while True:
            remaining = target - now
            if remaining <= 0:
                break
            if remaining > self.spin_ns:
                # sleep in slices so a pause or quit key acts within 100 ms
                time.sleep(min(remaining - self.spin_ns, 100_000_000) / 1e9)
                if controls.paused or controls.quitting:
                    return self.wait(t_ns)
                now = time.perf_counter_ns()
                continue
            while time.perf_counter_ns() < target:
                pass
            now = time.perf_counter_ns()
            break
        self._record(now - target)

    def _record(self, err_ns: int) -> None:
        err_ns = max(err_ns, 0)
        self._hist[min(err_ns // _BIN_NS, _BINS - 1)] += 1
        self._count += 1
        if err_ns > self._max_ns:
            self._max_ns = err_ns
        if err_ns > 2_000_000:
            self._late += 1

    def stats(self) -> ScheduleStats | None:
        if not self._count:
            return None
        return ScheduleStats(self._count, self._quantile(0.5), self._quantile(0.99),
                             self._max_ns / 1e6, self._late)

    def _quantile(self, q: float) -> float:
        need = q * self._count
        seen = 0
        for i, c in enumerate(self._hist):
            seen += c
            if seen >= need:
                return min((i + 1) * _BIN_NS, self._max_ns) / 1e6  # upper edge of the bin
        return self._max_ns / 1e6
