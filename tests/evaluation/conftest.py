"""Shared fixtures: the bundled synthetic town and a kinematic drive along one of its routes.

The kinematic drive is a test stand-in for the simulator: it moves exactly along the
route polygon's smoothed profile, so every error in a test result comes from the sensor errors
the test adds or from the matcher, and a test can assert a number.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from matcher.evaluation.drives import DriveData
from matcher.roadmap import load_map
from matcher.roadmap.route_profile import RouteProfile
from vehicle.simulator.route import plan_route
from vehicle.town import town_features, write_town


@pytest.fixture(scope="session")
def town(tmp_path_factory) -> tuple[Path, object]:
    path = write_town(tmp_path_factory.mktemp("town") / "town.osm")
    return path, load_map(path)


def route_through(net, feature: str) -> tuple[list[int], float, float]:
    wp = [tuple(float(v) for v in net.projection.to_xy(lo, la))
          for lo, la in town_features()[feature]]
    return plan_route(net, wp)


def kinematic_drive(net, feature: str, speed: float = 12.0, wheel_scale: float = 1.0,
                    gyro_bias_deg_s: float = 0.0, fix_sigma_m: float = 0.0,
                    seed: int = 0) -> DriveData:
    """Constant-speed drive along the route of ``feature`` with the given sensor errors."""
    edges, s0, s1 = route_through(net, feature)
    route = RouteProfile.from_edges(net, edges)
    end = route.length - (net.edge_length[edges[-1]] - s1)
    s = np.arange(s0 + 35.0, end - 35.0, speed * 0.02)  # keep clear of the profile's ends
    t = np.arange(s.size) * 0.02
    xy = route.xy_at(s)
    heading = route.heading_at(s)
    rng = np.random.default_rng(seed)
    fix_every = 50  # 1 Hz
    fi = np.arange(0, s.size, fix_every)
    noise = rng.normal(0.0, fix_sigma_m, (fi.size, 2)) if fix_sigma_m else np.zeros((fi.size, 2))
    ways = net.edge_way_id[[route.locate(v)[0] for v in s]]
    dphi = np.diff(heading)
    return DriveData(
        name=f"kinematic-{feature}", net=net, route_edges=list(edges),
        truth_t_s=t, truth_x=xy[:, 0], truth_y=xy[:, 1], truth_heading=heading, truth_s=s,
        truth_way=np.asarray(ways, dtype=np.int64),
        odo_t_s=t[1:], odo_ds=np.diff(s) * wheel_scale, odo_dphi=dphi,
        yaw_t_s=t[1:], yaw_rate=dphi / 0.02 + np.radians(gyro_bias_deg_s),
        fix_t_s=t[fi], fix_x=xy[fi, 0] + noise[:, 0], fix_y=xy[fi, 1] + noise[:, 1],
        fix_quality=np.full(fi.size, 2, dtype=np.int64))


@pytest.fixture(scope="session")
def make_drive(town):
    """``make_drive(feature, **errors)``: :func:`kinematic_drive` on the town."""
    return lambda feature, **kw: kinematic_drive(town[1], feature, **kw)
