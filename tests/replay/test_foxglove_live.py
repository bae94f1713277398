"""The live view: a real Foxglove SDK WebSocket server, a real ``websockets`` client speaking
Foxglove's WebSocket protocol that subscribes, and a real replay played into the sink. Loopback
only (127.0.0.1, a free port)."""

from __future__ import annotations

import asyncio
import json
import struct
import threading

import pytest
import websockets
from replay_fixtures import T0, drive_records, write_recording

from replay.foxglove_live import DEFAULT_HOST, FoxgloveLiveSink, parse_address
from replay.player import Player
from vehicle import layout
from vehicle.errors import UsageError
from vehicle.foxglove_messages import matched_fix
from vehicle.records import CanFrame, FixQuality, GnssFix, MatchedPosition

# the SDK's current name of the protocol, and the name older SDKs and servers use
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


async def _subscribe_and_collect(port: int, topics: set[str], subscribed: threading.Event,
                                 want: int, timeout_s: float = 20.0) -> dict:
    """Connect, subscribe to ``topics`` once advertised, return what arrived per topic."""
    got: dict[str, list[tuple[int, bytes]]] = {}
    channels: dict[int, dict] = {}
    sub_topic: dict[int, str] = {}
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS,
                                  open_timeout=timeout_s) as ws:
        assert ws.subprotocol in SUBPROTOCOLS

        async def collect() -> None:
            async for frame in ws:
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "serverInfo":
                        got.setdefault("_server", []).append((0, frame.encode()))
                    if msg["op"] == "advertise":
                        subs = []
                        for ch in msg["channels"]:
                            channels[ch["id"]] = ch
                            if ch["topic"] in topics:
                                sid = len(sub_topic) + 1
                                sub_topic[sid] = ch["topic"]
                                subs.append({"id": sid, "channelId": ch["id"]})
                        if subs:
                            await ws.send(json.dumps({"op": "subscribe",
                                                      "subscriptions": subs}))
                            if len(sub_topic) == len(topics):
                                subscribed.set()
                    continue
                assert frame[0] == 0x01  # MessageData
                sid, log_time = struct.unpack_from("<IQ", frame, 1)
                got.setdefault(sub_topic[sid], []).append((log_time, frame[13:]))
                if sum(len(v) for k, v in got.items() if k != "_server") >= want:
                    return

        await asyncio.wait_for(collect(), timeout_s)
    got["_channels"] = list(channels.values())
    return got


def _client(port: int, topics: set[str], want: int) -> tuple[threading.Thread, threading.Event,
                                                               dict]:
    subscribed = threading.Event()
    result: dict = {}

    def run() -> None:
        try:
            result.update(asyncio.run(_subscribe_and_collect(port, topics, subscribed, want)))
        except Exception as exc:  # surfaced by the test's assertions
            result["_error"] = exc
            subscribed.set()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread, subscribed, result


def test_client_subscribes_and_receives_the_replayed_stream(tmp_path):
    drive = write_recording(tmp_path / "drive.mcap", drive_records(300))
    sink = FoxgloveLiveSink(port=0, announce=None)
    try:
        assert sink.host == DEFAULT_HOST and sink.port > 0
        # channels exist (are advertised) once their first record is sent
        first = CanFrame(T0 - 1000, "chassis", 0x1A0, bytes(8))
        sink.send("/can/chassis/raw", first)
        match = MatchedPosition(T0, 48.0, 9.0, 1, 5.0, 2.0, "heading", 0.0, 1.0, True,
                                heading_deg=90.0)
        sink.send(layout.MATCH_FIX_TOPIC, (layout.MATCH_FIX_TOPIC, matched_fix(match, 0.5)),
                  T0)
        sink.send("/gnss/ttyUSB0/fix", GnssFix(T0, "ttyUSB0", 48.0, 9.0, FixQuality.GPS))
        topics = {"/can/chassis/raw", "/gnss/ttyUSB0/fix", layout.MATCH_FIX_TOPIC}
        thread, subscribed, result = _client(sink.port, topics, want=300 + 3 + 1)
        assert subscribed.wait(20) and "_error" not in result
        assert sink.wait_for_subscriber(10, at_least=3)
        stats = Player(drive, sink, rate=None).run()
        sink.send(layout.MATCH_FIX_TOPIC, (layout.MATCH_FIX_TOPIC, matched_fix(match, 0.5)),
                  T0 + 5)
        thread.join(30)
        assert not thread.is_alive() and "_error" not in result, result.get("_error")
    finally:
        sink.close()
    assert stats.delivered == stats.messages == 306
    info = json.loads(result["_server"][0][1])
    assert info["name"] == "trasse"
    schemas = {ch["topic"]: (ch["schemaName"], ch["encoding"]) for ch in result["_channels"]}
    assert schemas["/can/chassis/raw"] == ("trasse.CanFrame", "protobuf")
    assert schemas["/gnss/ttyUSB0/fix"] == ("foxglove.LocationFix", "json")
    assert schemas["/match/fix"] == ("foxglove.LocationFix", "json")
    can = result["/can/chassis/raw"]
    assert len(can) == 300
    decoded = [layout.decode_can_frame(data, t, "chassis") for t, data in can]
    expected = [r for r in drive_records(300) if isinstance(r, CanFrame)]
    assert [(f.t_ns, f.arbitration_id, f.data) for f in decoded] == [
        (f.t_ns, f.arbitration_id, f.data) for f in expected]
    fixes = result["/gnss/ttyUSB0/fix"]
    assert len(fixes) == 3 and json.loads(fixes[0][1])["gnss"]["hdop"] == 0.8
    (t_match, data), = result["/match/fix"]
    assert t_match == T0 + 5 and json.loads(data)["position_covariance"][0] == pytest.approx(4.0)


def test_binds_loopback_by_default_and_every_interface_only_by_name(capsys):
    assert parse_address("") == parse_address("8765")
    assert parse_address("").host == "127.0.0.1"
    assert parse_address("9000").port == 9000
    assert parse_address("192.168.1.5:8766") == parse_address("192.168.1.5:8766")
    assert parse_address("[::1]:8765").host == "::1"
    for bad in ("x", "host:", ":8765", "[::1]8765", "70000"):
        with pytest.raises(UsageError):
            parse_address(bad)
    sink = FoxgloveLiveSink.from_spec("0")
    try:
        assert sink.host == "127.0.0.1"
        assert "ws://127.0.0.1:" in capsys.readouterr().err
    finally:
        sink.close()


def test_send_without_a_client_never_blocks():
    sink = FoxgloveLiveSink(port=0, announce=None)
    try:
        for k in range(20_000):
            assert sink.send("/can/a/raw", CanFrame(T0 + k, "a", 0x100, bytes(8)))
        assert not sink.send("/x", object()) and sink.skipped == 1
        assert sink.write(GnssFix(T0, "/dev/ttyUSB0", 48.0, 9.0, FixQuality.GPS))
        assert "/gnss/ttyUSB0/fix" in sink._channels and not sink.write(object())
    finally:
        sink.close()
