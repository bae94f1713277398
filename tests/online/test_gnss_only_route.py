"""GNSS-only route pieces across a re-initialisation of the candidate set (Kubicka-format
network read by the real map loader, fixes fed to the engine as the benchmark does)."""

from __future__ import annotations

import numpy as np
from online_synth import T0_NS, to_lonlat, write_network

from matcher.online.engine import OnlineMatcher
from matcher.roadmap import load_map
from vehicle.records import FixQuality, GnssFix


def _gap_network(folder):
    """Road A east to x = 300 m, whose only continuation C turns off at 45°; the road the car
    drives on, D, goes on east from x = 310 m but is not connected to A (a gap in the map, as
    Kubicka track 00000075 has one of 10.6 m)."""
    along = np.linspace(0.0, 1.0, 61)[:, None]
    a = np.array([[0.0, 0.0]]) + along * [300.0, 0.0]
    c = np.array([[300.0, 0.0]]) + along * [300.0, 300.0]
    d = np.array([[310.0, 0.0]]) + along * [290.0, 0.0]
    return write_network(folder, [a, c, d])


def test_route_is_cut_back_to_the_last_fitting_fix(tmp_path):
    """The engine can only follow A onto C, the fixes go straight on: C fits less and less
    until the gates re-initialise the candidate set on D. The route kept for C must end
    where the fixes left it, not where the wrong alternative had got to by then."""
    forward = _gap_network(tmp_path / "map")
    net = load_map(tmp_path / "map")
    engine = OnlineMatcher(net)
    for k, x in enumerate(np.arange(0.0, 600.0, 10.0)):  # 10 m/s, 1 Hz, on the centreline
        lon, lat = to_lonlat(np.array(x), np.array(0.0))
        engine.feed(GnssFix(T0_NS + k * 1_000_000_000, "gps", float(lat), float(lon),
                            FixQuality.GPS))
    assert any(d.kind == "relocalise" for d in engine.diagnostics)
    route = engine.route()
    on_c = sum(float(net.edge_length[e]) for e in route if e in set(forward[1]))
    assert set(forward[0]) <= set(route)  # all of A
    assert route[-1] in forward[2]  # and on D at the end
    # the fixes leave C within its first arc (about 10 m); without the cut the route holds
    # C as far as the alternative followed it (over 100 m)
    assert on_c < 15.0, on_c
