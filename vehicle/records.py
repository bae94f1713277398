"""Record types shared by every package: what sources produce and what the matcher emits.

All are frozen dataclasses with slots (cheap, hashable, impossible to mutate by accident
on their way through the pipeline). Field ``t_ns`` is always host receive time in integer
nanoseconds (see :mod:`vehicle.clock`); ``source_ts_ns`` or ``utc_ns`` are the source's own
clock and are never substituted for host time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any


@dataclass(frozen=True, slots=True)
class CanFrame:
    """One CAN or CAN FD frame as the bus delivered it."""

    t_ns: int
    bus: str
    arbitration_id: int
    data: bytes
    is_extended: bool = False
    dlc: int | None = None  # None: len(data); FD frames carry the DLC code's byte length
    is_fd: bool = False
    bitrate_switch: bool = False
    error_state_indicator: bool = False
    is_error_frame: bool = False
    is_remote: bool = False
    source_ts_ns: int | None = None  # interface (kernel/hardware) timestamp, if any

    @property
    def length(self) -> int:
        return len(self.data) if self.dlc is None else self.dlc


@dataclass(frozen=True, slots=True)
class NmeaSentence:
    """One NMEA 0183 sentence exactly as it arrived (without the line terminator).

    ``t_ns`` is the host time of the sentence's first byte.
    """

    t_ns: int
    port: str
    text: str


class FixQuality(IntEnum):
    """GGA fix quality indicator (NMEA 0183 field 6)."""

    INVALID = 0
    GPS = 1
    DGPS = 2
    PPS = 3
    RTK_FIXED = 4
    RTK_FLOAT = 5
    ESTIMATED = 6  # dead reckoning
    MANUAL = 7
    SIMULATION = 8

    @property
    def is_corrected(self) -> bool:
        return self in (FixQuality.DGPS, FixQuality.PPS, FixQuality.RTK_FIXED, FixQuality.RTK_FLOAT)


@dataclass(frozen=True, slots=True)
class GnssFix:
    """A decoded position fix, merged from the sentences of one receiver epoch.

    ``utc_ns`` is the fix time from the receiver (UTC, ns since the epoch, or since midnight
    when no date has been seen yet: ``utc_has_date`` says which). Missing values are ``None``.
    """

    t_ns: int
    port: str
    lat: float
    lon: float
    quality: FixQuality
    utc_ns: int | None = None
    utc_has_date: bool = False
    altitude_m: float | None = None
    satellites: int | None = None
    hdop: float | None = None
    correction_age_s: float | None = None
    station_id: str | None = None
    speed_mps: float | None = None
    course_deg: float | None = None  # true course over ground, 0 = north, clockwise
    mode: int | None = None  # gpsd-style: 1 no fix, 2 = 2D, 3 = 3D


@dataclass(frozen=True, slots=True)
class Diagnostic:
    """Something the user must be able to find later: a drop, an error, rejected input."""

    t_ns: int
    source: str  # e.g. "can:chassis", "nmea:/dev/ttyUSB0", "matcher"
    kind: str  # short machine-readable reason, e.g. "bad_checksum", "bus_off", "gap"
    message: str
    detail: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class TruthPose:
    """Simulated ground truth of the vehicle (``/truth/pose``)."""

    t_ns: int
    lat: float
    lon: float
    heading_deg: float  # compass bearing: 0 = north, clockwise
    speed_mps: float
    way_id: int
    s_m: float  # arclength along the driven route


@dataclass(frozen=True, slots=True)
class MatchedPosition:
    """One output epoch of the matcher (``/match/position``)."""

    t_ns: int
    lat: float
    lon: float
    way_id: int | None
    s_m: float  # arclength along the matched route
    along_sigma_m: float  # σ of the arclength shift (§6.1)
    method: str
    p: float  # relative accuracy to the best alternative (§8.4.3); 0 for the best
    confidence: float  # 0..1
    # no surviving alternative puts the vehicle on another edge now (branches that differ only
    # in the junctions looked ahead do not count)
    decided: bool
    edge_id: int | None = None
    heading_deg: float | None = None
    alternatives: int = 1
