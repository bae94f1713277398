"""A simulated drive as arrays: ground truth plus decoded sensor streams (input of the matrix).

:func:`drive_from_recording` reads a simulator MCAP (``trasse simulate``): ``/truth/pose``,
``/truth/route``, raw CAN decoded through the recording's vehicle profile by the online
matcher's :class:`~matcher.online.inputs.MeasurementDecoder` (wheel-pulse odometry, yaw rate),
and the GNSS fixes. Everything is put into the map's metric plane, and the true position is
expressed as *map arclength along the true route's profile* (what the profile fits estimate).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from matcher.roadmap.route_profile import RouteProfile

__all__ = [
    "DriveData",
    "drive_from_recording",
    "drive_from_records",
    "drive_from_simulation",
    "true_route_offset",
]

Array = NDArray[np.float64]


@dataclass
class DriveData:
    """One drive in the map plane (x east, y north, metres; headings rad CCW from east).

    ``truth_s`` is the true map arclength along :attr:`route` (a :class:`RouteProfile` of the
    true edges, arclength 0 at the start of the first edge). Odometry arrays are per wheel step
    (Δs, Δφ of the rear-axle centre), yaw rates per sample, fixes with their GGA quality.
    """

    name: str
    net: object = field(repr=False)
    route_edges: list[int] = field(repr=False)
    truth_t_s: Array = field(repr=False)
    truth_x: Array = field(repr=False)
    truth_y: Array = field(repr=False)
    truth_heading: Array = field(repr=False)
    truth_s: Array = field(repr=False)
    truth_way: NDArray[np.int64] = field(repr=False)
    odo_t_s: Array = field(repr=False)
    odo_ds: Array = field(repr=False)
    odo_dphi: Array = field(repr=False)
    yaw_t_s: Array = field(repr=False)
    yaw_rate: Array = field(repr=False)
    fix_t_s: Array = field(repr=False)
    fix_x: Array = field(repr=False)
    fix_y: Array = field(repr=False)
    fix_quality: NDArray[np.int64] = field(repr=False)
    t0_ns: int = 0
    truth_lat: Array = field(default_factory=lambda: np.empty(0), repr=False)
    truth_lon: Array = field(default_factory=lambda: np.empty(0), repr=False)
    truth_heading_deg: Array = field(default_factory=lambda: np.empty(0), repr=False)
    #: the drive's records (CAN, NMEA fixes, truth) and vehicle profile, so the online engine
    #: can be run over it as ``trasse match`` runs a file (:func:`~matcher.evaluation.batch.
    #: run_engine`)
    records: list = field(default_factory=list, repr=False)
    profile: object = field(default=None, repr=False)
    #: every decoded :class:`~vehicle.records.GnssFix` in arrival order, invalid ones included
    #: (the ``fix_*`` arrays hold the valid ones): what the GNSS gate is fed
    #: (:func:`~matcher.evaluation.batch.gate_fixes`)
    gnss_fixes: list = field(default_factory=list, repr=False)

    @cached_property
    def route(self) -> RouteProfile:
        return RouteProfile.from_edges(self.net, self.route_edges, step_m=1.0)

    @property
    def length_m(self) -> float:
        return float(np.nanmax(self.truth_s) - np.nanmin(self.truth_s))

    def true_s_at(self, t_s: Array) -> Array:
        return np.interp(t_s, self.truth_t_s, self.truth_s, left=np.nan, right=np.nan)

    def true_xy_at(self, t_s: Array) -> tuple[Array, Array]:
        return (np.interp(t_s, self.truth_t_s, self.truth_x, left=np.nan, right=np.nan),
                np.interp(t_s, self.truth_t_s, self.truth_y, left=np.nan, right=np.nan))

    def true_heading_at(self, t_s: Array) -> Array:
        return np.interp(t_s, self.truth_t_s, self.truth_heading, left=np.nan, right=np.nan)


def true_route_offset(net, first_edge: int, x: float, y: float) -> float:
    """Arclength on ``first_edge`` of the point nearest (x, y): where the truth starts."""
    g = net.edge_geometry(first_edge)
    off = net.edge_point_offsets(first_edge)
    a, b = g[:-1], g[1:]
    d = b - a
    L2 = np.maximum((d * d).sum(axis=1), 1e-12)
    u = np.clip(((np.array([x, y]) - a) * d).sum(axis=1) / L2, 0.0, 1.0)
    p = a + u[:, None] * d
    k = int(np.argmin(np.hypot(p[:, 0] - x, p[:, 1] - y)))
    return float(off[k] + u[k] * np.sqrt(L2[k]))


def drive_from_recording(path: str | Path, net, name: str | None = None) -> DriveData:
    """Read a simulator recording (MCAP) into :class:`DriveData` (see module doc)."""
    from matcher.online.source import profile_for
    from vehicle.recording import read_records

    path = Path(path)
    return drive_from_records(read_records(path), net, profile_for(path, None),
                              _truth_route_edges(path), name or path.stem, str(path))


def drive_from_simulation(sim, net, name: str | None = None) -> DriveData:
    """:class:`DriveData` straight from an in-memory :class:`vehicle.simulator.simulate.
    Simulation` (same decoding as from its MCAP, without writing the file)."""
    return drive_from_records(sim.records(), net, sim.profile, list(sim.route.edges),
                              name or f"{sim.scenario.name}-seed{sim.seed}", "simulation")


def drive_from_records(records, net, profile, route_edges: list[int], name: str,
                       where: str = "records") -> DriveData:
    """Decode records (CAN via ``profile``, fixes, truth) into :class:`DriveData`."""
    from matcher.online.inputs import MeasurementDecoder, OdometryStep, YawRateSample
    from vehicle.errors import TrasseError
    from vehicle.records import GnssFix, TruthPose

    records = list(records)
    decoder = MeasurementDecoder(profile)
    truth: list[TruthPose] = []
    odo, yaw, fixes = [], [], []
    for record in records:
        if isinstance(record, TruthPose):
            truth.append(record)
            continue
        for m in decoder.decode(record):
            if isinstance(m, OdometryStep):
                odo.append(m)
            elif isinstance(m, YawRateSample):
                yaw.append(m)
            elif isinstance(m, GnssFix):
                fixes.append(m)
    if len(truth) < 2:
        raise TrasseError(f"{where}: no ground truth (/truth/pose) in this recording")
    if not route_edges:
        raise TrasseError(f"{where}: no true route (/truth/route)")
    t0 = truth[0].t_ns
    proj = net.projection
    tlat = np.array([p.lat for p in truth])
    tlon = np.array([p.lon for p in truth])
    tx, ty = (np.asarray(v, float) for v in proj.to_xy(tlon, tlat))
    heading_deg = np.array([p.heading_deg for p in truth])
    start = true_route_offset(net, route_edges[0], float(tx[0]), float(ty[0]))
    s_truth = np.array([p.s_m for p in truth]) - truth[0].s_m + start
    valid = [f for f in fixes if np.isfinite(f.lat) and np.isfinite(f.lon)]
    fx, fy = (proj.to_xy(np.array([f.lon for f in valid]), np.array([f.lat for f in valid]))
              if valid else (np.empty(0), np.empty(0)))

    def secs(items) -> Array:
        return np.array([(i.t_ns - t0) / 1e9 for i in items], dtype=float)

    return DriveData(
        name=name, net=net, route_edges=list(route_edges),
        truth_t_s=secs(truth), truth_x=tx, truth_y=ty,
        truth_heading=np.unwrap(np.radians(90.0 - heading_deg)), truth_s=s_truth,
        truth_way=np.array([p.way_id for p in truth], dtype=np.int64),
        odo_t_s=secs(odo), odo_ds=np.array([o.ds_m for o in odo], dtype=float),
        odo_dphi=np.array([o.dphi_rad for o in odo], dtype=float),
        yaw_t_s=secs(yaw), yaw_rate=np.array([y.rate_rad_s for y in yaw], dtype=float),
        fix_t_s=secs(valid), fix_x=np.asarray(fx, float), fix_y=np.asarray(fy, float),
        fix_quality=np.array([int(f.quality) for f in valid], dtype=np.int64), t0_ns=t0,
        truth_lat=tlat, truth_lon=tlon, truth_heading_deg=heading_deg, records=records,
        profile=profile, gnss_fixes=fixes)


def _truth_route_edges(path: Path) -> list[int]:
    """Edge ids of ``/truth/route`` (the last message wins)."""
    import json

    from mcap.reader import make_reader

    from vehicle.layout import TRUTH_ROUTE_TOPIC

    edges: list[int] = []
    with open(path, "rb") as f:
        for _schema, _channel, message in make_reader(f).iter_messages(
                topics=[TRUTH_ROUTE_TOPIC]):
            edges = [int(e) for e in json.loads(message.data)["edges"]]
    if not edges:
        from vehicle.errors import TrasseError

        raise TrasseError(f"{path}: no /truth/route in this recording")
    return edges
