"""The one `trasse` command: a thin dispatcher over the library packages.

Each subcommand lives in the package that does the work, as a module with two functions,
``configure(parser)`` and ``run(args) -> int``. The table below names them so that
``trasse --help`` lists every subcommand without importing the heavy modules behind them
(the pattern of python-can's format table: adding a command touches one line here).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from trasse import __version__
from vehicle.errors import TrasseError

#: name -> (module implementing configure/run, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("trasse.demo", "run the whole pipeline once on bundled data: simulate, live bench, record, match, report"),
    "record": ("logger.cli_record", "record CAN buses and NMEA serial ports into MCAP"),
    "recover": ("logger.cli_recover", "salvage every complete chunk of a damaged MCAP recording"),
    "info": ("vehicle.cli_info", "summarise an MCAP recording: channels, counts, time span, metadata"),
    "profile": ("vehicle.cli_profile", "validate a vehicle profile (TOML) and show its CAN mapping"),
    "eval": ("matcher.evaluation.cli_eval", "measure matching accuracy against ground truth and peers; write a report"),
    "replay": ("replay.cli_replay", "play recordings in time order, in real time or faster, into a sink"),
    "import": ("replay.cli_import", "convert another tool's log into a trasse MCAP recording"),
    "export": ("replay.cli_export", "write a recording as candump, ASC, BLF, GPX or GeoJSON"),
    "decode": ("replay.cli_decode", "add DBC-decoded /can/<bus>/signals to a recording (new file)"),
    "match": ("matcher.online.cli_match", "match a recording to the road network (offline; same engine as online)"),
    "timeref": ("matcher.online.cli_timeref", "estimate clock offset and scale between a recording's streams"),
    "daemon": ("logger.daemon.cli_daemon", "run the logger (and optionally the matcher) unattended as a service"),
    "status": ("logger.daemon.cli_status", "ask the running daemon what it is doing"),
    "map": ("matcher.roadmap.cli", "inspect road maps: info, route profiles"),
    "simulate": ("vehicle.cli_simulate", "simulate a drive on a road map with realistic sensor errors and ground truth"),
}


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="trasse",
        description=(
            "Record CAN and GNSS into MCAP, replay it, and match the drive to the road network "
            "by heading and curvature profiles (Czommer 2000)."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"trasse {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, (module_name, help_text) in COMMANDS.items():
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        if name == wanted:
            module = importlib.import_module(module_name)
            module.configure(sub_parser)
            sub_parser.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except TrasseError as exc:
        print(f"trasse {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
    except OSError as exc:
        # a file the command could not open, read or write: name it, no traceback
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"trasse {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # the last line of defence: one line, never a traceback
        if os.environ.get("TRASSE_DEBUG"):
            raise
        print(f"trasse {args.command}: error: internal error ({type(exc).__name__}: {exc}); "
              "run with TRASSE_DEBUG=1 for the traceback and please report it", file=sys.stderr)
        return 1
