"""A junction drive where the car cuts the corners: the route profile is the driven path.

The simulator's car keeps its lane (half a lane right of the centreline on the town's two-way
streets) and steers round each right-angle junction corner on its own line, so the centreline
and the car's path differ by metres of arclength at every turn. Gyro and wheels, no GNSS,
from a known start: the profile fit against the driven path (corners shortened by what the
car's own sensors measured it to save, §6.1) places the car to decimetres after each turn,
scored along the true driven path (:func:`matcher.evaluation.metrics.path_errors`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from matcher.evaluation.metrics import path_errors
from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.inputs import MeasurementDecoder
from matcher.online.source import iter_recording, profile_for

#: the blocks of the bundled town: east, then round the blocks (right turns), then left
WAYPOINTS = [(20.0, 0.0), (150.0, 60.0), (150.0, 150.0), (250.0, 150.0), (300.0, 100.0),
             (300.0, 0.0), (400.0, 0.0), (450.0, 100.0)]


@pytest.fixture(scope="module")
def junction_drive(tmp_path_factory):
    from matcher.roadmap import load_map
    from vehicle.simulator.route import plan_route, route_polyline
    from vehicle.simulator.simulate import simulate, write_mcap
    from vehicle.town import town_xy_to_lonlat, write_town

    work = tmp_path_factory.mktemp("junctions")
    town = write_town(work / "town.osm")
    net = load_map(town)
    xy = [tuple(map(float, net.projection.to_xy(*town_xy_to_lonlat(*p)))) for p in WAYPOINTS]
    edges, start, end = plan_route(net, xy)
    sim = simulate(net, "gyro-wheel", seed=1, route=route_polyline(net, edges, start, end),
                   map_path=town)
    rec = write_mcap(sim, work / "drive.mcap")
    return net, sim, rec


def _after_curves(net, sim, rec) -> tuple[dict[str, np.ndarray], float]:
    """Along-path errors of decided epochs from the end of each right-angle curve to 50 m
    after it (curves after the drive's first quarter), by turning sense; and the drive's
    decided share."""
    t0 = sim.truth[0]
    engine = OnlineMatcher(net, EngineConfig(start=(t0.lat, t0.lon, 50.0)))
    decoder = MeasurementDecoder(profile_for(rec, None))
    outs = [o for r in iter_recording(rec) for m in decoder.decode(r) for o in engine.feed(m)]
    tr = sim.truth
    tt = np.array([p.t_ns for p in tr], np.int64)
    along = path_errors(tt, [p.lat for p in tr], [p.lon for p in tr], [o.t_ns for o in outs],
                        [o.lat for o in outs], [o.lon for o in outs]).along_m
    tx, ty = net.projection.to_xy(np.array([p.lon for p in tr]), np.array([p.lat for p in tr]))
    driven = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(tx), np.diff(ty)))])
    heading = np.unwrap(np.radians(90.0 - np.array([p.heading_deg for p in tr])))
    route_s = np.array([p.s_m for p in tr])
    t_out = np.array([o.t_ns for o in outs], np.int64)
    s_out = np.interp(t_out, tt, driven)
    decided = np.array([o.decided for o in outs])
    late = tt[0] + 0.25 * (tt[-1] - tt[0])
    errors: dict[str, list[float]] = {"right": [], "left": []}
    for corner in np.arange(150.0, route_s[-1] - 60.0, 150.0):  # the 150 m grid's junctions
        i0, i1 = np.searchsorted(route_s, [corner - 40.0, corner + 60.0])
        turn = heading[i1] - heading[i0]
        if abs(abs(turn) - math.pi / 2) > math.radians(10) or tt[i0] < late:
            continue
        # the curve ends where the heading has settled within 5° of the new road's
        i_end = i0 + np.flatnonzero(np.abs(heading[i0:i1] - heading[i1]) > math.radians(5))[-1]
        use = (s_out >= driven[i_end]) & (s_out <= driven[i_end] + 50.0) & decided
        errors["right" if turn < 0 else "left"].extend(along[use])
    return {k: np.asarray(v) for k, v in errors.items()}, float(decided.mean())


def test_along_path_error_after_junction_corners(junction_drive):
    errors, decided = _after_curves(*junction_drive)
    right, left = errors["right"], errors["left"]
    assert right.size >= 20 and left.size >= 5 and decided >= 0.7
    # turns to the lane's side (right-hand traffic: the car on the inside, cutting the
    # corner against the centreline by about the lane offset times the turn)
    assert np.sqrt(np.mean(right ** 2)) <= 0.3
    assert np.max(np.abs(right)) <= 0.6
    # turns across the other lane: within a metre
    assert np.max(np.abs(left)) <= 1.0
