"""The dual carriageway separated, as the matcher benchmark selects and scores it, and a pair
of two-way roads 15 m apart that the direction of travel alone cannot tell apart.

The first part is the benchmark's own case (``benchmarks.matcher_drives.dual_carriageway_case``:
the longest oneway pair 10–20 m apart of a real OSM extract, driven through; scored by
``carriageway_scores`` and ``separated``) on the Krems extract of ``../shared/data/osm``. The
second is a small OSM file written here: a main road and a side road beside it, both two-way,
15 m apart over 520 m and joined at both ends, driven along either with wheel pulses, gyro and
DGPS; the epochs decided while the car is on the pair must name the driven road.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from benchmarks.bench_matcher import carriageway_drive, run_matcher
from benchmarks.matcher_drives import (
    OSM,
    DriveCache,
    DriveCase,
    carriageway_scores,
    dual_carriageway_case,
    separated,
)
from matcher.evaluation.drives import drive_from_recording
from matcher.online.source import iter_recording, profile_for
from vehicle.town import town_xy_to_lonlat

KREMS = OSM / "krems.osm.gz"

pytestmark = pytest.mark.slow


# ------------------------------------------------------------------ the benchmark's case


@pytest.mark.parametrize("scenario", [
    pytest.param("gyro-wheel", marks=pytest.mark.xfail(strict=True, reason=(
        "measured (Krems motorway, way 46762523, carriageways 12.4 m apart, "
        "start given 10-20 m off): 432 epochs on it, 22 % decided, none on another way. "
        "Without GNSS the start has no absolute heading, so the capture circle holds the "
        "opposite carriageway (way 99033293) driven its own way too; on the 5 km straight no "
        "curve tells them apart, its hypothesis survives beside 8 on the driven carriageway "
        "and no profile fit places the car along the road (along sigma unknown) until the "
        "first curve, epoch 336 of 432. North Bayreuth: 245 epochs, 4 % decided, none wrong "
        "(rivals on other roads of the circle survive to epoch 231). The decision is the "
        "engine's (matcher/online/engine.py), not this test's files"))),
    "wheel-dgps",
])
def test_the_benchmarks_dual_carriageway_is_separated(tmp_path, scenario):
    """Measured on this branch (Krems, 240 s, seed 0): wheel-dgps 345 epochs on the
    carriageway, 97 % decided, none on another way."""
    if not KREMS.is_file():
        pytest.skip(f"real OSM extract absent: {KREMS} (../shared/data/osm)")
    cache = DriveCache(tmp_path)
    net = cache.network(KREMS)
    found = dual_carriageway_case(net, KREMS, scenario)
    assert found is not None, "the Krems extract has its motorway's carriageways 12 m apart"
    case, edge, length, gap = found
    assert net.edge_reverse[edge] < 0 and length >= 300.0 and 10.0 <= gap <= 20.0
    r = carriageway_drive(case, cache, edge)
    assert r["on_carriageway"] >= 100, r  # the drive went along the carriageway
    assert separated(r), r


# ------------------------------------------------------------------ two two-way roads


GAP_M = 15.0
#: the side road leaves the main road at x = 0, runs 15 m north of it from x = 90 to 610 and
#: joins it again at x = 700; the main road goes on west (approach) and east (exit) of both
MAIN, SIDE, WEST, EAST = 501, 502, 503, 504


def _two_way_pair_osm(path: Path) -> Path:
    """An OSM file of the pair: four two-way ways sharing the nodes at x = 0 and x = 700."""
    def line(x0: float, y0: float, x1: float, y1: float, step: float = 10.0
             ) -> list[tuple[float, float]]:
        n = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / step))
        return [(x0 + (x1 - x0) * k / n, y0 + (y1 - y0) * k / n) for k in range(n + 1)]

    ways = {
        WEST: (line(-300.0, 0.0, 0.0, 0.0), "secondary"),
        MAIN: (line(0.0, 0.0, 700.0, 0.0), "secondary"),
        SIDE: (line(0.0, 0.0, 90.0, GAP_M) + line(90.0, GAP_M, 610.0, GAP_M)[1:]
               + line(610.0, GAP_M, 700.0, 0.0)[1:], "service"),
        EAST: (line(700.0, 0.0, 1000.0, 0.0), "secondary"),
    }
    ids: dict[tuple[float, float], int] = {}
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="test">']
    for points, _ in ways.values():
        for p in points:
            key = (round(p[0], 3), round(p[1], 3))
            if key not in ids:
                ids[key] = len(ids) + 1
                lon, lat = town_xy_to_lonlat(*key)
                lines.append(f'<node id="{ids[key]}" version="1" lat="{lat:.7f}" '
                             f'lon="{lon:.7f}"/>')
    for way_id, (points, highway) in ways.items():
        lines.append(f'<way id="{way_id}" version="1">')
        lines += [f'  <nd ref="{ids[(round(x, 3), round(y, 3))]}"/>' for x, y in points]
        lines += [f'  <tag k="highway" v="{highway}"/>', '  <tag k="name" v="w"/>', "</way>"]
    lines.append("</osm>")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _eastward_edges(net, ways: tuple[int, ...]) -> tuple[int, ...]:
    """The route east along ``ways`` in order: each way's edge that heads east."""
    out = []
    for w in ways:
        (edge,) = [int(e) for e in np.flatnonzero(net.edge_way_id == w)
                   if abs(float(net.position(int(e), 1.0)[2][0])) < math.pi / 2]
        out.append(edge)
    assert net.route_is_connected(out)
    return tuple(out)


SEEDS = (0, 1, 2)


@pytest.mark.parametrize("driven", [MAIN, SIDE])
def test_two_way_roads_15_m_apart_are_told_apart_with_dgps(tmp_path, driven):
    """Both roads are two-way, so every direction is legal on both: only the fixes (DGPS,
    1–3 m, with the simulator's correction drop-outs) and the 15 m between the roads separate
    them. Pooled over three drives east along ``driven``, at least 99 % of the epochs decided
    while the car is on it name it. Measured, seeds 0-2: side road 206 of 206 decided epochs
    right (70, 68, 68 of 77, 75, 76 on it), main road none wrong either. (The side road's
    wrong epochs at DGPS correction drop-outs went when the gate re-anchored on the first
    corrected fixes after the uncorrected ones.)"""
    osm = _two_way_pair_osm(tmp_path / "pair.osm")
    cache = DriveCache(tmp_path)
    net = cache.network(osm)
    edges = _eastward_edges(net, (WEST, driven, EAST))
    decided = wrong = on = 0
    rows = []
    for seed in SEEDS:
        case = DriveCase("pair", osm, seed, 120.0, scenario="wheel-dgps", edges=edges)
        path = cache.recording(case)
        d = drive_from_recording(path, net, case.label)
        outs, *_ = run_matcher(list(iter_recording(path)), net, profile_for(path, None))
        r = carriageway_scores(net, d, outs, driven)
        rows.append(r)
        on += r["on_carriageway"]
        decided += round(r["decided_share"] * r["on_carriageway"])
        wrong += r["wrong"]
    assert on >= 150 and decided >= 0.5 * on, rows  # the car drove the pair, mostly decided
    assert (decided - wrong) / decided >= 0.99, rows
