"""The player: reader → scheduler → sink, with loop, progress and statistics.

Like rosbag2's player, the options (rate, start/end, loop, topics, pause/step) belong here and
not to storage: :mod:`replay.reader` only reads, :mod:`replay.scheduler` only times, and a
:mod:`replay.sinks` sink only delivers.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from operator import itemgetter

import numpy as np

from replay.reader import ReplayReport, iter_batches, iter_column_batches
from replay.scheduler import Controls, Scheduler, ScheduleStats, realtime_priority
from replay.sinks import McapSink, Sink
from vehicle import layout
from vehicle.can_columns import ColumnBatch


@dataclass
class PlayStats:
    """What a run played, how fast, and how well it kept time."""

    messages: int = 0  # read and offered to the sink
    delivered: int = 0  # accepted by the sink
    per_topic: Counter[str] = field(default_factory=Counter)
    loops: int = 0
    wall_s: float = 0.0
    recording_s: float = 0.0  # host-time span played
    quit_early: bool = False
    realtime: bool = False  # ran with SCHED_FIFO priority
    schedule: ScheduleStats | None = None
    report: ReplayReport = field(default_factory=ReplayReport)

    @property
    def messages_per_s(self) -> float:
        return self.messages / self.wall_s if self.wall_s > 0 else 0.0

    def summary(self) -> str:
        lines = [f"played {self.messages} messages ({self.delivered} delivered) in "
                 f"{self.wall_s:.2f} s: {self.messages_per_s:,.0f} messages/s, "
                 f"{self.recording_s:.2f} s of recording"
                 + (f", {self.loops} loops" if self.loops > 1 else "")
                 + (" (quit)" if self.quit_early else "")]
        if self.schedule is not None:
            lines.append(str(self.schedule) + (" (SCHED_FIFO)" if self.realtime else ""))
        if self.report.damaged:
            lines.append(self.report.summary())
        return "\n".join(lines)


#: progress callback: (host time of the last message, messages so far, paused)
Progress = Callable[[int, int, bool], None]


class Player:
    """Play recordings into a sink: ``Player(paths, sink, rate=1.0).run() -> PlayStats``.

    ``rate=None`` plays as fast as possible. ``start_ns``/``end_ns`` are absolute host times
    (see :func:`replay.reader.recording_span` to turn offsets into them). ``loop`` repeats
    until ``controls.quit()`` (or ``max_loops``).
    """

    def __init__(self, paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
                 sink: Sink, rate: float | None = 1.0, *, topics: Iterable[str] | None = None,
                 start_ns: int | None = None, end_ns: int | None = None, loop: bool = False,
                 max_loops: int | None = None, controls: Controls | None = None,
                 progress: Progress | None = None, spin_s: float = 0.0001,
                 realtime: bool = False) -> None:
        self.paths = paths
        self.sink = sink
        self.rate = rate
        self.topics = list(topics) if topics is not None else None
        self.start_ns = start_ns
        self.end_ns = end_ns
        self.loop = loop
        self.max_loops = max_loops
        self.controls = controls or Controls()
        self.progress = progress
        self.scheduler = Scheduler(rate, self.controls, spin_s)
        self.realtime = realtime

    def run(self) -> PlayStats:
        with realtime_priority(self.realtime and self.rate is not None) as realtime:
            stats = self._run()
        stats.realtime = realtime
        return stats

    def _run(self) -> PlayStats:
        stats = PlayStats()
        controls = self.controls
        send = self.sink.send
        send_batch = getattr(self.sink, "send_batch", None)  # optional, see CallbackSink
        # optional too (the null sink): whole batches with CAN as columns, no object per frame
        send_columns = getattr(self.sink, "send_columns", None) if self.rate is None else None
        read = iter_batches if send_columns is None else iter_column_batches
        per_topic = stats.per_topic
        wait = self.scheduler.wait
        progress = self.progress
        first_t = last_t = None
        t0 = time.perf_counter()
        last_progress = 0.0
        while True:
            stats.loops += 1
            report = ReplayReport()
            self.scheduler.restart()
            for batch in read(self.paths, self.topics, self.start_ns, self.end_ns, report):
                if isinstance(batch, ColumnBatch) and (controls.paused or not len(batch)):
                    batch = batch.timed()  # paused: message by message below
                if isinstance(batch, ColumnBatch) or (self.rate is None and not controls.paused):
                    # the fast path: no timing, no per-message bookkeeping beyond counting
                    if isinstance(batch, ColumnBatch):
                        stats.delivered += send_columns(batch)
                        first, last = _count_columns(batch, per_topic)
                    elif not batch:
                        continue
                    else:
                        if send_batch is not None:
                            stats.delivered += send_batch(batch)
                        else:
                            for t, topic, record in batch:
                                if send(topic, record, t):
                                    stats.delivered += 1
                        per_topic.update(map(itemgetter(1), batch))
                        first, last = batch[0][0], batch[-1][0]
                    stats.messages += len(batch)
                    if first_t is None:
                        first_t = first
                    last_t = last
                    if progress is not None and time.perf_counter() - last_progress > 0.2:
                        progress(last_t, stats.messages, False)
                        last_progress = time.perf_counter()
                    if controls.quitting:
                        break
                    continue
                for t, topic, record in batch:
                    wait(t)
                    if controls.quitting:
                        break
                    if send(topic, record, t):
                        stats.delivered += 1
                    stats.messages += 1
                    per_topic[topic] += 1
                    if first_t is None:
                        first_t = t
                    last_t = t
                    if progress is not None:
                        now = time.perf_counter()
                        if now - last_progress > 0.2 or controls.paused:
                            progress(t, stats.messages, controls.paused)
                            last_progress = now
                if controls.quitting:
                    break
            stats.report = report
            if report.damaged and last_t is not None and isinstance(self.sink, McapSink):
                # a recording written from damaged input keeps the account of what was lost
                for diag in report.diagnostics(last_t):
                    send(layout.DIAGNOSTICS_TOPIC, diag, last_t)
            if controls.quitting:
                stats.quit_early = True
                break
            if not self.loop or (self.max_loops is not None and stats.loops >= self.max_loops):
                break
            if report.messages == 0:
                break  # nothing to loop over
        stats.wall_s = time.perf_counter() - t0
        if first_t is not None and last_t is not None:
            stats.recording_s = (last_t - first_t) / 1e9
        if self.rate is not None:
            stats.schedule = self.scheduler.stats()
        if progress is not None and last_t is not None:
            progress(last_t, stats.messages, False)
        return stats


def _count_columns(batch: ColumnBatch, per_topic: Counter[str]) -> tuple[int, int]:
    """Count a column batch's messages per topic; its first and last host time."""
    times = [t for _pos, (t, _topic, _record) in batch.others]
    per_topic.update(topic for _pos, (_t, topic, _record) in batch.others)
    can = batch.can
    if can is not None and len(can):
        for k, n in enumerate(np.bincount(can.bus, minlength=len(can.topics)).tolist()):
            if n:
                per_topic[can.topics[k]] += n
        times += [int(can.t_ns.min()), int(can.t_ns.max())]
    return min(times), max(times)
