"""CAN source: drops counted where the kernel reports them (udp_multicast), nothing lost."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from logger.recorder import Recorder
from tools.bench_traffic import frame_sequence
from vehicle.recording import read_records
from vehicle.records import CanFrame, Diagnostic

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_kernel_drops_are_counted_so_nothing_is_lost_silently(private_netns, tmp_path):
    """A tiny socket buffer and a flood: every frame is either in the file or counted."""
    out = tmp_path / "drops.mcap"
    group = "udp_multicast:239.74.163.23,port=43123"
    recorder = Recorder([f"{group},rcvbuf=1,name=flood"], [], out)
    recorder.start()
    try:
        assert recorder.wait_connected()
        subprocess.run([sys.executable, "-m", "tools.bench_traffic", "--can", group,
                        "--rate", "200000", "--duration", "0.1"], cwd=REPO, check=True,
                       capture_output=True, timeout=60)
        time.sleep(1.0)  # drop counters are polled every 0.5 s
    finally:
        recorder.stop()
    records = list(read_records(out))
    frames = [r for r in records if isinstance(r, CanFrame)]
    dropped = [d for d in records if isinstance(d, Diagnostic) and d.kind == "dropped"]
    reported = sum(d.detail["count"] for d in dropped)
    assert reported > 0, "the flood should overrun a minimal socket buffer"
    assert len(frames) + reported == 20_000
    assert recorder.status()["buses"]["flood"]["drops"] == reported
    seqs = [frame_sequence(f.data) for f in frames]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)  # no reordering, no duplicate


@pytest.mark.slow
def test_slow_writer_pushes_back_into_counted_kernel_drops(private_netns, tmp_path):
    """A consumer slower than the bus: memory stays bounded, every frame still accounted."""
    out = tmp_path / "slow.mcap"
    group = "udp_multicast:239.74.163.24,port=43124"
    backlog_seen = []

    def slow_hook(record: object) -> None:
        if isinstance(record, CanFrame) and frame_sequence(record.data) % 50 == 0:
            backlog_seen.append(recorder.status()["backlog"])
            time.sleep(0.002)  # 40 µs per frame on average: slower than the sender

    recorder = Recorder([f"{group},rcvbuf=65536,name=slow"], [], out, on_record=slow_hook)
    recorder.can_sources[0].max_backlog = 2000
    recorder.start()
    try:
        assert recorder.wait_connected()
        subprocess.run([sys.executable, "-m", "tools.bench_traffic", "--can", group,
                        "--rate", "50000", "--duration", "0.4"], cwd=REPO, check=True,
                       capture_output=True, timeout=60)
        deadline = time.monotonic() + 30
        while recorder.status()["backlog"] and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.0)
    finally:
        recorder.stop()
    records = list(read_records(out))
    frames = [r for r in records if isinstance(r, CanFrame)]
    reported = sum(d.detail["count"] for d in records
                   if isinstance(d, Diagnostic) and d.kind == "dropped")
    assert reported > 0 and len(frames) + reported == 20_000
    assert max(backlog_seen) <= 2000 + 256 + 64  # bounded: max_backlog + one check period


def _route(action: str) -> None:
    subprocess.run(["ip", "route", action, "239.0.0.0/8", "dev", "lo"], check=True,
                   capture_output=True)


@pytest.mark.slow
def test_bus_missing_at_start_is_recorded_once_it_appears(private_netns, tmp_path):
    """Without a multicast route the udp_multicast bus cannot open (ENODEV), like an
    unplugged adapter; once the route exists the recorder opens it by itself."""
    out = tmp_path / "late.mcap"
    group = "udp_multicast:239.74.163.25,port=43125"
    _route("del")
    try:
        recorder = Recorder([f"{group},name=late"], [], out)
        recorder.start()
        time.sleep(1.5)  # a few failed attempts: reported once, nothing else stops
        assert recorder.status()["buses"]["late"]["state"] == "unavailable"
    finally:
        _route("add")
    try:
        assert recorder.wait_connected(timeout=10)
        subprocess.run([sys.executable, "-m", "tools.bench_traffic", "--can", group,
                        "--rate", "1000", "--duration", "0.5"], cwd=REPO, check=True,
                       capture_output=True, timeout=60)
        time.sleep(0.5)
    finally:
        recorder.stop()
    records = list(read_records(out))
    kinds = [d.kind for d in records if isinstance(d, Diagnostic) and d.source == "can:late"]
    assert kinds == ["unavailable", "reconnected"]
    assert len([r for r in records if isinstance(r, CanFrame)]) == 500


@pytest.mark.parametrize("option", ["port=1.5", "hop_limit=x"])
def test_bus_option_of_the_wrong_type_is_a_diagnostic_not_a_dead_thread(private_netns,
                                                                        tmp_path, option):
    """python-can raises TypeError / struct.error for these; the bus is reported unavailable
    (once, on /diagnostics) and the other sources keep recording."""
    out = tmp_path / "typo.mcap"
    recorder = Recorder([f"udp_multicast:239.74.163.26,{option},name=typo",
                         "virtual:trasse-typo-ok,name=ok"], [], out)
    recorder.start()
    try:
        assert recorder.wait_connected(timeout=0.5) is False
        time.sleep(0.5)
        buses = recorder.status()["buses"]
        assert buses["typo"]["state"] == "unavailable"
        assert buses["ok"]["state"] == "active"
    finally:
        recorder.stop()
    diags = [d for d in read_records(out) if isinstance(d, Diagnostic) and d.source == "can:typo"]
    assert [d.kind for d in diags] == ["unavailable"]
    assert "cannot open CAN bus udp_multicast:239.74.163.26" in diags[0].message
