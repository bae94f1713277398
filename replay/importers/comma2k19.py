"""comma2k19 segment folders: raw CAN of four buses, u-blox GNSS and the IMU gyro, one clock.

Layout of a segment (numpy ``.npy`` files without extension): ``CAN/raw_can/{t,address,src,
data}``, ``GNSS/live_gnss_ublox/{t,value}`` (rows: lat, lon, speed m/s, UTC ms, altitude m,
bearing deg), ``IMU/gyro/{t,value}`` (rad/s about forward, right, down).

Clock: ``t`` is seconds on the device's monotonic clock, common to all sensors. Like
:class:`vehicle.clock.HostClock`, the import anchors it to wall time once, with the median of
the GNSS (UTC − t) differences rounded to the microsecond, so every ``t_ns`` is
``round(t·1e9) + clock_offset_ns`` and ``clock_offset_ns`` is kept in the metadata: the
original value of every sample is recoverable exactly.

Buses: ``src`` is the panda's bus number, 128 + bus for frames the panda itself sent; the bus
names are these numbers (``/can/0/raw`` … ``/can/129/raw``).

Payload length: ``data`` is dtype ``S8``, which strips trailing NUL bytes, so the true DLC is
lost. The importer restores it per (bus, id) as the larger of the longest payload seen for that
id in the segment and the message length in the DBC (``--dbc``: commaai/opendbc's
``_toyota_2017.dbc``, which trasse does not redistribute; a source checkout defaults to its
copy in ``../shared/data/dbc``, and without either the import stops with that said), or
8 — the classic CAN maximum and what almost all frames of this car carry — for ids the DBC does
not know. Taking the maximum never cuts a byte that was stored; for DBC messages it gives
exactly what the ECU sends (the comma data itself confirms the DBC lengths: no stored payload
of a DBC message is longer except 0x365 and 0x228, where the data wins).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from replay.importers import ImportOptions, JsonMessage, by_time
from vehicle import layout
from vehicle.errors import TrasseError, UsageError
from vehicle.records import CanFrame, FixQuality, GnssFix

#: a developer default only: opendbc's Toyota DBC in the shared data beside a source checkout
#: (absent once installed, where :func:`dbc_path` asks for ``--dbc``)
DEV_DBC = Path(__file__).resolve().parents[2].parent / "shared/data/dbc/_toyota_2017.dbc"
GNSS_PORT = "ublox"


def _load(folder: Path, *parts: str) -> np.ndarray:
    path = folder.joinpath(*parts)
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise TrasseError(f"{path}: not a comma2k19 numpy array ({exc})") from exc


def _segment(source: Path) -> Path:
    if (source / "CAN" / "raw_can").is_dir():
        return source
    raise TrasseError(f"{source}: not a comma2k19 segment (no CAN/raw_can folder)")


def clock_offset_ns(source: Path) -> int:
    """Wall-clock anchor of the segment's monotonic clock from the GNSS UTC stamps."""
    folder = _segment(source)
    gnss = folder / "GNSS" / "live_gnss_ublox"
    if not gnss.is_dir():
        return 0  # no UTC source: keep the device clock as is
    t = _load(gnss, "t")
    value = _load(gnss, "value")
    diffs = value[:, 3] * 1e6 - t * 1e9
    return round(float(np.median(diffs)) / 1000.0) * 1000


def dbc_path(options: ImportOptions) -> Path:
    """The DBC whose message lengths restore the DLCs: ``--dbc``, else the developer default."""
    dbc = options.dbc or DEV_DBC
    if not dbc.is_file():
        if options.dbc is not None:
            raise UsageError(f"--dbc {dbc}: no such file")
        raise UsageError("comma2k19: give --dbc FILE (commaai/opendbc's _toyota_2017.dbc, whose "
                         "message lengths restore the DLCs the segment's S8 payloads lost; "
                         f"the default {DEV_DBC} exists only beside a source checkout)")
    return dbc


def metadata(source: Path, options: ImportOptions) -> dict[str, str]:
    return {"clock_offset_ns": str(clock_offset_ns(source)),
            "clock": "comma2k19 device monotonic seconds + clock_offset_ns",
            "dlc_rule": "max(longest stored payload per id, DBC length or 8)",
            "dbc": dbc_path(options).name}


def _frame_lengths(address: np.ndarray, src: np.ndarray, data: np.ndarray,
                   dbc: Path) -> dict[tuple[int, int], int]:
    import cantools

    db = cantools.database.load_file(dbc, strict=False)
    nominal = {m.frame_id: m.length for m in db.messages}
    lengths: dict[tuple[int, int], int] = {}
    stored = np.char.str_len(data) if data.dtype.kind == "S" else np.array([len(x) for x in data])
    keys = src.astype(np.int64) << 32 | address.astype(np.int64)
    for key in np.unique(keys):
        s, a = int(key >> 32), int(key & 0xFFFFFFFF)
        longest = int(stored[keys == key].max())
        lengths[(s, a)] = max(longest, nominal.get(a, 8))
    return lengths


def _can(folder: Path, offset: int, dbc: Path) -> Iterator[CanFrame]:
    raw = folder / "CAN" / "raw_can"
    t = _load(raw, "t")
    address = _load(raw, "address")
    src = _load(raw, "src")
    data = _load(raw, "data")
    lengths = _frame_lengths(address, src, data, dbc)
    t_ns = np.round(t * 1e9).astype(np.int64) + offset
    buses = {int(s): str(int(s)) for s in np.unique(src)}
    for tn, a, s, d in zip(t_ns.tolist(), address.tolist(), src.tolist(), data.tolist(),
                           strict=True):
        yield CanFrame(tn, buses[s], a, d.ljust(lengths[(s, a)], b"\x00"), a > 0x7FF)


def _gnss(folder: Path, offset: int, port: str) -> Iterator[GnssFix]:
    gnss = folder / "GNSS" / "live_gnss_ublox"
    if not gnss.is_dir():
        return
    t_ns = np.round(_load(gnss, "t") * 1e9).astype(np.int64) + offset
    for tn, row in zip(t_ns.tolist(), _load(gnss, "value").tolist(), strict=True):
        lat, lon, speed, utc_ms, alt, bearing = row[:6]
        if not (math.isfinite(lat) and math.isfinite(lon)):
            continue
        yield GnssFix(tn, port, lat, lon, FixQuality.GPS, utc_ns=round(utc_ms * 1e6),
                      utc_has_date=True, altitude_m=alt, speed_mps=speed,
                      course_deg=bearing % 360.0)


def _gyro(folder: Path, offset: int) -> Iterator[JsonMessage]:
    """IMU gyro as vehicle signals; yaw positive left = minus the rate about the down axis."""
    gyro = folder / "IMU" / "gyro"
    if not gyro.is_dir():
        return
    topic = layout.vehicle_signals_topic("imu")
    t_ns = np.round(_load(gyro, "t") * 1e9).astype(np.int64) + offset
    rates = np.degrees(_load(gyro, "value"))
    for tn, (fwd, right, down) in zip(t_ns.tolist(), rates.tolist(), strict=True):
        yield JsonMessage(topic, tn, {"message": "IMU/gyro", "signals": {
            "yaw_rate_dps": -down, "roll_rate_dps": fwd, "pitch_rate_dps": right}})


def read(source: Path, options: ImportOptions) -> Iterator[object]:
    folder = _segment(source)
    offset = clock_offset_ns(folder)
    dbc = dbc_path(options)
    yield from by_time(_can(folder, offset, dbc), _gnss(folder, offset, options.port or GNSS_PORT),
                       _gyro(folder, offset))
