"""Offline matching of a recording: the online engine fed as fast as the machine allows.

Data flows one way (records → measurements → engine → sinks); the same :class:`OnlineMatcher`
runs in the daemon on live records.
"""

from __future__ import annotations

import contextlib
import gc
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.inputs import MeasurementDecoder, OdometryRun
from matcher.online.source import RecordingStream
from matcher.online.verdict import (
    NO_START_MESSAGE,
    NoStartError,
    match_warnings,
    warning_diagnostics,
)
from vehicle.can_columns import ColumnBatch
from vehicle.profile import VehicleProfile
from vehicle.records import Diagnostic, MatchedPosition

if TYPE_CHECKING:  # the sinks' module (MCAP writer, Foxglove schemas) loads only with a sink
    from matcher.online.outputs import MatchSink

__all__ = ["MatchSummary", "match_records"]


@dataclass
class MatchSummary:
    epochs: int = 0
    decided: int = 0
    fixes_accepted: int = 0
    fixes_rejected: int = 0
    diagnostics: int = 0
    route: list[int] = field(default_factory=list)
    wall_s: float = 0.0
    span_s: float = 0.0
    wheel_scale: float = 1.0
    yaw_bias_deg_s: float | None = None
    methods: dict[str, int] = field(default_factory=dict)
    #: reasons not to trust the output (:func:`matcher.online.verdict.match_warnings`); also
    #: written to the sinks as ``/diagnostics`` of kind ``untrusted``
    warnings: list[str] = field(default_factory=list)


def match_records(records: Iterable[object], net, profile: VehicleProfile | None,
                  config: EngineConfig | None = None, sinks: Iterable[MatchSink] = (),
                  progress: Callable[[int], None] | None = None) -> MatchSummary:
    """Match every record; write each epoch and diagnostic to the sinks (not closed here).

    A :class:`~matcher.online.source.RecordingStream` (``iter_recording``) is read and decoded
    a batch at a time (same measurements, several times faster); any other iterable record
    by record. ``progress(t_ns)`` is called about every 0.5 s of wall time with the current
    host time.
    """
    sinks = list(sinks)
    for sink in sinks:  # sinks that draw the map (McapSink's /match/route) need the network
        attach = getattr(sink, "attach_map", None)
        if attach is not None:
            attach(net)
    engine = OnlineMatcher(net, config)
    decoder = MeasurementDecoder(profile, speeds=False)  # the engine ignores them
    summary = MatchSummary()
    start = time.perf_counter()
    with _long_lived_objects_frozen():
        if isinstance(records, RecordingStream):
            first_t, last_t, n_diag = _match_batches(records.batches(), engine, decoder,
                                                     summary, sinks, progress)
        else:
            first_t, last_t, n_diag = _match_each(records, engine, decoder, summary, sinks,
                                                  progress)
    summary.wall_s = time.perf_counter() - start
    if engine.gate.accepted + engine.gate.rejected == 0 and engine.config.start is None:
        raise NoStartError(NO_START_MESSAGE)
    summary.span_s = (last_t - first_t) * 1e-9 if first_t is not None else 0.0
    summary.route = engine.route()
    summary.fixes_accepted = engine.gate.accepted
    summary.fixes_rejected = engine.gate.rejected
    summary.diagnostics = n_diag
    summary.wheel_scale = engine.gate.wheel_scale
    bias = engine.yaw_bias_rad_s
    summary.yaw_bias_deg_s = None if bias is None else bias * 57.29577951308232
    summary.warnings = match_warnings(
        epochs=summary.epochs, decided=summary.decided, fixes_accepted=engine.gate.accepted,
        fixes_seen=engine.gate.accepted + engine.gate.rejected, off_road=engine.off_road_fixes,
        lost_epochs=engine.lost_epochs, start_off_map=engine.start_off_map,
        relocalisations=engine.relocalisations)
    if summary.warnings:
        summary.diagnostics += _drain(warning_diagnostics(last_t or 0, summary.warnings), sinks)
    return summary


@contextlib.contextmanager
def _long_lived_objects_frozen() -> Iterator[None]:
    """Everything alive when the match starts (modules, the map, the DBC) moved out of the
    cyclic garbage collector's sight for the run (:func:`gc.freeze`), and back afterwards.

    The engine allocates a few hundred thousand short-lived objects per 10 minutes of
    driving, so the collector's older generations run now and then, and each of those runs
    would walk the objects of the imports and the map again (a fresh ``trasse match`` of a
    600 s drive: 35 → 28 ms of collection at 1 Hz GNSS, 51 → 41 ms at 10 Hz). Left alone when
    a caller froze objects already (its freeze is its own to undo)."""
    if gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def _match_batches(batches: Iterable[ColumnBatch], engine: OnlineMatcher,
                   decoder: MeasurementDecoder, summary: MatchSummary, sinks: list[MatchSink],
                   progress: Callable[[int], None] | None) -> tuple[int | None, int | None, int]:
    """The file path: whole batches decoded at once into fixes, diagnostics and the runs of
    odometry between them (:meth:`MeasurementDecoder.decode_runs`, :meth:`OnlineMatcher.feed_run`).

    Sinks see what :func:`_match_each` writes, in the same order, with one exception that
    needs a frame carrying two mapped quantities: the engine's diagnostics are written after
    each measurement here, after each record there.
    """
    report = _Progress(progress)
    first_t = last_t = None
    n_diag = 0
    for batch in batches:
        lo, hi = _batch_span(batch)
        if lo is not None:
            first_t = lo if first_t is None else first_t
            last_t = hi
        for m in decoder.decode_runs(batch):
            kind = type(m)
            if kind is Diagnostic:
                n_diag += 1
                for sink in sinks:
                    sink.diagnostic(m)
                continue
            outputs = engine.feed_run(m) if kind is OdometryRun else engine.feed(m)
            if outputs:  # most runs (10 Hz: five wheel steps) have none
                _emit(outputs, summary, sinks)
            if engine.diagnostics:
                n_diag += _drain(engine.diagnostics, sinks)
        report(last_t)
    return first_t, last_t, n_diag


class _Progress:
    """Calls ``progress`` with the latest host time at most every half second (wall)."""

    def __init__(self, progress: Callable[[int], None] | None) -> None:
        self._progress = progress
        self._next = time.perf_counter() + 0.5

    def __call__(self, t_ns: int | None) -> None:
        if self._progress is None or t_ns is None:
            return
        now = time.perf_counter()
        if now >= self._next:
            self._progress(t_ns)
            self._next = now + 0.5


def _emit(outputs: list[MatchedPosition], summary: MatchSummary, sinks: list[MatchSink]
          ) -> None:
    """Count the epochs and hand them to every sink."""
    methods = summary.methods
    for out in outputs:
        summary.epochs += 1
        summary.decided += out.decided
        methods[out.method] = methods.get(out.method, 0) + 1
        for sink in sinks:
            sink.write(out)


def _drain(diagnostics: list[Diagnostic], sinks: list[MatchSink]) -> int:
    """Hand pending diagnostics to every sink and empty the list; returns how many."""
    if not diagnostics:
        return 0
    pending = list(diagnostics)
    diagnostics.clear()
    for d in pending:
        for sink in sinks:
            sink.diagnostic(d)
    return len(pending)


def _batch_span(batch: ColumnBatch) -> tuple[int | None, int | None]:
    """(first, last) host time of a batch's records (they are in time order)."""
    times = [t for _p, (t, _topic, _r) in batch.others if t is not None]
    if batch.can is not None and len(batch.can):
        times += [int(batch.can.t_ns.min()), int(batch.can.t_ns.max())]
    return (min(times), max(times)) if times else (None, None)


def _match_each(records: Iterable[object], engine: OnlineMatcher, decoder: MeasurementDecoder,
                summary: MatchSummary, sinks: list[MatchSink],
                progress: Callable[[int], None] | None) -> tuple[int | None, int | None, int]:
    """Record by record (live streams and plain iterables)."""
    report = _Progress(progress)
    first_t = last_t = None
    n_diag = 0
    for record in records:
        t = getattr(record, "t_ns", None)
        if t is not None:
            first_t = t if first_t is None else first_t
            last_t = t
        for m in decoder.decode(record):
            _emit(engine.feed(m), summary, sinks)
        n_diag += _drain(decoder.diagnostics, sinks) + _drain(engine.diagnostics, sinks)
        report(t)
    return first_t, last_t, n_diag
