"""The branch test of the route decision without GNSS (§8.4.3): a route that parted from the
best one at a junction is excluded on the raw measured heading since the branch point, not
a hundred metres later when the smoothed profile window has reached it.

The drive is the matcher benchmark's own (``benchmarks/bench_matcher.py --table --scenario
gyro-wheel``, Krems seed 0: a 450 s gyro + wheel drive without GNSS from a start given 10–20 m
off the true one), simulated afresh and scored by the benchmark's measures: the distance
after each junction until the epochs stay decided on the right road
(:func:`matcher.evaluation.metrics.exclusion_distances`), the decided share, correct road.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import benchmarks.bench_matcher as bench
from benchmarks.matcher_drives import OSM, DriveCache, DriveCase
from matcher.evaluation.drives import drive_from_recording
from matcher.evaluation.scenarios import junctions
from matcher.online.engine import EngineConfig
from matcher.online.tuning import EngineTuning

KREMS = OSM / "krems.osm.gz"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def krems_drive(shared_data, tmp_path_factory):
    """The benchmark's Krems seed-0 drive: the route of its wheel-dgps drive, driven with
    gyro and wheels only (the benchmark simulates every scenario on the first one's route);
    its junctions' true arclengths."""
    if not KREMS.is_file():
        pytest.skip(f"{KREMS} is absent")
    cache = DriveCache(tmp_path_factory.mktemp("branch"))
    cache.recording(DriveCase("krems", KREMS, 0, 450.0, scenario="wheel-dgps"))
    case = DriveCase("krems", KREMS, 0, 450.0, scenario="gyro-wheel")
    d = drive_from_recording(cache.recording(case), cache.network(KREMS), case.label)
    js = np.array(sorted({s for s, _r, _w in junctions(d, 0.0, 0.0)}), dtype=float)
    return cache, case, js


@pytest.fixture(scope="module")
def krems_matched(krems_drive) -> dict:
    """The drive matched once with the engine's own numbers, scored by the benchmark (the
    tests that read the default run share it: a matching is most of a test's time)."""
    cache, case, _js = krems_drive
    return bench.scenario_drive(case, cache)


def _scored(cache, case, monkeypatch, tuning: EngineTuning) -> dict:
    """The benchmark's scenario drive, with the engine's numbers ``tuning`` (as its
    ``--tune`` sets them)."""
    monkeypatch.setattr(bench, "TUNING", tuning)
    return bench.scenario_drive(case, cache)


def _at(js: np.ndarray, excl: np.ndarray, s: float) -> float:
    """The exclusion distance of the junction nearest true arclength s."""
    return float(excl[int(np.argmin(np.abs(js - s)))])


def test_wrong_branch_excluded_soon_after_the_junction(krems_drive, krems_matched):
    _cache, _case, js = krems_drive
    r = krems_matched
    excl = r["excl"]
    # the two junctions 1462 m and 1481 m into the drive: a side street whose profile fit
    # stayed within p < 50 % of the right road's survived both (the epochs stayed undecided
    # for 391 m, past the next junction); the heading since the branch point excludes it
    # within 20 m of each
    assert _at(js, excl, 1462.0) <= 20.0
    assert _at(js, excl, 1481.0) <= 20.0
    # and more of the drive is decided (57 % without the branch test), none of it wrongly
    assert r["decided"] / r["epochs"] >= 0.62
    assert r["road_ok"] / r["road_n"] >= 0.995


@pytest.mark.xfail(strict=True, reason=(
    "the realistic driver's drive (session 14) no longer shows what the test is about: "
    "without the branch test 64 % of its epochs are decided (< 60 % asserted), so the "
    "side street does not survive there; remove this mark when a drive shows it again"))
def test_without_the_branch_test_the_side_street_survives(krems_drive, monkeypatch):
    """The same drive with the branch test off (an exclusion ratio no rival reaches): the
    side street is still there hundreds of metres on, as before the test existed."""
    cache, case, js = krems_drive
    off = dataclasses.replace(EngineTuning(), branch_exclusion_llr=float("inf"))
    r = _scored(cache, case, monkeypatch, off)
    late = _at(js, r["excl"], 1481.0)
    assert not late <= 50.0  # NaN (never within the stretch) or far beyond
    assert r["decided"] / r["epochs"] < 0.60


def test_engine_config_carries_the_branch_tunables():
    t = EngineConfig().tuning
    assert t.branch_min_m < t.branch_max_m
    assert t.branch_exclusion_llr > 0.0 and t.branch_heading_sigma > 0.0


def test_the_heading_near_the_car_passes_a_best_the_window_fits_loosely(krems_drive,
                                                                         krems_matched,
                                                                         monkeypatch):
    """The global test's second door: a best whose window σ0 is between 0.06 and 0.10 rad
    (corners far behind the car) counts as known when the raw heading over the last 60 m
    fits its road to 0.035 rad. Shut (RMS bound 0), the same drive decides fewer epochs;
    open, what it adds is on the right road."""
    cache, case, _js = krems_drive
    on = krems_matched
    shut = _scored(cache, case, monkeypatch,
                   dataclasses.replace(EngineTuning(), dr_near_heading_rms=0.0))
    # (measured: 269 decided epochs, 268 on the right road; shut 264 and 263)
    gained = on["decided"] - shut["decided"]
    assert gained >= 3
    assert on["road_ok"] - shut["road_ok"] == gained
    assert on["road_ok"] / on["road_n"] >= 0.995
