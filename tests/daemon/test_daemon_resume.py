"""The daemon's autonomous start: ``[matcher].start``, and the last matched position kept
across restarts so that a car parked without GNSS is matched from where it stopped.

The daemon runs as a subprocess (``daemon_harness``) on the bundled town map: a first run is
fed DGPS fixes along Querstraße 1 on a pty and stopped with SIGTERM; the state file it leaves
is read back; a second run has no GNSS at all, only the CAN frames of a simulated gyro + wheel
drive starting where the first run ended, sent on a udp_multicast bus in real time (inside the
test's network namespace), and must match them from the stored position.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import stat
import time
from pathlib import Path

import can
import numpy as np
import pytest
from daemon_harness import Daemon, Pty, matcher_config, port, street_fixes

from logger.daemon import matching, resume
from logger.daemon.config import ConfigError, default_state_file, parse_config
from vehicle.can_message import frame_to_message
from vehicle.profile import load_profile
from vehicle.records import Diagnostic, FixQuality, GnssFix, MatchedPosition
from vehicle.town import town_xy_to_lonlat, write_town

MINIMAL = """
[recording]
output = "rec"
[sources]
nmea = ["/dev/ttyUSB0:38400"]
"""
GROUP = "239.74.163.17"
END_X = 270.5  # where the GNSS run ends on Querstraße 1, 30 m before the junction at x = 300
SECRET = b"the victim's content\n"


def _config(tmp: Path, town: Path, sources: str, extra: str = "") -> str:
    return matcher_config(town, sources, 'state_file = "state/matcher-state.json"\n' + extra)


def _position(x: float, decided: bool = True) -> MatchedPosition:
    lon, lat = town_xy_to_lonlat(x, 0.0)
    return MatchedPosition(t_ns=1_700_000_000_000_000_000, lat=lat, lon=lon, way_id=1001,
                           s_m=12.0, along_sigma_m=1.2, method="heading", p=0.0,
                           confidence=0.9, decided=decided, edge_id=7, heading_deg=90.0)


# ------------------------------------------------------------------ configuration


def test_start_key_reaches_the_engine(tmp_path, caplog):
    town = write_town(tmp_path / "town.osm")
    lon, lat = town_xy_to_lonlat(200.0, 0.0)
    config = parse_config(MINIMAL + f"""
[matcher]
enabled = true
map = "{town}"
start = "{lat:.7f},{lon:.7f},30"
""", tmp_path / "daemon.toml")
    assert config.matcher.start == pytest.approx((lat, lon, 30.0))
    engine = matching.OnlineEngine(config.matcher, load_profile(None))
    assert engine.engine.config.start == config.matcher.start
    assert engine.engine.alternatives  # start positions on Querstraße 1 inside the 30 m
    # a configured start wins over a stored position
    resume.save_state(config.matcher.state_file, _position(500.0), town)
    engine = matching.OnlineEngine(config.matcher, load_profile(None))
    assert engine.engine.config.start == config.matcher.start and engine.resumed is None
    # a start with no road near it: one warning, the engine waits for GNSS
    far = parse_config(MINIMAL + f'[matcher]\nenabled = true\nmap = "{town}"\n'
                       'start = "10,10"\n', tmp_path / "d.toml")
    with caplog.at_level(logging.WARNING, logger="trasse.matcher"):
        assert matching.OnlineEngine(far.matcher, load_profile(None)).engine.start_off_map
    assert "no road within 50 m of [matcher].start 10.000000,10.000000" in caplog.text
    # the radius defaults to trasse match's 50 m
    plain = parse_config(MINIMAL + f'[matcher]\nstart = "{lat},{lon}"\n', tmp_path / "d.toml")
    assert plain.matcher.start[2] == 50.0


@pytest.mark.parametrize(("value", "why"), [
    ('"48.2"', "expected LAT,LON"), ('"48.2,x"', "must be numbers"),
    ('"91,10"', "latitude must lie"), ('"48,15,0"', "RADIUS_M must lie"),
    ("48.2", "must be a non-empty string"),
])
def test_bad_start_is_a_config_error_naming_the_key(tmp_path, value, why):
    with pytest.raises(ConfigError) as err:
        parse_config(MINIMAL + f"[matcher]\nstart = {value}\n", tmp_path / "daemon.toml")
    assert f"{tmp_path / 'daemon.toml'}: [matcher].start: " in str(err.value)
    assert why in str(err.value)
    assert "--start" not in str(err.value)


def test_state_file_default_and_key(tmp_path, monkeypatch):
    monkeypatch.delenv("STATE_DIRECTORY", raising=False)
    config = parse_config(MINIMAL, tmp_path / "daemon.toml")
    assert config.matcher.state_file == tmp_path / "rec" / "matcher-state.json"
    assert config.matcher.resume is True
    monkeypatch.setenv("STATE_DIRECTORY", "/var/lib/trasse")  # systemd StateDirectory=trasse
    assert default_state_file(tmp_path) == Path("/var/lib/trasse/matcher-state.json")
    config = parse_config(MINIMAL + '[matcher]\nstate_file = "s/last.json"\nresume = false\n',
                          tmp_path / "daemon.toml")
    assert config.matcher.state_file == tmp_path / "s" / "last.json"
    assert config.matcher.resume is False
    with pytest.raises(ConfigError, match=r"\[matcher\]\.state_file: must name a \.json"):
        parse_config(MINIMAL + '[matcher]\nstate_file = "rec"\n', tmp_path / "daemon.toml")


# ------------------------------------------------------------------ the state file


def test_state_round_trip_is_owner_only_and_atomic(tmp_path):
    path = tmp_path / "state" / "matcher-state.json"
    os.umask(0o022)  # even a permissive umask gives an owner-only file
    try:
        resume.save_state(path, _position(END_X), Path("/maps/town.osm"))
    finally:
        os.umask(0o077)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    state = json.loads(path.read_text())
    assert state["format"] == "trasse-matcher-state" and state["edge_id"] == 7
    assert state["heading_deg"] == 90.0 and state["along_sigma_m"] == 1.2
    assert resume.load_state(path) == state
    # radius 3σ, at least 20 m; start elements filtered by the heading
    lon, lat = town_xy_to_lonlat(END_X, 0.0)
    assert resume.resume_fields(path) == {"start": (lat, lon, 20.0), "start_heading_deg": 90.0}
    assert [p.name for p in path.parent.iterdir()] == ["matcher-state.json"]  # no temp left


@pytest.mark.parametrize("content", [
    b"", b"\xff\xfe garbage", b"{", b"[1, 2]", b'{"format": "other"}',
    b'{"format": "trasse-matcher-state", "version": 99, "lat": 1, "lon": 2, "t_ns": 1}',
    b'{"format": "trasse-matcher-state", "version": 1, "lat": 95, "lon": 2, "t_ns": 1}',
    b'{"format": "trasse-matcher-state", "version": 1, "lat": "48", "lon": 2, "t_ns": 1}',
    b'{"format": "trasse-matcher-state", "version": 1, "lat": 48, "lon": 9, "t_ns": 1, '
    b'"heading_deg": NaN}',
    b'{"format": "trasse-matcher-state", "version": 1, "lat": 48, "lon": 9, "t_ns": 1, '
    b'"edge_id": "7"}',
    b'{"format": "trasse-matcher-state", "version": 1, "lat": 48, "lon": 9, "t_ns": 1, '
    b'"way_id": -3}',
    b"{" + b" " * 20000 + b"}",
])
def test_damaged_or_foreign_state_is_ignored_with_a_warning(tmp_path, caplog, content):
    path = tmp_path / "matcher-state.json"
    path.write_bytes(content)
    with caplog.at_level(logging.WARNING, logger="trasse.matcher"):
        assert resume.resume_fields(path) is None
    assert f"matcher state {path} ignored: " in caplog.text


def test_state_is_never_read_or_written_through_a_link(tmp_path, caplog):
    victim = tmp_path / "victim"
    victim.write_bytes(SECRET)
    path = tmp_path / "matcher-state.json"
    path.symlink_to(victim)
    with caplog.at_level(logging.WARNING, logger="trasse.matcher"):
        assert resume.load_state(path) is None
    assert "it is a symbolic link" in caplog.text
    resume.save_state(path, _position(END_X), None)
    assert victim.read_bytes() == SECRET  # the link was replaced, its target untouched
    assert not path.is_symlink() and json.loads(path.read_text())["lat"] > 48
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    assert resume.load_state(fifo) is None  # never blocks on a FIFO


def test_keeper_saves_decided_positions_at_most_every_interval(tmp_path):
    keeper = resume.StateKeeper(tmp_path / "s.json", None)
    keeper.offer(None, 0.0)
    assert keeper.saves == 0
    first = _position(100.0)
    keeper.offer(first, 0.0)
    later = dataclasses.replace(_position(110.0), t_ns=first.t_ns + 10**9)
    keeper.offer(later, 5.0)  # within the interval: not yet
    assert keeper.saves == 1
    keeper.offer(later, 5.0, force=True)  # stop: whatever is newer
    keeper.offer(later, 20.0)  # nothing newer: no write
    assert keeper.saves == 2
    assert json.loads((tmp_path / "s.json").read_text())["t_ns"] == later.t_ns
    # a failure is logged, never raised (the recording goes on)
    bad = resume.StateKeeper(tmp_path / "s.json" / "x.json", None)
    bad.offer(first, 0.0)
    assert bad.saves == 0 and bad.last_error


# ------------------------------------------------------------------ the stored edge


def _stored_engine(tmp: Path, town: Path, caplog, **fields) -> matching.OnlineEngine:
    """The daemon's engine after a stop at ``END_X`` east on Querstraße 1, with the state's
    ``fields`` replaced (the stored edge as the town map numbers it, unless given)."""
    from matcher.roadmap import load_map

    net = load_map(town)
    edge = _querstrasse_east_edge(net)
    position = dataclasses.replace(_position(END_X), edge_id=edge, way_id=1001)
    config = parse_config(MINIMAL + f'[matcher]\nenabled = true\nmap = "{town}"\n'
                          'state_file = "state/matcher-state.json"\n', tmp / "daemon.toml")
    resume.save_state(config.matcher.state_file, position, town)
    if fields:
        path = config.matcher.state_file
        path.write_text(json.dumps(json.loads(path.read_text()) | fields))
    with caplog.at_level(logging.INFO, logger="trasse.matcher"):
        return matching.OnlineEngine(config.matcher, load_profile(None))


def _querstrasse_east_edge(net) -> int:
    """The town's edge east along Querstraße 1 (y = 0) through ``END_X``."""
    x, y = _town_xy(net, END_X, 0.0)
    hits = net.index.query(x, y, 1.0)
    (edge,) = [int(e) for e, h in zip(hits.edge, hits.heading, strict=True) if abs(h) < 0.1]
    return edge


def test_the_start_is_the_stored_edge_when_it_is_in_the_map(tmp_path, caplog):
    town = write_town(tmp_path / "town.osm")
    engine = _stored_engine(tmp_path, town, caplog)
    edge = _querstrasse_east_edge(engine.net)
    # one start position: the stored edge at the foot of the stored position (the capture
    # circle of 20 m would have held both directions of Querstraße 1 every 5 m, and the
    # heading filter keeps a dozen)
    assert [(a.link.edge, round(a.s, 1)) for a in engine.engine.alternatives] == \
        [(edge, round(END_X - 150.0, 1))]  # the edge starts at the junction x = 150
    assert engine.resumed_edge == edge and engine.resume_fallback is None
    # it starts with what the last drive knew: the stored along-track σ, a road not in doubt
    (start,) = engine.engine.alternatives
    assert start.along_sigma == 1.2 and start.profile_rank == 0.0
    assert f"starting on the stored edge {edge}" in caplog.text
    # heading unknown: both directions of the stored road, at the same place
    engine = _stored_engine(tmp_path, town, caplog, heading_deg=None)
    starts = {(a.link.edge, round(a.s, 1)) for a in engine.engine.alternatives}
    reverse = int(engine.net.edge_reverse[edge])
    assert starts == {(edge, 120.5), (reverse, 29.5)}
    # heading west: the reverse direction only
    engine = _stored_engine(tmp_path, town, caplog, heading_deg=270.0)
    assert [(a.link.edge, round(a.s, 1)) for a in engine.engine.alternatives] == \
        [(reverse, 29.5)]


@pytest.mark.parametrize(("fields", "why"), [
    ({"edge_id": 5000}, "stored edge 5000 not used: edge 5000 is not in the map (it has 88 "
                        "edges)"),
    ({"way_id": 4242}, "is on way 1001 in this map, not on way 4242"),
    ({"lat": None}, "the position lies more than 5 m from edge"),
    ({"heading_deg": 0.0}, "the heading 0° fits neither direction of edge"),
])
def test_a_stored_edge_the_map_does_not_have_falls_back_to_the_circle(tmp_path, caplog,
                                                                        fields, why):
    town = write_town(tmp_path / "town.osm")
    if fields.get("lat", 0) is None:  # 8 m north of Querstraße 1: another map's geometry
        lon, lat = town_xy_to_lonlat(END_X, 8.0)
        fields = {"lat": lat, "lon": lon}
    engine = _stored_engine(tmp_path, town, caplog, **fields)
    assert engine.resumed_edge is None and why in engine.resume_fallback
    # every road of the capture circle, as without a stored edge (a heading that fits no
    # road there leaves none: the engine then waits for GNSS, as the daemon says)
    circle = engine.engine.alternatives
    assert len(circle) > 1 or "heading" in why
    assert "starting from every road within 20 m of the last matched position" in caplog.text
    assert why in caplog.text
    # and in /diagnostics with the first output
    lon, lat = town_xy_to_lonlat(END_X, 0.0)
    out = engine.feed(GnssFix(1, "nmea:gps0", lat, lon, FixQuality.DGPS))
    (diag,) = [d for d in out if isinstance(d, Diagnostic) and d.kind == "resume_edge_unusable"]
    assert why in diag.message and diag.source == "matcher"


def test_the_fallback_names_the_map_the_state_was_matched_on(tmp_path, caplog):
    town = write_town(tmp_path / "town.osm")
    engine = _stored_engine(tmp_path, town, caplog, edge_id=5000, map="/maps/old-town.osm")
    assert engine.resumed_edge is None and len(engine.engine.alternatives) > 1
    assert ("stored edge 5000 not used: edge 5000 is not in the map (it has 88 edges) (it was "
            "matched on /maps/old-town.osm); starting from every road within 20 m") in caplog.text


def test_status_says_whether_the_start_is_on_the_stored_edge():
    from logger.daemon.cli_status import format_status

    matcher = {"enabled": True, "state": "running", "method": "auto", "matched": 3,
               "dropped": 0, "errors": 0, "start": [48.1, 11.5, 20.0], "resumed": True,
               "resumed_edge": 7, "resume_fallback": None}
    text = "\n".join(format_status({"matcher": matcher}))
    assert "within 20 m (the last matched position, on its stored edge 7)" in text
    assert "WARNING" not in text
    matcher |= {"resumed_edge": None, "resume_fallback": "stored edge 5000 not used: edge "
                "5000 is not in the map (it has 88 edges)"}
    text = "\n".join(format_status({"matcher": matcher}))
    assert "within 20 m (the last matched position)" in text
    assert ("WARNING  stored edge 5000 not used: edge 5000 is not in the map (it has 88 edges): "
            "started from every road of the capture circle") in text


# ------------------------------------------------------------------ the daemon


def _gnss_run(tmp: Path, town: Path, extra: str = "") -> tuple[dict, str]:
    """A daemon fed DGPS fixes east along Querstraße 1 up to ``END_X``, stopped with
    SIGTERM; its last status and log."""
    gps = Pty(tmp / "gps0")
    daemon = Daemon(tmp, _config(tmp, town, f'nmea = ["{tmp / "gps0"}:38400"]', extra))
    try:
        daemon.wait_note("READY=1")
        daemon.wait("port and matcher ready", lambda s: port(s).get("connected")
                    and s["matcher"]["state"] == "running")
        epochs = street_fixes(160.0, round((END_X - 160.0) / 1.5) + 1, 1.5)
        for epoch in epochs:
            for sentence in epoch:
                gps.write(sentence)
            time.sleep(0.05)
        # saved while running (a power cut keeps it), not only at the stop
        status = daemon.wait("matched and saved", lambda s: s["matcher"]["queued"] == 0
                             and port(s).get("fixes", 0) >= len(epochs) - 1
                             and s["matcher"]["matched"] >= 30
                             and (s["matcher_state"] or {}).get("saves", 0) >= 1)
        assert (tmp / "state" / "matcher-state.json").is_file()
        assert daemon.terminate() == 0, daemon.log()
        return status, daemon.log()
    finally:
        daemon.close()
        gps.unplug()


@pytest.mark.slow
def test_sigterm_stores_the_last_position_and_never_follows_a_link(tmp_path):
    town = write_town(tmp_path / "town.osm")
    victim = tmp_path / "victim"
    victim.write_bytes(SECRET)
    (tmp_path / "state").mkdir(mode=0o700)
    path = tmp_path / "state" / "matcher-state.json"
    path.symlink_to(victim)  # planted where the state goes
    status, log = _gnss_run(tmp_path, town)
    assert "matcher state" in log and "it is a symbolic link" in log  # not read either
    assert status["matcher"]["resumed"] is False
    assert victim.read_bytes() == SECRET
    assert not path.is_symlink()
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    state = json.loads(path.read_text())
    lon, lat = town_xy_to_lonlat(END_X, 0.0)
    assert state["format"] == "trasse-matcher-state" and state["way_id"] == 1001
    assert abs(state["lat"] - lat) < 3e-5 and abs(state["lon"] - lon) < 1.5e-4  # ≈ 10 m
    assert abs(math.remainder(state["heading_deg"] - 90.0, 360.0)) < 10.0
    assert 0.0 <= state["along_sigma_m"] < 10.0 and state["edge_id"] is not None
    last = status["matcher"]["last_position"]
    assert state["t_ns"] >= last["t_ns"] - 2 * 10**9


@pytest.mark.slow
def test_garbage_state_file_is_ignored(tmp_path):
    town = write_town(tmp_path / "town.osm")
    (tmp_path / "state").mkdir(mode=0o700)
    (tmp_path / "state" / "matcher-state.json").write_bytes(b"\x00garbage{")
    gps = Pty(tmp_path / "gps0")
    daemon = Daemon(tmp_path, _config(tmp_path, town,
                                      f'nmea = ["{tmp_path / "gps0"}:38400"]'))
    try:
        daemon.wait_note("READY=1")
        status = daemon.wait("matcher running", lambda s: s["matcher"]["state"] == "running")
        assert status["matcher"]["resumed"] is False and status["matcher"]["start"] is None
        assert daemon.terminate() == 0, daemon.log()
    finally:
        daemon.close()
        gps.unplug()
    assert "matcher state" in daemon.log() and "ignored: " in daemon.log()
    assert "Traceback" not in daemon.log()


def _town_xy(net, x: float, y: float) -> tuple[float, float]:
    lon, lat = town_xy_to_lonlat(x, y)
    px, py = net.projection.to_xy(np.array([lon]), np.array([lat]))
    return float(px[0]), float(py[0])


@pytest.mark.slow
@pytest.mark.netns
def test_next_run_without_gnss_starts_from_the_stored_position(tmp_path, private_netns):
    """Measured (town, seed 3, 45 s from 1.5 m past the stored position, left at x = 300,
    right at y = 150, left at x = 450): the daemon gave 24 epochs, 20 decided, the first two
    on the stored edge of Querstraße 1 (1001), the rest on Längsstraße 3 (1007) and
    Querstraße 2 (1002) of the true path; the engine on the simulation's own timestamps gives
    24 and 19. Started from the capture circle instead (no stored edge), it gave 10 decided
    (11 on the simulation's timestamps), the first one past the junction. The bounds leave
    room for timing jitter, not for a start that ignores the stored edge."""
    from matcher.roadmap import load_map
    from vehicle.simulator.route import plan_route, route_polyline
    from vehicle.simulator.simulate import simulate

    town = write_town(tmp_path / "town.osm")
    _gnss_run(tmp_path, town)
    state = json.loads((tmp_path / "state" / "matcher-state.json").read_text())
    first_run = set((tmp_path / "rec").glob("*.match.mcap"))

    net = load_map(town)
    edges, s0, s1 = plan_route(net, [_town_xy(net, *p) for p in (
        (END_X + 1.5, 0.0), (300.0, 0.0), (300.0, 150.0), (450.0, 150.0), (450.0, 300.0),
        (300.0, 300.0))])
    sim = simulate(net, "gyro-wheel", seed=3, route=route_polyline(net, edges, s0, s1),
                   map_path=town, duration_s=45.0)
    assert not sim.fixes  # no GNSS at all
    truth = np.column_stack(net.projection.to_xy(np.array([p.lon for p in sim.truth]),
                                                 np.array([p.lat for p in sim.truth])))

    daemon = Daemon(tmp_path, _config(
        tmp_path, town, f'can = ["udp_multicast:{GROUP},port=43327,name=bench"]'))
    sender = can.Bus(interface="udp_multicast", channel=GROUP, port=43327)
    try:
        daemon.wait_note("READY=1")
        status = daemon.wait("matcher running", lambda s: s["matcher"]["state"] == "running")
        assert status["matcher"]["resumed"] is True
        lat, lon, radius = status["matcher"]["start"]
        assert (lat, lon) == (state["lat"], state["lon"]) and radius == 20.0
        # the drive's CAN frames in real time (the matcher integrates the gyro over the
        # daemon's receive times)
        t0, w0 = sim.can_frames[0].t_ns, time.monotonic()
        for frame in sim.can_frames:
            ahead = (frame.t_ns - t0) / 1e9 - (time.monotonic() - w0)
            if ahead > 0.002:
                time.sleep(ahead)
            sender.send(frame_to_message(frame))
        status = daemon.wait("matched", lambda s: s["matcher"]["queued"] == 0
                             and s["matcher"]["fed"] >= 0.99 * len(sim.can_frames))
        assert daemon.terminate() == 0, daemon.log()
    finally:
        sender.shutdown()
        daemon.close()
    assert "starting from the last matched position" in daemon.log()
    assert f"starting on the stored edge {state['edge_id']}" in daemon.log()
    assert status["matcher"]["resumed_edge"] == state["edge_id"]
    assert status["matcher"]["resume_fallback"] is None
    m = status["matcher"]
    assert m["errors"] == 0 and m["dropped"] == 0 and m["matched"] >= 15
    (companion,) = set((tmp_path / "rec").glob("*.match.mcap")) - first_run
    from vehicle.recording import read_records

    positions = [r for r in read_records(companion) if isinstance(r, MatchedPosition)]
    decided = [r for r in positions if r.decided]
    assert len(decided) >= 14, [(r.edge_id, r.decided) for r in positions]
    xy = np.column_stack(net.projection.to_xy(np.array([r.lon for r in decided]),
                                              np.array([r.lat for r in decided])))
    off_path = np.min(np.hypot(xy[:, None, 0] - truth[None, :, 0],
                               xy[:, None, 1] - truth[None, :, 1]), axis=1)
    assert np.all(off_path < 8.0), off_path  # on the driven path, not elsewhere in the town
    assert {r.way_id for r in decided} <= {p.way_id for p in sim.truth}
    # the first epoch is decided, on the stored edge (the car left the garage along it)
    assert positions[0].decided and positions[0].edge_id == state["edge_id"], \
        [(r.edge_id, r.decided) for r in positions]
    # and where the stored position said: the first decided epochs lie near it
    sx, sy = net.projection.to_xy(np.array([state["lon"]]), np.array([state["lat"]]))
    assert math.hypot(xy[0, 0] - float(sx[0]), xy[0, 1] - float(sy[0])) < 250.0


@pytest.mark.slow
def test_a_stored_edge_gone_from_the_map_falls_back_to_the_circle_and_says_so(tmp_path):
    """The map was rebuilt: the stored edge id is not in it. The daemon starts from every
    road of the capture circle, says why in its log, its status and ``/diagnostics``."""
    from vehicle.recording import read_records

    town = write_town(tmp_path / "town.osm")
    (tmp_path / "state").mkdir(mode=0o700)
    path = tmp_path / "state" / "matcher-state.json"
    resume.save_state(path, dataclasses.replace(_position(END_X), edge_id=5000), town)
    gps = Pty(tmp_path / "gps0")
    daemon = Daemon(tmp_path, _config(tmp_path, town, f'nmea = ["{tmp_path / "gps0"}:38400"]'))
    try:
        daemon.wait_note("READY=1")
        status = daemon.wait("port and matcher ready", lambda s: port(s).get("connected")
                             and s["matcher"]["state"] == "running")
        assert status["matcher"]["resumed"] is True
        assert status["matcher"]["resumed_edge"] is None
        why = "stored edge 5000 not used: edge 5000 is not in the map (it has 88 edges)"
        assert status["matcher"]["resume_fallback"] == why
        epochs = street_fixes(END_X, 20, 1.5)
        for epoch in epochs:
            for sentence in epoch:
                gps.write(sentence)
            time.sleep(0.05)
        daemon.wait("matched", lambda s: s["matcher"]["queued"] == 0
                    and s["matcher"]["matched"] >= 5)
        assert daemon.terminate() == 0, daemon.log()
    finally:
        daemon.close()
        gps.unplug()
    assert f"{why} (another map?); starting from every road within 20 m" in daemon.log()
    assert "Traceback" not in daemon.log()
    (companion,) = (tmp_path / "rec").glob("*.match.mcap")
    diagnostics = [r for r in read_records(companion)
                   if isinstance(r, Diagnostic) and r.kind == "resume_edge_unusable"]
    assert len(diagnostics) == 1 and why in diagnostics[0].message
