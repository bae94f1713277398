"""`trasse profile`: check a vehicle profile against its DBC before a drive, not during it."""

from __future__ import annotations

import argparse
from pathlib import Path

from vehicle.profile import BENCH_PROFILE, load_profile


def configure(parser: argparse.ArgumentParser) -> None:
    parser.epilog = (
        "Exit status 2 when the profile or its DBC is invalid (the message says where).\n\n"
        "examples:\n"
        "  trasse profile                                   # the bundled bench profile\n"
        "  trasse profile vehicle/profiles/toyota_rav4.toml\n")
    parser.add_argument("file", nargs="?", type=Path, default=None,
                        help="profile TOML (default: the bundled bench profile "
                        f"{BENCH_PROFILE.name})")


def run(args: argparse.Namespace) -> int:
    p = load_profile(args.file)
    g = p.geometry
    print(f"{p.path}: {p.name}: valid")
    print(f"  geometry: a = {g.half_track_m} m, b = {g.wheelbase_m} m, {g.instrumented_axle} "
          f"axle instrumented, {g.pulses_per_metre:.2f} pulses/m")
    if p.can:
        c = p.can
        print(f"  DBC {c.dbc_path}")
        if c.wheel_pulses:
            w = c.wheel_pulses
            print(f"  wheel pulses: {w.message} {w.signals} ({w.counter_bits}-bit counters)")
        if c.wheel_speeds:
            print(f"  wheel speeds: {c.wheel_speeds.message} {c.wheel_speeds.signals}")
        if c.yaw_rate:
            y = c.yaw_rate
            print(f"  yaw rate: {y.message}.{y.signal}, positive "
                  f"{'left' if y.sign > 0 else 'right'}")
        if c.vehicle_speed:
            print(f"  vehicle speed: {c.vehicle_speed.message}.{c.vehicle_speed.signal}")
    if p.gnss.port:
        print(f"  GNSS: {p.gnss.port} at {p.gnss.baud} baud")
    return 0
