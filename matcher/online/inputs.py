"""Records → measurement streams for the matcher (issue 8, item 1).

The matcher never sees CAN bytes: raw frames are decoded through the vehicle profile and its DBC
(cantools) into wheel-pulse odometry steps and yaw rates; GNSS fixes arrive already decoded on
``/gnss/<port>/fix``. Differential odometry follows ALGORITHMS.md §2: rear wheels by the
linear formulas, front (steered) wheels by the exact ones, written here in curvature form so the
straight-line limit Δs_L = Δs_R is numerically stable.

Decoding and odometry are issue 3's (``vehicle.can_mapping``, ``vehicle.odometry``); this
module only maps their results onto the few measurement types the engine consumes, and nothing
else in ``matcher.online`` touches CAN. Live records go through :meth:`MeasurementDecoder.decode`
one at a time; a file's batches through :meth:`MeasurementDecoder.decode_batch`, which gives the
same stream bit for bit about ten times faster (issue 8: file to measurements in a few µs per
CAN frame, see ``benchmarks/bench_inputs.py``).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from vehicle.can_columns import CanColumns, ColumnBatch
from vehicle.can_mapping import (
    ProfileDecoder,
    UndecodableFrame,
    VehicleSpeed,
    WheelPulses,
    WheelSpeeds,
)
from vehicle.can_mapping import YawRate as DecodedYaw
from vehicle.odometry import DifferentialOdometer
from vehicle.profile import VehicleProfile
from vehicle.records import CanFrame, Diagnostic, GnssFix

__all__ = ["MeasurementDecoder", "OdometryStep", "SpeedSample", "YawRateSample",
           "differential_step"]


@dataclass(frozen=True, slots=True)
class OdometryStep:
    """Distance and heading change of the rear-axle centre since the previous wheel frame."""

    t_ns: int
    ds_m: float  # signed: negative when reversing
    dphi_rad: float  # positive = left (counter-clockwise)
    dt_s: float


@dataclass(frozen=True, slots=True)
class YawRateSample:
    t_ns: int
    rate_rad_s: float  # positive = left


@dataclass(frozen=True, slots=True)
class SpeedSample:
    t_ns: int
    speed_mps: float


def _build(cls: type, *columns: np.ndarray) -> list[object]:
    """``[cls(*row) for row in zip(*columns)]`` for the frozen measurement dataclasses, with
    the columns as Python ints and floats, about four times faster: the objects are made with
    ``object.__new__`` and their slots filled by the slot descriptors (a frozen dataclass's
    ``__init__`` goes through ``object.__setattr__`` per field). The result is equal in every
    respect to a normally built one."""
    n = len(columns[0])
    new = object.__new__
    out = [new(cls) for _ in range(n)]
    for name, column in zip(cls.__slots__, columns, strict=True):
        deque(map(cls.__dict__[name].__set__, out, column.tolist()), maxlen=0)
    return out


def differential_step(ds_left: float, ds_right: float, half_track_m: float,
                      wheelbase_m: float = 0.0) -> tuple[float, float]:
    """(Δs, Δφ) of the rear-axle centre from the two wheel distances (ALGORITHMS.md §2).

    ``wheelbase_m`` 0 gives the rear-wheel formulas Δs = (Δs_L+Δs_R)/2, κ = (Δs_R−Δs_L)/(a(Δs_L+
    Δs_R)); > 0 the exact steered-front-wheel geometry R_L,R = √((R_h ∓ a)² + b²). With κ = 1/R_h
    (left positive) and q = Δs_R/Δs_L the front relation is the quadratic
    (1−q²) + 2a(1+q²)κ + (1−q²)(a²+b²)κ² = 0, solved by the cancellation-free root.
    """
    total = ds_left + ds_right
    if total == 0.0:
        return 0.0, 0.0
    a, b = half_track_m, wheelbase_m
    if b <= 0.0:
        kappa = (ds_right - ds_left) / (a * total)
        ds = 0.5 * total
        return ds, kappa * ds
    # forward or reverse alike: work with magnitudes and restore the sign
    sign = 1.0 if total > 0 else -1.0
    left, right = abs(ds_left), abs(ds_right)
    if left == 0.0 or right == 0.0:  # one wheel still: pivot, fall back to the linearisation
        kappa = (right - left) / (a * (left + right))
    else:
        q2 = (right / left) ** 2
        big_b = 2.0 * a * (1.0 + q2)
        disc = big_b * big_b - 4.0 * (1.0 - q2) ** 2 * (a * a + b * b)
        kappa = 2.0 * (q2 - 1.0) / (big_b + math.sqrt(max(disc, 0.0)))
    factor = (math.hypot(1.0 - a * kappa, b * kappa) + math.hypot(1.0 + a * kappa, b * kappa))
    ds = (left + right) / factor
    return sign * ds, sign * kappa * ds


class MeasurementDecoder:
    """Turns records into measurements: CAN frames via the profile, fixes pass through.

    CAN decoding is issue 3's :class:`vehicle.can_mapping.ProfileDecoder` (DBC through
    cantools, checksum and length checks) and the wheel pulses go through its
    :class:`vehicle.odometry.DifferentialOdometer` (counter unwrapping, direction bits, the
    exact front-wheel geometry in its quantisation-safe form). Undecodable frames become
    :class:`Diagnostic` records instead of exceptions, so one bad frame never loses the drive.
    """

    def __init__(self, profile: VehicleProfile | None, *, speeds: bool = True) -> None:
        """``speeds=False`` leaves out the :class:`SpeedSample` of the vehicle-speed signal:
        the online matcher ignores them (the wheel pulses are its odometer), and at 50 Hz
        they would be most of the objects made for it."""
        self.profile = profile
        self.speeds = speeds
        self.diagnostics: list[Diagnostic] = []
        self._decoder = None
        self._odometer = None
        self._last_speeds_t: int | None = None
        if profile is None or profile.can is None:
            return
        self._decoder = ProfileDecoder(profile)
        self._ids = self._decoder.frame_ids
        if profile.can.wheel_pulses is not None:
            self._odometer = DifferentialOdometer(profile)

    @property
    def has_can(self) -> bool:
        return self._decoder is not None

    def decode(self, record: object) -> list[object]:
        """Measurements from one record: ``OdometryStep``, ``YawRateSample``, ``SpeedSample``
        or the ``GnssFix`` itself; anything else yields nothing."""
        if isinstance(record, GnssFix):
            return [record]
        if isinstance(record, CanFrame) and self._decoder is not None and \
                record.arbitration_id in self._ids:
            return self._decode_can(record)
        return []

    def decode_all(self, records: Iterable[object]) -> Iterator[object]:
        for record in records:
            yield from self.decode(record)

    def decode_batch(self, batch: ColumnBatch | Iterable[object]) -> list[object]:
        """The measurements of a whole batch (a :class:`ColumnBatch` of
        :func:`replay.reader.iter_column_batches`, or records), in order, vectorised.

        Exactly what :meth:`decode` gives record by record (same values to the last bit, same
        order, same decoder state afterwards), except that each undecodable frame's
        :class:`Diagnostic` comes *in* the list at the frame's place instead of in
        :attr:`diagnostics`, so a consumer can keep them in stream order.
        """
        if not isinstance(batch, ColumnBatch):
            batch = ColumnBatch.from_records(batch)
        keys: list[np.ndarray] = []
        items: list[object] = []
        others = batch.others
        if self._decoder is not None and any(
                isinstance(r, CanFrame) and r.arbitration_id in self._ids
                for _p, (_t, _topic, r) in others):
            # frames the column reader left as records must update the odometer in their
            # place: decode this (rare) batch record by record
            return self._decode_records([r for _t, _topic, r in batch.timed()])
        fixes = [(p, r) for p, (_t, _topic, r) in others if isinstance(r, GnssFix)]
        if fixes:
            keys.append(np.array([4 * p for p, _r in fixes], np.int64))
            items.extend(r for _p, r in fixes)
        if batch.can is not None and self._decoder is not None:
            self._decode_columns(batch.can, keys, items)
        if not keys:
            return []
        order = np.argsort(np.concatenate(keys), kind="stable")
        return [items[k] for k in order.tolist()]

    def _decode_records(self, records: Iterable[object]) -> list[object]:
        out: list[object] = []
        for record in records:
            out.extend(self.decode(record))
            if self.diagnostics:
                out.extend(self.diagnostics)
                self.diagnostics.clear()
        return out

    def _decode_columns(self, cols: CanColumns, keys: list[np.ndarray], items: list[object]
                        ) -> None:
        """Append the measurements of the CAN columns to ``items`` with their sort keys
        (4 × the frame's place + the quantity's index within the frame)."""
        decoded, errors = self._decoder.decode_columns(cols)
        if errors:
            keys.append(np.array([4 * int(cols.pos[row]) for row, _e in errors], np.int64))
            items.extend(e.to_diagnostic() for _row, e in errors)
        for d in decoded:
            v = d.values
            key = 4 * cols.pos[d.rows] + d.index
            if d.kind == "yaw":
                made = _build(YawRateSample, v["t_ns"], v["rate_rad_s"])
            elif d.kind == "speed" and self.speeds:
                made = _build(SpeedSample, v["t_ns"], v["speed_mps"])
            elif d.kind == "pulses" and self._odometer is not None:
                first, t, dt, ds, dphi = self._odometer.update_batch(
                    v["t_ns"], v["counts"], v["directions"])
                key = key[first:]
                made = _build(OdometryStep, t, ds, dphi, dt)
            elif d.kind == "speeds":
                key, made = self._speeds_batch(key, v)
            else:
                continue
            keys.append(key)
            items.extend(made)

    def _speeds_batch(self, key: np.ndarray, v: dict) -> tuple[np.ndarray, list[object]]:
        """:meth:`_speeds` for many frames (same arithmetic, element by element)."""
        t = v["t_ns"]
        if not len(t):
            return key, []
        geo = self.profile.geometry
        first = 0
        if self._last_speeds_t is None:
            first, self._last_speeds_t = 1, int(t[0])
        t = t[first:]
        dt = np.diff(t, prepend=self._last_speeds_t) * 1e-9
        if len(t):
            self._last_speeds_t = int(t[-1])
        sp = v["speeds_mps"]
        axle = "rear" if "rear_left" in sp and "rear_right" in sp else "front"
        left, right = sp[f"{axle}_left"][first:] * dt, sp[f"{axle}_right"][first:] * dt
        a = geo.half_track_m
        if axle == "front" and geo.wheelbase_m > 0.0:
            steps = [differential_step(dl, dr, a, geo.wheelbase_m)
                     for dl, dr in zip(left.tolist(), right.tolist(), strict=True)]
            ds = np.array([x[0] for x in steps])
            dphi = np.array([x[1] for x in steps])
        else:  # differential_step's rear-wheel branch
            total = left + right
            moving = total != 0.0
            with np.errstate(divide="ignore", invalid="ignore"):
                kappa = (right - left) / (a * total)
            ds = np.where(moving, 0.5 * total, 0.0)
            dphi = np.where(moving, kappa * (0.5 * total), 0.0)
        return key[first:], _build(OdometryStep, t, ds, dphi, dt)

    def _decode_can(self, frame: CanFrame) -> list[object]:
        try:
            values = self._decoder.decode_all(frame)
        except UndecodableFrame as exc:
            if len(self.diagnostics) < 10_000:  # bounded: a broken bus must not eat memory
                self.diagnostics.append(exc.to_diagnostic())
            return []
        out: list[object] = []
        for v in values:
            if isinstance(v, WheelPulses) and self._odometer is not None:
                step = self._odometer.update(v)
                if step is not None:
                    out.append(OdometryStep(step.t_ns, step.ds, step.dphi, step.dt_s))
            elif isinstance(v, DecodedYaw):
                out.append(YawRateSample(v.t_ns, v.rate_rad_s))
            elif isinstance(v, VehicleSpeed) and self.speeds:
                out.append(SpeedSample(v.t_ns, v.speed_mps))
            elif isinstance(v, WheelSpeeds):
                step = self._speeds(v)
                if step is not None:
                    out.append(step)
        return out

    def _speeds(self, v) -> OdometryStep | None:
        """Wheel speeds (no pulse counters, e.g. Toyota): integrate over the frame interval."""
        geo = self.profile.geometry
        last_t, self._last_speeds_t = self._last_speeds_t, v.t_ns
        if last_t is None:
            return None
        dt = (v.t_ns - last_t) * 1e-9
        sp = v.speeds_mps
        axle = "rear" if "rear_left" in sp and "rear_right" in sp else "front"
        b = geo.wheelbase_m if axle == "front" else 0.0
        ds, dphi = differential_step(sp[f"{axle}_left"] * dt, sp[f"{axle}_right"] * dt,
                                     geo.half_track_m, b)
        return OdometryStep(v.t_ns, ds, dphi, dt)
