"""``trasse simulate``: a drive on a road map with realistic sensor errors and ground truth."""

from __future__ import annotations

import argparse
import datetime as dt
import sys
import tempfile
import time
from pathlib import Path

from vehicle.errors import TrasseError
from vehicle.safe_output import atomic_path, check_distinct, check_output

_EPILOG = """\
An existing -o file is refused unless --force is given; the recording appears only when it
is complete (a failed or interrupted run leaves an earlier file as it was).

The output is a trasse recording in the logger's layout (raw CAN per the vehicle profile's DBC,
raw NMEA, the decoded fixes) plus /truth/pose (50 Hz) and /truth/route. The same seed gives
the same file, byte for byte (the start time is fixed unless --start is given).

examples:
  trasse simulate -o drive.mcap                       # 5 min in the bundled synthetic town
  trasse simulate --scenario wheel-gps --seed 3 --duration 600 -o gps.mcap
  trasse simulate --map ../shared/data/osm/krems.osm.gz --scenario gyro-wheel -o krems.mcap
  trasse simulate --scenario tunnel -o tunnel.mcap    # hard cases drive the synthetic town
  trasse simulate --write-town town.osm               # write the synthetic town and stop
  trasse simulate --live --can udp_multicast:239.74.163.2 --nmea-pty --rate 1
                                                      # the bench: what the logger records
"""


def configure(parser: argparse.ArgumentParser) -> None:
    from vehicle.simulator.scenarios import SCENARIOS

    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = _EPILOG
    parser.add_argument("--map", metavar="FILE",
                        help="road map: OSM .osm/.osm.gz/.osm.pbf or a Kubicka folder "
                             "(default: the bundled synthetic town)")
    parser.add_argument("--scenario", default="city", choices=list(SCENARIOS),
                        metavar="NAME",
                        help="sensor configuration or hard case: " + "; ".join(
                            f"{s.name}: {s.description}" for s in SCENARIOS.values())
                        + " (default: city)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--duration", type=float, default=300.0, metavar="SECONDS",
                        help="length of the drive; hard-case routes may end earlier "
                             "(default 300)")
    parser.add_argument("-o", "--output", metavar="FILE.mcap", help="write the recording here")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing -o recording (without it: refused, exit 2), "
                             "or let --write-town replace one")
    parser.add_argument("--profile", metavar="TOML",
                        help="vehicle profile (default: the bundled bench profile)")
    parser.add_argument("--start", metavar="ISO8601",
                        help="host time of the first record, e.g. 2026-05-04T08:00:00Z "
                             "(default: fixed 2026-05-04T08:00:00Z; --live: now)")
    parser.add_argument("--gnss-port", metavar="NAME",
                        help="port name the NMEA is recorded under (default: the profile's)")
    parser.add_argument("--write-town", metavar="FILE.osm",
                        help="write the synthetic town (OSM XML) to FILE; without -o/--live, "
                             "only that")
    live = parser.add_argument_group("live bench")
    live.add_argument("--live", action="store_true",
                      help="emit the drive in real time onto a CAN bus and a serial port")
    live.add_argument("--can", metavar="IFACE:CHANNEL",
                      help="python-can bus, e.g. udp_multicast:239.74.163.2 (only inside a "
                           "private network namespace) or virtual:bench")
    target = live.add_mutually_exclusive_group()
    target.add_argument("--nmea-pty", action="store_true",
                        help="create a pseudo-terminal for the NMEA and print its path")
    target.add_argument("--nmea", metavar="PORT", help="write NMEA to this serial port")
    live.add_argument("--rate", type=float, default=1.0,
                      help="speed-up factor of the live replay (default 1: real time)")


def _start_ns(args: argparse.Namespace) -> int:
    from vehicle.simulator.simulate import DEFAULT_START_NS

    if args.start:
        try:
            stamp = dt.datetime.fromisoformat(args.start.replace("Z", "+00:00"))
        except ValueError:
            raise TrasseError(f"--start {args.start!r}: not an ISO 8601 time") from None
        if stamp.tzinfo is None:
            stamp = stamp.replace(tzinfo=dt.UTC)
        return int(stamp.timestamp() * 1e9)
    if args.live:
        return time.time_ns() // 1_000_000 * 1_000_000
    return DEFAULT_START_NS


def run(args: argparse.Namespace) -> int:
    from vehicle.town import write_town

    inputs = [p for p in (args.map, args.profile) if p]
    if args.output:  # refused before minutes of simulation, not after
        check_output(args.output, inputs=inputs, replace=args.force, what="recording")
        if args.write_town:
            check_distinct([("--write-town", args.write_town), ("-o", args.output)])
    if args.write_town:
        with atomic_path(args.write_town, inputs=[p for p in (args.profile,) if p],
                         what="town map", replace_recordings=args.force) as tmp:
            write_town(tmp)
        print(f"wrote synthetic town {args.write_town}")
        if not args.output and not args.live:
            return 0
    if not args.output and not args.live:
        raise TrasseError("give -o FILE.mcap, --live, or --write-town FILE.osm")
    if args.live and not (args.can or args.nmea_pty or args.nmea):
        raise TrasseError("--live needs --can IFACE:CHANNEL and/or --nmea-pty / --nmea PORT")
    if args.duration <= 0:
        raise TrasseError(f"--duration {args.duration}: must be > 0")

    from matcher.roadmap import load_map
    from vehicle.profile import load_profile
    from vehicle.progress import progress
    from vehicle.simulator.simulate import simulate, write_mcap

    profile = load_profile(args.profile)
    steps = progress(3 if args.output else 2, f"simulate {args.scenario}", unit="step",
                     quiet=args.quiet)  # load the map, drive, write the file
    with tempfile.TemporaryDirectory(prefix="trasse-town-") as tmp, steps:
        map_path = Path(args.map) if args.map else write_town(Path(tmp) / "town.osm")
        net = load_map(map_path)
        steps.update()
        sim = simulate(net, args.scenario, seed=args.seed, duration_s=args.duration,
                       profile=profile, start_ns=_start_ns(args), gnss_port=args.gnss_port,
                       map_path=map_path)
        steps.update()
        traj = sim.trajectory
        print(f"simulated {args.scenario!r} seed {args.seed} on {net.name}: "
              f"{traj.t_s[-1]:.1f} s, {traj.travelled_m[-1] / 1000:.2f} km, "
              f"{len(sim.can_frames)} CAN frames, {len(sim.nmea)} NMEA sentences, "
              f"{len(sim.truth)} truth poses", file=sys.stderr)
        if args.output:
            with atomic_path(args.output, inputs=inputs, replace=args.force,
                             what="recording") as tmp:
                write_mcap(sim, tmp)
            steps.update()
            print(f"wrote {args.output}")
    if args.live:
        return _run_live(args, sim)
    return 0


def _run_live(args: argparse.Namespace, sim) -> int:

    from vehicle.can_spec import open_bus, parse_can_spec
    from vehicle.netns import refuse_multicast_off_loopback
    from vehicle.simulator.live import PtyPort, SerialPort, run_live

    bus = port = None
    try:
        if args.can:
            spec = parse_can_spec(args.can)
            refuse_multicast_off_loopback(spec.interface, f"--can {args.can}")
            bus = open_bus(spec)
        if args.nmea_pty:
            port = PtyPort()
            print(f"NMEA on {port.path}", flush=True)
        elif args.nmea:
            port = SerialPort(args.nmea, sim.profile.gnss.baud)
        print(f"live: {args.rate:g}× real time, Ctrl-C stops", flush=True)
        stats = run_live(sim.records(), bus=bus, nmea_port=port, rate=args.rate)
        print(f"sent {stats.can_frames} CAN frames, {stats.nmea_sentences} NMEA sentences "
              f"({stats.nmea_dropped} dropped), at most {stats.late_s * 1000:.0f} ms late")
    finally:
        if bus is not None:
            bus.shutdown()
        if port is not None:
            port.close()
    return 0
