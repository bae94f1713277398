"""`trasse record`: CAN buses and NMEA serial ports into MCAP until Ctrl-C.

Thin layer over :class:`logger.recorder.Recorder`; the status line goes to stderr (one line
rewritten in place on a terminal, a line every ``--status-interval`` otherwise).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from logger.status import format_status, parse_duration, parse_size
from vehicle.errors import TrasseError, UsageError

if TYPE_CHECKING:
    from vehicle.profile import VehicleProfile


def _size(text: str) -> int:
    try:
        return parse_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _duration(text: str) -> float:
    try:
        return parse_duration(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = (
        "SIGINT/SIGTERM finish the current file and exit 0; SIGHUP starts a new file "
        "(directory output).\n"
        "An existing FILE.mcap is refused unless --force is given. The file is written in\n"
        "place as it records, so a crash leaves everything flushed (see trasse recover).\n\n"
        "examples:\n"
        "  trasse record --can socketcan:can0 --nmea /dev/ttyUSB0:38400 -o drive.mcap\n"
        "  trasse record --can udp_multicast:239.74.163.2,name=chassis --profile car.toml "
        "-o recordings/\n"
        "  trasse record --nmea /dev/ttyACM0 -o gnss.mcap -q   # no status line\n"
    )
    parser.add_argument("--can", action="append", default=[], metavar="INTERFACE:CHANNEL",
                        help="a python-can bus, INTERFACE:CHANNEL[,key=value...] (repeat for "
                             "several); keys go to can.Bus, name=NAME names the bus in topics "
                             "(default: the channel), rcvbuf=BYTES sizes the socket buffer")
    parser.add_argument("--nmea", action="append", default=[], metavar="PORT[:BAUD]",
                        help="a GNSS receiver's serial port, e.g. /dev/ttyUSB0:38400 (repeat "
                             "for several; default baud 9600, or the profile's)")
    parser.add_argument("--profile", type=Path, metavar="FILE.toml",
                        help="vehicle profile: its DBC decodes mapped frames into "
                             "/can/<bus>/signals; profile text and DBC hash go into the file")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="PATH",
                        help="FILE.mcap for one file, or a directory for rotated files named "
                             "by start time")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing FILE.mcap (without it an existing file is "
                             "refused, exit 2); a directory output never replaces a file in it")
    parser.add_argument("--rotate-size", type=_size, metavar="SIZE",
                        help="directory output: start a new file after SIZE (e.g. 512M; "
                             "default 256M when neither limit is given)")
    parser.add_argument("--rotate-duration", type=_duration, metavar="DURATION",
                        help="directory output: start a new file every DURATION (e.g. 10m; "
                             "default 10m when neither limit is given)")
    parser.add_argument("--flush-interval", type=float, default=0.5, metavar="SECONDS",
                        help="hand data to the OS at least this often: the most a crash can "
                             "lose (default 0.5)")
    parser.add_argument("--status-interval", type=float, default=1.0, metavar="SECONDS",
                        help="status line period on stderr; 0 turns it off (default 1)")


def run(args: argparse.Namespace) -> int:
    # here, not at the top: python-can, pyserial and mcap cost `trasse record --help` 0.3 s
    from logger.recorder import Recorder
    from vehicle.profile import load_profile

    if not args.can and not args.nmea:
        raise TrasseError("nothing to record: give at least one --can or --nmea source")
    profile = load_profile(args.profile) if args.profile else None
    _check_target(args.output, profile, args.force)
    nmea = args.nmea
    if profile is not None and profile.gnss.baud:
        nmea = [s if _has_baud(s) else f"{s}:{profile.gnss.baud}" for s in nmea]
    recorder = Recorder(args.can, nmea, args.output, profile=profile,
                        rotate_bytes=args.rotate_size, rotate_seconds=args.rotate_duration,
                        flush_interval_s=args.flush_interval, replace=args.force)
    interactive = sys.stderr.isatty()
    if args.quiet:
        args.status_interval = 0

    def show(status: dict[str, Any]) -> None:
        line = format_status(status)
        if interactive:
            print(f"\r\x1b[K{line}", end="", file=sys.stderr, flush=True)
        else:
            print(line, file=sys.stderr, flush=True)

    code = recorder.run_until_signal(
        status_every_s=args.status_interval or None,
        on_status=show if args.status_interval else None)
    if interactive and args.status_interval:
        print(file=sys.stderr)
    files = recorder.output.files
    if not args.quiet:
        print(f"trasse record: {recorder.messages} messages in {len(files)} file"
              f"{'s' if len(files) != 1 else ''}: {', '.join(map(str, files))}",
              file=sys.stderr)
    if recorder.error:
        print(f"trasse record: error: {recorder.error}", file=sys.stderr)
    return code


def _check_target(target: Path, profile: VehicleProfile | None, force: bool) -> None:
    """One file: never an input (profile, DBC), an existing one only with ``--force``. A
    directory: made now, so a bad path is one line before any bus is opened."""
    from logger.output import is_directory_target
    from vehicle.safe_output import check_output

    if not is_directory_target(target):
        inputs = [profile.path] if profile is not None and profile.path else []
        if profile is not None and profile.can is not None:
            inputs.append(profile.can.dbc_path)
        check_output(target, inputs=inputs, replace=force, what="recording")
        return
    if target.exists() and not target.is_dir():
        raise UsageError(f"{target}: exists and is not a directory; give FILE.mcap for one "
                         "file or a directory for rotated files")
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TrasseError(f"{target}: cannot create the output directory: "
                          f"{exc.strerror or exc}") from None


def _has_baud(spec: str) -> bool:
    _port, sep, baud = spec.rpartition(":")
    return bool(sep) and baud.isdigit()
