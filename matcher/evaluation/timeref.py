"""Time referencing on real drives with a known added delay (dissertation §8.1).

The clock estimator is the online matcher's (:func:`matcher.online.timeref.estimate_clock`):
yaw rate vs time, matched with the 4-parameter profile fit. Real drives have no clock truth, but
delaying one stream by a known amount gives one: the estimated offset must grow by exactly that
amount. Drives (``../shared/data``):

- comma2k19 RAV4 segment 40 (comma.ai, MIT): IMU gyro (~104 Hz) vs the Toyota CAN yaw rate
  (KINEMATICS 0x24, decoded with opendbc's ``_toyota_2017.dbc``) and vs u-blox course (9.7 Hz);
- GENIVI Munich drive (Continental via GENIVI, MPL-2.0): gyro (~50 Hz) vs GPS course (1 Hz).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from matcher.online.timeref import YawRateStream, estimate_clock, yaw_rate_from_course

__all__ = ["DELAYS_S", "comma_streams", "delayed_in_signal", "evaluate_timeref",
           "genivi_streams"]

DELAYS_S = (0.05, 0.25, 0.5, 1.3)


def comma_streams(data: Path) -> dict[str, YawRateStream]:
    """IMU gyro, Toyota CAN yaw rate and GNSS-course yaw rate of the comma2k19 segment."""
    import cantools

    d = data / "comma2k19" / "rav4_2018-08-02_segment40"
    t = np.load(d / "CAN/raw_can/t")
    addr = np.load(d / "CAN/raw_can/address")
    src = np.load(d / "CAN/raw_can/src")
    raw = np.load(d / "CAN/raw_can/data")
    db = cantools.database.load_file(data / "dbc" / "_toyota_2017.dbc", strict=False)
    sel = (addr == 0x24) & (src == 0)  # KINEMATICS on the main bus
    # the npy dtype S8 strips trailing NUL bytes: pad back to 8 (data README)
    yaw = [db.decode_message(0x24, bytes(x).ljust(8, b"\0"))["YAW_RATE"] for x in raw[sel]]
    gyro = np.load(d / "IMU/gyro/value")
    gnss = np.load(d / "GNSS/live_gnss_ublox/value")  # lat lon speed utc alt bearing
    return {
        # IMU axes forward/right/down: left-positive yaw = minus the down-axis rate
        "imu gyro": YawRateStream("imu gyro", np.load(d / "IMU/gyro/t"), -gyro[:, 2]),
        "CAN yaw rate": YawRateStream("CAN yaw rate", t[sel], np.radians(yaw)),
        "GNSS course": yaw_rate_from_course(np.load(d / "GNSS/live_gnss_ublox/t"), gnss[:, 5],
                                            gnss[:, 2], name="GNSS course"),
    }


def genivi_streams(data: Path) -> dict[str, YawRateStream]:
    """Gyro and GPS-course yaw rate of the GENIVI Munich drive (``$GVGYRO``, ``$GVGPSC``)."""
    gyro, course = [], []
    with open(data / "genivi" / "logfile-munich1.gvsl") as f:
        for line in f:
            ms, _, rest = line.strip().partition("$")
            if rest.startswith("GVGYRO,"):
                gyro.append((float(ms) / 1e3, float(rest.split(",")[2])))
            elif rest.startswith("GVGPSC,"):
                fields = rest.split(",")
                course.append((float(ms) / 1e3, float(fields[2]), float(fields[3])))
    g, c = np.array(gyro), np.array(course)
    return {"gyro": YawRateStream("gyro", g[:, 0], np.radians(g[:, 1])),
            "GPS course": yaw_rate_from_course(c[:, 0], c[:, 2], c[:, 1], name="GPS course")}


def delayed_in_signal(stream: YawRateStream, delay_s: float) -> YawRateStream:
    """The stream's signal delayed by ``delay_s`` but sampled at its original instants.

    Shifting the time stamps (``YawRateStream.delayed``) is recovered exactly by construction;
    a real latency moves the signal under a fixed sampling clock, so the estimator has to
    resolve fractions of a sampling interval. The signal between samples is linear
    interpolation (the best a 1 Hz stream allows); samples before the first delayed value go.
    """
    t = stream.t_s
    keep = t - delay_s >= t[0]
    rate = np.interp(t[keep] - delay_s, t, stream.rate)
    return YawRateStream(stream.name, t[keep], rate, stream.smoothing_s)


def _pair_rows(drive: str, ref: YawRateStream, other: YawRateStream,
               delays: tuple[float, ...]) -> list[dict[str, object]]:
    base = estimate_clock(ref, other)
    rows = [{"drive": drive, "pair": f"{ref.name} → {other.name}", "added_s": 0.0,
             "offset_s": base.offset_s, "sigma_s": base.offset_sigma_s, "error_ms": None,
             "converged": base.converged}]
    for d in delays:
        rel = estimate_clock(ref, delayed_in_signal(other, d))
        err = (rel.offset_s - base.offset_s - d) * 1e3
        rows.append({"drive": drive, "pair": f"{ref.name} → {other.name}", "added_s": d,
                     "offset_s": rel.offset_s, "sigma_s": rel.offset_sigma_s,
                     "error_ms": err if math.isfinite(err) else None,
                     "converged": rel.converged})
    return rows


def evaluate_timeref(data: Path, delays: tuple[float, ...] = DELAYS_S) -> list[dict[str, object]]:
    """Offset estimates without and with each added delay, for every real pair available."""
    rows: list[dict[str, object]] = []
    if (data / "comma2k19").is_dir() and (data / "dbc").is_dir():
        s = comma_streams(data)
        rows += _pair_rows("comma2k19 RAV4", s["imu gyro"], s["CAN yaw rate"], delays)
        rows += _pair_rows("comma2k19 RAV4", s["imu gyro"], s["GNSS course"], delays)
    if (data / "genivi" / "logfile-munich1.gvsl").is_file():
        s = genivi_streams(data)
        rows += _pair_rows("GENIVI Munich", s["gyro"], s["GPS course"], delays)
    return rows
