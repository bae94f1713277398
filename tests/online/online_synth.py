"""Synthetic drives for the online matcher's tests: exact kinematics → bench CAN + GNSS fixes.

Tests build small drives here, without the simulator: a path from a piecewise
constant curvature κ(s) (so the yaw rate is finite everywhere), the bench profile's front wheel
pulses by the exact steered-wheel geometry, yaw rate frames and 10 Hz GNSS fixes, encoded with
cantools through the bench DBC and written by the real RecordingWriter.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vehicle.can_mapping import xor_checksum
from vehicle.profile import load_profile
from vehicle.recording import RecordingMetadata, RecordingWriter
from vehicle.records import CanFrame, FixQuality, GnssFix

T0_NS = 1_700_000_000_000_000_000
LAT0, LON0 = 48.78, 9.18
M_PER_DEG_LAT = 111_320.0


def _with_checksum(data: bytes) -> bytes:
    """The bench DBC's CHECKSUM: XOR of bytes 1..7, in byte 0."""
    return bytes([xor_checksum(data)]) + bytes(data[1:])


def to_lonlat(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (LON0 + x / (M_PER_DEG_LAT * math.cos(math.radians(LAT0))),
            LAT0 + y / M_PER_DEG_LAT)


@dataclass
class Path2D:
    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    phi: np.ndarray  # math angle, counter-clockwise from east
    kappa: np.ndarray


def path_from_curvature(segments: list[tuple[float, float]], step: float = 0.05,
                        x0: float = 0.0, y0: float = 0.0, phi0: float = 0.0) -> Path2D:
    """segments: (length m, curvature 1/m) in driving order."""
    kap = np.concatenate([np.full(max(1, round(L / step)), k) for L, k in segments])
    s = np.arange(kap.size + 1) * step
    phi = phi0 + np.concatenate(([0.0], np.cumsum(kap * step)))
    mid = 0.5 * (phi[1:] + phi[:-1])  # chord headings
    x = x0 + np.concatenate(([0.0], np.cumsum(step * np.cos(mid))))
    y = y0 + np.concatenate(([0.0], np.cumsum(step * np.sin(mid))))
    return Path2D(s, x, y, phi, np.append(kap, kap[-1]))


def write_drive(path: Path, p: Path2D, *, speed: float = 10.0, gyro_bias_dps: float = 0.0,
                wheel_scale: float = 1.0, gnss_sigma: float = 0.0, gnss_latency_s: float = 0.0,
                utc_minus_host_s: float = 0.0, gnss_hz: float = 10.0, can: bool = True,
                seed: int = 1, with_course: bool = True, stand_s: float = 0.0,
                outage_s: tuple[float, float] | None = None,
                gnss_offset: tuple[float, float] = (0.0, 0.0),
                offset_s: tuple[float, float] | None = None,
                quality: FixQuality = FixQuality.DGPS) -> dict:
    """Drive ``p`` at constant ``speed`` after standing ``stand_s`` seconds at its start;
    no fixes in the ``outage_s`` interval (a tunnel); every fix ``gnss_offset`` (x, y m) off
    on top of its wandering error (an SA-era receiver's bias; only in the ``offset_s``
    interval if one is given: multipath) and of ``quality``; returns the
    truth (t, s, x, y, phi) at the CAN rate."""
    rng = np.random.default_rng(seed)
    # GNSS error: slowly varying (AR(1), τ = 30 s) as real receivers show, plus small white
    # noise; increments between fixes stay good (diss. 8.2.3), positions wander by ``gnss_sigma``
    profile = load_profile()
    db = profile.dbc
    geo = profile.geometry
    duration = stand_s + p.s[-1] / speed
    t = np.arange(0.0, duration, 0.02)
    s = np.maximum(t - stand_s, 0.0) * speed
    kap = np.interp(s, p.s, p.kappa)
    x = np.interp(s, p.s, p.x)
    y = np.interp(s, p.s, p.y)
    phi = np.interp(s, p.s, p.phi)
    meta = RecordingMetadata(vehicle_profile=profile.text, vehicle_profile_name=profile.name,
                             source="simulator", anchor_wall_ns=T0_NS)
    a, b = geo.half_track_m, geo.wheelbase_m
    ppm = geo.pulses_per_metre * wheel_scale
    with RecordingWriter(path, meta, flush_interval_s=None) as w:  # same bytes every run
        if can:
            pulses_l = pulses_r = 0.0
            for i in range(t.size):
                tn = T0_NS + round(t[i] * 1e9)
                moving = t[i] >= stand_s
                if i:
                    ds = s[i] - s[i - 1]
                    k = kap[i]
                    pulses_l += math.hypot(1 - a * k, b * k) * ds * ppm
                    pulses_r += math.hypot(1 + a * k, b * k) * ds * ppm
                cl, cr = int(pulses_l) % 1024, int(pulses_r) % 1024
                data = db.encode_message("WHEEL_PULSES", {
                    "CHECKSUM": 0, "COUNTER": i % 16, "QBIT_FL": 0, "QBIT_FR": 0, "QBIT_RL": 0,
                    "QBIT_RR": 0, "WHL_PUL_FL": cl, "WHL_PUL_FR": cr, "WHL_PUL_RL": cl,
                    "WHL_PUL_RR": cr, "WHL_DIR_FL": 1 if moving else 3,
                    "WHL_DIR_FR": 1 if moving else 3, "WHL_DIR_RL": 1 if moving else 3,
                    "WHL_DIR_RR": 1 if moving else 3})
                w.write_can(CanFrame(tn, "chassis", 0x1A0, _with_checksum(data)))
                yaw = math.degrees(kap[i] * speed * moving) + gyro_bias_dps
                data = db.encode_message("YAW_RATE", {
                    "CHECKSUM": 0, "COUNTER": i % 16, "QBIT_YAW": 0,
                    "YAW_RATE": max(-163.8, min(163.8, yaw)), "LAT_ACCEL": 0.0})
                w.write_can(CanFrame(tn + 1000, "chassis", 0x1B0, _with_checksum(data)))
        step = 1.0 / gnss_hz
        rho = math.exp(-step / 30.0)
        err = rng.normal(0, gnss_sigma, 2)
        for tf in np.arange(0.0, duration, step):
            sf = max(tf - stand_s, 0.0) * speed
            err = rho * err + math.sqrt(1 - rho * rho) * rng.normal(0, gnss_sigma, 2)
            white = rng.normal(0, 0.05 if gnss_sigma else 0.0, 2)
            off = gnss_offset if offset_s is None or offset_s[0] <= tf < offset_s[1] else (0, 0)
            xf = float(np.interp(sf, p.s, p.x)) + err[0] + white[0] + off[0]
            yf = float(np.interp(sf, p.s, p.y)) + err[1] + white[1] + off[1]
            if outage_s is not None and outage_s[0] <= tf < outage_s[1]:
                continue
            lon, lat = to_lonlat(np.array(xf), np.array(yf))
            ph = float(np.interp(sf, p.s, p.phi))
            course = (90.0 - math.degrees(ph)) % 360.0
            host = T0_NS + round((tf + gnss_latency_s) * 1e9)
            utc = T0_NS + round((tf + utc_minus_host_s) * 1e9)
            w.write_fix(GnssFix(host, "ttyUSB0", float(lat), float(lon), quality,
                                utc_ns=utc, utc_has_date=True, satellites=9, hdop=0.9,
                                speed_mps=speed if tf >= stand_s else 0.0,
                                course_deg=course if with_course and tf >= stand_s else None))
    return {"t": t, "s": s, "x": x, "y": y, "phi": phi}


def write_network(folder: Path, polylines: list[np.ndarray], name: str = "net",
                  node_step: float = 10.0) -> list[list[int]]:
    """Write polylines (x, y arrays in the synthetic plane) as a Kubicka-format map folder,
    every road two-way, nodes every ``node_step`` metres; polylines sharing an end point share
    the node. Returns, per polyline, the arc ids (line numbers) of its forward direction."""
    folder.mkdir(parents=True, exist_ok=True)
    nodes: list[tuple[float, float]] = []
    index: dict[tuple[int, int], int] = {}

    def node(x: float, y: float) -> int:
        key = (round(x * 100), round(y * 100))
        if key not in index:
            index[key] = len(nodes)
            nodes.append((x, y))
        return index[key]

    arcs: list[tuple[int, int]] = []
    forward: list[list[int]] = []
    for line in polylines:
        s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))))
        picks = np.unique(np.concatenate((np.searchsorted(s, np.arange(0, s[-1], node_step)),
                                          [len(s) - 1])))
        ids = [node(*line[k]) for k in picks]
        fw = []
        for a, b in itertools.pairwise(ids):
            fw.append(len(arcs))
            arcs.append((a, b))
            arcs.append((b, a))
        forward.append(fw)
    xy = np.array(nodes)
    lon, lat = to_lonlat(xy[:, 0], xy[:, 1])
    (folder / f"{name}.nodes").write_text(
        "".join(f"{a:.9f}\t{b:.9f}\n" for a, b in zip(lon, lat, strict=True)))
    (folder / f"{name}.arcs").write_text("".join(f"{a}\t{b}\n" for a, b in arcs))
    return forward


#: S-bend drive with a junction at 330 m where a side road veers left (1/60 m⁻¹ for 40 m)
MAIN_SEGMENTS = [(80, 0), (60, 1 / 40), (100, 0), (70, -1 / 35), (90, 0), (50, 1 / 30),
                 (120, 0), (60, -1 / 45), (100, 0), (80, 1 / 50), (150, 0)]
JUNCTION_S = 330.0


def branch_scenario(folder: Path) -> tuple[Path2D, list[list[int]]]:
    """Write the junction network (Kubicka format, nodes every 5 m) and return the driven main
    path and the forward arc ids of (main before junction, main after, side road)."""
    main = path_from_curvature(MAIN_SEGMENTS)
    j = int(np.searchsorted(main.s, JUNCTION_S))
    side = path_from_curvature([(40, 1 / 60), (100, 0)], x0=main.x[j], y0=main.y[j],
                               phi0=main.phi[j])
    forward = write_network(folder, [np.column_stack((main.x[:j + 1], main.y[:j + 1])),
                                     np.column_stack((main.x[j:], main.y[j:])),
                                     np.column_stack((side.x, side.y))], node_step=5.0)
    return main, forward
