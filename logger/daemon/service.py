"""The supervisor: runs the recorder unattended and keeps everything around it going.

One :class:`Daemon` owns, for the life of the process:

* the recorder (:class:`logger.recorder.Recorder`, which writes and rotates the MCAP files and
  retries sources that are missing or vanish: nothing here restarts it for that);
* retention (:mod:`.retention`), the recording trigger (:mod:`.triggers`), the optional
  matcher (:mod:`.matching`) and its outputs (:mod:`.outputs`);
* the status socket (:mod:`.status_server`) and systemd's notify/watchdog (:mod:`.systemd`).

The main thread runs a supervisor tick (5 Hz): it reads the recorder's status, notices closed
files, applies the trigger, enforces retention, pings the watchdog only while the recorder
answers, and handles the signals the handlers merely flagged: SIGHUP re-reads the
configuration (a bad file is refused and the running configuration stays) and starts a new
file; SIGTERM/SIGINT stop everything with every file finalised. The recorder's ``on_record``
hook (its thread, every record) does only cheap work and can never raise into the recorder.

Matched positions are written to ``/match/position`` of a companion file ``<recording>.match
.mcap`` beside each recording (the recorder's API has no way to inject records into its own
file; replay merges the pair by host time).

The host is protected from the daemon's own files, as gpsd and systemd services are: the
process umask (``[recording].umask``, default 077) makes every recording, companion and
output owner-only; the recording directory must be one nobody else can write (so nobody can
plant a link where the next file will be created); the companion is created with
``O_EXCL | O_NOFOLLOW``; retention never deletes a file of the current drive. A SIGHUP with
any bad file, or a failure while applying it, is logged and the daemon runs on: it never
exits 1 on a reload (systemd would restart it), and stops only on SIGTERM/SIGINT.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import stat
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from logger.daemon import journal
from logger.daemon.config import ConfigError, DaemonConfig, load_config, load_trusted_profile
from logger.daemon.live_view import LiveView
from logger.daemon.matching import MatcherWorker
from logger.daemon.outputs import MatchOutputs
from logger.daemon.resume import StateKeeper
from logger.daemon.retention import Retention
from logger.daemon.status_server import StatusServer
from logger.daemon.systemd import Notifier, watchdog_interval_s
from logger.daemon.triggers import RecordingTrigger, trim_recording
from vehicle.errors import TrasseError
from vehicle.profile import VehicleProfile
from vehicle.recording import RecordingMetadata, RecordingWriter
from vehicle.records import Diagnostic, MatchedPosition

log = logging.getLogger("trasse.daemon")

TICK_S = 0.2
# Records queued in the recorder beyond this (≈ 40 s at 5,000 frames/s) mean its writer is
# stuck (hung storage): the watchdog is then no longer pinged and systemd restarts us.
MAX_HEALTHY_BACKLOG = 200_000
STATUS_NOTE_INTERVAL_S = 10.0
MATCH_SUFFIX = ".match.mcap"
NEVER_BYTES = 1 << 62  # a size limit no file reaches
#: a file the daemon creates beside the recordings: new (never an existing file) and never
#: through a symlink someone planted where it is about to be created
NEW_FILE_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC


def check_recording_dir(directory: Path, where: str) -> None:
    """Refuse a recording directory that someone else could write: they could plant a link
    where the next file or companion is created, or swap a closed recording retention deletes.
    The directory itself may be a symlink (e.g. to a data partition): that is the
    configuration's choice, made by its owner."""
    st = os.stat(directory)
    if not stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"{where}: [recording].output: {directory} is not a directory")
    if st.st_uid not in (os.geteuid(), 0) or st.st_mode & 0o022:
        raise ConfigError(
            f"{where}: [recording].output: {directory} (owner uid {st.st_uid}, mode "
            f"{stat.S_IMODE(st.st_mode):04o}) can be written by someone other than the daemon's "
            "user; give it a directory of its own (chmod go-w)")
    if not os.access(directory, os.W_OK):
        raise TrasseError(f"{where}: [recording].output: {directory} is not writable by this "
                          "user")


class MatchFile:
    """``/match/position`` into a companion file of the recorder's current file."""

    def __init__(self, profile: VehicleProfile) -> None:
        self.profile = profile  # stored in the next companion opened
        self._lock = threading.Lock()
        self._writer: RecordingWriter | None = None
        self._stream: Any = None  # the file the writer writes (opened here, closed here)
        self._target: Path | None = None  # companion of the recorder's current file
        self.path: Path | None = None  # the file open now, if any
        self.written = 0
        self.net: Any = None  # the matcher's map: /match/route needs it (None: /match/fix only)
        self._fox: Any = None  # the Foxglove map topics of the open companion

    @staticmethod
    def companion(recording: str | Path) -> Path:
        path = Path(recording)
        return path.with_name(path.name.removesuffix(".mcap") + MATCH_SUFFIX)

    def follow(self, recording: str | Path | None) -> None:
        """The recorder moved to ``recording``: close the old companion, open the next lazily."""
        target = self.companion(recording) if recording else None
        with self._lock:
            if target != self._target:
                self._close_locked()
                self._target = target

    def write(self, record: MatchedPosition | Diagnostic) -> None:
        with self._lock:
            if self._writer is None:
                if self._target is None:
                    return
                self._open_locked(self._target)
            self._writer.write(record)
            if isinstance(record, MatchedPosition):  # Foxglove's Map panel shows it
                if self._fox.net is None and self.net is not None:
                    self._fox.attach_map(self.net)
                self._fox.write(record)
            self.written += 1

    def _open_locked(self, target: Path) -> None:
        metadata = RecordingMetadata(vehicle_profile=self.profile.text,
                                     vehicle_profile_name=self.profile.name, source="matcher")
        try:
            fd = os.open(target, NEW_FILE_FLAGS, 0o666)  # the umask makes it 0600 by default
        except FileExistsError:
            self._target = None  # never replace a file that is there, whatever it is
            raise TrasseError(f"{target} exists already; matched positions of this file are "
                              "not written") from None
        self._stream = os.fdopen(fd, "wb")
        try:
            self._writer = RecordingWriter(self._stream, metadata)
        except BaseException:
            self._stream.close()
            raise
        from matcher.online.outputs import MapTopics

        self._fox = MapTopics(self._writer, self.net)
        self.path = target

    def _close_locked(self) -> None:
        try:
            if self._fox is not None:
                self._fox.close()  # the whole route, once more, before the file is sealed
            if self._writer is not None:
                self._writer.close()
        finally:
            if self._stream is not None:
                self._stream.close()
            self._writer, self._stream, self.path, self._fox = None, None, None, None

    def close(self) -> None:
        with self._lock:
            self._close_locked()
            self._target = None


class Daemon:
    """``trasse daemon``: construct with a validated configuration, then :meth:`run`."""

    def __init__(self, config: DaemonConfig, *, notifier: Notifier | None = None) -> None:
        self.config = config
        self.notifier = notifier or Notifier()
        self.state = "starting"
        self._started_monotonic = time.monotonic()
        self._started_wall = datetime.now(UTC)
        self.reloads = 0
        self.hook_errors = 0
        self.discarded_idle_files = 0
        self.recorder_restarts = 0
        self.matcher_error: str | None = None
        self._signals: set[int] = set()
        self._recorder: Any = None
        self._recorder_status: dict[str, Any] = {}
        self._status_server: StatusServer | None = None
        self._matcher: MatcherWorker | None = None
        self._outputs: MatchOutputs | None = None
        self._match_file: MatchFile | None = None
        self._live: LiveView | None = None  # [outputs].foxglove
        self._keeper: StateKeeper | None = None  # the matcher's last position (resume)
        self._trigger: RecordingTrigger | None = None
        self._retention: Retention | None = None
        self._profile: VehicleProfile | None = None
        # file bookkeeping (for the trigger's whole-file gating and the companion files)
        self._current_file: str | None = None
        self._closed_seen: set[str] = set()
        self._kept: set[str] = set()
        self._trigger_was_active = False
        self._rotation_from: str | None = None
        self._pre_roll: dict[str, int] = {}  # idle file -> keep from this host time (pre_s)
        # The current drive: its files are never deleted by retention. A drive begins when the
        # daemon starts recording (mode "always": the daemon's run) or when the trigger's
        # condition begins; it stays protected until the next one begins.
        self._drive: set[str] = set()
        self._drive_open = config.trigger.mode == "always"
        self._trimmer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="trim")
        self._watchdog_s = watchdog_interval_s() if config.watchdog else None

    # ------------------------------------------------------------------ lifecycle

    def run(self) -> int:
        """Start, supervise until SIGTERM/SIGINT, stop with every file finalised; exit code."""
        os.umask(self.config.recording.umask)  # before the first file or directory
        self._install_signal_handlers()
        try:
            self._start()
        except BaseException:
            self._shutdown()
            raise
        try:
            self._loop()
        finally:
            self._shutdown()
        return 0

    def _install_signal_handlers(self) -> None:
        def flag(signum: int, _frame: object) -> None:
            self._signals.add(signum)  # handled by the supervisor tick, never in the handler

        for signum in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            signal.signal(signum, flag)

    def _start(self) -> None:
        c = self.config
        self._profile = load_trusted_profile(c.recording.profile)
        self._trigger = RecordingTrigger(c.trigger, self._profile, where=f"{c.path}: [trigger]")
        c.recording.output.mkdir(parents=True, exist_ok=True)
        check_recording_dir(c.recording.output, str(c.path))
        self._retention = Retention(c.retention, c.recording.output)
        self._retention.enforce()  # make room before the first byte
        self._status_server = StatusServer(c.status.socket, self.status, c.status.listen)
        self._start_live_view(c)
        self._start_matcher_or_log(c)
        self._start_recorder(c)
        self.state = "running"
        self._tick()
        self.notifier.ready(self._summary())
        log.info("recording %s into %s (status: %s)", ", ".join(
            [*c.sources.can, *c.sources.nmea]), c.recording.output, c.status.socket)

    def _start_recorder(self, c: DaemonConfig) -> None:
        from logger.recorder import Recorder

        rotate_bytes, rotate_seconds = c.recording.rotate_bytes, c.recording.rotate_seconds
        if rotate_bytes is None and rotate_seconds is None:
            rotate_bytes = NEVER_BYTES  # both 0: one file until SIGHUP (not the defaults)
        self._recorder = Recorder(
            list(c.sources.can), list(c.sources.nmea), c.recording.output,
            profile=self._profile, rotate_bytes=rotate_bytes, rotate_seconds=rotate_seconds,
            flush_interval_s=c.recording.flush_interval_s, on_record=self._on_record)
        self._recorder.start()

    def _stop_recorder(self) -> None:
        if self._recorder is None:
            return
        recorder, self._recorder = self._recorder, None
        try:
            recorder.stop()  # finalises every file (summary, indexes)
        except Exception:
            log.exception("recorder did not stop cleanly")
        with contextlib.suppress(Exception):
            self._recorder_status = recorder.status()
        self._follow_files(self._recorder_status, final=True)

    def _start_live_view(self, c: DaemonConfig) -> None:
        """The Foxglove server, when configured; one that cannot start is logged, the
        recording goes on without it."""
        if c.outputs.foxglove is None:
            return
        try:
            self._live = LiveView(c.outputs.foxglove)
        except TrasseError as exc:
            log.error("Foxglove live view off: %s (recording continues)", exc)

    def _stop_live_view(self) -> None:
        live, self._live = self._live, None
        if live is not None:
            with contextlib.suppress(Exception):
                live.close()

    def _start_matcher(self, c: DaemonConfig) -> None:
        self.matcher_error = None
        if not c.matcher.enabled:
            return
        self._outputs = MatchOutputs(c.outputs)
        if self._match_file is None:
            self._match_file = MatchFile(self._profile)
            self._match_file.follow(self._current_file)
        else:  # kept over a reload: the companion open now goes on, the next has the profile
            self._match_file.profile = self._profile
        self._keeper = StateKeeper(c.matcher.state_file, c.matcher.map)
        self._matcher = MatcherWorker(c.matcher, self._profile, self._on_match_output)

    def _start_matcher_or_log(self, c: DaemonConfig) -> None:
        """The matcher is a bonus: when it cannot start, the recording goes on without it."""
        try:
            self._start_matcher(c)
        except (TrasseError, OSError) as exc:
            self._stop_matcher()
            self.matcher_error = f"cannot start: {exc}"
            log.error("matcher and outputs off: %s (recording continues)", exc)

    def _stop_matcher(self, keep_match_file: bool = False) -> None:
        """Stop the matcher and its outputs; ``keep_match_file`` (a reload that keeps the
        matcher on) leaves the companion of the current recording open, so the restarted
        matcher appends to it rather than finding it there and starting no file."""
        matcher, self._matcher = self._matcher, None
        if matcher is not None:
            matcher.stop()
            if self._keeper is not None:  # where the car is now: the next start begins there
                self._keeper.offer(matcher.last_decided, time.monotonic(), force=True)
        parts = [self._outputs] if keep_match_file else [self._match_file, self._outputs]
        for part in parts:
            if part is not None:
                with contextlib.suppress(Exception):
                    part.close()
        self._outputs = None
        if not keep_match_file:
            self._match_file = None

    def _loop(self) -> None:
        while True:
            time.sleep(TICK_S)
            signals, self._signals = self._signals, set()
            if signals & {signal.SIGTERM, signal.SIGINT}:
                log.info("stopping (%s)", ", ".join(signal.Signals(s).name for s in signals))
                return
            if signal.SIGHUP in signals:
                self._reload()
            self._tick()

    def _shutdown(self) -> None:
        was_running = self.state not in ("starting", "stopped")
        self.state = "stopping"
        self.notifier.stopping()
        self._stop_recorder()
        self._stop_matcher()
        self._stop_live_view()
        self._trimmer.shutdown(wait=True)  # a pre-roll being cut is finished, not abandoned
        if self._status_server is not None:
            self._status_server.close()
            self._status_server = None
        self.state = "stopped"
        if was_running:
            log.info("stopped; every file finalised")

    # ------------------------------------------------------------------ hooks (other threads)

    def _on_record(self, record: object) -> None:
        """The recorder's hook, on its thread, for every record: cheap, and never raises."""
        try:
            trigger = self._trigger
            if trigger is not None:
                trigger.observe(record)
            matcher = self._matcher
            if matcher is not None:
                matcher.submit(record)
            live = self._live
            if live is not None:
                live.offer(record)
        except Exception:
            self.hook_errors += 1
            if self.hook_errors == 1:
                log.exception("record hook failed (recording continues; counted in status)")

    def _on_match_output(self, record: MatchedPosition | Diagnostic) -> None:
        """Matcher thread: a matched epoch (or diagnostic) to the companion MCAP, positions
        also to the outputs."""
        try:
            if self._match_file is not None:
                if self._match_file.net is None and self._matcher is not None:
                    self._match_file.net = self._matcher.net
                self._match_file.write(record)
        finally:  # a companion that cannot be written must not silence the outputs
            if self._outputs is not None and isinstance(record, MatchedPosition):
                self._outputs.publish(record)
            live = self._live
            if live is not None:
                with contextlib.suppress(Exception):  # a bonus: never the matcher's end
                    live.offer(record)

    # ------------------------------------------------------------------ supervisor tick

    _next_retention = 0.0
    _last_tick = 0.0
    _next_ping = 0.0
    _next_note = 0.0

    def _tick(self) -> None:
        now = time.monotonic()
        self._last_tick = now
        healthy = self._read_recorder_status()
        self._follow_files(self._recorder_status)
        self._apply_trigger()
        if now >= self._next_retention and self._retention is not None:
            self._next_retention = now + self.config.retention.check_interval_s
            try:
                self._retention.enforce(self._protected_files())
            except OSError as exc:
                log.error("retention check failed: %s", exc)
        if self._outputs is not None:
            self._outputs.poll()
        if self._matcher is not None and self._keeper is not None:
            self._keeper.offer(self._matcher.last_decided, now)
        if healthy and self._watchdog_s and now >= self._next_ping:
            self._next_ping = now + self._watchdog_s
            self.notifier.watchdog()
        if now >= self._next_note:
            self._next_note = now + STATUS_NOTE_INTERVAL_S
            self.notifier.status(self._summary())

    def _read_recorder_status(self) -> bool:
        if self._recorder is None:
            if self.state == "running":  # a restart failed earlier: try again when due
                self._restart_failed_recorder()
            return False
        try:
            self._recorder_status = self._recorder.status()
        except Exception:
            log.exception("recorder status failed")
            return False
        if self._recorder_status.get("state") == "failed":
            self._restart_failed_recorder()
            return False
        stuck = (self._recorder_status.get("backlog") or 0) > MAX_HEALTHY_BACKLOG
        if stuck != self._writer_stuck:
            self._writer_stuck = stuck
            (log.error if stuck else log.info)(
                "recorder backlog %d records: writer %s", self._recorder_status["backlog"],
                "stuck, watchdog no longer pinged" if stuck else "caught up")
        return not stuck

    _restart_pause_s = 1.0
    _restart_at = 0.0
    _writer_stuck = False

    def _restart_failed_recorder(self) -> None:
        """The recorder gave up (disk full, output gone): make room and start it again.

        Its files are already closed and valid; retention runs first (a full disk is the usual
        cause), then a new recorder starts in the same directory, with a growing pause so a
        persistent fault does not spin.
        """
        now = time.monotonic()
        if now < self._restart_at:
            return
        error = self._recorder_status.get("error")
        log.error("recorder failed (%s); restarting it in the same directory", error)
        self._stop_recorder()
        if self._retention is not None:
            with contextlib.suppress(OSError):
                self._retention.enforce(self._protected_files())
        try:
            self._start_recorder(self.config)
            self._restart_pause_s = 1.0
        except (TrasseError, OSError) as exc:
            self._recorder = None
            log.error("recorder restart failed: %s; retrying in %.0f s", exc,
                      self._restart_pause_s)
        self._restart_at = now + self._restart_pause_s
        self._restart_pause_s = min(2 * self._restart_pause_s, 60.0)
        self.recorder_restarts += 1

    def _protected_files(self) -> list[str]:
        """What retention must never delete: the open files and every file of the current
        drive (with their companions), e.g. the file a full disk just sealed."""
        files = {self._current_file, *self._drive}
        if self._match_file is not None and self._match_file.path is not None:
            files.add(str(self._match_file.path))
        return [str(p) for f in files if f for p in (f, MatchFile.companion(f))]

    def _follow_files(self, status: dict[str, Any], final: bool = False) -> None:
        """Notice files the recorder closed (rotation, new_file, stop)."""
        current = status.get("current_file")
        current = str(current) if current and not final else None
        files = status.get("files")  # the recorder's closed files, when it lists them
        closed = [str(f) for f in files if isinstance(f, (str, Path))] if isinstance(
            files, (list, tuple)) else []
        if self._current_file and self._current_file != current:
            closed.append(self._current_file)
        if self._drive_open:
            self._drive.update(closed)
            if current:
                self._drive.add(current)
        for path in closed:
            if path != current and path not in self._closed_seen:
                self._closed_seen.add(path)
                self._file_closed(path)
        if current != self._current_file:
            self._current_file = current
            if self._match_file is not None:
                self._match_file.follow(current)

    def _file_closed(self, path: str) -> None:
        log.info("file closed: %s", path)
        pre_roll_from = self._pre_roll.pop(path, None)
        if self.config.trigger.mode == "always" or path in self._kept:
            self._kept.discard(path)
            return
        if pre_roll_from is not None:
            # The condition began in this file: keep its last pre_s seconds (on the trim
            # thread: rewriting a big file must not hold up the tick and its watchdog pings).
            self._trimmer.submit(self._trim, Path(path), pre_roll_from)
            return
        # The trigger's condition never held while this file was open: not wanted.
        for victim in (Path(path), MatchFile.companion(path)):
            with contextlib.suppress(FileNotFoundError):
                victim.unlink()
        self.discarded_idle_files += 1
        log.info("trigger: discarded %s (%s never held while it was open)", path,
                 self.config.trigger.mode)

    @staticmethod
    def _trim(path: Path, from_ns: int) -> None:
        try:
            kept = trim_recording(path, from_ns)
            log.info("trigger: kept the last %d messages of %s (pre-roll)", kept, path)
        except (TrasseError, OSError, ValueError) as exc:
            log.error("trigger: cannot cut %s to its pre-roll, keeping it whole: %s", path, exc)

    def _apply_trigger(self) -> None:
        trigger = self._trigger
        if trigger is None or trigger.mode == "always" or self._recorder is None:
            return
        active = trigger.active()
        if active != self._trigger_was_active:
            self._trigger_was_active = active
            why = "condition holds" if active else f"lapsed for {trigger.config.hold_s} s"
            log.info("trigger: %s, starting a new file", why)
            self._rotation_from = self._current_file
            if active:  # a new drive: the file open now (its pre-roll) and those to come
                self._drive = {self._current_file} if self._current_file else set()
            self._drive_open = active
            if active and self._current_file and trigger.activated_t_ns is not None:
                self._pre_roll[self._current_file] = (trigger.activated_t_ns
                                                      - int(trigger.config.pre_s * 1e9))
            try:
                self._recorder.new_file()
            except Exception:
                log.exception("recorder could not start a new file")
            self._read_recorder_status()
            self._follow_files(self._recorder_status)
        if self._rotation_from is not None and self._current_file == self._rotation_from:
            return  # the recorder has not switched yet: do not credit the old file
        self._rotation_from = None
        if active and self._current_file:
            self._kept.add(self._current_file)

    # ------------------------------------------------------------------ SIGHUP

    def _reload(self) -> None:
        """SIGHUP. Whatever is wrong with the new files (syntax, a key, an encoding, a profile
        or DBC, a file others may write), the running configuration stays; whatever fails
        while applying a valid one is logged, and the daemon records on. It never exits here."""
        log.info("SIGHUP: re-reading %s", self.config.path)
        try:
            new = load_config(self.config.path)
            profile = load_trusted_profile(new.recording.profile)
            trigger = RecordingTrigger(new.trigger, profile, where=f"{new.path}: [trigger]")
        except Exception as exc:  # any bad file: refused, never the end of the daemon
            why = str(exc) if isinstance(exc, TrasseError) else f"{type(exc).__name__}: {exc}"
            log.error("reload refused, the running configuration stays: %s", why)
            self.notifier.status(f"reload refused: {why}")
            return
        self.notifier.reloading()
        self.state = "reloading"
        try:
            self._apply(new, profile, trigger)
        except Exception:
            log.exception("reload: applying the new configuration failed part-way; the "
                          "daemon runs on (the recorder is restarted if it is down)")
        self.reloads += 1
        self.state = "running"
        self._tick()
        self.notifier.ready(self._summary())
        log.info("configuration reloaded; new file started")

    def _apply(self, new: DaemonConfig, profile: VehicleProfile, trigger: RecordingTrigger
               ) -> None:
        old, self.config = self.config, new
        os.umask(new.recording.umask)
        journal.set_level(new.log_level)
        self._watchdog_s = watchdog_interval_s() if new.watchdog else None
        recorder_changed = (new.recording != old.recording or new.sources != old.sources
                            or profile.text != self._profile.text)
        matcher_changed = (new.matcher != old.matcher or new.outputs != old.outputs
                           or profile.text != self._profile.text)
        if new.trigger != old.trigger or profile.text != self._profile.text:
            self._trigger, self._trigger_was_active = trigger, False
            self._drive_open = new.trigger.mode == "always"
        self._profile = profile
        if new.status != old.status:
            self._restart_status_server(old)
        if new.outputs.foxglove != old.outputs.foxglove:
            self._stop_live_view()
            self._start_live_view(new)
        if matcher_changed:
            self._stop_matcher(keep_match_file=new.matcher.enabled and not recorder_changed)
        if recorder_changed:
            log.info("sources or recording settings changed: restarting the recorder")
            self._stop_recorder()
            try:
                new.recording.output.mkdir(parents=True, exist_ok=True)
                check_recording_dir(new.recording.output, str(new.path))
                self._start_recorder(new)
            except (TrasseError, OSError) as exc:
                log.error("recorder cannot start with the new settings (%s); recording on "
                          "with the previous [recording] and [sources]", exc)
                self.config = replace(new, recording=old.recording, sources=old.sources)
                os.umask(old.recording.umask)
                self._start_recorder(self.config)
        else:
            try:
                self._recorder.new_file()
            except Exception:
                log.exception("recorder could not start a new file")
        retention = Retention(self.config.retention, self.config.recording.output)
        if self._retention is not None:
            retention.deleted_total = self._retention.deleted_total
            retention.freed_total = self._retention.freed_total
        self._retention = retention
        self._next_retention = 0.0
        if matcher_changed:
            self._start_matcher_or_log(self.config)

    def _restart_status_server(self, old: DaemonConfig) -> None:
        if self._status_server is not None:
            self._status_server.close()
            self._status_server = None
        try:
            self._status_server = StatusServer(self.config.status.socket, self.status,
                                               self.config.status.listen)
        except (TrasseError, OSError) as exc:
            log.error("new status socket failed (%s); keeping %s", exc, old.status.socket)
            self.config = replace(self.config, status=old.status)
            try:
                self._status_server = StatusServer(old.status.socket, self.status,
                                                   old.status.listen)
            except (TrasseError, OSError) as exc2:
                log.error("status socket off: %s (recording continues)", exc2)

    # ------------------------------------------------------------------ status

    def _summary(self) -> str:
        """One line for systemd's STATUS= (``systemctl status trasse``)."""
        st = self._recorder_status
        name = Path(st["current_file"]).name if st.get("current_file") else "no file"
        frames = sum(b.get("frames", 0) for b in (st.get("buses") or {}).values())
        fixes = sum(p.get("fixes", 0) for p in (st.get("ports") or {}).values())
        return f"{self.state}: {name}, {frames} CAN frames, {fixes} fixes"

    def status(self) -> dict[str, Any]:
        """Everything ``trasse status`` shows (called from the status server's thread)."""
        c = self.config
        retention = self._retention
        trigger = self._trigger
        recorder = self._recorder
        recorder_status = self._recorder_status
        if recorder is not None:  # live numbers, even if the supervisor tick were stuck
            with contextlib.suppress(Exception):
                recorder_status = recorder.status()
        return {
            "daemon": {
                "pid": os.getpid(), "state": self.state, "config": str(c.path),
                "uptime_s": round(time.monotonic() - self._started_monotonic, 3),
                "started": self._started_wall.isoformat(timespec="seconds"),
                "reloads": self.reloads, "hook_errors": self.hook_errors,
                "recorder_restarts": self.recorder_restarts,
                "supervisor_tick_age_s": round(time.monotonic() - self._last_tick, 3),
                "watchdog_interval_s": self._watchdog_s,
                "software_version": RecordingMetadata().software_version,
            },
            "recorder": recorder_status,
            "disk": {"directory": str(c.recording.output),
                     **(retention.status() if retention else {})},
            "trigger": {**(trigger.status() if trigger else {"mode": c.trigger.mode}),
                        "discarded_idle_files": self.discarded_idle_files},
            "matcher": self._matcher.status() if self._matcher else {
                "enabled": False, **({"error": self.matcher_error} if self.matcher_error
                                     else {})},
            "outputs": self._outputs.status() if self._outputs else {},
            "foxglove": self._live.status() if self._live else None,
            "matcher_state": {"file": str(self._keeper.path), "saves": self._keeper.saves,
                              "error": self._keeper.last_error} if self._keeper else None,
            "match_file": str(self._match_file.path) if self._match_file and
            self._match_file.path else None,
        }
