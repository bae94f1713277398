"""The real maps in ../shared/data load: every OSM extract (GraphHopper test files, © OSM
contributors, ODbL) and Kubicka et al. 2015 networks (Zenodo 57731, derived from OSM)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely import LineString, Point

from matcher.roadmap import MapError, load_map
from matcher.roadmap.kubicka import load_kubicka_track
from matcher.roadmap.projection import LinearisedProjection, LocalProjection

OSM_FILES = ["andorra.osm.pbf", "bautzen.osm", "monaco.osm.gz", "krems.osm.gz",
             "north-bayreuth.osm.gz", "berlin-siegessaeule.osm.gz", "issue-70.osm.gz",
             "map-issue13.osm.gz"]


@pytest.mark.parametrize("name", OSM_FILES)
def test_osm_extract_loads(shared_data, name):
    net = load_map(shared_data / "osm" / name)
    assert net.num_edges > 30 and net.num_nodes > 30
    assert np.all(net.edge_length > 0)
    # topology is consistent with the geometry: edges start and end at their nodes
    gs = net.geometry_start
    np.testing.assert_allclose(net.geometry_xy[gs[:-1]], net.node_xy[net.edge_from], atol=1e-6)
    np.testing.assert_allclose(net.geometry_xy[gs[1:] - 1], net.node_xy[net.edge_to], atol=1e-6)
    rev = net.edge_reverse
    paired = rev >= 0
    assert np.all(rev[rev[paired]] == np.flatnonzero(paired))
    # projection centred on the map: coordinates stay within a few tens of km
    assert np.abs(net.node_xy).max() < 50_000


def test_andorra_numbers(shared_data):
    net = load_map(shared_data / "osm" / "andorra.osm.pbf")
    min_lon, min_lat, max_lon, max_lat = net.bbox_lonlat
    assert 1.40 < min_lon < max_lon < 1.80 and 42.40 < min_lat < max_lat < 42.70  # Andorra
    assert 300 < net.total_length_m / 1000 < 600
    assert 0 < np.count_nonzero(net.edge_reverse < 0) < net.num_edges  # some one-way roads


def test_restrictions_applied_on_real_data(shared_data):
    net = load_map(shared_data / "osm" / "north-bayreuth.osm.gz")
    assert net.stats.restrictions_applied >= 30
    banned = sorted(net.restrictions.banned)
    e_from, e_to = banned[0]
    assert net.edge_to[e_from] == net.edge_from[e_to]
    assert e_to not in net.successors(e_from)


def test_kubicka_network(shared_data):
    folder = shared_data / "kubicka" / "00000017"
    net = load_map(folder)
    arcs = np.loadtxt(folder / "00000017.arcs", dtype=int)
    nodes = np.loadtxt(folder / "00000017.nodes")
    assert net.num_edges == len(arcs) and net.num_nodes == len(nodes)
    np.testing.assert_array_equal(net.edge_way_id, np.arange(len(arcs)))
    np.testing.assert_array_equal(net.edge_from, arcs[:, 0])
    lon, lat = net.projection.to_lonlat(net.node_xy[:, 0], net.node_xy[:, 1])
    np.testing.assert_allclose(lon, nodes[:, 0], atol=1e-9)  # longitude first
    np.testing.assert_allclose(lat, nodes[:, 1], atol=1e-9)
    track = load_kubicka_track(folder)
    assert net.route_is_connected(track.route)  # the ground truth follows the topology
    assert 48.7 < track.lat.mean() < 48.9  # Stuttgart


def test_kubicka_bad_line_is_named(tmp_path):
    folder = tmp_path / "00000099"
    folder.mkdir()
    (folder / "00000099.nodes").write_text("9.0\t48.0\n9.001\t48.0\n")
    (folder / "00000099.arcs").write_text("0\t1\n1\tx\n")
    with pytest.raises(MapError, match=r"00000099\.arcs:2: not a number"):
        load_map(folder)
    (folder / "00000099.arcs").write_text("0\t1\n1\t5\n")
    with pytest.raises(MapError, match=r"00000099\.arcs:2: node id out of range"):
        load_map(folder)
    (folder / "00000099.nodes").write_text("48.0\t9.0\n48.0\t190.0\n")
    with pytest.raises(MapError, match=r"00000099\.nodes:2: not lon lat"):
        load_map(folder)
    with pytest.raises(MapError, match="not a Kubicka folder"):
        load_map(tmp_path)


def test_projection_round_trip_and_orientation():
    proj = LocalProjection(9.17, 48.78)
    lon = np.array([9.17, 9.18, 9.17, 9.10])
    lat = np.array([48.78, 48.78, 48.79, 48.70])
    x, y = proj.to_xy(lon, lat)
    assert (x[0], y[0]) == pytest.approx((0.0, 0.0), abs=1e-6)
    assert x[1] > 700 and abs(y[1]) < 5  # east
    assert y[2] == pytest.approx(1112.0, abs=2.0) and abs(x[2]) < 1e-6  # north, 1' ≈ 1853 m
    back_lon, back_lat = proj.to_lonlat(x, y)
    np.testing.assert_allclose(back_lon, lon, atol=1e-10)
    np.testing.assert_allclose(back_lat, lat, atol=1e-10)
    sx, sy = proj.to_xy(9.17, 48.78)
    assert isinstance(sx, float) and isinstance(sy, float)
    # conformal: a small square stays a square (equal east and north scale)
    dx = np.subtract(*proj.to_xy([9.1001, 9.1], [48.7, 48.7])[0][::-1])
    dy = np.subtract(*proj.to_xy([9.1, 9.1], [48.7001, 48.7])[1][::-1])
    ratio_ellipsoid = dx / dy  # = cos(lat)·N/M for a conformal map
    lat_r = np.radians(48.7)
    e2 = 0.00669437999014
    n_over_m = (1 - e2 * np.sin(lat_r) ** 2) / (1 - e2)
    assert abs(ratio_ellipsoid) == pytest.approx(np.cos(lat_r) * n_over_m, rel=1e-4)


def test_index_matches_brute_force(shared_data):
    net = load_map(shared_data / "osm" / "monaco.osm.gz")
    lines = [LineString(net.edge_geometry(e)) for e in range(net.num_edges)]
    rng = np.random.default_rng(7)
    points = net.node_xy[rng.integers(0, net.num_nodes, 60)] + rng.normal(0, 25, (60, 2))
    for x, y in points:
        hits = net.index.query(x, y, 40.0)
        p = Point(x, y)
        dist = np.array([line.distance(p) for line in lines])
        np.testing.assert_array_equal(hits.edge, np.flatnonzero(dist <= 40.0))
        np.testing.assert_allclose(hits.distance, dist[hits.edge], atol=1e-6)
        for e, off, heading in zip(hits.edge, hits.offset, hits.heading, strict=True):
            px, py, _ = net.position(e, off)
            assert np.hypot(px[0] - x, py[0] - y) == pytest.approx(dist[e], abs=1e-6)
            # the direction of the side the point lies on (either side at a vertex)
            sides = net.position(e, [off - 1e-6, off + 1e-6])[2]
            assert np.max(np.cos(sides - heading)) == pytest.approx(1.0, abs=1e-9)
    far = net.index.query(1e7, 1e7, 50.0)
    assert far.edge.size == 0


def test_positions_vectorised_matches_single_edge_lookup(shared_data):
    net = load_map(shared_data / "osm" / "krems.osm.gz")
    rng = np.random.default_rng(11)
    edges = rng.integers(0, net.num_edges, 400)
    offsets = rng.uniform(-5.0, 1.0, 400) + rng.uniform(0, 1, 400) * net.edge_length[edges]
    offsets[:20] = net.edge_length[edges[:20]]  # exactly at the end node
    x, y, h = net.positions(edges, offsets)
    for k, (e, off) in enumerate(zip(edges, offsets, strict=True)):
        px, py, ph = net.position(int(e), off)
        assert (x[k], y[k]) == pytest.approx((px[0], py[0]), abs=1e-6)
        assert np.cos(h[k] - ph[0]) == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(np.column_stack([x[:20], y[:20]]),
                               net.node_xy[net.edge_to[edges[:20]]], atol=1e-6)


def test_linearised_projection_is_the_projection_to_a_few_centimetres():
    """The online engine's scalar form: within its ±0.005° span around the reference point
    (set by the first call, moved when the vehicle leaves the span) it is the exact
    transverse Mercator to a few centimetres (5 cm 500 m out: the Jacobian is a forward
    difference), both ways, in the same (lon, lat) order."""
    proj = LocalProjection(9.17, 48.78)
    plane = LinearisedProjection(proj)
    rng = np.random.default_rng(2)
    lon0, lat0 = 9.175, 48.782
    assert plane.to_xy(lon0, lat0) == pytest.approx(proj.to_xy(lon0, lat0), abs=1e-9)
    for dlon, dlat in rng.uniform(-0.0045, 0.0045, (200, 2)):
        lon, lat = lon0 + dlon, lat0 + dlat
        x, y = plane.to_xy(lon, lat)
        ex, ey = proj.to_xy(lon, lat)
        assert isinstance(x, float) and math.hypot(x - ex, y - ey) < 0.05
        back_lon, back_lat = plane.to_lonlat(x, y)
        assert (back_lon, back_lat) == (pytest.approx(lon, abs=1e-9),
                                        pytest.approx(lat, abs=1e-9))
    assert plane._ref[:2] == (lon0, lat0)  # one reference point for all of them
    # 2 km north: a new reference point, exact again there
    x, y = plane.to_xy(9.175, 48.80)
    assert plane._ref[:2] == (9.175, 48.80)
    assert (x, y) == (pytest.approx(proj.to_xy(9.175, 48.80)[0], abs=1e-6),
                      pytest.approx(proj.to_xy(9.175, 48.80)[1], abs=1e-6))
    # an output far from the reference goes through the exact inverse
    far = plane.to_lonlat(*proj.to_xy(9.30, 48.70))
    assert far == (pytest.approx(9.30, abs=1e-10), pytest.approx(48.70, abs=1e-10))


def test_kubicka_track_is_the_network_it_came_with(shared_data):
    """One track type for the loader and the evaluation: its arcs are the network's edges (same
    ids, lengths to the projection's rounding) and its fixes project into both planes alike."""
    folder = shared_data / "kubicka" / "00000005"
    net = load_map(folder)
    track = load_kubicka_track(folder)
    assert track.name == "00000005" and track.points == 1045
    np.testing.assert_array_equal(track.arcs[:, 0], net.edge_from)
    np.testing.assert_array_equal(track.arcs[:, 1], net.edge_to)
    np.testing.assert_allclose(track.arc_length_m, net.edge_length, rtol=2e-3, atol=0.05)
    assert track.x[0] == pytest.approx(0.0, abs=1e-6) and track.y[0] == pytest.approx(0.0,
                                                                                         abs=1e-6)
    assert track.route_length_m == pytest.approx(float(net.edge_length[track.route].sum()),
                                                 rel=2e-3)


def test_kubicka_track_route_out_of_range_is_named(tmp_path):
    folder = tmp_path / "00000098"
    folder.mkdir()
    tables = {"nodes": [(9.0, 48.0), (9.001, 48.0)], "arcs": [(0, 1), (1, 0)],
              "track": [(9.0, 48.0, 0), (9.001, 48.0, 1)], "route": [(0,), (1,), (7,)]}
    for kind, rows in tables.items():
        (folder / f"00000098.{kind}").write_text("".join("\t".join(map(str, r)) + "\n"
                                                         for r in rows))
    with pytest.raises(MapError, match=r"00000098\.route:3: arc id 7 out of range 0\.\.1"):
        load_kubicka_track(folder)
    (folder / "00000098.route").write_text("0\n1\n")
    assert load_kubicka_track(folder).route.tolist() == [0, 1]
    (folder / "00000098.track").write_text("9.0\t48.0\t0\n")
    with pytest.raises(MapError, match=r"00000098\.track: fewer than two fixes"):
        load_kubicka_track(folder)
