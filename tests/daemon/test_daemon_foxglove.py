"""``[outputs].foxglove``: the daemon's live stream through the Foxglove SDK's WebSocket server.

The daemon runs as a subprocess recording DGPS fixes from a pty with the matcher on the
bundled town; a real ``websockets`` client speaking Foxglove's WebSocket protocol subscribes to
the recorded NMEA, the decoded fixes and ``/match/position`` and must receive them. Loopback
only (127.0.0.1, a port free at the start).
"""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import threading
import time

import pytest
import websockets
from daemon_harness import Daemon, Pty, matcher_config, port, street_fixes

from logger.daemon.config import ConfigError, parse_config
from vehicle.town import write_town

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]  # today's name, older SDKs'
MINIMAL = '[recording]\noutput = "rec"\n[sources]\nnmea = ["/dev/ttyUSB0"]\n'


def test_foxglove_key(tmp_path):
    def outputs(text: str):
        return parse_config(MINIMAL + "[outputs]\n" + text, tmp_path / "d.toml").outputs

    assert outputs("").foxglove is None  # off by default
    assert outputs('foxglove = "8765"\n').foxglove == ("127.0.0.1", 8765)  # loopback
    assert outputs('foxglove = "192.168.7.2:9000"\n').foxglove == ("192.168.7.2", 9000)
    assert outputs('foxglove = "[::1]:8765"\n').foxglove == ("::1", 8765)
    for bad in ('"0.0.0.0:8765"', '"[::]:8765"'):
        with pytest.raises(ConfigError, match=r"\[outputs\]\.foxglove: .*every interface"):
            outputs(f"foxglove = {bad}\n")
    assert outputs('foxglove = "0.0.0.0:8765"\nfoxglove_allow_any_address = true\n'
                   ).foxglove == ("0.0.0.0", 8765)
    with pytest.raises(ConfigError, match=r"\[outputs\]\.foxglove: .*port must be a number"):
        outputs('foxglove = "localhost:http"\n')


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _watch(port_: int, topics: set[str], ready: threading.Event,
                 seen: dict[str, list[bytes]]) -> None:
    """Subscribe to ``topics`` as they are advertised; collect until each has a message.

    A subscription the server answers with an error status (seen under load: a channel
    advertised a moment before the server can take subscriptions to it) is sent again with a
    new id, as a client that wants the topic would."""
    names: dict[int, str] = {}  # subscription id -> topic
    channels: dict[str, int] = {}  # topic -> channel id
    next_id = iter(range(1, 1 << 30))

    async def subscribe(wanted: list[str]) -> None:
        subs = []
        for topic in wanted:
            sid = next(next_id)
            names[sid] = topic
            subs.append({"id": sid, "channelId": channels[topic]})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    async with websockets.connect(f"ws://127.0.0.1:{port_}", subprotocols=SUBPROTOCOLS,
                                  open_timeout=20) as ws:
        ready.set()
        async for frame in ws:
            if isinstance(frame, bytes):
                if frame[0] == 0x01:  # MessageData: subscription id, log time, payload
                    (sid,) = struct.unpack_from("<I", frame, 1)
                    seen.setdefault(names[sid], []).append(frame[13:])
                    if set(seen) >= topics:
                        return
                continue
            msg = json.loads(frame)
            if msg["op"] == "advertise":
                wanted = [c["topic"] for c in msg["channels"] if c["topic"] in topics]
                channels.update({c["topic"]: c["id"] for c in msg["channels"]})
                if wanted:
                    await subscribe(wanted)
            elif msg["op"] == "status" and msg.get("level", 0) >= 2:  # an error
                await asyncio.sleep(0.2)
                await subscribe([t for t in channels if t in topics and t not in seen])


@pytest.mark.slow
def test_daemon_serves_its_live_stream_to_foxglove(tmp_path):
    town = write_town(tmp_path / "town.osm")
    gps = Pty(tmp_path / "gps0")
    ws_port = _free_port()
    daemon = Daemon(tmp_path, matcher_config(town, f'nmea = ["{tmp_path / "gps0"}:38400"]')
                    + f'[outputs]\nfoxglove = "{ws_port}"\n')
    topics = {"/nmea/gps0/raw", "/gnss/gps0/fix", "/match/position"}
    seen: dict[str, list[bytes]] = {}
    ready = threading.Event()
    errors: list[BaseException] = []

    def client() -> None:
        try:
            asyncio.run(asyncio.wait_for(_watch(ws_port, topics, ready, seen), 60))
        except BaseException as exc:  # surfaced below
            errors.append(exc)
            ready.set()

    try:
        daemon.wait_note("READY=1")
        status = daemon.wait("port and matcher ready", lambda s: port(s).get("connected")
                             and s["matcher"]["state"] == "running")
        assert status["foxglove"]["listen"] == f"127.0.0.1:{ws_port}"
        watcher = threading.Thread(target=client, daemon=True)
        watcher.start()
        assert ready.wait(20) and not errors, errors
        # the first records advertise the channels; the client subscribes, later ones arrive
        for epoch in street_fixes(20.0, 200, 1.5):
            for sentence in epoch:
                gps.write(sentence)
            time.sleep(0.05)
            if not watcher.is_alive():
                break
        watcher.join(30)
        assert not errors, errors
        assert set(seen) >= topics, sorted(seen)
        status = daemon.status()
        assert status["foxglove"]["sent"] >= len(seen["/nmea/gps0/raw"])
        assert daemon.terminate() == 0, daemon.log()
    finally:
        daemon.close()
        gps.unplug()
    assert json.loads(seen["/match/position"][-1])["way_id"] == 1001  # Querstraße 1
    assert json.loads(seen["/nmea/gps0/raw"][0])["text"].startswith("$GP")
    assert "Foxglove live view on ws://127.0.0.1:" in daemon.log()
