"""The matcher benchmark's truth-side measures (benchmarks.matcher_drives) on hand-made paths."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.matcher_drives import (
    DriveCache,
    DriveCase,
    curves_in_window,
    exclusion_median,
    longest_wrong_stretch,
    truth_curves,
    with_gnss_rate,
)
from vehicle.errors import UsageError


def _path(parts: list[tuple[float, float]], step: float = 0.2) -> tuple[np.ndarray, ...]:
    """Arclength and heading of a path made of (length m, curvature 1/m) pieces."""
    s, h = [0.0], [0.0]
    for length, kappa in parts:
        n = round(length / step)
        for _ in range(n):
            s.append(s[-1] + step)
            h.append(h[-1] + kappa * step)
    return np.array(s), np.array(h)


def test_two_arcs_between_straights_are_two_curves_where_the_arcs_are():
    # straight 200 m, left R 100 m quarter circle, straight 200 m, right R 50 m, straight
    arc1, arc2 = 0.5 * math.pi * 100, 0.5 * math.pi * 50
    s, h = _path([(200, 0), (arc1, 1 / 100), (200, 0), (arc2, -1 / 50), (200, 0)])
    curves = truth_curves(s, h)
    assert curves.shape == (2, 2)
    starts = np.array([200.0, 400.0 + arc1])
    ends = starts + np.array([arc1, arc2])
    # the ±30 m local cubic spreads each curvature step over ±30 m around it
    assert np.all(np.abs(curves[:, 0] - starts) < 30.0)
    assert np.all(np.abs(curves[:, 1] - ends) < 30.0)


def test_gentle_bend_below_one_over_300_m_is_no_curve():
    s, h = _path([(200, 0), (600, 1 / 500), (200, 0)])
    assert truth_curves(s, h).shape == (0, 2)


def test_standstill_samples_do_not_break_the_curve_count():
    s, h = _path([(200, 0), (150, 1 / 80), (200, 0)])
    stop = np.searchsorted(s, 100.0)
    s = np.insert(s, stop, np.full(500, s[stop]))  # 500 samples standing at s = 100 m
    h = np.insert(h, stop, np.full(500, h[stop]))
    assert truth_curves(s, h).shape == (1, 2)


def test_short_path_has_no_curves():
    s, h = _path([(40, 1 / 20)])
    assert truth_curves(s, h).shape == (0, 2)


def test_curves_in_window_counts_runs_overlapping_the_last_300_m():
    curves = np.array([[100.0, 150.0], [400.0, 450.0]])
    got = curves_in_window(curves, np.array([50.0, 120.0, 420.0, 449.0, 460.0, np.nan]))
    assert got.tolist() == [0, 1, 2, 2, 1, 0]
    assert curves_in_window(np.empty((0, 2)), np.array([10.0])).tolist() == [0]


def test_exclusion_median_counts_unresolved_junctions_as_never_excluded():
    # the third junction has only 50 m to the next one: it cannot count against 75 m
    med, n = exclusion_median([30.0, np.nan, 60.0, 200.0], [100.0, 100.0, 50.0, 100.0])
    assert (med, n) == (200.0, 3)
    assert exclusion_median([30.0, np.nan, 60.0], [100.0] * 3) == (60.0, 3)
    assert exclusion_median([np.nan, np.nan], [100.0, 100.0]) == (math.inf, 2)
    med, n = exclusion_median([10.0], [20.0])
    assert math.isnan(med) and n == 0


def test_longest_wrong_stretch_in_metres_and_where_it_starts():
    s = np.arange(6) * 10.0
    assert longest_wrong_stretch(s, [True] * 6, [1, 0, 0, 1, 0, 1]) == (20.0, 10.0)
    # an undecided epoch ends a wrong stretch (its road is no decision)
    assert longest_wrong_stretch(s, [1, 1, 0, 1, 1, 1], [1, 0, 0, 0, 0, 1]) == (20.0, 30.0)
    # a stretch still wrong at the end of the drive runs to the last epoch
    assert longest_wrong_stretch(s, [True] * 6, [1, 1, 1, 1, 0, 0]) == (10.0, 40.0)
    length, where = longest_wrong_stretch(s, [True] * 6, [True] * 6)
    assert length == 0.0 and math.isnan(where)


@pytest.mark.parametrize("rate_hz", [10.0, 5.0])
def test_receiver_rerun_at_a_higher_rate_gives_fixes_at_that_rate(town, rate_hz):
    from vehicle.simulator.simulate import simulate

    path, net = town
    sim = simulate(net, "city", seed=3, duration_s=30.0, map_path=path)
    frames = list(sim.can_frames)
    fast = with_gnss_rate(sim, net, rate_hz)
    assert fast.can_frames == frames  # wheel pulses and gyro stay as simulated
    utc = np.array([f.utc_ns for f in fast.fixes if f.utc_ns is not None])
    assert utc.size > 0.8 * 30 * rate_hz
    assert np.median(np.diff(utc)) == pytest.approx(1e9 / rate_hz)
    t = [n.t_ns for n in fast.nmea]
    assert t == sorted(t)  # the logger sees the sentences in order on one serial line


def test_resolved_behind_follows_from_decided_and_ignores_branches_ahead(town):
    """The benchmark's exclusion measure: every decided epoch is resolved, and epochs whose
    only rivals are branches of the junction ahead are resolved although not decided."""
    from benchmarks.bench_matcher import run_matcher
    from vehicle.simulator.simulate import simulate

    path, net = town
    # a drive with epochs whose only rivals lie ahead (seed 6: 15 of them with the receiver
    # models as calibrated now; which seeds have any changes with every calibration)
    sim = simulate(net, "city", seed=6, duration_s=120.0, map_path=path)
    outs, epoch_s, behind, wall = run_matcher(list(sim.records()), net, sim.profile)
    decided = np.array([m.decided for m in outs])
    behind = np.array(behind)
    assert len(outs) == len(behind) == len(epoch_s) > 50 and wall > 0
    assert behind[decided].all()
    assert behind.sum() > decided.sum()


def test_centreline_feet_lie_on_the_true_way_beside_the_position(tmp_path):
    """The floor measure's output: the foot of each true position on its own way's
    centreline, NaN when that way is not near."""
    from benchmarks.matcher_drives import centreline_feet
    from matcher.roadmap import load_map
    from vehicle.town import write_town

    net = load_map(write_town(tmp_path / "town.osm"))
    e = int(np.argmax(net.edge_length))  # a long edge: its middle is far from its ends
    mx, my, heading = (float(v[0]) for v in net.position(e, 0.5 * float(net.edge_length[e])))
    # 2.5 m to the right of the centreline (a lane), and the same point on a way not there
    px, py = mx + 2.5 * math.sin(heading), my - 2.5 * math.cos(heading)
    lon, lat = net.projection.to_lonlat(np.array([px, px]), np.array([py, py]))
    way = int(net.edge_way_id[e])
    missing = int(net.edge_way_id.max()) + 1
    foot_lat, foot_lon = centreline_feet(net, lat, lon, np.array([way, missing]))
    fx, fy = net.projection.to_xy(foot_lon[:1], foot_lat[:1])
    assert math.hypot(float(fx[0]) - mx, float(fy[0]) - my) < 0.05
    assert math.isnan(foot_lat[1]) and math.isnan(foot_lon[1])


def test_a_no_gnss_start_is_given_10_to_20_m_off_the_true_one():
    from benchmarks.matcher_drives import offset_start
    from matcher.roadmap.projection import LocalProjection

    frame = LocalProjection(15.6, 48.41)
    dist = []
    for seed in range(40):
        lat, lon, radius = offset_start(48.41, 15.6, seed)
        x, y = frame.to_xy([lon], [lat])
        dist.append(math.hypot(x[0], y[0]))
        assert radius == 50.0
    assert min(dist) >= 10.0 and max(dist) <= 20.0 and np.ptp(dist) > 5.0
    assert offset_start(48.41, 15.6, 3) == offset_start(48.41, 15.6, 3)  # seeded


def test_dual_carriageways_are_found_in_krems_and_a_route_drives_through_one():
    """The Krems extract's motorway: two oneway carriageways about 12 m apart (OSM data)."""
    from benchmarks.matcher_drives import OSM, dual_carriageways, route_through
    from matcher.roadmap import load_map

    path = OSM / "krems.osm.gz"
    if not path.is_file():
        pytest.skip(f"{path} absent")
    net = load_map(path)
    pairs = dual_carriageways(net)
    assert pairs
    edge, length, gap = pairs[0]
    assert length >= 300.0 and 10.0 <= gap <= 20.0
    assert net.edge_reverse[edge] < 0  # oneway
    edges = route_through(net, edge)
    assert edge in edges and net.route_is_connected(list(edges))
    assert len(set(edges)) == len(edges)


def test_pooled_scenario_counts_a_drive_without_output_as_undecided():
    from benchmarks.bench_matcher import pooled_scenario

    empty = np.empty(0)
    drive = {"epochs": 100, "decided": 90, "length_m": 1000.0, "path": np.array([0.3, -0.4]),
             "heading": np.array([1.0, 1.0]), "path_cross": np.array([0.1, 0.1]), "unscored": 0,
             "road_ok": 89, "road_n": 90, "excl": np.array([20.0, 40.0, np.nan]),
             "clearance": np.array([100.0, 100.0, 100.0]), "z_path": np.array([0.3, -0.4]),
             "sigma": np.array([0.5, 0.15])}
    silent = {"epochs": 0, "decided": 0, "length_m": 1000.0, "path": empty, "heading": empty,
              "path_cross": empty, "unscored": 0, "road_ok": 0, "road_n": 0, "excl": empty,
              "clearance": empty, "z_path": empty, "sigma": empty}
    p = pooled_scenario([drive, silent])
    assert p["decided"] == pytest.approx(0.45)  # (0.9 + 0) / 2
    assert p["silent"] == 1
    assert p["along_path_rms_m"] == pytest.approx(math.sqrt((0.09 + 0.16) / 2))
    assert p["correct_road"] == pytest.approx(89 / 90)
    assert p["exclusion_median_m"] == 40.0  # the unresolved junction counts as ∞
    assert p["within_1_sigma"] == 0.5 and p["within_2_sigma"] == 0.5


def test_the_scenario_table_says_when_the_engine_takes_no_start(tmp_path, monkeypatch, capsys):
    import benchmarks.bench_matcher as bench
    from benchmarks.matcher_drives import OSM, DriveCache

    if not (OSM / "krems.osm.gz").is_file():
        pytest.skip("no OSM extracts")
    monkeypatch.setattr(bench, "engine_has_start", lambda: False)
    out = bench.bench_scenarios(DriveCache(tmp_path), 1, [0], 90.0)
    text = capsys.readouterr().out
    assert out["gyro-wheel"] == out["odometer"] == {"note": bench.NO_START_SUPPORT}
    assert text.count(bench.NO_START_SUPPORT) == 2
    for scenario in ("wheel-dgps", "wheel-gps"):
        p = out[scenario]
        assert p["drives"] == 1 and p["along_n"] > 0 and math.isfinite(p["along_path_rms_m"])
        assert set(p["pass"]) == {"along", "road", "decided", "exclusion"}
    assert "PASS" in text or "FAIL" in text


def test_a_drive_cache_without_keep_never_overwrites_a_recording(tmp_path):
    """Without ``keep`` the cache simulates every drive afresh; a recording already in its
    folder (an earlier run's, perhaps of another route) is refused, byte for byte untouched."""
    case = DriveCase("town", tmp_path / "town.osm", 0, 30.0, scenario="gyro-wheel")
    target = tmp_path / f"{case.label}.mcap"
    target.write_bytes(b"an earlier run's drive")
    with pytest.raises(UsageError, match="never overwrites"):
        DriveCache(tmp_path).recording(case)
    assert target.read_bytes() == b"an earlier run's drive"


def test_tune_pairs_replace_engine_tuning_fields():
    """``bench_matcher --tune KEY=VALUE``: the table's engine tuning with those fields
    replaced (booleans, numbers, tuples), the rest the defaults; a key that is no field, or a
    value that is no literal, is refused naming it."""
    import benchmarks.bench_matcher as bench
    from matcher.online.tuning import EngineTuning

    t = bench.tuning_overrides(["calib_enabled=false", "refit_max_m=12.5",
                                "branch_slacks_m=(0.0, 5.0)"])
    assert (t.calib_enabled, t.refit_max_m, t.branch_slacks_m) == (False, 12.5, (0.0, 5.0))
    assert t.dr_turn_hold_m == EngineTuning().dr_turn_hold_m
    assert bench.tuning_overrides([]) == EngineTuning()
    with pytest.raises(ValueError, match="no_such_field"):
        bench.tuning_overrides(["no_such_field=1"])
    with pytest.raises(ValueError, match="maybe"):
        bench.tuning_overrides(["calib_enabled=maybe"])


def test_two_runs_simulating_one_drive_into_one_cache_folder_share_its_file(town, tmp_path):
    """Two benchmark runs started at once on one ``--cache`` folder (two scenarios' tables)
    both simulate the base drive: the second waits for the first's file and takes it. Without
    the lock the second found the first's file there when it came to write its own, refused
    to replace it, and skipped the map ("no OSM extract could be driven")."""
    import subprocess
    import sys
    from pathlib import Path

    path, _net = town
    cache = tmp_path / "cache"
    cache.mkdir()
    code = ("import sys; from pathlib import Path; "
            "from benchmarks.matcher_drives import DriveCache, DriveCase; "
            "c = DriveCache(Path(sys.argv[1]), keep=True); "
            "print(c.recording(DriveCase('town', Path(sys.argv[2]), 3, 40.0, "
            "scenario='wheel-dgps')).stat().st_size)")
    repo = Path(__file__).resolve().parents[2]
    runs = [subprocess.Popen([sys.executable, "-c", code, str(cache), str(path)], cwd=repo,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for _ in range(2)]
    outs = [run.communicate(timeout=300) for run in runs]
    assert [run.returncode for run in runs] == [0, 0], [err[-300:] for _out, err in outs]
    assert outs[0][0] == outs[1][0] and int(outs[0][0]) > 10_000
    assert len(list(cache.glob("*.mcap"))) == 1
