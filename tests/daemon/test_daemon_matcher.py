"""The daemon with the online matcher on live GNSS (bundled town map, NMEA on a pty).

GNSS only, so no CAN bus and no network namespace: the bench writes GGA + RMC along a town
street into a pty; the daemon records them and matches them with the project's matcher; the
test reads the map-matched NMEA from the daemon's output pty with pyserial (as gpsd would),
the JSON lines from its socket, and ``/match/position`` from the companion file with the
stock ``mcap`` reader. A second run plugs in an engine that always raises: the recording must
be complete anyway.
"""

from __future__ import annotations

import contextlib
import json
import socket
import threading
import time
from pathlib import Path

import pynmea2
import pytest
import serial
from daemon_harness import Daemon, Pty, matcher_config, port, read_all, street_fixes
from mcap.reader import make_reader

from vehicle.town import town_xy_to_lonlat, write_town

pytestmark = pytest.mark.slow

EPOCHS = 120
STEP_M = 1.5  # per epoch, 20 epochs/s: 30 m/s along Querstraße 1 (y = 0, x 20 → 200 m)


def fixes() -> list[list[str]]:
    return street_fixes(20.0, EPOCHS, STEP_M)


def config(tmp: Path, town: Path, engine: str | None = None, method: str = "auto",
           json_file: str = "match.jsonl") -> str:
    engine_line = f'engine = "{engine}"' if engine else ""
    return matcher_config(town, f'nmea = ["{tmp / "gps0"}:38400"]', f"""method = "{method}"
{engine_line}
[outputs]
nmea_pty = "out/gnss-matched"
json_socket = "run/match.sock"
json_file = "{json_file}"
""")


def test_daemon_matches_live_gnss(tmp_path):
    town = write_town(tmp_path / "town.osm")
    gps = Pty(tmp_path / "gps0")
    daemon = Daemon(tmp_path, config(tmp_path, town))
    matched_nmea: list[str] = []
    stop = threading.Event()
    try:
        daemon.wait_note("READY=1")
        daemon.wait("port and matcher ready", lambda s: port(s).get("connected")
                    and s["matcher"]["state"] == "running")
        # a navigation program on the matched-NMEA pty, and a JSON stream client
        nav = serial.Serial(str(tmp_path / "out" / "gnss-matched"), 38400, timeout=0.2)

        def navigation_program() -> None:
            with contextlib.suppress(serial.SerialException):  # the daemon closed the pty
                while not stop.is_set():
                    line = nav.readline().decode(errors="replace").strip()
                    if line:
                        matched_nmea.append(line)

        reader = threading.Thread(target=navigation_program, daemon=True)
        reader.start()
        stream = socket.socket(socket.AF_UNIX)
        stream.connect(str(tmp_path / "run" / "match.sock"))
        stream.settimeout(10)
        lines = stream.makefile()

        for epoch in fixes():
            for sentence in epoch:
                gps.write(sentence)
            time.sleep(0.05)
        status = daemon.wait("matched", lambda s: port(s).get("fixes", 0) >= EPOCHS - 1 and
                             s["matcher"]["queued"] == 0 and s["matcher"]["matched"] >= 50)
        first = json.loads(lines.readline())
        m = status["matcher"]
        assert m["errors"] == 0 and m["dropped"] == 0
        last = m["last_position"]
        x_lon, y_lat = town_xy_to_lonlat(20.0 + (EPOCHS - 1) * STEP_M, 0.0)
        assert abs(last["lat"] - y_lat) < 2e-5 and abs(last["lon"] - x_lon) < 1e-3
        assert last["way_id"] == 1001  # Querstraße 1
        assert first["way_id"] == 1001 and first["t_ns"] <= last["t_ns"]

        assert daemon.terminate() == 0, daemon.log()
        stop.set()
        reader.join(2)
    finally:
        stop.set()
        daemon.close()
        with contextlib.suppress(OSError):
            gps.unplug()

    matched = m["matched"]
    # the navigation program saw GGA + RMC of the matched positions
    ggas = [pynmea2.parse(x) for x in matched_nmea if x.startswith("$GPGGA")]
    assert len(ggas) >= matched - 5 and ggas[-1].gps_qual in (1, 6)
    assert abs(ggas[-1].latitude - y_lat) < 1e-4
    # JSON file: one line per matched epoch
    assert len((tmp_path / "match.jsonl").read_text().splitlines()) >= matched
    # /match/position in the companion file, read with the stock reader
    (companion,) = (tmp_path / "rec").glob("*.match.mcap")
    with open(companion, "rb") as f:
        topics = [c.topic for _s, c, _m in make_reader(f).iter_messages()]
    assert topics.count("/match/position") >= matched
    # beside it Foxglove's map topics: a LocationFix per epoch, the route on the daemon's map
    assert topics.count("/match/fix") == topics.count("/match/position")
    assert topics.count("/match/route") >= 1
    _seqs, texts, _speeds, _files = read_all(tmp_path / "rec")
    assert len(texts) == 2 * EPOCHS  # the recording itself is complete


# A test-only engine, put into the daemon's fixed engine table inside the daemon process (no
# configuration can name code to import).
CRASHING_ENGINE = '''
from logger.daemon import config, matching

class Crashing:
    def feed(self, record):
        raise RuntimeError("matcher bug")

matching.ENGINES["crashing"] = lambda matcher_config, profile: Crashing()
config.MATCH_ENGINES = (*config.MATCH_ENGINES, "crashing")
'''


def test_matcher_crash_never_stops_the_recording(tmp_path):
    town = write_town(tmp_path / "town.osm")
    gps = Pty(tmp_path / "gps0")
    daemon = Daemon(tmp_path, config(tmp_path, town, engine="crashing"),
                    prelude=CRASHING_ENGINE)
    try:
        daemon.wait_note("READY=1")
        daemon.wait("port connected", lambda s: port(s).get("connected"))
        sent = []
        for epoch in fixes()[:60]:
            for sentence in epoch:
                gps.write(sentence)
                sent.append(sentence)
            time.sleep(0.02)
        status = daemon.wait("all recorded", lambda s: port(s).get("sentences", 0) >= 120
                             and s["matcher"]["errors"] >= 10)
        assert status["matcher"]["restarts"] >= 1
        assert "matcher bug" in status["matcher"]["last_error"]
        assert status["daemon"]["state"] == "running"
        assert daemon.terminate() == 0, daemon.log()
    finally:
        daemon.close()
        with contextlib.suppress(OSError):
            gps.unplug()
    _seqs, texts, _speeds, _files = read_all(tmp_path / "rec")
    assert texts == sent
    assert not list((tmp_path / "rec").glob("*.match.mcap"))  # nothing matched, no file
