"""The online matcher inside the daemon: its own thread, a bounded queue, failures contained.

The recording is the appliance's first duty; map matching is a bonus. So the matcher never
runs on the recorder's thread: :meth:`MatcherWorker.submit` (called from the recorder's
``on_record`` hook) only puts the record in a bounded queue and, when the matcher has fallen
behind and the queue is full, drops it and counts the drop. The worker thread feeds the engine
and hands every :class:`~vehicle.records.MatchedPosition` (and every ``Diagnostic`` it reports,
e.g. rejected fixes) to ``on_output`` (the daemon writes them to ``/match/position`` and
``/diagnostics`` and the positions to the outputs). An exception from the engine is logged
and counted; after ``MAX_CONSECUTIVE_ERRORS`` in a row the engine is rebuilt (with a growing
pause), and the recording goes on regardless.

The engine interface is deliberately small; ``[matcher].engine`` names one of the project's
own engines in :data:`ENGINES` (a fixed table: a configuration file that could name any
``module:callable`` would let whoever edits it run code as the daemon's user)::

    factory(config: MatcherConfig, profile: VehicleProfile | None) -> engine
    engine.feed(record) -> Iterable[MatchedPosition | Diagnostic]  # CanFrame or GnssFix
    engine.close() -> None                             # optional
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any, Protocol

from logger.daemon.config import MatcherConfig
from vehicle import layout
from vehicle.profile import VehicleProfile
from vehicle.records import CanFrame, Diagnostic, GnssFix, MatchedPosition

log = logging.getLogger("trasse.matcher")

MAX_CONSECUTIVE_ERRORS = 10
MAX_RESTART_PAUSE_S = 60.0
_STOP = object()


class MatcherEngine(Protocol):
    def feed(self, record: object) -> Iterable[MatchedPosition | Diagnostic]: ...


EngineFactory = Callable[[MatcherConfig, VehicleProfile | None], MatcherEngine]


class OnlineEngine:
    """The project's online matcher behind this interface.

    Records are decoded into measurements through the vehicle profile
    (:class:`matcher.online.inputs.MeasurementDecoder`) and fed to
    :class:`matcher.online.engine.OnlineMatcher`, the same engine ``trasse match`` runs on
    files. The diagnostics both collect (rejected fixes, undecodable frames) are handed on
    with the positions and cleared, so they cannot pile up over weeks.
    """

    def __init__(self, config: MatcherConfig, profile: VehicleProfile | None) -> None:
        from matcher.online.engine import OnlineMatcher
        from matcher.online.inputs import MeasurementDecoder
        from matcher.roadmap import load_map

        if config.map is None:
            raise ValueError("the online matcher needs [matcher].map")
        t0 = time.perf_counter()
        self.net = load_map(config.map)
        log.info("matcher: map %s loaded in %.1f s", config.map, time.perf_counter() - t0)
        self.resumed = None
        #: the stored edge the start was placed on (None: the capture circle), and why the
        #: stored edge was not used when there was one
        self.resumed_edge: int | None = None
        self.resume_fallback: str | None = None
        state = None
        if config.start is None and config.resume and config.state_file is not None:
            from logger.daemon.resume import load_state, resume_fields_of

            state = load_state(config.state_file)
            self.resumed = resume_fields_of(state) if state is not None else None
            if self.resumed is not None:
                lat, lon, radius = self.resumed["start"]
                log.info("matcher: starting from the last matched position %.6f,%.6f "
                         "(capture radius %.0f m, %s)", lat, lon, radius, config.state_file)
        self.engine_config = engine_config(config, self.resumed)
        self.engine = OnlineMatcher(self.net, self.engine_config)
        if state is not None and self.resumed is not None:
            self._start_on_stored_edge(state, config.map)
        if self.engine.start_off_map:
            where = "the last matched position" if self.resumed else "[matcher].start"
            log.warning("matcher: no road within %.0f m of %s %.6f,%.6f (another map?): "
                        "nothing to match from until a GNSS fix comes",
                        self.engine_config.start[2], where, *self.engine_config.start[:2])
        self.decoder = MeasurementDecoder(profile)

    def _start_on_stored_edge(self, state: dict[str, Any], map_path: Any) -> None:
        """Replace the capture circle's start positions by the stored edge's: the car is
        parked where the last drive left it. When that edge is not in this map (or no longer
        where the position is: the map changed) the circle stays, with a warning in the log
        and a ``resume_edge_unusable`` diagnostic."""

        from matcher.online.start import edge_start_alternatives
        from matcher.roadmap.network import heading_from_compass

        edge = state.get("edge_id")
        if isinstance(edge, bool) or not isinstance(edge, int):
            return  # no edge stored (an older state file): the circle, as before
        way = state.get("way_id")
        heading_deg = state.get("heading_deg")
        heading = None if heading_deg is None else heading_from_compass(heading_deg)
        x, y = self.net.projection.to_xy(state["lon"], state["lat"])
        alternatives, why = edge_start_alternatives(
            self.net, float(x), float(y), edge, heading,
            way if isinstance(way, int) and not isinstance(way, bool) else None,
            state.get("along_sigma_m"))
        if alternatives:
            self.engine.alternatives = alternatives
            self.resumed_edge = edge
            log.info("matcher: starting on the stored edge %d (%s)", edge, ", ".join(
                f"edge {a.link.edge} at {a.s:.1f} m" for a in alternatives))
            return
        radius = self.engine_config.start[2]
        self.resume_fallback = f"stored edge {edge} not used: {why}"
        stored_map = state.get("map")
        where = f"it was matched on {stored_map}" if isinstance(stored_map, str) \
            and stored_map != str(map_path) else "another map?"
        message = (f"{self.resume_fallback} ({where}); starting from every road within "
                   f"{radius:.0f} m of the last matched position")
        log.warning("matcher: %s", message)
        self.engine.diagnostics.append(Diagnostic(
            0, "matcher", "resume_edge_unusable", message,
            {"edge_id": edge, "way_id": way, "radius_m": radius}))

    def feed(self, record: object) -> list[MatchedPosition | Diagnostic]:
        out: list[MatchedPosition | Diagnostic] = []
        for measurement in self.decoder.decode(record):
            out.extend(self.engine.feed(measurement))
        for diagnostics in (self.decoder.diagnostics, self.engine.diagnostics):
            if diagnostics:
                out.extend(diagnostics)
                diagnostics.clear()
        return out


def engine_config(config: MatcherConfig, resumed: dict[str, Any] | None = None) -> Any:
    """The matcher settings ``trasse match`` takes as flags, from ``[matcher]``: the same
    engine with the same numbers, whether it runs on a file or in the car. ``resumed``: the
    start fields from the last run's position (:func:`logger.daemon.resume.resume_fields`),
    used only when no ``start`` is configured."""
    from matcher.online.engine import EngineConfig

    start: dict[str, Any] = {"start": config.start} if config.start is not None else (
        resumed or {})
    return EngineConfig(method=config.method, window_m=config.window_m,
                        lane_offset_m=config.lane_offset_m, fix_mode=config.fix_mode, **start)


#: ``[matcher].engine`` → factory; its keys are exactly ``config.MATCH_ENGINES`` (tested)
ENGINES: dict[str, EngineFactory] = {"online": OnlineEngine}


class MatcherWorker:
    """Runs one engine on its own thread, fed through a bounded queue."""

    def __init__(self, config: MatcherConfig, profile: VehicleProfile | None,
                 on_output: Callable[[MatchedPosition | Diagnostic], None]) -> None:
        self.config = config
        self.profile = profile
        self.on_output = on_output
        self._queue: queue.Queue[object] = queue.Queue(maxsize=config.queue_size)
        self._can_ids = self._wanted_can_ids(profile)
        self.state = "starting"
        self.fed = 0
        self.dropped = 0
        self.errors = 0
        self.restarts = 0
        self.matched = 0
        self.diagnostics = 0
        self.last_error: str | None = None
        self.last_position: MatchedPosition | None = None
        self.last_decided: MatchedPosition | None = None  # kept across restarts (resume)
        self.start: tuple[float, float, float] | None = config.start
        self.resumed = False
        self.resumed_edge: int | None = None  # the start was placed on the stored edge
        self.resume_fallback: str | None = None  # why the stored edge was not used
        self.net: Any = None  # the engine's road network once it is loaded (for the outputs)
        self._thread = threading.Thread(target=self._run, name="matcher", daemon=True)
        self._thread.start()

    @staticmethod
    def _wanted_can_ids(profile: VehicleProfile | None) -> set[int] | None:
        """Frame ids the profile maps (odometry, yaw, speed); None: feed every frame."""
        if profile is None or profile.can is None:
            return None
        from vehicle.can_mapping import ProfileDecoder

        return ProfileDecoder(profile).frame_ids

    # ---------------------------------------------------------------- recorder's thread

    def submit(self, record: object) -> None:
        """Offer a record to the matcher; never blocks (drops and counts when full)."""
        kind = type(record)
        if kind is CanFrame:
            if self._can_ids is not None and record.arbitration_id not in self._can_ids:
                return
        elif kind is not GnssFix:
            return
        try:
            self._queue.put_nowait(record)
        except queue.Full:
            self.dropped += 1

    # ---------------------------------------------------------------- worker thread

    def _build(self) -> MatcherEngine:
        engine = ENGINES[self.config.engine](self.config, self.profile)
        self.net = getattr(engine, "net", None)
        resumed = getattr(engine, "resumed", None)
        if resumed is not None:
            self.start, self.resumed = resumed["start"], True
        self.resumed_edge = getattr(engine, "resumed_edge", None)
        self.resume_fallback = getattr(engine, "resume_fallback", None)
        return engine

    def _run(self) -> None:
        pause = 1.0
        while True:
            self.state = "loading"
            try:
                engine = self._build()
            except Exception as exc:
                self._failed(f"cannot start engine: {type(exc).__name__}: {exc}")
                if self._sleep_or_stop(pause):
                    return
                pause = min(2 * pause, MAX_RESTART_PAUSE_S)
                continue
            self.state = "running"
            outcome = self._feed_loop(engine)
            with contextlib.suppress(Exception):
                getattr(engine, "close", lambda: None)()
            if outcome == "stop":
                self.state = "stopped"
                return
            self.restarts += 1
            log.error("matcher: %d errors in a row, restarting the engine in %.0f s",
                      MAX_CONSECUTIVE_ERRORS, pause)
            if self._sleep_or_stop(pause):
                return
            pause = min(2 * pause, MAX_RESTART_PAUSE_S)

    def _feed_loop(self, engine: MatcherEngine) -> str:
        consecutive = 0
        while True:
            record = self._queue.get()
            if record is _STOP:
                return "stop"
            self.fed += 1
            try:
                for out in engine.feed(record) or ():
                    if isinstance(out, MatchedPosition):
                        self.matched += 1
                        self.last_position = out
                        if out.decided:
                            self.last_decided = out
                    else:
                        self.diagnostics += 1
                    self.on_output(out)
                if consecutive:
                    consecutive, self.state = 0, "running"
            except Exception as exc:
                consecutive += 1
                self._failed(f"{type(exc).__name__}: {exc}", quiet=consecutive > 1)
                if consecutive >= MAX_CONSECUTIVE_ERRORS:
                    return "restart"

    def _failed(self, message: str, quiet: bool = False) -> None:
        self.errors += 1
        self.last_error = message
        self.state = "failed"
        (log.debug if quiet else log.error)("matcher: %s (recording continues)", message)

    def _sleep_or_stop(self, seconds: float) -> bool:
        """Wait, discarding queued records (stale for a restarted engine); True on stop."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                record = self._queue.get(timeout=left)
            except queue.Empty:
                break
            if record is _STOP:
                self.state = "stopped"
                return True
            self.dropped += 1
        return False

    # ---------------------------------------------------------------- control

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the thread; records still queued after ``timeout_s`` are abandoned."""
        deadline = time.monotonic() + timeout_s
        while self._thread.is_alive():
            try:
                self._queue.put(_STOP, timeout=0.1)
                break
            except queue.Full:
                if time.monotonic() > deadline:
                    break
        self._thread.join(max(0.0, deadline - time.monotonic()))

    def status(self) -> dict[str, Any]:
        last = self.last_position
        return {
            "enabled": True, "state": self.state, "engine": self.config.engine,
            "method": self.config.method, "window_m": self.config.window_m,
            "lane_offset_m": self.config.lane_offset_m, "fix_mode": self.config.fix_mode,
            "start": list(self.start) if self.start is not None else None,
            "resumed": self.resumed, "resumed_edge": self.resumed_edge,
            "resume_fallback": self.resume_fallback,
            "map": str(self.config.map) if self.config.map else None,
            "fed": self.fed, "matched": self.matched, "diagnostics": self.diagnostics,
            "dropped": self.dropped,
            "queued": self._queue.qsize(), "errors": self.errors, "restarts": self.restarts,
            "last_error": self.last_error,
            "last_position": layout.match_to_json(last) if last is not None else None,
        }
