"""A drive matched against a map of somewhere else: ``trasse match`` says the track lies
outside the map (stderr and ``/diagnostics``) and ``--strict`` exits 1, while the same drive on
its own map is trusted."""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

from matcher.online.verdict import match_warnings
from trasse.cli import main


@pytest.fixture(scope="module")
def town_drive(tmp_path_factory):
    """A 120 s wheel + DGPS drive on the bundled town, and the town's map file."""
    from matcher.roadmap import load_map
    from vehicle.simulator.scenarios import get_scenario
    from vehicle.simulator.simulate import simulate, write_mcap
    from vehicle.town import write_town

    root = tmp_path_factory.mktemp("outside")
    town = write_town(root / "town.osm")
    sim = simulate(load_map(town), get_scenario("wheel-dgps"), seed=3, duration_s=120.0,
                   map_path=town)
    return write_mcap(sim, root / "drive.mcap"), town


def test_a_drive_on_another_map_lies_outside_it(town_drive, shared_data, tmp_path, capsys):
    rec, _town = town_drive
    out = tmp_path / "matched.mcap"
    assert main(["match", str(rec), "--map", str(shared_data / "osm" / "monaco.osm.gz"),
                 "-o", str(out), "--strict", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "warning: the track lies outside the map: none of the" in err
    assert "accepted fixes lies near a road" in err
    # without --strict the same warnings, exit 0 (the output says what it is)
    assert main(["match", str(rec), "--map", str(shared_data / "osm" / "monaco.osm.gz"),
                 "-o", str(out), "--force", "--quiet"]) == 0
    assert "the track lies outside the map" in capsys.readouterr().err
    with open(out, "rb") as f:
        untrusted = [json.loads(m.data)["message"] for _s, _c, m in
                     make_reader(f).iter_messages(topics=["/diagnostics"])
                     if json.loads(m.data)["kind"] == "untrusted"]
    assert any(m.startswith("the track lies outside the map") for m in untrusted)


def test_the_same_drive_on_its_own_map_is_trusted(town_drive, capsys):
    rec, town = town_drive
    assert main(["match", str(rec), "--map", str(town), "--strict", "--quiet"]) == 0
    assert "outside the map" not in capsys.readouterr().err


def test_fixes_accepted_but_no_epoch_is_outside_the_map():
    warnings = match_warnings(epochs=0, decided=0, fixes_accepted=40, fixes_seen=50,
                              off_road=0, lost_epochs=0, start_off_map=False)
    assert warnings[0] == ("the track lies outside the map: none of the 40 accepted fixes "
                           "lies near a road")
    assert warnings[1].startswith("nothing was matched")
    # no fix accepted at all: nothing to say about the map, only that nothing matched
    assert match_warnings(epochs=0, decided=0, fixes_accepted=0, fixes_seen=50, off_road=0,
                          lost_epochs=0, start_off_map=False) == [
        "nothing was matched (no fix was accepted)"]
