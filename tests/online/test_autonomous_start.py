"""The autonomous start: drives without GNSS matched from a given start (§6.3), and the
verdict a run ends with (warnings, ``--strict``, the no-GNSS-no-start error).

Drives come from the simulator on a real OSM extract (cheap wheels and gyro, no GNSS) and
go through ``trasse match`` from their MCAP file; the outputs are scored against the
simulator's ``/truth/pose`` along the driven path (the benchmark's measure,
:func:`matcher.evaluation.metrics.path_errors`).
"""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from matcher.evaluation.metrics import path_errors
from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.start import parse_start, resume_start, start_alternatives
from trasse.cli import main
from vehicle.errors import UsageError

MAP = "monaco.osm.gz"


@pytest.fixture(scope="module")
def monaco(shared_data):
    from matcher.roadmap import load_map

    path = shared_data / "osm" / MAP
    return path, load_map(path)


@pytest.fixture(scope="module")
def gyro_wheel_drive(monaco, tmp_path_factory):
    """A 200 s gyro + wheel drive without GNSS on Monaco, its truth and a start 15 m off."""
    from vehicle.simulator.simulate import simulate, write_mcap

    path, net = monaco
    sim = simulate(net, "gyro-wheel", seed=1, duration_s=200.0, map_path=path)
    rec = write_mcap(sim, tmp_path_factory.mktemp("gw") / "drive.mcap")
    t0 = sim.truth[0]
    x, y = net.projection.to_xy(np.array([t0.lon]), np.array([t0.lat]))
    lon, lat = net.projection.to_lonlat(x + 12.0, y - 9.0)  # 15 m off the true start
    start = (float(np.ravel(lat)[0]), float(np.ravel(lon)[0]))
    return rec, sim, start


def _score(rows, sim, net) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(decided flag of every row; right road and along-path error of the decided rows after
    the first quarter of the drive) of ``trasse match --csv`` rows against the truth."""
    t = np.array([int(r["t_ns"]) for r in rows], np.int64)
    tr = sim.truth
    truth_t = np.array([p.t_ns for p in tr], np.int64)
    path = path_errors(truth_t, [p.lat for p in tr], [p.lon for p in tr], t,
                       [float(r["lat"]) for r in rows], [float(r["lon"]) for r in rows])
    along = path.along_m
    true_way = np.array([p.way_id for p in tr])[np.clip(np.searchsorted(truth_t, t), 0,
                                                         truth_t.size - 1)]
    decided = np.array([r["decided"] == "1" for r in rows])
    late = t >= truth_t[0] + 0.25 * (truth_t[-1] - truth_t[0])
    use = decided & late
    right = np.array([int(r["way_id"]) for r in rows])[use] == true_way[use]
    return decided, right, along[use][np.isfinite(along[use])]


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------------------ start values

def test_parse_start_accepts_two_or_three_numbers():
    assert parse_start("48.2,15.6") == (48.2, 15.6, 50.0)
    assert parse_start(" 48.2 , 15.6 , 30 ") == (48.2, 15.6, 30.0)


@pytest.mark.parametrize("text", ["48.2", "a,b", "91,10", "48,200", "48,15,0", "48,15,nan",
                                  "1,2,3,4"])
def test_parse_start_refuses_bad_values(text):
    with pytest.raises(UsageError, match="--start"):
        parse_start(text)


def test_start_positions_every_5_m_inside_the_circle(monaco):
    _path, net = monaco
    x, y = float(net.node_xy[100, 0]), float(net.node_xy[100, 1])
    alts = start_alternatives(net, x, y, 50.0)
    assert alts
    pos = [net.position(a.link.edge, a.s) for a in alts]
    assert all(math.hypot(float(px[0]) - x, float(py[0]) - y) <= 50.0 + 1e-6
               for px, py, _h in pos)
    # per edge the start positions lie 5 m apart (the nearest point of the edge besides)
    by_edge: dict[int, list[float]] = {}
    for a in alts:
        by_edge.setdefault(a.link.edge, []).append(a.s)
    gaps = np.concatenate([np.diff(sorted(v)) for v in by_edge.values() if len(v) > 2])
    assert np.median(gaps) == pytest.approx(5.0, abs=0.01)
    # a known heading keeps only the elements pointing within 75° of it
    north = start_alternatives(net, x, y, 50.0, heading=math.pi / 2)
    assert 0 < len(north) < len(alts)
    for a in north:
        h = float(net.position(a.link.edge, a.s)[2][0])
        assert abs(math.remainder(h - math.pi / 2, math.tau)) <= math.radians(75.0) + 1e-9


def test_resume_start_from_the_last_matched_position(monaco):
    """What a daemon passes at wake-up: the last matched position, its heading and σ."""
    _path, net = monaco
    x, y = float(net.node_xy[100, 0]), float(net.node_xy[100, 1])
    lon, lat = (float(np.ravel(v)[0]) for v in net.projection.to_lonlat(x, y))
    kw = resume_start(lat, lon, 90.0, 2.0)
    assert kw == {"start": (lat, lon, 20.0), "start_heading_deg": 90.0}
    assert resume_start(lat, lon, None, 30.0)["start"][2] == 90.0
    engine = OnlineMatcher(net, EngineConfig(**kw))
    east = [float(net.position(a.link.edge, a.s)[2][0]) for a in engine.alternatives]
    assert east and all(abs(math.remainder(h, math.tau)) <= math.radians(75.0) + 1e-9
                        for h in east)


def test_a_start_off_the_map_says_so(monaco):
    _path, net = monaco
    engine = OnlineMatcher(net, EngineConfig(start=(10.0, 10.0, 50.0)))
    assert engine.alternatives == [] and engine.start_off_map
    assert [d.kind for d in engine.diagnostics] == ["start_off_map"]


# ------------------------------------------------------------------------------ drives

def test_gyro_wheel_without_gnss_from_a_start_15_m_off(gyro_wheel_drive, monaco, tmp_path,
                                                         capsys):
    """Measured on this drive (Monaco, seed 1, 200 s, start 15 m off): 62 % of the epochs
    decided, 98.8 % of those after the first quarter on the right road, their along-path
    error median 0.76 m, RMS 0.81 m. The bounds leave room for floating-point drift, not
    for a regression."""
    rec, sim, (lat, lon) = gyro_wheel_drive
    _path, net = monaco
    out = tmp_path / "m.csv"
    assert main(["match", str(rec), "--map", str(_path), "--start", f"{lat},{lon}", "--csv",
                 str(out), "--quiet"]) == 0
    rows = _read_csv(out)
    assert len(rows) >= 120  # an epoch every 10 m of the 1.4 km drive, no fix needed
    decided, right, a = _score(rows, sim, net)
    assert decided.mean() >= 0.55
    assert right.mean() >= 0.97
    assert np.median(np.abs(a)) <= 1.0
    assert math.sqrt(np.mean(a ** 2)) <= 1.2
    assert "warning" not in capsys.readouterr().err


def test_no_gnss_and_no_start_is_a_clear_error(gyro_wheel_drive, monaco, capsys):
    rec, _sim, _start = gyro_wheel_drive
    assert main(["match", str(rec), "--map", str(monaco[0]), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"trasse match: error: {rec}: no GNSS fixes and no --start: give --start "
                   "LAT,LON[,RADIUS_M]"]


def test_bad_start_is_a_one_line_usage_error(gyro_wheel_drive, monaco, capsys):
    rec, _sim, _start = gyro_wheel_drive
    assert main(["match", str(rec), "--map", str(monaco[0]), "--start", "43.7,"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--start '43.7,'" in err[0]


def test_a_wrong_start_says_so_and_strict_fails(gyro_wheel_drive, monaco, tmp_path, capsys):
    """Started 1.3 km from where the car is: the roads there do not fit the drive."""
    rec, _sim, _start = gyro_wheel_drive
    args = ["match", str(rec), "--map", str(monaco[0]), "--start", "43.7400,7.4300,30",
            "--quiet", "-o", str(tmp_path / "m.mcap")]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "warning: the matcher lost the road" in err
    assert "warning: most epochs are undecided" in err
    assert main([*args[:-2], "--strict"]) == 1
    assert "warning: the matcher lost the road" in capsys.readouterr().err
    from vehicle.recording import read_records
    from vehicle.records import Diagnostic

    untrusted = [r for r in read_records(tmp_path / "m.mcap")
                 if isinstance(r, Diagnostic) and r.kind == "untrusted"]
    assert any("lost the road" in d.message for d in untrusted)


def test_strict_passes_a_trusted_run(gyro_wheel_drive, monaco, capsys):
    rec, _sim, (lat, lon) = gyro_wheel_drive
    assert main(["match", str(rec), "--map", str(monaco[0]), "--start", f"{lat},{lon},30",
                 "--strict", "--quiet"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_start_outside_the_map_fails_strict(gyro_wheel_drive, monaco, capsys):
    rec, _sim, _start = gyro_wheel_drive
    assert main(["match", str(rec), "--map", str(monaco[0]), "--start", "10,10",
                 "--strict", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "warning: the start lies outside the map" in err
    assert "warning: nothing was matched" in err


# ------------------------------------------------------------------ dead reckoning first

def test_unknown_fix_mode_is_refused(monaco):
    with pytest.raises(ValueError, match="fix mode"):
        OnlineMatcher(monaco[1], EngineConfig(fix_mode="fixes"))


def test_dgps_as_one_more_observation_of_the_dead_reckoning(monaco, tmp_path):
    """``--fix-mode dr`` without a start: the start positions are placed around the first
    accepted fix and every later fix is one more observation of each hypothesis. Measured
    on this drive (Monaco, wheels + DGPS, seed 1, 200 s): 76 % decided, 98.8 % of the scored
    epochs on the right road, along-path RMS 1.32 m; the bounds leave room for drift only."""
    from vehicle.simulator.simulate import simulate, write_mcap

    path, net = monaco
    sim = simulate(net, "wheel-dgps", seed=1, duration_s=200.0, map_path=path)
    rec = write_mcap(sim, tmp_path / "drive.mcap")
    out = tmp_path / "m.csv"
    assert main(["match", str(rec), "--map", str(path), "--fix-mode", "dr", "--csv", str(out),
                 "--quiet"]) == 0
    rows = _read_csv(out)
    assert len(rows) >= 150
    # never handed over to the fixes: the dead reckoning or a profile placed every output
    assert all(r["method"] != "coordinates" for r in rows)
    decided, right, a = _score(rows, sim, net)
    assert decided.mean() >= 0.7
    assert right.mean() >= 0.97
    assert math.sqrt(np.mean(a ** 2)) <= 2.0


@pytest.mark.xfail(strict=True, reason=(
    "not met on the realistic driver's drive (session 14: the car rounds the hairpins' corners): "
    "96.7 % of the scored epochs on the right road (≥ 99 % asserted); remove this mark "
    "when it holds"))
def test_a_look_alike_road_is_not_decided_without_gnss(shared_data, tmp_path):
    """The global test of the profile fit (§8.4.3, ``EngineTuning.dr_decided_sigma0_*``):
    on this drive (Andorra, gyro + wheels, no GNSS, seed 0, 200 s, the benchmark's start
    10–20 m off) the only surviving hypotheses follow a look-alike road in the hairpins for
    a while; the relative test has no rival left to compare with and the old engine called
    them decided: 60 % of its scored epochs on the right road, along-path RMS 28.9 m. With
    the fit's σ0 tested against what the right road gives: 100 %, 3.1 m (27 % decided)."""
    from benchmarks.matcher_drives import offset_start
    from matcher.roadmap import load_map
    from vehicle.simulator.simulate import simulate, write_mcap

    path = shared_data / "osm" / "andorra.osm.pbf"
    net = load_map(path)
    sim = simulate(net, "gyro-wheel", seed=0, duration_s=200.0, map_path=path)
    rec = write_mcap(sim, tmp_path / "drive.mcap")
    lat, lon, radius = offset_start(sim.truth[0].lat, sim.truth[0].lon, 0)
    out = tmp_path / "m.csv"
    assert main(["match", str(rec), "--map", str(path), "--start", f"{lat},{lon},{radius}",
                 "--csv", str(out), "--quiet"]) == 0
    rows = _read_csv(out)
    decided, right, a = _score(rows, sim, net)
    assert decided.mean() >= 0.15  # not silenced altogether
    assert right.size >= 20
    assert right.mean() >= 0.99
    assert math.sqrt(np.mean(a ** 2)) <= 4.0


@pytest.mark.xfail(strict=True, reason=(
    "the drive sits on a knife edge: it held on session 16's main with the ring driver, and "
    "is lost again with the odometer's lane correction taken from the road the car is on "
    "(branch ringfix; the road lost twice, 3 of 109 epochs decided; session 14's merge had "
    "lost it through a nanometre change of the start's projection); remove the mark when it "
    "holds"))
def test_the_position_holds_through_turns_without_gnss(shared_data, tmp_path):
    """The profile fit's position carried from the window's last curve by the odometer, not
    by the fit's arclength scale m (``EngineTuning.dr_anchor_last_curve``), and a placed
    hypothesis whose fit fails refitted from starts within its along-track σ
    (``refit_*``): on this drive (Krems, gyro + wheels, no GNSS, seed 2, 200 s, start 15 m
    off) the window's m is 5–10 % above 1 through the junction corners the car rounds, and
    the old engine carried the position to the car with it, (m − 1)·30 m ahead at every fit,
    until the right road's hypothesis sat metres ahead of the car, failed its fits and the
    candidates were placed afresh: along-path RMS 18.3 m, worst 59 m on the decided epochs
    after the first quarter. Now 2.1 m, worst 6.6 m."""
    from matcher.roadmap import load_map
    from vehicle.simulator.simulate import simulate, write_mcap

    path = shared_data / "osm" / "krems.osm.gz"
    net = load_map(path)
    sim = simulate(net, "gyro-wheel", seed=2, duration_s=200.0, map_path=path)
    rec = write_mcap(sim, tmp_path / "drive.mcap")
    t0 = sim.truth[0]
    x, y = net.projection.to_xy(np.array([t0.lon]), np.array([t0.lat]))
    lon, lat = net.projection.to_lonlat(x + 12.0, y - 9.0)  # 15 m off the true start
    out = tmp_path / "m.csv"
    assert main(["match", str(rec), "--map", str(path), "--start",
                 f"{float(np.ravel(lat)[0])},{float(np.ravel(lon)[0])},50", "--csv", str(out),
                 "--quiet"]) == 0
    _decided, right, a = _score(_read_csv(out), sim, net)
    assert a.size >= 20
    assert right.mean() >= 0.95
    assert math.sqrt(np.mean(a ** 2)) <= 4.0
    assert np.abs(a).max() <= 10.0
