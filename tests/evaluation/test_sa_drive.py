"""The SA drive: wheels and 2000-era GPS with Selective Availability (``wheel-gps``), matched by
the engine of ``trasse match`` and scored as the matrix scores it. The fixes are tens of metres
off for minutes; the matched positions must not follow them: on the road (across it, to the
lane) and on the right road most of the time. (The issue's targets, ≤ 3 m along-path and
≥ 99 % correct road, are not met yet: benchmarks/README.md.)"""

from __future__ import annotations

import numpy as np
import pytest

from matcher.evaluation.batch import run_engine
from matcher.evaluation.drives import drive_from_simulation
from matcher.evaluation.metrics import path_errors
from vehicle.simulator.scenarios import get_scenario
from vehicle.simulator.simulate import simulate

SEEDS = (1, 2, 3, 4)


@pytest.fixture(scope="module")
def sa_drives(town):
    path, net = town
    out = []
    for seed in SEEDS:
        sim = simulate(net, get_scenario("wheel-gps"), seed=seed, duration_s=240.0,
                       map_path=path)
        out.append(drive_from_simulation(sim, net, f"wheel-gps-{seed}"))
    return out


@pytest.fixture(scope="module")
def matched(sa_drives):
    return [run_engine(d, "wheel-gps", "auto") for d in sa_drives]


def _fix_cross_rms(d) -> float:
    truth_t_ns = np.round(d.truth_t_s * 1e9).astype(np.int64) + d.t0_ns
    lon, lat = d.net.projection.to_lonlat(d.fix_x, d.fix_y)
    fixes = path_errors(truth_t_ns, d.truth_lat, d.truth_lon,
                        np.round(d.fix_t_s * 1e9).astype(np.int64) + d.t0_ns, lat, lon)
    return float(np.sqrt(np.nanmean(fixes.cross_m ** 2)))


def test_sa_fixes_are_tens_of_metres_off(sa_drives) -> None:
    for d in sa_drives:
        tx, ty = d.true_xy_at(d.fix_t_s)
        assert np.nanmedian(np.hypot(d.fix_x - tx, d.fix_y - ty)) >= 20.0, d.name
        assert _fix_cross_rms(d) >= 20.0, d.name


def test_the_sa_drive_reports_its_sigma_beside_the_true_errors(matched) -> None:
    for r in matched:
        assert r.success and r.epochs > 50, r.drive
        assert r.sigma_n > 0 and r.sigma_n_all >= r.sigma_n
        assert 0.0 <= r.within_1_sigma_all <= r.within_2_sigma_all <= 1.0


@pytest.mark.xfail(strict=True, reason="not met yet: the cross bound holds on all four drives "
                   "(1.6-4.0 m, branch sagps: the first fix after an outage keeps its road), "
                   "correct road on seed 2 does not (88 %); remove this mark when it holds")
def test_the_matched_positions_do_not_follow_the_sa_fixes(matched) -> None:
    for r in matched:
        # across the road the matcher is on its lane; the fixes are where SA put them
        assert r.cross_rms_m <= 5.0, (r.drive, r.cross_rms_m)
        assert r.correct_road_rate >= 0.9, (r.drive, r.correct_road_rate)
