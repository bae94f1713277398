"""Simulate a drive and produce exactly what the logger would record, plus ground truth.

:func:`simulate` runs the drive (:mod:`vehicle.simulator.drive`) and the sensor models and
returns a :class:`Simulation` whose records are in the logger's layout: raw CAN frames per the
vehicle profile and its DBC (:mod:`vehicle.can_mapping`), raw NMEA sentences with host times
that include the receiver's output latency (:mod:`vehicle.nmea_out`), the fixes the logger's
own NMEA decoder makes of them, ``/truth/pose`` at 50 Hz and ``/truth/route``. The file
also holds the CAN frames decoded through the DBC (``/can/<bus>/signals``, wheel speeds and
yaw rate to plot) and the truth as Foxglove's ``/truth/fix``.
:func:`write_mcap` writes them with :class:`vehicle.recording.RecordingWriter`.

Determinism: every random draw comes from ``numpy.random.default_rng`` seeded by the seed, all
times from ``start_ns`` (a fixed default, not the wall clock), the writer does not flush on wall
time and the metadata names no host: the same seed gives the same bytes.
"""

from __future__ import annotations

import datetime as dt
import heapq
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vehicle.can_mapping import CanEncoder, CanSample
from vehicle.foxglove_messages import truth_fix
from vehicle.layout import TRUTH_FIX_TOPIC
from vehicle.nmea_decode import FixAssembler
from vehicle.nmea_out import epoch_records
from vehicle.profile import VehicleProfile, load_profile
from vehicle.recording import RecordingMetadata, RecordingWriter, sha256_file
from vehicle.records import CanFrame, GnssFix, NmeaSentence, TruthPose
from vehicle.sensors.gnss import GnssEpoch, GnssModel, simulate_gnss
from vehicle.sensors.gyro import GyroModel, measure_yaw_rate, roll_rate_from_lateral_acceleration
from vehicle.sensors.wheel import pulse_counts
from vehicle.simulator.drive import DT_S, Trajectory, drive
from vehicle.simulator.route import (
    RouteError,
    RoutePolyline,
    plan_route,
    random_route,
    read_way_tags,
    route_polyline,
)
from vehicle.simulator.scenarios import Scenario, get_scenario

#: fixed default start (host time) so that files do not depend on when they were made
DEFAULT_START_NS = int(dt.datetime(2026, 5, 4, 8, 0, tzinfo=dt.UTC).timestamp()) * 1_000_000_000
DEFAULT_GNSS_PORT = "/dev/ttyUSB0"
_NS = 1_000_000_000


@dataclass
class Simulation:
    """Everything one simulated drive produced (records are sorted by host time)."""

    scenario: Scenario
    seed: int
    profile: VehicleProfile
    trajectory: Trajectory
    start_ns: int
    can_frames: list[CanFrame] = field(default_factory=list)
    nmea: list[NmeaSentence] = field(default_factory=list)
    fixes: list[GnssFix] = field(default_factory=list)
    truth: list[TruthPose] = field(default_factory=list)
    gnss_epochs: list[GnssEpoch] = field(default_factory=list)
    map_name: str = ""
    map_path: str | None = None

    @property
    def route(self) -> RoutePolyline:
        return self.trajectory.route

    def records(self) -> Iterator[object]:
        """All logged records merged in host-time order (what the logger would have seen)."""
        yield from heapq.merge(self.can_frames, self.nmea, self.fixes, self.truth,
                               key=lambda r: r.t_ns)

    def metadata(self) -> RecordingMetadata:
        extra = {"seed": str(self.seed), "scenario": self.scenario.name,
                 "sensors": ",".join(self.scenario.sensors), "map": self.map_name,
                 "gnss_model": self.scenario.gnss or "", "gyro_grade": self.scenario.gyro or "",
                 "duration_s": f"{self.trajectory.t_s[-1]:.2f}"}
        if self.map_path and Path(self.map_path).is_file():
            extra["map_sha256"] = sha256_file(self.map_path)
        dbc = [RecordingMetadata.dbc_entry(self.profile.can.dbc_path)] if self.profile.can \
            else []
        return RecordingMetadata(vehicle_profile=self.profile.text,
                                 vehicle_profile_name=self.profile.name, dbc_files=dbc,
                                 source="simulator", host="simulator",
                                 anchor_wall_ns=self.start_ns, extra=extra)


def route_for(net, scenario: Scenario, rng: np.random.Generator, duration_s: float | None
              ) -> RoutePolyline:
    """The scenario's route: a town feature through its waypoints, or a random drive."""
    if scenario.route is not None:
        from vehicle.town import town_features

        waypoints = town_features()[scenario.route]
        xy = [tuple(map(float, net.projection.to_xy(lon, lat))) for lon, lat in waypoints]
        try:
            edges, start, end = plan_route(net, xy)
        except RouteError as exc:
            raise RouteError(f"scenario {scenario.name!r} drives the synthetic town "
                             f"(trasse simulate --write-town): {exc}") from None
        return route_polyline(net, edges, start, end)
    length = 12.0 * (duration_s if duration_s is not None else 300.0) + 500.0
    return route_polyline(net, random_route(net, rng, length))


def simulate(net, scenario: Scenario | str = "city", *, seed: int = 0,
             duration_s: float | None = None, profile: VehicleProfile | None = None,
             start_ns: int = DEFAULT_START_NS, gnss_port: str | None = None,
             route: RoutePolyline | None = None, map_path: str | Path | None = None
             ) -> Simulation:
    """Drive ``scenario`` on ``net`` (a :class:`matcher.roadmap.RoadNetwork`).

    ``map_path`` (defaults to ``net.source``) is read again for way tags the network does not
    keep (tunnel, lanes, maxspeed). ``duration_s`` caps the drive; hard-case routes end where
    their route ends. ``route`` overrides the scenario's route.
    """
    scenario = get_scenario(scenario) if isinstance(scenario, str) else scenario
    profile = profile or load_profile()
    map_path = map_path if map_path is not None else getattr(net, "source", None)
    way_info = read_way_tags(map_path)
    rng = np.random.default_rng([seed, 0x51A])
    route = route or route_for(net, scenario, rng, duration_s)
    traj = drive(net, route, way_info, profile.geometry, params=scenario.driver, seed=seed,
                 duration_s=duration_s)
    sim = Simulation(scenario, seed, profile, traj, start_ns,
                     map_name=getattr(net, "name", ""),
                     map_path=str(map_path) if map_path else None)
    sim.truth = _truth(net, traj, start_ns)
    sim.can_frames = _can(profile, scenario, traj, start_ns, np.random.default_rng([seed, 1]))
    if scenario.gnss is not None:
        port = gnss_port or profile.gnss.port or DEFAULT_GNSS_PORT
        sim.gnss_epochs, sim.nmea, sim.fixes = _gnss(
            net, traj, scenario, port, profile.gnss.baud, start_ns,
            np.random.default_rng([seed, 2]))
    return sim


# --------------------------------------------------------------------------- parts


def compass_deg(theta: np.ndarray) -> np.ndarray:
    """Math heading (radians CCW from east) → compass bearing (degrees clockwise from north)."""
    return (90.0 - np.degrees(theta)) % 360.0


def _truth(net, traj: Trajectory, start_ns: int) -> list[TruthPose]:
    lon, lat = net.projection.to_lonlat(traj.x, traj.y)
    heading = compass_deg(traj.theta)
    ways = np.asarray(traj.route.ways)[traj.edge_index]
    t_ns = start_ns + np.round(traj.t_s * _NS).astype(np.int64)
    return [TruthPose(int(t), float(la), float(lo), round(float(h), 6), round(abs(float(v)), 6),
                      int(w), round(float(s), 4))
            for t, la, lo, h, v, w, s in zip(t_ns, lat, lon, heading, traj.v, ways,
                                             traj.route_s, strict=True)]


def _can(profile: VehicleProfile, scenario: Scenario, traj: Trajectory, start_ns: int,
         rng: np.random.Generator) -> list[CanFrame]:
    if profile.can is None or (scenario.wheels is None and scenario.gyro is None):
        return []
    counts = directions = None
    if scenario.wheels is not None:
        counts, directions = pulse_counts(traj.wheel_travel, DT_S,
                                          profile.geometry.pulses_per_metre, scenario.wheels, rng,
                                          backward=traj.moving_backward)
    yaw = None
    if scenario.gyro is not None:
        true_rate = np.concatenate([[0.0], traj.yaw_rate[:-1]])  # mean over the last cycle
        roll = roll_rate_from_lateral_acceleration(traj.t_s, traj.lateral_acceleration())
        yaw = measure_yaw_rate(traj.t_s, true_rate, roll, GyroModel.grade(scenario.gyro), rng)
    speeds = None
    if scenario.wheels is not None and profile.can.wheel_speeds is not None:
        # cars that send wheel speeds instead of counters: the speed over the last cycle,
        # with the same tyre scale as the pulses
        speeds = {w: np.diff(traj.wheel_travel[w], prepend=0.0) / DT_S
                  * scenario.wheels.scale.get(w, 1.0) for w in traj.wheel_travel}
    encoder = CanEncoder(profile)
    frames: list[CanFrame] = []
    t_ns = start_ns + np.round(traj.t_s * _NS).astype(np.int64)
    wheel_names = list(counts) if counts else []
    for k in range(traj.n):
        sample = CanSample(
            int(t_ns[k]),
            pulse_counts={w: int(counts[w][k]) for w in wheel_names} if counts else None,
            directions={w: int(directions[w][k]) for w in wheel_names} if directions else None,
            yaw_rate_rad_s=float(yaw[k]) if yaw is not None else None,
            speed_mps=float(traj.v[k]) if counts else None,
            wheel_speeds_mps={w: float(v[k]) for w, v in speeds.items()} if speeds else None)
        frames.extend(encoder.encode(sample))
    return frames


def _gnss(net, traj: Trajectory, scenario: Scenario, port: str, baud: int, start_ns: int,
          rng: np.random.Generator
          ) -> tuple[list[GnssEpoch], list[NmeaSentence], list[GnssFix]]:
    model = GnssModel.preset(scenario.gnss)
    epochs = simulate_gnss(traj.t_s, traj.x, traj.y, traj.v, traj.theta, traj.in_tunnel, model,
                           rng, start_host_ns=start_ns,
                           host_minus_utc_s=scenario.host_minus_utc_s,
                           host_drift_ppm=scenario.host_drift_ppm)
    xs = np.array([e.x if e.valid else 0.0 for e in epochs])
    ys = np.array([e.y if e.valid else 0.0 for e in epochs])
    lon, lat = net.projection.to_lonlat(xs, ys) if epochs else ([], [])
    sentences: list[NmeaSentence] = []
    for e, lo, la in zip(epochs, lon, lat, strict=True):
        sentences += epoch_records(e, float(lo) if e.valid else math.nan,
                                   float(la) if e.valid else math.nan, port, baud)
    return epochs, sentences, _decode_fixes(sentences, port)


def _decode_fixes(sentences: list[NmeaSentence], port: str) -> list[GnssFix]:
    """The fixes the logger writes on ``/gnss/<port>/fix``, made by the logger's own decoder.

    The decoder lives in ``vehicle`` with the records, so there is no "logger missing" case:
    a recording never goes out without its fixes."""
    assembler = FixAssembler(port)
    fixes: list[GnssFix] = []
    for sentence in sentences:
        fixes += assembler.feed(sentence)
    fixes += assembler.flush()
    return sorted(fixes, key=lambda f: f.t_ns)


def _signal_decoder(profile: VehicleProfile, frames: list[CanFrame]):
    """The one DBC signal decoder (:mod:`vehicle.can_signals`), so a simulated file has the
    ``/can/<bus>/signals`` a recording made with the profile has; None without a DBC."""
    if profile.can is None or not frames:
        return None
    from vehicle.can_signals import SignalDecoder  # numpy column decoders: only when needed

    return SignalDecoder(profile, sorted({f.bus for f in frames}))


def write_mcap(sim: Simulation, path: str | Path) -> Path:
    """Write the simulation as a trasse recording (same seed, same bytes): beside every
    record its decoded form where the logger would write one (``/can/<bus>/signals``
    through the profile's DBC) and Foxglove's ``/truth/fix`` beside ``/truth/pose``."""
    path = Path(path)
    decoder = _signal_decoder(sim.profile, sim.can_frames)
    with RecordingWriter(path, sim.metadata(), flush_interval_s=None) as writer:
        writer.write_truth_route(sim.start_ns, sim.route.edges, sim.route.ways, sim.map_name)
        for record in sim.records():
            writer.write(record)
            if isinstance(record, TruthPose):
                writer.write_json(TRUTH_FIX_TOPIC, truth_fix(record), record.t_ns)
            elif decoder is not None and isinstance(record, CanFrame):
                decoded = decoder.decode(record)
                if isinstance(decoded, tuple):
                    writer.write_can_signals(record, *decoded)
                elif decoded is not None:
                    writer.write_diagnostic(decoded)
    return path
