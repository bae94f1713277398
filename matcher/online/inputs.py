"""Records → measurement streams for the matcher.

The matcher never sees CAN bytes: raw frames are decoded through the vehicle profile and its DBC
(cantools) into wheel-pulse odometry steps and yaw rates; GNSS fixes arrive already decoded on
``/gnss/<port>/fix``. Differential odometry (Czommer 2000 §4.2: rear wheels by the linear
formulas, front (steered) wheels by the exact ones) is :mod:`vehicle.odometry`'s, for wheel
pulses and wheel speeds alike.

Decoding and odometry live in ``vehicle.can_mapping`` and ``vehicle.odometry``; this
module only maps their results onto the few measurement types the engine consumes, and nothing
else in ``matcher.online`` touches CAN. Live records go through :meth:`MeasurementDecoder.decode`
one at a time; a file's batches through :meth:`MeasurementDecoder.decode_batch`, which gives the
same stream bit for bit about ten times faster (target: file to measurements in a few µs per
CAN frame, see ``benchmarks/bench_inputs.py``), or, for the engine's file path, through
:meth:`MeasurementDecoder.decode_runs`: the same stream with the odometry steps and yaw-rate
samples between fixes as :class:`OdometryRun` columns instead of one object each.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from itertools import pairwise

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
from vehicle.odometry import DifferentialOdometer, OdometryStep, axle_step, axle_steps
from vehicle.profile import Geometry, VehicleProfile
from vehicle.records import CanFrame, Diagnostic, GnssFix

__all__ = ["MeasurementDecoder", "OdometryColumns", "OdometryRun", "OdometryStep", "SpeedSample",
           "YawRateSample", "split_runs"]


@dataclass(frozen=True, slots=True)
class YawRateSample:
    t_ns: int
    rate_rad_s: float  # positive = left


@dataclass(frozen=True, slots=True)
class SpeedSample:
    t_ns: int
    speed_mps: float


@dataclass(frozen=True, slots=True)
class OdometryColumns:
    """Odometry steps as columns of plain lists, each step with the latest yaw-rate sample
    before it (``None``: none yet in these columns, so the engine's own latest applies)."""

    t_ns: list[int]
    ds_m: list[float]
    dphi_rad: list[float]
    dt_s: list[float]
    yaw_rate: list[float | None]
    yaw_t: list[int | None]
    ordered: bool  # host times never go backwards from step to step


@dataclass(slots=True)
class OdometryRun:
    """The odometry steps and yaw-rate samples between two fixes: steps ``lo:hi`` of a
    decoded batch's columns, and the run's last yaw sample (the yaw state it leaves).

    The file path's unit of work for the engine (at 10 Hz GNSS a run is five steps
    and five yaw samples; one small object per run instead of one per measurement, and the
    batch's columns shared by its runs)."""

    steps: OdometryColumns
    lo: int
    hi: int
    last_yaw: tuple[float, int] | None
    ordered: bool  # host times never go backwards within the run

    @classmethod
    def of(cls, measurements: Iterable[object]) -> OdometryRun:
        """The run of these :class:`OdometryStep` and :class:`YawRateSample` objects in this
        order (anything else is ignored, as the engine ignores a :class:`SpeedSample`)."""
        t_ns: list[int] = []
        ds: list[float] = []
        dphi: list[float] = []
        dt: list[float] = []
        rates: list[float | None] = []
        times: list[int | None] = []
        rate = yaw_t = None
        for m in measurements:
            kind = type(m)
            if kind is OdometryStep:
                t_ns.append(m.t_ns)
                ds.append(m.ds_m)
                dphi.append(m.dphi_rad)
                dt.append(m.dt_s)
                rates.append(rate)
                times.append(yaw_t)
            elif kind is YawRateSample:
                rate, yaw_t = m.rate_rad_s, m.t_ns
        ordered = _nondecreasing(t_ns)
        steps = OdometryColumns(t_ns, ds, dphi, dt, rates, times, ordered)
        return cls(steps, 0, len(t_ns), None if yaw_t is None else (rate, yaw_t), ordered)


def _nondecreasing(values: list[int]) -> bool:
    return all(a <= b for a, b in pairwise(values))


_RUN_KINDS = (OdometryStep, YawRateSample, SpeedSample)


def split_runs(measurements: Iterable[object]) -> list[object]:
    """The measurements with every stretch of odometry, yaw rate and (dropped) speed samples
    as one :class:`OdometryRun`; everything else (fixes, diagnostics) one by one, in place."""
    out: list[object] = []
    run: list[object] = []
    for m in measurements:
        if type(m) in _RUN_KINDS:
            run.append(m)
            continue
        if run:
            out.append(OdometryRun.of(run))
            run = []
        out.append(m)
    if run:
        out.append(OdometryRun.of(run))
    return out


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


#: one kind of measurement of a batch: (dataclass, sort keys, its columns), or (None, sort
#: keys, finished objects: fixes, diagnostics)
_Piece = tuple[type | None, np.ndarray, tuple[np.ndarray, ...] | list[object]]


def _in_stream_order(pieces: list[tuple[np.ndarray, ...]], index: np.ndarray,
                     width: int) -> list[np.ndarray]:
    """The columns of one kind's pieces joined and taken in stream order (``index``)."""
    if not pieces:
        return [np.empty(0)] * width
    joined = [np.concatenate(c) for c in zip(*pieces, strict=True)] if len(pieces) > 1 \
        else list(pieces[0])
    return [c[index] for c in joined]


class MeasurementDecoder:
    """Turns records into measurements: CAN frames via the profile, fixes pass through.

    CAN decoding is :class:`vehicle.can_mapping.ProfileDecoder` (DBC through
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
        decoded = self._decode_pieces(batch)
        if decoded is None:
            return self._decode_records(r for _t, _topic, r in batch.timed())
        keys: list[np.ndarray] = []
        items: list[object] = []
        for kind, key, values in decoded:
            keys.append(key)
            items.extend(values if kind is None else _build(kind, *values))
        if not keys:
            return []
        order = np.argsort(np.concatenate(keys), kind="stable")
        return [items[k] for k in order.tolist()]

    def decode_runs(self, batch: ColumnBatch | Iterable[object]) -> list[object]:
        """:meth:`decode_batch` for the engine (:meth:`OnlineMatcher.feed_run`): the fixes
        and diagnostics as there, every stretch of odometry steps and yaw-rate samples
        between them as one :class:`OdometryRun` (speed samples left out: the engine
        ignores them). No object is built per step or sample (30,000 of them in a
        five-minute drive at 50 Hz)."""
        if not isinstance(batch, ColumnBatch):
            batch = ColumnBatch.from_records(batch)
        decoded = self._decode_pieces(batch)
        if decoded is None:
            return split_runs(self._decode_records(r for _t, _topic, r in batch.timed()))
        objects: list[object] = []
        object_keys, step_keys, yaw_keys = [], [], []
        steps: list[tuple[np.ndarray, ...]] = []
        yaws: list[tuple[np.ndarray, ...]] = []
        for kind, key, values in decoded:
            if kind is None:
                object_keys.append(key)
                objects.extend(values)
            elif kind is OdometryStep:
                step_keys.append(key)
                steps.append(values)
            elif kind is YawRateSample:
                yaw_keys.append(key)
                yaws.append(values)
        groups = (object_keys, step_keys, yaw_keys)
        sizes = [sum(len(k) for k in keys) for keys in groups]
        if not sum(sizes):
            return []
        # stream order of all three; which of them each place holds (0, 1, 2)
        order = np.argsort(np.concatenate([k for keys in groups for k in keys]),
                           kind="stable")
        code = np.repeat(np.arange(3, dtype=np.int8), sizes)[order]
        is_step, is_yaw = code == 1, code == 2
        step_index = order[is_step] - sizes[0]
        t, ds, dphi, dt = (c.tolist() for c in _in_stream_order(steps, step_index, 4))
        yaw_t, yaw_rate = _in_stream_order(yaws, order[is_yaw] - sizes[0] - sizes[1], 2)
        # per step the latest yaw sample before it in the batch (-1: none yet)
        n_yaw = np.cumsum(is_yaw)
        yaw_of_step = n_yaw[is_step] - 1
        own = int(np.searchsorted(yaw_of_step, 0))  # the steps before the batch's first yaw
        pick = yaw_of_step[own:]
        columns = OdometryColumns(
            t, ds, dphi, dt, [None] * own + yaw_rate[pick].tolist(),
            [None] * own + yaw_t[pick].tolist(),
            not (len(t) > 1 and bool(np.any(np.diff(t) < 0))))
        # cut before every fix and diagnostic: the steps and yaw samples before each
        breaks = np.flatnonzero(code == 0)
        step_cut = [*np.cumsum(is_step)[breaks].tolist(), sizes[1]]
        yaw_cut = [*n_yaw[breaks].tolist(), sizes[2]]
        # each run's last yaw sample (the batch's last before the cut; unused without one)
        last = np.maximum(np.array(yaw_cut) - 1, 0)
        last_rate = yaw_rate[last].tolist() if sizes[2] else [None] * len(yaw_cut)
        last_t = yaw_t[last].tolist() if sizes[2] else [None] * len(yaw_cut)
        out: list[object] = []
        s0 = y0 = 0
        for obj, s1, y1, rate, rate_t in zip([*order[breaks].tolist(), None], step_cut,
                                             yaw_cut, last_rate, last_t, strict=True):
            if s1 > s0 or y1 > y0:
                out.append(OdometryRun(columns, s0, s1, (rate, rate_t) if y1 > y0 else None,
                                       columns.ordered or _nondecreasing(t[s0:s1])))
            if obj is not None:
                out.append(objects[obj])
            s0, y0 = s1, y1
        return out

    def _decode_records(self, records: Iterable[object]) -> list[object]:
        out: list[object] = []
        for record in records:
            out.extend(self.decode(record))
            if self.diagnostics:
                out.extend(self.diagnostics)
                self.diagnostics.clear()
        return out

    def _decode_pieces(self, batch: ColumnBatch) -> list[_Piece] | None:
        """The batch's measurements as pieces (kind, sort keys, columns); None for the rare
        batch whose mapped frames the column reader left as records: they must update the
        odometer in their place, so that batch is decoded record by record."""
        others = batch.others
        if self._decoder is not None and any(
                isinstance(r, CanFrame) and r.arbitration_id in self._ids
                for _p, (_t, _topic, r) in others):
            return None
        pieces: list[_Piece] = []
        fixes = [(p, r) for p, (_t, _topic, r) in others if isinstance(r, GnssFix)]
        if fixes:
            pieces.append((None, np.array([4 * p for p, _r in fixes], np.int64),
                           [r for _p, r in fixes]))
        if batch.can is not None and self._decoder is not None:
            self._decode_columns(batch.can, pieces)
        return pieces

    def _decode_columns(self, cols: CanColumns, pieces: list[_Piece]) -> None:
        """Append the measurements of the CAN columns to ``pieces`` with their sort keys
        (4 × the frame's place + the quantity's index within the frame)."""
        decoded, errors = self._decoder.decode_columns(cols)
        if errors:
            pieces.append((None, np.array([4 * int(cols.pos[row]) for row, _e in errors],
                                          np.int64),
                           [e.to_diagnostic() for _row, e in errors]))
        for d in decoded:
            v = d.values
            key = 4 * cols.pos[d.rows] + d.index
            if d.kind == "yaw":
                pieces.append((YawRateSample, key, (v["t_ns"], v["rate_rad_s"])))
            elif d.kind == "speed" and self.speeds:
                pieces.append((SpeedSample, key, (v["t_ns"], v["speed_mps"])))
            elif d.kind == "pulses" and self._odometer is not None:
                first, t, dt, ds, dphi = self._odometer.update_batch(
                    v["t_ns"], v["counts"], v["directions"])
                pieces.append((OdometryStep, key[first:], (t, ds, dphi, dt)))
            elif d.kind == "speeds":
                pieces.append(self._speeds_batch(key, v))

    def _speeds_batch(self, key: np.ndarray, v: dict) -> _Piece:
        """:meth:`_speeds` for many frames (same arithmetic, element by element)."""
        t = v["t_ns"]
        if not len(t):
            return OdometryStep, key, (t, np.empty(0), np.empty(0), np.empty(0))
        geo = self.profile.geometry
        first = 0
        if self._last_speeds_t is None:
            first, self._last_speeds_t = 1, int(t[0])
        t = t[first:]
        dt = np.diff(t, prepend=self._last_speeds_t) * 1e-9
        if len(t):
            self._last_speeds_t = int(t[-1])
        sp = v["speeds_mps"]
        axle, b = _speed_axle(sp, geo)
        left, right = sp[f"{axle}_left"][first:] * dt, sp[f"{axle}_right"][first:] * dt
        ds, dphi, _kappa = axle_steps(left, right, geo.half_track_m, b)
        return OdometryStep, key[first:], (t, ds, dphi, dt)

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
                    out.append(step)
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
        axle, b = _speed_axle(sp, geo)
        ds, dphi, _kappa = axle_step(sp[f"{axle}_left"] * dt, sp[f"{axle}_right"] * dt,
                                     geo.half_track_m, b)
        return OdometryStep(v.t_ns, ds, dphi, dt)


def _speed_axle(speeds: Mapping[str, object], geo: Geometry) -> tuple[str, float]:
    """Which axle's wheel speeds give the odometry (the rear when both rear wheels report: the
    linear formulas; else the steered front, exact, with the wheelbase) and its wheelbase
    term."""
    axle = "rear" if "rear_left" in speeds and "rear_right" in speeds else "front"
    return axle, geo.wheelbase_m if axle == "front" else 0.0
