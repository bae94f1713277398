"""The recording engine: sources in their own threads, one writer thread, files that stay valid.

Data flows one way: each source thread (:class:`~logger.can_source.CanSource`,
:class:`~logger.serial_source.SerialSource`) stamps host time and puts records on one
``queue.SimpleQueue``; the writer thread takes them in arrival order, writes them through
:class:`~logger.output.RecordingOutput` (rotation, crash-safe flushing, disk-full handling),
decodes DBC signals of mapped frames (a batch at a time), and shows every written record to the
``on_record`` hook (the online matcher). Per source the order is the order of arrival, so
every bus and port is in the file in order.

Crash safety: the writer closes the open chunk and hands it to the OS at least every
``flush_interval_s`` (also when traffic stops), so ``kill -9`` loses at most that much plus the
queue (milliseconds); ``trasse recover`` salvages the complete chunks.
"""

from __future__ import annotations

import contextlib
import queue
import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

from logger.can_source import CanBatch, CanSource
from logger.output import RecordingOutput
from logger.serial_source import SerialSource, parse_nmea_spec
from vehicle import layout
from vehicle.can_signals import SignalDecoder
from vehicle.can_spec import parse_can_spec
from vehicle.clock import HostClock
from vehicle.errors import RecordingError, TrasseError
from vehicle.netns import refuse_multicast_off_loopback
from vehicle.profile import VehicleProfile
from vehicle.recording import RecordingMetadata
from vehicle.records import Diagnostic

_STOP = object()
_ROTATE = object()
_BATCH_INTERVAL_S = 0.01  # writer wake-up period: the queue's latency, not a limit
_SWITCH_INTERVAL_S = 0.0005
_SIGNAL_ROWS = 2048  # mapped frames kept before their signals are decoded together


class Recorder:
    """Record CAN buses and NMEA ports into MCAP (one file, or a rotating directory).

    ``can_specs``: ``INTERFACE:CHANNEL[,key=value…]`` (``name=`` names the bus in topics);
    ``nmea_specs``: ``PORT[:BAUD]``. Sources missing at start or lost later are retried
    without stopping the recording. ``start()``/``stop()`` for library use,
    ``run_until_signal()`` for the CLI and daemons (SIGINT/SIGTERM finish cleanly, SIGHUP
    starts a new file).
    """

    def __init__(
        self,
        can_specs: list[str],
        nmea_specs: list[str],
        output: str | Path,
        *,
        profile: VehicleProfile | None = None,
        rotate_bytes: int | None = None,
        rotate_seconds: float | None = None,
        flush_interval_s: float = 0.5,
        on_record: Callable[[object], None] | None = None,
        replace: bool = False,
    ) -> None:
        can_parsed = [parse_can_spec(s) for s in can_specs]
        for spec in can_parsed:
            refuse_multicast_off_loopback(spec.interface, f"--can {spec.text}")
        nmea_parsed = [parse_nmea_spec(s) for s in nmea_specs]
        if not can_parsed and not nmea_parsed:
            raise TrasseError("nothing to record: give at least one --can or --nmea source")
        _check_unique([layout.can_raw_topic(s.name) for s in can_parsed], "--can bus names")
        _check_unique([layout.nmea_raw_topic(s.port) for s in nmea_parsed], "--nmea ports")
        self.profile = profile
        self.clock = HostClock()
        self.recording_id = uuid.uuid4().hex
        self.flush_interval_s = flush_interval_s
        self.on_record = on_record
        self._queue: queue.SimpleQueue[object] = queue.SimpleQueue()
        sink = self._queue.put
        self._frames_written = 0
        self.can_sources = [CanSource(s, self.clock, sink, backlog=self._backlog)
                            for s in can_parsed]
        self.serial_sources = [SerialSource(s, self.clock, sink) for s in nmea_parsed]
        self.output = RecordingOutput(output, self._metadata_for, rotate_bytes=rotate_bytes,
                                      rotate_seconds=rotate_seconds, replace=replace)
        self.signals = (SignalDecoder(profile, [s.name for s in can_parsed])
                        if profile is not None and profile.can is not None else None)
        self.output.before_finish = self._write_signals
        self.messages = 0
        self.error: str | None = None
        self._started_mono = 0.0
        self._writer_thread: threading.Thread | None = None
        self._stopped = threading.Event()
        self._failed = threading.Event()
        self._lock = threading.Lock()
        self._hook_failed = False

    # ----------------------------------------------------------------- metadata

    def _metadata_for(self, index: int) -> RecordingMetadata:
        profile = self.profile
        dbc: list[dict[str, str]] = []
        if profile is not None and profile.can is not None:
            dbc = [RecordingMetadata.dbc_entry(profile.can.dbc_path)]
        return RecordingMetadata(
            vehicle_profile=profile.text if profile else "",
            vehicle_profile_name=profile.name if profile else "",
            dbc_files=dbc,
            source="logger",
            anchor_wall_ns=self.clock.anchor_wall_ns,
            extra={
                "recording_id": self.recording_id,
                "file_index": str(index),
                "can_sources": "\n".join(s.spec.text for s in self.can_sources),
                "nmea_sources": "\n".join(s.spec.text for s in self.serial_sources),
                "flush_interval_s": str(self.flush_interval_s),  # bounds a kill's loss
            },
        )

    # ----------------------------------------------------------------- control

    def start(self) -> None:
        """Open the first file and start every source; errors opening the output raise."""
        self._started_mono = time.monotonic()
        if self.signals is not None:
            self.signals.prepare()
        # The receive threads need the GIL back within a fraction of the socket buffer's
        # time (208 KiB ≈ 5 ms at 40k frames/s); CPython's default 5 ms switch interval
        # lets the writer hold it that long.
        sys.setswitchinterval(min(sys.getswitchinterval(), _SWITCH_INTERVAL_S))
        self.output.open_next(self.clock.now_ns())
        self._queue.put(Diagnostic(self.clock.now_ns(), "logger", "started",
                                   f"recording {self.recording_id} started", {
                                       "can": [s.spec.text for s in self.can_sources],
                                       "nmea": [s.spec.text for s in self.serial_sources]}))
        self._writer_thread = threading.Thread(target=self._write_loop, name="logger-writer",
                                               daemon=True)
        self._writer_thread.start()
        for source in self.sources:
            source.start()

    def wait_connected(self, timeout: float = 5.0) -> bool:
        """Block until every source is open (tests, bench set-up); False on timeout."""
        deadline = time.monotonic() + timeout
        while not all(s.connected for s in self.sources):
            if time.monotonic() > deadline or self._failed.is_set():
                return False
            time.sleep(0.01)
        return True

    @property
    def sources(self) -> list[CanSource | SerialSource]:
        return [*self.can_sources, *self.serial_sources]

    def stop(self) -> None:
        """Stop every source, write what they delivered, finish every file (idempotent)."""
        with self._lock:
            if self._stopped.is_set():
                return
            for source in self.sources:
                source.request_stop()
            for source in self.sources:
                source.stop()
            if self._writer_thread is not None:
                self._queue.put(Diagnostic(self.clock.now_ns(), "logger", "stopped",
                                           "recording stopped", self._summary()))
                self._queue.put(_STOP)
                self._writer_thread.join()
            self._stopped.set()

    def new_file(self) -> None:
        """Finish the current file and continue in a new one (directory output; SIGHUP)."""
        if not self.output.rotating:
            raise RecordingError(f"{self.output.target}: a single-file recording cannot "
                                 f"start a new file; record into a directory")
        self._queue.put(_ROTATE)

    @property
    def failed(self) -> bool:
        return self._failed.is_set()

    def run_until_signal(self, *, status_every_s: float | None = None,
                         on_status: Callable[[dict[str, Any]], None] | None = None) -> int:
        """Record until SIGINT/SIGTERM (exit 0) or a fatal write error (exit 1)."""
        got_signal = threading.Event()

        def finish(_signum: int, _frame: object) -> None:
            got_signal.set()

        def rotate(_signum: int, _frame: object) -> None:
            if self.output.rotating:
                self.new_file()

        previous = {sig: signal.signal(sig, finish) for sig in (signal.SIGINT, signal.SIGTERM)}
        previous[signal.SIGHUP] = signal.signal(signal.SIGHUP, rotate)
        try:
            self.start()
            wait = status_every_s if status_every_s else 0.2
            while not got_signal.is_set() and not self._failed.is_set():
                got_signal.wait(wait)
                if on_status is not None and status_every_s:
                    on_status(self.status())
        finally:
            self.stop()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        if on_status is not None:
            on_status(self.status())
        return 1 if self._failed.is_set() else 0

    # ----------------------------------------------------------------- status

    def status(self) -> dict[str, Any]:
        out = self.output
        return {
            "recording_id": self.recording_id,
            "state": "failed" if self.failed else ("stopped" if self._stopped.is_set()
                                                   else "recording"),
            "error": self.error,
            "uptime_s": round(time.monotonic() - self._started_mono, 3)
            if self._started_mono else 0.0,
            "buses": {s.name: s.status() for s in self.can_sources},
            "ports": {s.name: s.status() for s in self.serial_sources},
            "current_file": str(out.current_path) if out.current_path else None,
            "bytes_written": out.bytes_written,
            "files": [str(p) for p in out.files],
            "messages": self.messages,
            "backlog": self._backlog(),
        }

    def _backlog(self) -> int:
        """Frames received but not yet written (the receive threads' back-pressure)."""
        return sum(s.frames for s in self.can_sources) - self._frames_written

    def _summary(self) -> dict[str, Any]:
        return {"buses": {s.name: s.status() for s in self.can_sources},
                "ports": {s.name: s.status() for s in self.serial_sources}}

    # ----------------------------------------------------------------- writer

    def _write_loop(self) -> None:
        """Every ``_BATCH_INTERVAL_S``: write everything queued, then flush if due.

        Waking on a timer instead of on every record matters: a writer blocked in
        ``queue.get`` is woken by each put and takes the GIL at the receive thread's next
        system call, so the two threads would hand the GIL back and forth per frame (the
        CPython convoy effect), which costs more CPU than the writing itself.
        """
        get_nowait = self._queue.get_nowait
        interval_ns = int(self.flush_interval_s * 1e9)
        last_flush = time.monotonic_ns()
        try:
            while True:
                time.sleep(_BATCH_INTERVAL_S)
                while True:
                    try:
                        item = get_nowait()
                    except queue.Empty:
                        break
                    if item is _STOP:
                        self.output.close()
                        return
                    if item is _ROTATE:
                        self.output.open_next(self.clock.now_ns())
                    else:
                        self._write(item)
                now = time.monotonic_ns()
                if now - last_flush >= interval_ns:
                    self._write_signals()
                    self.output.flush()
                    last_flush = now
        except (RecordingError, OSError) as exc:
            self._fail(exc)
        except Exception as exc:  # a bug must stop the recording loudly, not silently
            self._fail(RecordingError(f"internal error in the writer: {exc!r}; recording "
                                      f"stopped"))
            with contextlib.suppress(Exception):
                self.output.close()
            raise

    def _write(self, record: object) -> None:
        if type(record) is CanBatch:
            self._write_batch(record)
            return
        # NMEA sentences, fixes, diagnostics: one record at a time (CAN comes in batches)
        self.output.write(record, record.t_ns)  # type: ignore[attr-defined]
        self.messages += 1
        hook = self.on_record
        if hook is not None:
            self._call_hook(hook, record)

    def _write_batch(self, batch: CanBatch) -> None:
        """One bus's frames: raw first, then their signals decoded together, then the
        diagnostics of frames that did not decode; the hook sees the frames in order."""
        output, rows = self.output, batch.rows
        output.write_can_rows(batch.bus, rows)
        self.messages += len(rows)
        self._frames_written += len(rows)
        hook = self.on_record
        if hook is not None:
            for frame in batch.frames():
                self._call_hook(hook, frame)
        if self.signals is not None:
            self.signals.add_rows(batch.bus, rows)
            if self.signals.pending_rows >= _SIGNAL_ROWS:
                self._write_signals()

    def _write_signals(self) -> None:
        """Decode and write the signals of the frames written so far (before every flush,
        rotation and close too, so a file holds the signals of its own frames)."""
        if self.signals is None or not self.signals.pending_rows:
            return
        output, hook = self.output, self.on_record
        for bus, signals, diagnostics in self.signals.take():
            output.write_signal_rows(bus, signals)
            self.messages += len(signals)
            for diag in diagnostics:
                output.write(diag, diag.t_ns)
                if hook is not None:
                    self._call_hook(hook, diag)
            self.messages += len(diagnostics)

    def _call_hook(self, hook: Callable[[object], None], record: object) -> None:
        try:
            hook(record)
        except Exception as exc:  # a broken consumer must not stop the recording
            if not self._hook_failed:
                self._hook_failed = True
                diag = Diagnostic(self.clock.now_ns(), "logger", "on_record_error",
                                  f"logger: the on_record hook raised {exc!r}; recording "
                                  f"continues, later hook errors are not reported",
                                  {"error": repr(exc)})
                with contextlib.suppress(RecordingError):
                    self.output.write(diag, diag.t_ns)

    def _fail(self, exc: BaseException) -> None:
        self.error = str(exc)
        self._failed.set()
        for source in self.sources:
            source.request_stop()  # nothing can be written any more


def _check_unique(topics: list[str], what: str) -> None:
    seen: set[str] = set()
    for topic in topics:
        if topic in seen:
            raise TrasseError(f"{what}: two sources would share the topic {topic}; give "
                              f"each a distinct name (CAN: name=...)")
        seen.add(topic)
