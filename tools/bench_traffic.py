"""Bench traffic with a checkable answer: numbered CAN frames and NMEA epochs at given rates.

Used by the logger's end-to-end tests and its benchmark (a developer tool, not in the wheel),
and useful from a source checkout on a real bench to prove that a logger set-up loses
nothing: every CAN frame carries its sequence number (bytes 0..3, little endian) and every
NMEA epoch is a deterministic function of its index, so the recording can be checked frame
by frame (:func:`expected_frame`, :func:`nmea_epoch`).

Run as ``python -m tools.bench_traffic --can udp_multicast:239.74.163.9 --rate 20000
--duration 60 [--nmea-fd FD | --nmea-port PATH] [--nmea-hz 10] [--via-bus]``; prints a JSON
summary (frames, achieved rate, how far the sender fell behind its schedule, its CPU).

On ``udp_multicast`` the frames go out as python-can's own datagrams, encoded ahead of the
loop (:func:`udp_multicast_datagrams`) and written with ``sendto``: through
``can.Message`` and ``bus.send`` this sender reached only ~27.5k frames/s on the 2-core bench
machine, below the rates the logger is measured at. ``--via-bus`` (and every other interface)
sends through python-can's bus.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import struct
import sys
import threading
import time

import can
import numpy as np
from can.interfaces.udp_multicast.utils import pack_message

from vehicle.can_spec import CanSpec, open_bus, parse_can_spec
from vehicle.errors import TrasseError
from vehicle.netns import refuse_multicast_off_loopback
from vehicle.nmea_out import lat_field, lon_field, sentence

#: ids cycle through the bench DBC's messages and some unmapped ones
FRAME_IDS = (0x1A0, 0x1B0, 0x1C0, 0x300, 0x301, 0x302, 0x303, 0x304)
_ORIGIN = (52.5163, 13.3777)  # where the bench "drives": Berlin, Siegessäule area


def expected_frame(seq: int) -> tuple[int, bytes]:
    """(arbitration id, data) of frame number ``seq``."""
    return FRAME_IDS[seq % len(FRAME_IDS)], struct.pack("<IHBB", seq & 0xFFFFFFFF,
                                                          seq >> 32 & 0xFFFF, seq % 251, 0x5A)


def frame_sequence(data: bytes) -> int:
    low, high, _check, _mark = struct.unpack("<IHBB", data[:8])
    return high << 32 | low


def nmea_epoch(index: int, hz: float = 10.0) -> list[str]:
    """GGA (DGPS, correction age, station) + RMC of epoch ``index``: 10 m/s due east."""
    t = index / hz
    day_s = 10 * 3600 + t
    hh, mm, ss = int(day_s // 3600), int(day_s // 60 % 60), day_s % 60
    stamp = f"{hh:02d}{mm:02d}{ss:05.2f}"
    lat = lat_field(_ORIGIN[0], decimals=6)
    lon = lon_field(_ORIGIN[1] + 10.0 * t / 67_800.0, decimals=6)  # ≈ 10 m/s at 52.5° N
    age = f"{index % 10 / 10 + 1:.1f}"
    gga = sentence("GP", "GGA", (stamp, *lat, *lon, "2", "09", "0.9", "35.0", "M", "39.0", "M",
                                 age, "0042"))
    rmc = sentence("GP", "RMC", (stamp, "A", *lat, *lon, "19.438", "90.0", "131226", "", "",
                                 "D"))
    return [gga, rmc]


def expected_message(seq: int) -> can.Message:
    """Frame number ``seq`` as the :class:`can.Message` python-can would send."""
    arb, data = expected_frame(seq)
    return can.Message(arbitration_id=arb, data=data, is_extended_id=False)


# --------------------------------------------------------------------------- udp_multicast


def _datagram_templates() -> tuple[np.ndarray, int]:
    """One :func:`pack_message` datagram per id of :data:`FRAME_IDS` (as uint8 rows) and the
    offset of the 8 payload bytes in them.

    python-can's datagram is a msgpack map of fixed keys; with a float timestamp (0.0, as
    ``can.Message`` defaults to) and ids of the same msgpack width every bench frame has the
    same length and its payload at the same offset, so frames differ only there. Checked here
    against ``pack_message`` itself, so a python-can that encodes differently fails loudly.
    """
    marker = bytes(range(0xA0, 0xA8))
    rows = []
    offset = -1
    for arb in FRAME_IDS:
        packed = pack_message(can.Message(arbitration_id=arb, data=marker, is_extended_id=False))
        at = packed.find(marker)
        if at < 0 or offset not in (-1, at) or (rows and len(packed) != len(rows[0])):
            raise RuntimeError("python-can's udp_multicast datagrams of the bench ids differ in "
                               "layout; send --via-bus")
        offset = at
        rows.append(packed)
    return np.frombuffer(b"".join(rows), np.uint8).reshape(len(FRAME_IDS), -1), offset


_TEMPLATES, _DATA_OFFSET = _datagram_templates()
DATAGRAM_SIZE = _TEMPLATES.shape[1]


def udp_multicast_datagrams(first: int, count: int) -> bytes:
    """Frames ``first`` … ``first + count - 1`` as python-can's udp_multicast datagrams, each
    :data:`DATAGRAM_SIZE` bytes, back to back: byte for byte ``pack_message`` of
    :func:`expected_message` (tested), built with numpy for a whole block at once."""
    seq = np.arange(first, first + count, dtype=np.uint64)
    out = _TEMPLATES[(seq % len(FRAME_IDS)).astype(np.intp)]
    payload = np.empty((count, 8), np.uint8)
    payload[:, 0:4] = (seq & 0xFFFFFFFF).astype("<u4").view(np.uint8).reshape(count, 4)
    payload[:, 4:6] = (seq >> 32 & 0xFFFF).astype("<u2").view(np.uint8).reshape(count, 2)
    payload[:, 6] = seq % 251
    payload[:, 7] = 0x5A
    out[:, _DATA_OFFSET:_DATA_OFFSET + 8] = payload
    return out.tobytes()


def udp_multicast_socket(spec: CanSpec) -> tuple[socket.socket, tuple]:
    """A plain sending socket for ``spec``'s group (hop limit as python-can sets it) and the
    destination; not bound and not a member, so it receives nothing itself."""
    port = spec.kwargs.get("port", 43113)
    hop_limit = spec.kwargs.get("hop_limit", 1)
    try:
        family, _type, _proto, _name, address = socket.getaddrinfo(
            spec.channel, port, type=socket.SOCK_DGRAM)[0]
        sock = socket.socket(family, socket.SOCK_DGRAM)
        if family == socket.AF_INET:
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, hop_limit)
        else:
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, hop_limit)
    except (OSError, TypeError, ValueError) as exc:
        raise TrasseError(f"--can {spec.text}: cannot open a sending socket: {exc}") from exc
    return sock, address


#: udp_multicast options the raw sender understands; any other sends through the bus
RAW_OPTIONS = frozenset({"port", "hop_limit"})
_BLOCK = 4096  # frames encoded at a time: 660 KB, a tenth of a second at 40k/s


def send_udp_multicast(sock: socket.socket, address: tuple, rate: float, duration_s: float,
                       stop: threading.Event) -> dict[str, float]:
    """Send numbered frames at ``rate`` per second as pre-encoded python-can datagrams.

    Paced against the clock: every wake-up sends what is due since the start (so a late
    wake-up catches up instead of lowering the rate) and then sleeps 0.2 ms; ``behind_max``
    is the most frames the sender was ever behind its schedule when it woke up.
    """
    total = int(rate * duration_s)
    size = DATAGRAM_SIZE
    sendto = sock.sendto
    block_first, block = 0, memoryview(udp_multicast_datagrams(0, min(_BLOCK, total)))
    seq, behind_max = 0, 0
    start = time.time()
    t0 = time.perf_counter()
    while seq < total and not stop.is_set():
        due = min(total, int((time.perf_counter() - t0) * rate) + 1)
        behind_max = max(behind_max, due - seq)
        while seq < due:
            end = min(due, block_first + _BLOCK)
            offset = (seq - block_first) * size
            for _ in range(end - seq):
                try:
                    sendto(block[offset:offset + size], address)
                except BlockingIOError:  # the socket's send buffer is full: wait, resend
                    time.sleep(0.0001)
                    continue
                offset += size
                seq += 1
            if seq == block_first + _BLOCK and seq < total:
                block_first = seq
                block = memoryview(udp_multicast_datagrams(seq, min(_BLOCK, total - seq)))
        time.sleep(0.0002)
    return {"frames": seq, "t_first": start, "t_last": time.time(), "behind_max": behind_max}


# --------------------------------------------------------------------------- any python-can bus


def send_can(bus: can.BusABC, rate: float, duration_s: float, stop: threading.Event
             ) -> dict[str, float]:
    """Send numbered frames at ``rate`` per second through ``bus.send``."""
    seq, behind_max = 0, 0
    start = time.time()
    t0 = time.perf_counter()
    total = int(rate * duration_s)
    while seq < total and not stop.is_set():
        due = min(total, int((time.perf_counter() - t0) * rate) + 1)
        behind_max = max(behind_max, due - seq)
        while seq < due:
            bus.send(expected_message(seq))
            seq += 1
        time.sleep(0.0005)
    return {"frames": seq, "t_first": start, "t_last": time.time(), "behind_max": behind_max}


def send_nmea(fd: int, hz: float, duration_s: float, stop: threading.Event) -> int:
    """Write NMEA epochs to ``fd`` at ``hz``; returns the number of epochs written."""
    count = int(hz * duration_s)
    t0 = time.perf_counter()
    for i in range(count):
        delay = t0 + i / hz - time.perf_counter()
        if delay > 0 and stop.wait(delay):
            return i
        os.write(fd, "".join(s + "\r\n" for s in nmea_epoch(i, hz)).encode())
    return count


def _send(args: argparse.Namespace, stop: threading.Event) -> dict[str, object]:
    spec = parse_can_spec(args.can)
    refuse_multicast_off_loopback(spec.interface, f"--can {spec.text}")
    cpu0 = resource.getrusage(resource.RUSAGE_THREAD)
    raw = spec.interface == "udp_multicast" and not args.via_bus and set(spec.kwargs) <= RAW_OPTIONS
    if raw:
        sock, address = udp_multicast_socket(spec)
        with sock:
            sent = send_udp_multicast(sock, address, args.rate, args.duration, stop)
    else:
        with open_bus(spec) as bus:
            sent = send_can(bus, args.rate, args.duration, stop)
    cpu1 = resource.getrusage(resource.RUSAGE_THREAD)
    elapsed = max(1e-9, sent["t_last"] - sent["t_first"])
    cpu = cpu1.ru_utime + cpu1.ru_stime - cpu0.ru_utime - cpu0.ru_stime
    return {**sent, "achieved_rate": round(sent["frames"] / elapsed, 1),
            "sender": "datagrams" if raw else "bus.send", "sender_cpu_s": round(cpu, 3)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--can", help="bus to send on, INTERFACE:CHANNEL[,key=value...]")
    parser.add_argument("--rate", type=float, default=1000.0, help="CAN frames per second")
    parser.add_argument("--duration", type=float, default=5.0, help="seconds")
    parser.add_argument("--nmea-fd", type=int, help="inherited fd to write NMEA to (pty master)")
    parser.add_argument("--nmea-port", help="or a serial port / pty path to write NMEA to")
    parser.add_argument("--nmea-hz", type=float, default=10.0)
    parser.add_argument("--start-delay", type=float, default=0.0)
    parser.add_argument("--via-bus", action="store_true",
                        help="udp_multicast: send through python-can's bus.send, not "
                             "pre-encoded datagrams")
    args = parser.parse_args(argv)
    time.sleep(args.start_delay)
    stop = threading.Event()
    result: dict[str, object] = {}
    nmea_fd = args.nmea_fd
    if args.nmea_port:
        nmea_fd = os.open(args.nmea_port, os.O_WRONLY | os.O_NOCTTY)
    nmea_thread = None
    if nmea_fd is not None:
        def nmea() -> None:
            result["nmea_epochs"] = send_nmea(nmea_fd, args.nmea_hz, args.duration, stop)
        nmea_thread = threading.Thread(target=nmea, daemon=True)
        nmea_thread.start()
    if args.can:
        try:
            result.update(_send(args, stop))
        except TrasseError as exc:
            stop.set()
            print(f"bench_traffic: {exc}", file=sys.stderr)
            return exc.exit_code
    if nmea_thread is not None:
        nmea_thread.join()
    json.dump(result, sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
