"""The bench sender's pre-encoded udp_multicast datagrams are python-can's own frames.

Byte for byte against python-can's ``pack_message``, and end to end: the sender process
puts N frames on the wire and a real ``can.Bus(interface="udp_multicast")`` receives exactly
those frames, decoded as python-can decodes any other sender's.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
from can.interfaces.udp_multicast.utils import pack_message

from logger.can_source import _grow_receive_buffer
from tools.bench_traffic import (
    DATAGRAM_SIZE,
    FRAME_IDS,
    expected_frame,
    expected_message,
    udp_multicast_datagrams,
)

REPO = Path(__file__).resolve().parents[2]
GROUP, PORT = "239.74.163.41", 43141


@pytest.mark.parametrize("first", [0, 2**32 - 5, 3 * 2**40 + 7])
def test_datagrams_are_byte_for_byte_python_cans(first):
    count = 3 * len(FRAME_IDS) + 1
    blob = udp_multicast_datagrams(first, count)
    assert len(blob) == count * DATAGRAM_SIZE
    got = [blob[i * DATAGRAM_SIZE:(i + 1) * DATAGRAM_SIZE] for i in range(count)]
    assert got == [pack_message(expected_message(first + i)) for i in range(count)]


def _send(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.bench_traffic", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=60)


def _receive_all(bus: can.BusABC, quiet_s: float = 1.0, first_s: float = 30.0
                 ) -> list[can.Message]:
    """Every frame until the bus is quiet for ``quiet_s``; the sender's start (importing
    numpy and python-can) may take longer than that on a loaded machine."""
    got: list[can.Message] = []
    while (msg := bus.recv(quiet_s if got else first_s)) is not None:
        got.append(msg)
    return got


@pytest.mark.parametrize("via_bus", [False, True])
def test_python_can_bus_receives_exactly_the_sent_frames(private_netns, via_bus):
    """Same frames, same decoding, whether they were pre-encoded or sent by ``bus.send``."""
    n = 6000
    with can.Bus(interface="udp_multicast", channel=GROUP, port=PORT) as bus:
        # a buffer for the whole burst: this test is about decoding, not about keeping up
        with socket.socket(fileno=os.dup(bus.fileno())) as sock:
            assert _grow_receive_buffer(sock, 32 * 2**20) >= 4 * 2**20
        sender = subprocess.Popen(
            [sys.executable, "-m", "tools.bench_traffic", "--can",
             f"udp_multicast:{GROUP},port={PORT}", "--rate", "10000", "--duration",
             str(n / 10000), *(["--via-bus"] if via_bus else [])],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        t0 = time.time()
        got = _receive_all(bus)
        out, err = sender.communicate(timeout=30)
    assert sender.returncode == 0, err
    summary = json.loads(out)
    assert summary["frames"] == n
    assert summary["sender"] == ("bus.send" if via_bus else "datagrams")
    assert len(got) == n
    for i, msg in enumerate(got):
        assert msg.equals(expected_message(i), timestamp_delta=None), (i, msg)
        assert (msg.arbitration_id, bytes(msg.data)) == expected_frame(i)
        assert msg.dlc == 8 and not (msg.is_extended_id or msg.is_fd or msg.is_remote_frame
                                     or msg.is_error_frame)
    # the receiver stamps arrival (python-can replaces the datagram's timestamp)
    assert t0 - 1 < got[0].timestamp <= got[-1].timestamp < time.time()


def test_sender_errors_are_one_line(private_netns):
    bad_type = _send("--can", f"udp_multicast:{GROUP},port=1.5", "--duration", "0.1")
    assert bad_type.returncode == 1
    assert bad_type.stderr.count("\n") == 1 and "Traceback" not in bad_type.stderr
    assert "port=1.5" in bad_type.stderr
    via_bus = _send("--can", f"udp_multicast:{GROUP},port=1.5", "--via-bus", "--duration", "0.1")
    assert via_bus.returncode == 1 and via_bus.stderr.count("\n") == 1
    assert "cannot open CAN bus udp_multicast" in via_bus.stderr
    usage = _send("--can", "nosuch:x")
    assert usage.returncode == 2 and "unknown python-can interface" in usage.stderr
