"""The simulator on the synthetic town: determinism, logger layout, decodability, ground truth."""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np
import pynmea2
import pytest
from mcap.reader import make_reader

from matcher.roadmap import load_map
from vehicle.can_mapping import ProfileDecoder, WheelPulses, YawRate, xor_checksum
from vehicle.odometry import dead_reckon, odometry_from_travel, unwrap_counts
from vehicle.profile import BENCH_PROFILE, PROFILES_DIR, load_profile, parse_profile
from vehicle.recording import read_metadata, read_records
from vehicle.records import CanFrame, FixQuality, GnssFix, NmeaSentence, TruthPose
from vehicle.simulator.scenarios import get_scenario
from vehicle.simulator.simulate import simulate, write_mcap
from vehicle.town import write_town


@pytest.fixture(scope="module")
def town(tmp_path_factory):
    path = write_town(tmp_path_factory.mktemp("town") / "town.osm")
    return load_map(path)


@functools.cache
def _fine_profile(axle: str):
    """The bench profile with 10× the wheel resolution (2 mm): 'error-free' wheel sensors."""
    text = BENCH_PROFILE.read_text().replace("pulses_per_revolution = 96",
                                             "pulses_per_revolution = 960")
    return parse_profile(text.replace('instrumented_axle = "front"',
                                      f'instrumented_axle = "{axle}"'), base=PROFILES_DIR)


def _nmea_checksum_ok(text: str) -> bool:
    body, _, given = text[1:].partition("*")
    value = 0
    for ch in body:
        value ^= ord(ch)
    return text.startswith("$") and f"{value:02X}" == given


def test_same_seed_same_bytes(town, tmp_path):
    a = write_mcap(simulate(town, "city", seed=7, duration_s=20), tmp_path / "a.mcap")
    b = write_mcap(simulate(town, "city", seed=7, duration_s=20), tmp_path / "b.mcap")
    c = write_mcap(simulate(town, "city", seed=8, duration_s=20), tmp_path / "c.mcap")
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()


def test_recording_has_the_logger_layout_and_everything_decodes(town, tmp_path):
    sim = simulate(town, "tunnel", seed=3)
    path = write_mcap(sim, tmp_path / "tunnel.mcap")
    with open(path, "rb") as f:  # the stock reader sees the layout
        summary = make_reader(f).get_summary()
    topics = {ch.topic for ch in summary.channels.values()}
    assert topics == {"/can/chassis/raw", "/can/chassis/signals", "/nmea/ttyUSB0/raw",
                      "/gnss/ttyUSB0/fix", "/truth/pose", "/truth/fix", "/truth/route"}
    meta = read_metadata(path)
    assert meta.source == "simulator" and meta.extra["seed"] == "3"
    assert meta.extra["scenario"] == "tunnel" and meta.vehicle_profile == sim.profile.text
    assert meta.dbc_files[0]["name"] == "trasse_bench.dbc"
    profile = load_profile()
    db = profile.dbc
    counts = {"can": 0, "nmea": 0, "truth": 0, "fix": 0}
    last_truth = None
    for record in read_records(path):
        if isinstance(record, CanFrame):
            values = db.decode_message(record.arbitration_id, record.data)  # cantools
            assert record.data[0] == xor_checksum(record.data) == values["CHECKSUM"]
            counts["can"] += 1
        elif isinstance(record, NmeaSentence):
            msg = pynmea2.parse(record.text, check=True)
            assert _nmea_checksum_ok(record.text), record.text
            assert msg.sentence_type in {"GGA", "GSA", "RMC", "VTG"}
            counts["nmea"] += 1
        elif isinstance(record, TruthPose):
            if last_truth is not None:
                assert record.t_ns - last_truth.t_ns == 20_000_000  # 50 Hz
                assert record.s_m >= last_truth.s_m - 1e-6
            last_truth = record
            counts["truth"] += 1
        elif isinstance(record, GnssFix):
            counts["fix"] += 1
    assert counts["can"] == 3 * counts["truth"] > 3000
    assert counts["nmea"] == 4 * len(sim.gnss_epochs)
    # the logger's decoder makes one fix of every epoch with a position (none in the tunnel)
    assert counts["fix"] == sum(e.valid for e in sim.gnss_epochs) < len(sim.gnss_epochs)


def test_truth_heading_speed_and_offset_are_consistent(town):
    sim = simulate(town, "city", seed=11, duration_s=120)
    poses = sim.truth
    x, y = town.projection.to_xy(np.array([p.lon for p in poses]),
                                 np.array([p.lat for p in poses]))
    step = np.hypot(np.diff(x), np.diff(y))
    speed = np.array([p.speed_mps for p in poses])
    np.testing.assert_allclose(step, 0.5 * (speed[:-1] + speed[1:]) * 0.02, atol=2e-3)
    moving = step > 0.05
    bearing = np.degrees(np.arctan2(np.diff(x), np.diff(y))) % 360
    heading = np.array([p.heading_deg for p in poses[:-1]])
    diff = (bearing - heading + 180) % 360 - 180
    assert np.percentile(np.abs(diff[moving]), 99) < 2.0  # compass bearing, clockwise
    # never on the centreline: right-hand lane of two-way roads
    lateral = sim.trajectory.lateral_m
    assert -2.3 < np.median(lateral) < -1.2
    assert set(p.way_id for p in poses) <= set(sim.route.ways)
    assert 8.0 < speed.max() < 20.0


def test_drive_stops_and_respects_limits(town):
    sim = simulate(town, replace(get_scenario("perfect"), route="blocks"), seed=1)
    traj = sim.trajectory
    assert len(traj.stops) >= 2  # stops at junctions, with standstill
    assert np.all(traj.v <= 50 / 3.6 + 1e-9)  # residential maxspeed 50
    assert np.max(np.abs(traj.lateral_acceleration())) < 4.0  # a calm driver in corners
    assert np.all(np.abs(traj.kappa) <= sim.scenario.driver.kappa_max + 1e-12)


def test_dead_reckoning_of_error_free_sensors_reproduces_the_truth(town):
    """Over 2.1 km of city blocks: perfect sensors, 2 mm wheel resolution, rear wheels."""
    profile = _fine_profile("rear")
    scenario = replace(get_scenario("perfect"), route="blocks")
    sim = simulate(town, scenario, seed=5, profile=profile)
    decoder = ProfileDecoder(profile)
    raw: dict[str, list[int]] = {"rear_left": [], "rear_right": []}
    yaw = []
    for frame in sim.can_frames:
        value = decoder.decode(frame)
        if isinstance(value, WheelPulses):
            for w in raw:
                raw[w].append(value.counts[w])
        elif isinstance(value, YawRate):
            yaw.append(value.rate_rad_s)
    ppm = profile.geometry.pulses_per_metre
    left = unwrap_counts(raw["rear_left"], 1024) / ppm
    right = unwrap_counts(raw["rear_right"], 1024) / ppm
    ds, dphi, _ = odometry_from_travel(left, right, profile.geometry.half_track_m,
                                       profile.geometry.wheelbase_m, front=False)
    tx, ty = town.projection.to_xy(np.array([p.lon for p in sim.truth]),
                                   np.array([p.lat for p in sim.truth]))
    theta0 = math.radians(90.0 - sim.truth[0].heading_deg)
    assert ds.sum() > 2000.0
    x, y, _ = dead_reckon(ds, dphi, tx[0], ty[0], theta0)
    assert np.max(np.hypot(x - tx, y - ty)) < 0.15  # differential odometer
    x, y, _ = dead_reckon(ds, np.asarray(yaw[1:]) * 0.02, tx[0], ty[0], theta0)
    assert np.max(np.hypot(x - tx, y - ty)) < 0.15  # gyro heading + wheel distance


def test_front_wheel_dead_reckoning_with_the_exact_formulas(town):
    """Steered front wheels: the exact formulas need κ at each instant, which pulses give only
    over a window; with 2 mm resolution the error stays well below a metre over 2.1 km."""
    profile = _fine_profile("front")
    sim = simulate(town, replace(get_scenario("perfect"), route="blocks"), seed=5,
                   profile=profile)
    decoder = ProfileDecoder(profile)
    pulses = [v for v in map(decoder.decode, sim.can_frames) if isinstance(v, WheelPulses)]
    ppm = profile.geometry.pulses_per_metre
    left = unwrap_counts([p.counts["front_left"] for p in pulses], 1024) / ppm
    right = unwrap_counts([p.counts["front_right"] for p in pulses], 1024) / ppm
    geo = profile.geometry
    tx, ty = town.projection.to_xy(np.array([p.lon for p in sim.truth]),
                                   np.array([p.lat for p in sim.truth]))
    theta0 = math.radians(90.0 - sim.truth[0].heading_deg)
    ds, dphi, _ = odometry_from_travel(left, right, geo.half_track_m, geo.wheelbase_m,
                                       window_m=0.3)
    x, y, _ = dead_reckon(ds, dphi, tx[0], ty[0], theta0)
    exact = np.max(np.hypot(x - tx, y - ty))
    inc_l, inc_r = np.diff(left), np.diff(right)
    rear = dead_reckon((inc_l + inc_r) / 2, (inc_r - inc_l) / (2 * geo.half_track_m),
                       tx[0], ty[0], theta0)
    linear = np.max(np.hypot(rear[0] - tx, rear[1] - ty))
    assert exact < 0.6
    assert linear > 50 * exact  # the rear formulas on front wheels: far off (L690)


def test_gnss_models_behave_as_the_dissertation_reports(town):
    gps = simulate(town, "wheel-gps", seed=2, duration_s=300).gnss_epochs
    dgps = simulate(town, "wheel-dgps", seed=2, duration_s=300).gnss_epochs
    gps_err = np.array([e.error_m for e in gps if e.valid])
    assert np.median(gps_err) > 10.0  # Selective Availability
    corrected = np.array([e.error_m for e in dgps if e.quality == FixQuality.DGPS])
    fallback = np.array([e.error_m for e in dgps if e.quality == FixQuality.GPS])
    assert np.percentile(corrected, 90) < 3.5
    assert len(fallback) and np.median(fallback) > 40  # drop-outs: 45–70 m jumps
    for e in dgps:
        assert (e.correction_age_s is not None) == (e.quality == FixQuality.DGPS)
        if e.valid:
            assert e.satellites >= 4 and e.hdop < 5
        latency = e.host_ns - e.utc_ns
        assert 80_000_000 <= latency <= 300_000_000
    tunnel = simulate(town, "tunnel", seed=1)
    tunnel_epochs = [e for e in tunnel.gnss_epochs
                     if np.interp((e.utc_ns - tunnel.start_ns) / 1e9, tunnel.trajectory.t_s,
                                  tunnel.trajectory.in_tunnel.astype(float)) > 0.99]
    assert tunnel_epochs and not any(e.valid for e in tunnel_epochs)


def _way_ids(root_path, **tags):
    import xml.etree.ElementTree as ET

    out = set()
    for w in ET.parse(root_path).getroot().iter("way"):
        t = {tag.get("k"): tag.get("v") for tag in w.iter("tag")}
        if all(t.get(k) == v for k, v in tags.items()):
            out.add(int(w.get("id")))
    return out


@pytest.mark.parametrize(("scenario", "must_use"), [
    ("hairpins", {"name": "Serpentine"}),
    ("tunnel", {"tunnel": "yes"}),
    ("tunnel-junction", {"name": "Tunnelast", "tunnel": "yes"}),
    ("dual-carriageway", {"highway": "primary", "oneway": "yes"}),
    ("slip-road", {"highway": "primary_link"}),
    ("long-straight", {"name": "Lange Gerade"}),
])
def test_hard_cases_drive_their_feature(town, scenario, must_use):
    sim = simulate(town, scenario, seed=2)
    wanted = _way_ids(town.source, **must_use)
    driven = {p.way_id for p in sim.truth}
    assert wanted & driven, scenario
    traj = sim.trajectory
    assert traj.v[0] == 0.0 and traj.v[-1] == 0.0  # from standstill to standstill
    if scenario == "tunnel-junction":
        assert traj.in_tunnel.any()


def test_u_turn_in_the_turning_circle(town):
    sim = simulate(town, "u-turn", seed=4)
    traj = sim.trajectory
    assert sim.route.u_turn_at  # the route reverses at the dead end
    turned = np.unwrap(traj.theta)
    assert abs(turned[-1] - turned[0]) == pytest.approx(math.pi, abs=0.15)
    assert np.max(np.abs(traj.kappa)) <= sim.scenario.driver.kappa_max + 1e-12
    # the car comes back in the other lane: right of the centreline in both directions
    first, last = traj.lateral_m[: traj.n // 4], traj.lateral_m[-traj.n // 4:]
    assert np.median(first) < -1.0 and np.median(last) < -1.0


def test_the_driver_rounds_junction_corners_inside_its_lane(town):
    """The blocks route's 90° junction turns are driven as a driver drives them: inside the
    corner of the lane line (2–3.5 m from its vertex: :func:`drive.round_corners`), never
    swinging out of it (within 0.8 m of the rounded line it steers along over the whole
    drive; the pure pursuit of the bare vertex swung 3–9 m wide and looped at short edges)."""
    from shapely.geometry import LineString, Point

    from vehicle.simulator import drive as D
    from vehicle.simulator.route import read_way_tags

    scenario = replace(get_scenario("city"), route="blocks")
    sim = simulate(town, scenario, seed=0)
    traj, route, params = sim.trajectory, sim.route, scenario.driver
    # the driver's own lane line (drive.drive draws its lane offsets first from this rng)
    rng = np.random.default_rng([0, 0x7A55E])
    offsets = D.lane_offsets(route, read_way_tags(town.source),
                             [town.reverse_edge(e) >= 0 for e in route.edges], params, rng)
    rounded = LineString(D.build_target_path(route, offsets, params).xy)
    vertex_line = D.build_target_path(route, offsets, replace(params, corner_smoothing_m=0.0)).xy
    off_line = np.array([rounded.distance(Point(x, y))
                         for x, y in zip(traj.x[::5], traj.y[::5], strict=True)])
    assert np.max(off_line) < 0.8, np.percentile(off_line, [50, 99, 100])
    g = np.gradient(route.xy, axis=0)
    heading = np.unwrap(np.arctan2(g[:, 1], g[:, 0]))
    grid = np.arange(20.0, route.s[-1] - 20.0, 1.0)
    turning = np.abs(np.interp(grid + 10, route.s, heading) -
                     np.interp(grid - 10, route.s, heading)) > math.radians(60)
    runs = np.flatnonzero(np.diff(np.r_[0, turning.astype(int), 0]))
    passes = []
    for a, b in zip(runs[::2], runs[1::2], strict=True):
        s_v = 0.5 * (grid[a] + grid[b - 1])
        vertex = vertex_line[int(np.searchsorted(route.s, s_v))]
        h_in, h_out = np.interp([s_v - 10.0, s_v + 10.0], route.s, heading)
        inward = np.array([math.cos(h_out) - math.cos(h_in), math.sin(h_out) - math.sin(h_in)])
        near = np.hypot(traj.x - vertex[0], traj.y - vertex[1])
        k = int(np.argmin(near))
        side = float(np.dot([traj.x[k] - vertex[0], traj.y[k] - vertex[1]], inward))
        passes.append((round(float(near[k]), 2), side > 0))
    assert len(passes) >= 6, "the blocks route turns at junctions"
    assert all(2.0 < d < 3.5 and inside for d, inside in passes), passes


@pytest.mark.shared
@pytest.mark.parametrize("name", ["krems.osm.gz", "bautzen.osm"])
def test_simulates_on_real_osm_extracts(shared_data, name):
    """Real extracts (© OpenStreetMap contributors, ODbL; GraphHopper test files)."""
    net = load_map(shared_data / "osm" / name)
    sim = simulate(net, "wheel-dgps", seed=1, duration_s=90)
    assert sim.trajectory.travelled_m[-1] > 300
    x, y = net.projection.to_xy(np.array([p.lon for p in sim.truth]),
                                np.array([p.lat for p in sim.truth]))
    # the car stays within a lane or two of the route centreline (corner cutting included),
    # except in the turning bulb of a U-turn at a dead end
    route = sim.route.xy
    near_u_turn = np.zeros(len(x), dtype=bool)
    for s_u in sim.route.u_turn_at:
        near_u_turn |= np.abs(sim.trajectory.route_s - s_u) < 40.0
    keep = ~near_u_turn
    d = np.array([np.min(np.hypot(*(route - (px, py)).T))
                  for px, py in zip(x[keep][::25], y[keep][::25], strict=True)])
    assert np.percentile(d, 95) < 4.0
    assert {p.way_id for p in sim.truth} <= set(sim.route.ways)


def test_reversing_sets_the_direction_bits_and_the_odometer_follows(town):
    from vehicle.odometry import DifferentialOdometer
    from vehicle.sensors.wheel import WheelSensorModel

    scenario = replace(get_scenario("parking"), wheels=WheelSensorModel.perfect(),
                       route="slip_road")
    sim = simulate(town, scenario, seed=1)
    traj = sim.trajectory
    assert -traj.ds[traj.ds < 0].sum() == pytest.approx(12.0, abs=0.05)
    raw_dirs = {sim.profile.dbc.decode_message(f.arbitration_id, f.data,
                                               decode_choices=False)["WHL_DIR_FL"]
                for f in sim.can_frames if f.arbitration_id == 0x1A0}
    assert raw_dirs == {1, 2, 3}  # forward, reverse, standstill
    decoder = ProfileDecoder(sim.profile)
    odometer = DifferentialOdometer(sim.profile)
    backwards = 0.0
    for v in map(decoder.decode, sim.can_frames):
        if isinstance(v, WheelPulses) and (step := odometer.update(v)) is not None and \
                odometer.direction == -1:
            backwards += step.ds_m
    assert backwards == pytest.approx(-12.0, abs=0.1)
    assert all(p.speed_mps >= 0 for p in sim.truth)
    s_m = np.array([p.s_m for p in sim.truth])
    assert s_m[-1] < s_m.max() - 11.0  # backing up along the route


def test_online_odometer_matches_the_offline_one(town):
    """The streaming odometer settles each interval with a centred window: same heading as
    :func:`odometry_from_travel` on the same frames, up to the last half window."""
    from vehicle.odometry import DifferentialOdometer

    sim = simulate(town, replace(get_scenario("perfect"), route="hairpins"), seed=5)
    profile = sim.profile
    decoder = ProfileDecoder(profile)
    pulses = [v for v in map(decoder.decode, sim.can_frames) if isinstance(v, WheelPulses)]
    odometer = DifferentialOdometer(profile, curvature_window_m=1.0)
    steps = [odometer.update(p) for p in pulses][1:]
    ppm = profile.geometry.pulses_per_metre
    left = unwrap_counts([p.counts["front_left"] for p in pulses], 1024) / ppm
    right = unwrap_counts([p.counts["front_right"] for p in pulses], 1024) / ppm
    ds, dphi, _ = odometry_from_travel(left, right, profile.geometry.half_track_m,
                                       profile.geometry.wheelbase_m, window_m=1.0)
    online_phi = np.cumsum([s.dphi_rad for s in steps])
    # all but the last half window before the final stop is settled: nearly the same heading
    assert online_phi[-1] == pytest.approx(np.sum(dphi), abs=1e-3)
    assert np.max(np.abs(online_phi - np.cumsum(dphi))) < math.radians(5)  # transient
    assert sum(s.ds_m for s in steps) == pytest.approx(ds.sum(), abs=0.01)


def _ring_route(net, ring_way: int, entry_way: int, laps: float):
    """Edges from the ``entry_way`` edge into the ring ``ring_way`` round it for ``laps``
    (whole edges) and out at the first exit after that."""
    way = np.asarray(net.edge_way_id)
    entry = next(e for e in np.flatnonzero(way == entry_way)
                 if any(way[f] == ring_way for f in net.successors(int(e))))
    edges = [int(entry)]
    ring_edges = np.flatnonzero(way == ring_way)
    circumference = float(np.sum(np.asarray(net.edge_length)[ring_edges]))
    driven = 0.0
    while True:
        nxt = list(net.successors(edges[-1]))
        on_ring = [f for f in nxt if way[f] == ring_way]
        off_ring = [f for f in nxt if way[f] != ring_way and net.reverse_edge(edges[-1]) != f]
        if driven >= laps * circumference and off_ring and way[edges[-1]] == ring_way:
            return [*edges, int(off_ring[0])], circumference
        edges.append(int(on_ring[0]))
        driven += float(net.edge_length[edges[-1]])


@pytest.mark.shared
def test_the_driver_keeps_a_small_roundabouts_ring(shared_data):
    """Andorra's roundabout at Carrer de la Constitució (one-way ring, r 8.6 m, 54 m; the
    benchmark's drive andorra seed 0 goes round it): the car drives the ring's lane, not a
    circle inside or outside it. Before: the junction corners' rounding (σ 5 m over ±10 m)
    reached onto the ring after the entry and drew the lane line 1.5 m inside there (σ²/2r),
    and the entry road's right lane (−1.75 m) was blended over 20 m into the ring, so the
    car drove 1.2 m inside, then up to 1 m outside. Only the driver's wander (σ 0.15 m) may
    move it off the ring's line; the entry and exit curves may stay rounded (the ring's first
    and last 5 m)."""
    from vehicle.simulator import drive as D
    from vehicle.simulator.driver import DriverParams
    from vehicle.simulator.route import read_way_tags, route_polyline

    path = shared_data / "osm" / "andorra.osm.pbf"
    net = load_map(path)
    ring_way = 24914563
    edges, circumference = _ring_route(net, ring_way=ring_way, entry_way=24914526, laps=1.2)
    route = route_polyline(net, edges)
    way_info = read_way_tags(path)
    traj = D.drive(net, route, way_info, load_profile().geometry, seed=0)
    # the driver's own lane offsets (drive.drive draws them first from this rng)
    offsets = D.lane_offsets(route, way_info, [net.reverse_edge(e) >= 0 for e in route.edges],
                             DriverParams(), np.random.default_rng([0, 0x7A55E]))
    ring = np.asarray(route.ways)[route.edge_index] == ring_way
    s_in, s_out = route.s[ring][0], route.s[ring][-1]
    xy = route.xy[ring]
    a = np.column_stack([2 * xy, np.ones(len(xy))])
    cx, cy, c = np.linalg.lstsq(a, (xy**2).sum(axis=1), rcond=None)[0]
    r_map = math.sqrt(c + cx * cx + cy * cy)
    assert 8.3 < r_map < 8.9 and 50.0 < circumference < 58.0
    assert s_out - s_in > 1.1 * circumference
    inner = (traj.route_s > s_in + 5.0) & (traj.route_s < s_out - 5.0)
    off = np.interp(traj.route_s[inner], route.s, offsets)  # left + = inwards on the ring
    lane = D.lane_offsets(route, way_info, [net.reverse_edge(e) >= 0 for e in route.edges],
                          DriverParams(wander_m=0.0), np.random.default_rng([0, 0x7A55E]))
    lane = np.interp(traj.route_s[inner], route.s, lane)  # the lane without the wander
    assert np.max(np.abs(lane)) < 0.3, np.max(np.abs(lane))  # main: the entry lane's −0.9 m
    r_car = np.hypot(traj.x[inner] - cx, traj.y[inner] - cy)
    beside = r_car - (r_map - off)  # the car's distance outside its lane line on the ring
    assert abs(np.median(beside)) < 0.15, np.median(beside)  # −0.10: the polygon's chords
    # the pursuit's overshoot just after the entry curve: 0.55 m (main: 1.2 m inside there)
    assert np.min(beside) > -0.6, np.min(beside)
    on = (traj.route_s >= s_in) & (traj.route_s <= s_out)
    driven = float(np.abs(traj.ds[on]).sum())
    assert driven / (s_out - s_in) == pytest.approx(1.0, abs=0.02), (driven, s_out - s_in)


@pytest.mark.shared
def test_the_u_turn_bulb_follows_a_bent_dead_end_stub(shared_data):
    """North Bayreuth's dead end of way 27826831 (144 m, bent 15° some 15 m before its end;
    the benchmark's drive north-bayreuth seed 2 turns there twice): the car swings out to the
    right and turns round the designed bulb (a circle of ``u_turn_radius_m`` 6 m, its far
    side 2r − w ≈ 10.3 m right of the centreline), never to the left of the road. The bulb
    was built on the straight line of the stub's last 8 m, off the bent road before it, and
    the car, steering at the jump, looped 5 m to the left of the centreline there."""
    from shapely.geometry import LineString

    from vehicle.simulator.drive import drive
    from vehicle.simulator.driver import DriverParams
    from vehicle.simulator.route import read_way_tags, route_polyline

    path = shared_data / "osm" / "north-bayreuth.osm.gz"
    net = load_map(path)
    way = np.asarray(net.edge_way_id)
    stub = next(int(e) for e in np.flatnonzero(way == 27826831)
                if list(net.successors(int(e))) == [net.reverse_edge(int(e))])
    route = route_polyline(net, [stub, net.reverse_edge(stub)])
    assert len(route.u_turn_at) == 1
    s_u = route.u_turn_at[0]
    traj = drive(net, route, read_way_tags(path), load_profile().geometry, seed=2)
    params = DriverParams()
    turned = np.unwrap(traj.theta)
    assert abs(turned[-1] - turned[0]) == pytest.approx(math.pi, abs=0.3)
    near = np.abs(traj.route_s - s_u) < 40.0
    assert LineString(np.column_stack([traj.x[near], traj.y[near]])).is_simple  # no loop
    approach = (traj.route_s > s_u - 30.0) & (traj.route_s < s_u - 4.0)
    assert np.max(traj.lateral_m[approach]) < -1.0, np.max(traj.lateral_m[approach])  # main +5.2
    reach = 2 * params.u_turn_radius_m - params.lane_width_m / 2
    assert np.min(traj.lateral_m[near]) > -reach - 0.5, np.min(traj.lateral_m[near])
