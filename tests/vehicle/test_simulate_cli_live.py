"""`trasse simulate` and the live bench (real python-can buses, a real pty read with pyserial)."""

from __future__ import annotations

import threading
import time

import can
import pytest
import serial

from matcher.roadmap import load_map
from trasse.cli import main
from vehicle.recording import read_metadata, read_records
from vehicle.records import CanFrame, NmeaSentence, TruthPose
from vehicle.simulator.live import PtyPort, run_live
from vehicle.simulator.simulate import simulate
from vehicle.town import write_town


@pytest.fixture(scope="module")
def short_sim(tmp_path_factory):
    net = load_map(write_town(tmp_path_factory.mktemp("town") / "town.osm"))
    return simulate(net, "city", seed=9, duration_s=6)


def _collect_serial(path: str, out: list[bytes], stop: threading.Event) -> None:
    with serial.Serial(path, 38400, timeout=0.05) as port:
        while not stop.is_set():
            out.append(port.read(4096))


def _collect_can(bus: can.BusABC, out: list[can.Message], stop: threading.Event) -> None:
    while not stop.is_set():
        msg = bus.recv(timeout=0.05)
        if msg is not None:
            out.append(msg)


def _live_roundtrip(sim, interface: str, channel: str) -> None:
    sender = can.Bus(interface=interface, channel=channel)
    receiver = can.Bus(interface=interface, channel=channel)
    pty = PtyPort()
    chunks: list[bytes] = []
    received: list[can.Message] = []
    stop = threading.Event()
    readers = [threading.Thread(target=_collect_serial, args=(pty.path, chunks, stop)),
               threading.Thread(target=_collect_can, args=(receiver, received, stop))]
    for reader in readers:
        reader.start()
    time.sleep(0.1)
    try:
        t0 = time.monotonic()
        stats = run_live(sim.records(), bus=sender, nmea_port=pty, rate=30.0)
        elapsed = time.monotonic() - t0
    finally:
        time.sleep(0.5)
        stop.set()
        for reader in readers:
            reader.join()
        sender.shutdown()
        receiver.shutdown()
        pty.close()
    assert 6.0 / 30 * 0.8 < elapsed < 3.0  # paced at 30× real time
    assert stats.can_frames == len(sim.can_frames) == len(received)
    assert [(m.arbitration_id, bytes(m.data)) for m in received] == [
        (f.arbitration_id, f.data) for f in sim.can_frames]
    lines = b"".join(chunks).decode("ascii").split("\r\n")
    assert [line for line in lines if line] == [s.text for s in sim.nmea]
    assert stats.nmea_dropped == 0


def test_live_bench_on_a_virtual_bus_and_a_pty(short_sim):
    _live_roundtrip(short_sim, "virtual", "trasse-sim-test")


@pytest.mark.netns
def test_live_bench_on_udp_multicast(short_sim, private_netns):
    _live_roundtrip(short_sim, "udp_multicast", "239.74.163.21")


def test_cli_writes_town_and_a_deterministic_recording(tmp_path, capsys):
    town = tmp_path / "town.osm"
    assert main(["simulate", "--write-town", str(town)]) == 0
    assert town.read_text().startswith("<?xml")
    args = ["simulate", "--map", str(town), "--scenario", "slip-road", "--seed", "4",
            "--duration", "30"]
    assert main([*args, "-o", str(tmp_path / "a.mcap")]) == 0
    assert main([*args, "-o", str(tmp_path / "b.mcap")]) == 0
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
    meta = read_metadata(tmp_path / "a.mcap")
    assert meta.extra["scenario"] == "slip-road" and meta.extra["map"] == "town"
    kinds = {type(r) for r in read_records(tmp_path / "a.mcap")}
    assert {CanFrame, NmeaSentence, TruthPose} <= kinds
    capsys.readouterr()
    assert main(["simulate"]) == 1
    assert "give -o FILE.mcap" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["simulate", "--scenario", "no-such", "-o", str(tmp_path / "x.mcap")])
