"""``trasse match --start auto``: the start found on the whole map from the drive's dead reckoning.

Real recordings (the simulator's MCAP files, read back as ``trasse match`` reads any) on real
OSM files: a Monaco drive without GNSS whose start the search finds and which is then matched
on the right road; a drive along the town map's 1.8 km straight, which fits every straight
road and must keep the one-line "no GNSS and no start" error; the usage errors.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
from dataclasses import replace

import numpy as np
import pytest

from matcher.online.map_start import MapStartSearch, TrackReader, find_map_start, layout
from matcher.online.settings import add_engine_arguments, engine_config_from_args
from matcher.online.start import AUTO_START, parse_start
from trasse.cli import main
from vehicle.errors import UsageError

NO_START = "no GNSS fixes and no --start: give --start LAT,LON[,RADIUS_M]"


@pytest.fixture(scope="module")
def monaco_drive(shared_data, tmp_path_factory):
    """A 200 s gyro + wheel drive without GNSS on Monaco (seed 1), its map and network."""
    from matcher.roadmap import load_map
    from vehicle.simulator.simulate import simulate, write_mcap

    path = shared_data / "osm" / "monaco.osm.gz"
    net = load_map(path)
    sim = simulate(net, "gyro-wheel", seed=1, duration_s=200.0, map_path=path)
    rec = write_mcap(sim, tmp_path_factory.mktemp("auto") / "drive.mcap")
    return rec, sim, path, net


@pytest.fixture(scope="module")
def straight_drive(tmp_path_factory):
    """The town's 1.8 km straight without curvature, wheels and gyro, no GNSS."""
    from matcher.roadmap import load_map
    from vehicle.simulator.scenarios import get_scenario
    from vehicle.simulator.simulate import simulate, write_mcap
    from vehicle.town import write_town

    folder = tmp_path_factory.mktemp("straight")
    town = write_town(folder / "town.osm")
    net = load_map(town)
    sim = simulate(net, replace(get_scenario("long-straight"), gnss=None), seed=0,
                   map_path=town)
    return write_mcap(sim, folder / "straight.mcap"), town


def _distance_m(net, lat0, lon0, lat1, lon1) -> float:
    x, y = net.projection.to_xy(np.array([lon0, lon1]), np.array([lat0, lat1]))
    return float(math.hypot(x[1] - x[0], y[1] - y[0]))


def test_parse_start_takes_auto():
    assert parse_start("auto") == AUTO_START
    assert parse_start(" AUTO ") == AUTO_START
    with pytest.raises(UsageError, match="LAT,LON,RADIUS_M or auto"):
        parse_start("automatic")


def test_only_a_command_that_finds_the_start_takes_auto():
    parser = argparse.ArgumentParser()
    add_engine_arguments(parser)
    args = parser.parse_args(["--start", "auto"])
    with pytest.raises(UsageError, match="only trasse match finds the start"):
        engine_config_from_args(args)
    assert engine_config_from_args(args, auto_start=True).start is None


def test_the_start_is_found_and_the_drive_matched_from_it(monaco_drive, tmp_path, capsys):
    """Measured on this drive: found 2.8 m from the true start after 500 m of dead
    reckoning; then 110 of the 138 epochs decided. The bounds leave room for floating-point
    drift, not for a regression."""
    rec, sim, path, net = monaco_drive
    out = tmp_path / "m.csv"
    assert main(["match", str(rec), "--map", str(path), "--start", "auto", "--csv",
                 str(out)]) == 0
    err = capsys.readouterr().err
    found = re.search(r"start found on the map at (-?[\d.]+),(-?[\d.]+) heading", err)
    assert found, err
    t0 = sim.truth[0]
    assert _distance_m(net, t0.lat, t0.lon, float(found[1]), float(found[2])) <= 50.0
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    truth_t = np.array([p.t_ns for p in sim.truth], np.int64)
    t = np.array([int(r["t_ns"]) for r in rows], np.int64)
    true_way = np.array([p.way_id for p in sim.truth])[np.clip(np.searchsorted(truth_t, t),
                                                                0, truth_t.size - 1)]
    decided = np.array([r["decided"] == "1" for r in rows])
    late = t >= truth_t[0] + 0.25 * (truth_t[-1] - truth_t[0])
    use = decided & late
    assert decided.mean() >= 0.5
    right = np.array([int(r["way_id"]) for r in rows])[use] == true_way[use]
    assert right.mean() >= 0.97


def test_the_search_places_the_pose_and_heading(monaco_drive):
    """The library call: the pose lies on the true start and points the way the car went."""
    from matcher.online.inputs import MeasurementDecoder
    from matcher.online.source import iter_recording, profile_for

    rec, sim, _path, net = monaco_drive
    decoder = MeasurementDecoder(profile_for(rec, None), speeds=False)
    found, why = find_map_start((decoder.decode_runs(b) for b in iter_recording(rec).batches()),
                                net)
    assert found is not None, why
    x0, y0 = net.projection.to_xy(np.array([sim.truth[0].lon]), np.array([sim.truth[0].lat]))
    assert math.hypot(found.x - float(x0[0]), found.y - float(y0[0])) <= 15.0
    true_heading = math.radians(90.0 - sim.truth[0].heading_deg)
    assert abs(math.remainder(found.heading - true_heading, math.tau)) <= math.radians(15.0)
    assert 300.0 <= found.metres <= 1500.0


def test_a_straight_drive_is_ambiguous_and_keeps_the_error(straight_drive, capsys):
    rec, town = straight_drive
    assert main(["match", str(rec), "--map", str(town), "--start", "auto", "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"trasse match: error: {rec}: {NO_START} (--start auto: ")
    assert "fit the map at more than one place" in err[0]


def test_an_ambiguous_search_says_how_far_it_read(straight_drive, capsys):
    """Without --quiet each try that did not decide is one line on stderr (the search may
    take a minute), the error still the last line."""
    rec, town = straight_drive
    assert main(["match", str(rec), "--map", str(town), "--start", "auto"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    tries = [line for line in err if line.endswith("; reading on")]
    assert tries and all(line.startswith(f"{rec}: ") and " m read: " in line for line in tries)
    assert err[-1].startswith(f"trasse match: error: {rec}: {NO_START} (--start auto: ")


def test_the_track_is_the_engines_dead_reckoning(straight_drive):
    """Along the straight the dead-reckoned track runs straight ahead: the engine's
    odometry with the gyro bias from the initial standstill removed (within 2 % sideways)."""
    from matcher.online.inputs import MeasurementDecoder
    from matcher.online.source import iter_recording, profile_for
    from matcher.roadmap import load_map

    rec, town = straight_drive
    reader = TrackReader(load_map(town), 1000.0)
    decoder = MeasurementDecoder(profile_for(rec, None), speeds=False)
    for batch in iter_recording(rec).batches():
        reader.feed(decoder.decode_runs(batch))
        if reader.metres >= 800.0:
            break
    assert reader.has_gyro and reader.engine.yaw_bias_rad_s is not None
    s, phi = reader.heading()
    u, v = layout(s, phi, 5.0)
    assert u[-1] >= 780.0 and np.max(np.abs(v)) <= 0.02 * u[-1]


def test_usage_errors_are_exit_2(monaco_drive, tmp_path, capsys):
    rec, _sim, path, _net = monaco_drive
    assert main(["match", str(rec), "--map", str(path), "--start", "autostart"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "LAT,LON,RADIUS_M or auto" in err[0]


def test_the_daemon_config_refuses_auto_with_why(tmp_path):
    from logger.daemon.config import ConfigError, parse_config
    from vehicle.town import write_town

    town = write_town(tmp_path / "town.osm")
    text = (f'[recording]\noutput = "rec"\n[sources]\nnmea = ["/dev/ttyUSB0"]\n'
            f'[matcher]\nenabled = true\nmap = "{town}"\nstart = "auto"\n')
    with pytest.raises(ConfigError, match=r"\[matcher\]\.start: 'auto': the daemon matches "
                                          "as the car drives"):
        parse_config(text, tmp_path / "daemon.toml")


def test_the_raster_is_the_distance_to_the_roads(monaco_drive):
    """Points on the roads read at most a cell's diagonal; a point off the map the cap."""
    _rec, _sim, _path, net = monaco_drive
    search = MapStartSearch(net)
    raster = search.raster
    on = raster.distance(search.px[:500], search.py[:500])
    assert np.max(on) <= math.sqrt(2.0) * raster.cell + 0.1 and np.median(on) == 0.0
    far = raster.distance(np.array([1e6]), np.array([1e6]))
    assert far[0] == pytest.approx(raster.cap, abs=0.1)
