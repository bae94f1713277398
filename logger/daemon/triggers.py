"""Recording triggers: keep data only while the vehicle moves, or while a signal is in a range.

A parked car with the ignition on produces hours of identical frames; a bench may only matter
while a test signal is set. The trigger watches the live records (every record the recorder
writes passes :meth:`RecordingTrigger.observe`, on the recorder's thread, so it is cheap: a
dict lookup for CAN frames it does not care about) and says whether the condition held within
the last ``hold_s`` seconds (the hold keeps short stops, e.g. at traffic lights, in one file).

The trigger gates whole files (the recorder always writes; see :mod:`.service`): when the
condition becomes true the daemon starts a new file, when it has been false for ``hold_s`` it
starts another, and files during which the condition never held are deleted once closed,
except that the one open when the condition began is cut to its last ``pre_s`` seconds (the
trigger itself was written there, before the new file could begin).
The recorder therefore stays simple and never drops a frame in the middle of a drive.

Modes: ``always``; ``moving`` (vehicle speed ≥ ``min_speed_mps`` from the profile's CAN speed
signal or wheel speeds, or from GNSS speed over ground; ``speed_source`` picks, ``auto`` takes
either); ``signal`` (``message``/``signal`` of the profile's DBC within ``min``..``max``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message

from logger.daemon.config import ConfigError, TriggerConfig
from vehicle.can_mapping import ProfileDecoder, UndecodableFrame, VehicleSpeed, WheelSpeeds
from vehicle.profile import VehicleProfile
from vehicle.recording import RecordingMetadata, RecordingWriter, iter_raw, read_metadata
from vehicle.records import CanFrame, GnssFix
from vehicle.safe_output import atomic_path

log = logging.getLogger("trasse.trigger")

STALE_NS = 2_000_000_000  # a condition last seen holding longer ago than this has lapsed


class RecordingTrigger:
    """Whether recording is wanted now, from the records seen so far."""

    def __init__(self, config: TriggerConfig, profile: VehicleProfile | None,
                 where: str = "[trigger]") -> None:
        self.config = config
        self.mode = config.mode
        self._hold_ns = int(config.hold_s * 1e9)
        self._holding = False  # the condition held at the latest observation ...
        self._last_obs_ns = 0  # ... made at this monotonic time
        self._last_true_ns: int | None = None  # monotonic time the condition last held
        self.last_value: float | None = None
        self.activated_t_ns: int | None = None  # host time of the record that started it
        self.observed = 0
        self.bad_frames = 0
        self._can_ids: set[tuple[int, bool]] = set()
        self._use_gnss = False
        self._decoder: ProfileDecoder | None = None
        self._message: Any = None
        if self.mode == "moving":
            self._setup_moving(profile, where)
        elif self.mode == "signal":
            self._setup_signal(profile, where)

    def _setup_moving(self, profile: VehicleProfile | None, where: str) -> None:
        source = self.config.speed_source
        can = profile.can if profile is not None else None
        mappings = [m for m in (can.vehicle_speed, can.wheel_speeds) if m] if can else []
        if source == "can" and not mappings:
            raise ConfigError(f"{where}.speed_source: \"can\" needs a vehicle_speed or "
                              "wheel_speeds mapping in the vehicle profile")
        if source in ("can", "auto") and mappings:
            self._decoder = ProfileDecoder(profile)
            for mapping in mappings:
                message = profile.dbc.get_message_by_name(mapping.message)
                self._can_ids.add((message.frame_id, bool(message.is_extended_frame)))
        self._use_gnss = source in ("gnss", "auto")

    def _setup_signal(self, profile: VehicleProfile | None, where: str) -> None:
        if profile is None or profile.can is None:
            raise ConfigError(f"{where}.message: needs a vehicle profile with a DBC")
        try:
            self._message = profile.dbc.get_message_by_name(self.config.message)
        except KeyError:
            raise ConfigError(f"{where}.message: {self.config.message!r} is not in "
                              f"{profile.can.dbc_path.name}") from None
        if self.config.signal not in {s.name for s in self._message.signals}:
            raise ConfigError(f"{where}.signal: {self.config.signal!r} is not a signal of "
                              f"{self.config.message}")
        self._can_ids.add((self._message.frame_id, bool(self._message.is_extended_frame)))

    # ---------------------------------------------------------------- hot path

    def observe(self, record: object) -> None:
        """Look at one record (called for every record written; must stay cheap)."""
        if self.mode == "always":
            return
        if type(record) is CanFrame:
            if (record.arbitration_id, record.is_extended) not in self._can_ids:
                return
            value = self._can_value(record)
        elif self._use_gnss and type(record) is GnssFix:
            value = record.speed_mps
        else:
            return
        if value is None:
            return
        self.observed += 1
        self.last_value = value
        holds = self._holds(value)
        if holds and not self.active():
            self.activated_t_ns = record.t_ns
        if holds or self._holding:  # also stamp the moment it stops holding
            self._last_true_ns = time.monotonic_ns()
        self._holding = holds
        self._last_obs_ns = time.monotonic_ns()

    def _can_value(self, frame: CanFrame) -> float | None:
        try:
            if self._message is not None:
                signals = self._message.decode(frame.data, decode_choices=False)
                return float(signals[self.config.signal])
            for decoded in self._decoder.decode_all(frame):
                if isinstance(decoded, VehicleSpeed):
                    return abs(decoded.speed_mps)
                if isinstance(decoded, WheelSpeeds) and decoded.speeds_mps:
                    return sum(map(abs, decoded.speeds_mps.values())) / len(decoded.speeds_mps)
        except (UndecodableFrame, ValueError, KeyError, TypeError):
            self.bad_frames += 1  # damaged frames are the recorder's to report
        return None

    def _holds(self, value: float) -> bool:
        if self.mode == "moving":
            return value >= self.config.min_speed_mps
        lo, hi = self.config.min, self.config.max
        return (lo is None or value >= lo) and (hi is None or value <= hi)

    # ---------------------------------------------------------------- state

    def active(self, now_monotonic_ns: int | None = None) -> bool:
        """True while recording is wanted: always, or the condition held within ``hold_s``."""
        if self.mode == "always":
            return True
        if self._last_true_ns is None:
            return False
        now = time.monotonic_ns() if now_monotonic_ns is None else now_monotonic_ns
        if self._holding and now - self._last_obs_ns <= max(self._hold_ns, STALE_NS):
            return True  # holds now (a silent source counts as "not holding" after a while)
        return now - self._last_true_ns <= self._hold_ns

    def status(self) -> dict[str, Any]:
        return {"mode": self.mode, "active": self.active(), "last_value": self.last_value,
                "observed": self.observed, "bad_frames": self.bad_frames,
                "hold_s": self.config.hold_s}


def _messages_from(path: Path, from_ns: int) -> Iterator[tuple[Channel, Message]]:
    """Messages logged at or after ``from_ns``: through the chunk index (skipping whole chunks
    before it) for a finalised file, else by streaming everything readable."""
    with open(path, "rb") as f:
        try:
            reader = make_reader(f)
            indexed = bool(reader.get_summary() and reader.get_summary().chunk_indexes)
        except (McapError, ValueError, OSError, EOFError):
            indexed = False
        if indexed:
            for _schema, channel, message in reader.iter_messages(starting_at=from_ns):
                yield channel, message
            return
    for channel, message in iter_raw(path):
        if message.log_time >= from_ns:
            yield channel, message


def trim_recording(path: Path, from_ns: int) -> int:
    """Cut a closed recording down to the messages logged at or after ``from_ns``.

    The pre-roll of a trigger: rewritten through a new temporary file (``safe_output``:
    created exclusively, so never through a link planted under a predictable name) and
    renamed over the original, so a crash leaves either the old or the new file, never half
    of one. Metadata is kept (plus ``trigger_trimmed_from_ns``). Returns the messages kept;
    with none kept the file is deleted.
    """
    metadata = read_metadata(path) or RecordingMetadata()
    metadata.extra["trigger_trimmed_from_ns"] = str(from_ns)
    kept = 0
    try:
        with atomic_path(path, what="trimmed recording") as tmp, open(tmp, "wb") as f:
            with RecordingWriter(f, metadata, flush_interval_s=None) as writer:
                for channel, message in _messages_from(path, from_ns):
                    writer.write_raw(channel.topic, message.data, message.log_time,
                                     message.publish_time, message.sequence, channel.metadata)
                    kept += 1
            if not kept:
                raise _NothingKept  # atomic_path removes the temporary file
    except _NothingKept:
        path.unlink()
    return kept


class _NothingKept(Exception):
    """Nothing of the file is wanted: its temporary copy goes, then the file."""
