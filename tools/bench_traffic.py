"""Bench traffic with a checkable answer: numbered CAN frames and NMEA epochs at given rates.

Used by the logger's end-to-end tests and its benchmark (a developer tool, not in the wheel),
and useful from a source checkout on a real bench to prove that a logger set-up loses
nothing: every CAN frame carries its sequence number (bytes 0..3, little endian) and every
NMEA epoch is a deterministic function of its index, so the recording can be checked frame
by frame (:func:`expected_frame`, :func:`nmea_epoch`).

Run as ``python -m tools.bench_traffic --can udp_multicast:239.74.163.9 --rate 20000
--duration 60 [--nmea-fd FD | --nmea-port PATH] [--nmea-hz 10]``; prints a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
import threading
import time

import can

from vehicle.can_spec import parse_can_spec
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


def send_can(bus: can.BusABC, rate: float, duration_s: float, stop: threading.Event
             ) -> tuple[int, float, float]:
    """Send numbered frames at ``rate`` per second; returns (count, t_first, t_last)."""
    seq = 0
    start = time.time()
    t0 = time.perf_counter()
    total = int(rate * duration_s)
    while seq < total and not stop.is_set():
        due = min(total, int((time.perf_counter() - t0) * rate) + 1)
        while seq < due:
            arb, data = expected_frame(seq)
            bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
            seq += 1
        time.sleep(0.0005)
    return seq, start, time.time()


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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--can", help="bus to send on, INTERFACE:CHANNEL[,key=value...]")
    parser.add_argument("--rate", type=float, default=1000.0, help="CAN frames per second")
    parser.add_argument("--duration", type=float, default=5.0, help="seconds")
    parser.add_argument("--nmea-fd", type=int, help="inherited fd to write NMEA to (pty master)")
    parser.add_argument("--nmea-port", help="or a serial port / pty path to write NMEA to")
    parser.add_argument("--nmea-hz", type=float, default=10.0)
    parser.add_argument("--start-delay", type=float, default=0.0)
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
        spec = parse_can_spec(args.can)
        with can.Bus(interface=spec.interface, channel=spec.channel, **spec.kwargs) as bus:
            frames, t_first, t_last = send_can(bus, args.rate, args.duration, stop)
        result.update(frames=frames, t_first=t_first, t_last=t_last)
    if nmea_thread is not None:
        nmea_thread.join()
    json.dump(result, sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
