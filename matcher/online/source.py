"""Where the matcher's records come from: a recording, in host-time order, with its profile.

Records come through the replay engine's reader (``replay.reader.iter_timed``, or
``iter_column_batches`` for whole batches with CAN as numpy columns):
time-ordered, tolerant of damage, and restricted to the topics the matcher uses (raw CAN and
decoded fixes), which skips decoding ground truth and NMEA text.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from replay.reader import ReplayReport, iter_column_batches, iter_timed
from vehicle.can_columns import ColumnBatch
from vehicle.input_file import check_input_file
from vehicle.profile import VehicleProfile, load_profile, parse_profile
from vehicle.recording import read_metadata

__all__ = ["MATCHER_TOPICS", "TIMEREF_TOPICS", "RecordingStream", "SignalMessage",
           "iter_recording", "profile_for", "recording_span"]

@dataclass(frozen=True, slots=True)
class SignalMessage:
    """A JSON message of a topic without a record type (``/vehicle/<source>/signals``)."""

    t_ns: int
    topic: str
    obj: Any


#: what the matcher reads from a recording
MATCHER_TOPICS = ("/can/*/raw", "/gnss/*/fix")
#: time referencing also uses decoded vehicle signals (imported IMU or GENIVI gyro)
TIMEREF_TOPICS = (*MATCHER_TOPICS, "/vehicle/*/signals")


class RecordingStream:
    """The records of one recording in host-time order: an iterator, and :meth:`batches`
    for consumers that decode whole batches (the matcher's file path).

    Either way is read once; use one or the other (they share the report).
    """

    def __init__(self, path: str | Path, report: ReplayReport | None = None,
                 topics: tuple[str, ...] = MATCHER_TOPICS) -> None:
        self.path = Path(path)
        check_input_file(self.path, "recording (MCAP file)")
        self.report = report
        self.topics = topics
        self._records: Iterator[object] | None = None

    def __iter__(self) -> RecordingStream:
        return self

    def __next__(self) -> object:
        if self._records is None:
            self._records = self._iter_records()
        return next(self._records)

    def _iter_records(self) -> Iterator[object]:
        for t_ns, topic, record in iter_timed([self.path], topics=self.topics,
                                              report=self.report):
            # decoded JSON outside the record types (vehicle signals) keeps its time here
            yield SignalMessage(t_ns, topic, record[1]) if isinstance(record, tuple) else record

    def batches(self) -> Iterator[ColumnBatch]:
        """The same records a chunk at a time, CAN frames as numpy columns (records outside
        the record types stay ``(topic, payload)`` tuples here)."""
        return iter_column_batches([self.path], topics=self.topics, report=self.report)


def iter_recording(path: str | Path, report: ReplayReport | None = None,
                   topics: tuple[str, ...] = MATCHER_TOPICS) -> RecordingStream:
    """CAN frames and GNSS fixes (or ``topics``) of one recording in host-time order (damage
    tolerated: read ``report.summary()`` afterwards); ``.batches()`` gives them batch-wise."""
    return RecordingStream(path, report, topics)


def profile_for(recording: str | Path, profile_path: str | Path | None) -> VehicleProfile | None:
    """The vehicle profile to decode a recording with: ``--profile`` if given, else the copy
    stored in the recording's metadata, else None (then CAN is ignored: GNSS-only)."""
    if profile_path is not None:
        return load_profile(profile_path)
    meta = read_metadata(recording)
    if meta is not None and meta.vehicle_profile:
        return parse_profile(meta.vehicle_profile, where=f"{recording}: stored profile")
    return None


def recording_span(path: str | Path) -> tuple[int, int] | None:
    """(first, last) host time from the file's statistics, for progress; None if unknown."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:  # damaged or unindexed file: progress is a nicety, never an error
        return None
    stats = summary.statistics if summary is not None else None
    if stats is None or stats.message_count == 0:
        return None
    return stats.message_start_time, stats.message_end_time
