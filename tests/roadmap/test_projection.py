"""The local plane computed with numpy is PROJ's transverse Mercator: pyproj, given the plane's
own CRS, is the reference, over the extents of real maps and of wide areas at many latitudes."""

from __future__ import annotations

import numpy as np
import pytest
from pyproj import Transformer

from matcher.roadmap import load_map
from matcher.roadmap.projection import LinearisedProjection, LocalProjection

#: what the issue allows (1 mm); the formula agrees with PROJ to a few nanometres
MAX_ERROR_M = 1e-6
MAX_ERROR_DEG = 1e-11  # ~1 µm on the ground


def _reference(proj: LocalProjection) -> Transformer:
    return Transformer.from_crs("EPSG:4326", proj.crs, always_xy=True)


def _check_against_pyproj(proj: LocalProjection, x: np.ndarray, y: np.ndarray) -> None:
    """Both directions at plane points (x, y), pyproj's answers as the truth."""
    ref = _reference(proj)
    lon, lat = ref.transform(x, y, direction="INVERSE")
    got_x, got_y = proj.to_xy(lon, lat)
    assert np.abs(got_x - x).max() < MAX_ERROR_M
    assert np.abs(got_y - y).max() < MAX_ERROR_M
    got_lon, got_lat = proj.to_lonlat(x, y)
    assert np.abs(got_lon - lon).max() < MAX_ERROR_DEG
    assert np.abs(got_lat - lat).max() < MAX_ERROR_DEG


@pytest.mark.parametrize("name", ["bautzen.osm", "monaco.osm.gz", "krems.osm.gz"])
def test_the_plane_of_a_real_map_is_pyprojs(shared_data, name):
    net = load_map(shared_data / "osm" / name, build_index=False)
    lo, hi = net.node_xy.min(axis=0) - 2000, net.node_xy.max(axis=0) + 2000
    x, y = (g.ravel() for g in np.meshgrid(np.linspace(lo[0], hi[0], 61),
                                           np.linspace(lo[1], hi[1], 59)))
    _check_against_pyproj(net.projection, x, y)
    # and the map's own nodes: what the loader projected is what pyproj gives for them
    lon, lat = net.projection.to_lonlat(net.node_xy[:, 0], net.node_xy[:, 1])
    ref_x, ref_y = _reference(net.projection).transform(lon, lat)
    assert np.abs(ref_x - net.node_xy[:, 0]).max() < MAX_ERROR_M
    assert np.abs(ref_y - net.node_xy[:, 1]).max() < MAX_ERROR_M


@pytest.mark.parametrize("lon0, lat0", [(15.6213, 48.4102), (-122.41, 37.77), (0.0, 0.0),
                                        (151.2093, -33.8688), (25.78, 71.17), (-68.3, -54.8),
                                        (179.5, 10.0)])
def test_wide_areas_at_many_latitudes(lon0, lat0):
    """±1° around the centre (±110 km, beyond any map the matcher loads)."""
    proj = LocalProjection(lon0, lat0)
    rng = np.random.default_rng(7)
    lon = lon0 + rng.uniform(-1, 1, 5000)
    lat = lat0 + rng.uniform(-1, 1, 5000)
    x, y = _reference(proj).transform(lon, lat)
    _check_against_pyproj(proj, np.asarray(x), np.asarray(y))


def test_the_centre_is_the_origin_and_the_crs_carries_it():
    proj = LocalProjection(15.6213456789012, 48.4102345678901)
    assert proj.to_xy(proj.lon0, proj.lat0) == pytest.approx((0.0, 0.0), abs=1e-9)
    operation = proj.crs.coordinate_operation
    params = {p.name: p.value for p in operation.params}
    assert operation.method_name == "Transverse Mercator"
    # (the CRS keeps 15 significant digits: 1e-10 m)
    assert params["Latitude of natural origin"] == pytest.approx(proj.lat0, rel=1e-14)
    assert params["Longitude of natural origin"] == pytest.approx(proj.lon0, rel=1e-14)
    assert params["Scale factor at natural origin"] == 1


def test_scalars_in_floats_out_arrays_in_arrays_out():
    proj = LocalProjection(9.17, 48.78)
    x, y = proj.to_xy(9.18, 48.79)
    assert type(x) is float and type(y) is float
    lon, lat = proj.to_lonlat(x, y)
    assert type(lon) is float and lon == pytest.approx(9.18, abs=1e-12)
    assert type(lat) is float and lat == pytest.approx(48.79, abs=1e-12)
    xs, ys = proj.to_xy([9.18, 9.19], np.array([48.79, 48.80]))
    assert xs.dtype == np.float64 and xs.shape == (2,) and xs[0] == x and ys[0] == y


def test_linearised_projection_follows_the_formula():
    proj = LocalProjection(9.17, 48.78)
    plane = LinearisedProjection(proj)
    for lon, lat in [(9.171, 48.781), (9.19, 48.77), (9.30, 48.70)]:
        x, y = plane.to_xy(lon, lat)
        ex, ey = proj.to_xy(lon, lat)
        assert abs(x - ex) < 0.05 and abs(y - ey) < 0.05  # linear to centimetres nearby
