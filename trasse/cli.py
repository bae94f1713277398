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

from vehicle.errors import TrasseError

#: name -> (module implementing configure/run, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("trasse.demo", "run the whole pipeline once on bundled data: simulate, live bench, record, match, report"),
    "record": ("logger.cli_record", "record CAN buses and NMEA serial ports into MCAP"),
    "recover": ("logger.cli_recover", "salvage every complete chunk of a damaged MCAP recording"),
    "info": ("replay.cli_info", "summarise an MCAP recording: channels, counts, time span, metadata"),
    "profile": ("vehicle.cli_profile", "validate a vehicle profile (TOML) and show its CAN mapping"),
    "eval": ("matcher.evaluation.cli_eval", "measure matching accuracy against ground truth and peers; write a report"),
    "replay": ("replay.cli_replay", "play recordings in time order, in real time or faster, into a sink"),
    "import": ("replay.cli_import", "convert another tool's log into a trasse MCAP recording"),
    "export": ("replay.cli_export", "write a recording as candump, ASC, BLF, GPX or GeoJSON"),
    "decode": ("replay.cli_decode", "add DBC-decoded /can/<bus>/signals to a recording (new file)"),
    "match": ("matcher.online.cli_match", "match a recording to the road network (offline; same engine as online)"),
    "batch": ("fleet.cli_batch", "match many recordings on a Dask cluster (local or remote) into one Parquet dataset"),
    "timeref": ("matcher.online.cli_timeref", "estimate clock offset and scale between a recording's streams"),
    "daemon": ("logger.daemon.cli_daemon", "run the logger (and optionally the matcher) unattended as a service"),
    "status": ("logger.daemon.cli_status", "ask the running daemon what it is doing"),
    "map": ("matcher.roadmap.cli", "inspect road maps: info, route profiles"),
    "simulate": ("trasse.cli_simulate", "simulate a drive on a road map with realistic sensor errors and ground truth"),
}


def leaf_parsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """The parsers that take a command's options: ``parser`` itself, or the parsers of its
    verbs when it has some (``trasse map info``), recursively."""
    verbs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not verbs:
        return [parser]
    return [leaf for action in verbs for sub in dict.fromkeys(action.choices.values())
            for leaf in leaf_parsers(sub)]


def add_common_flags(parser: argparse.ArgumentParser) -> None:
    """``-q/--quiet`` and ``-v/--verbose`` on every command (its own where it defines them):
    the one place the command-line convention is applied, so no command can miss it."""
    for leaf in leaf_parsers(parser):
        leaf.formatter_class = argparse.RawDescriptionHelpFormatter
        if "--quiet" not in leaf._option_string_actions:
            leaf.add_argument("-q", "--quiet", action="store_true",
                              help="no progress and no informational messages on stderr "
                                   "(errors still)")
        if "--verbose" not in leaf._option_string_actions:
            leaf.add_argument("-v", "--verbose", action="count", default=0,
                              help="more detail on stderr: -v logs at INFO, -vv at DEBUG")


def configure_command(name: str, parser: argparse.ArgumentParser) -> None:
    """Build subcommand ``name``'s parser: its module's ``configure`` and the common flags."""
    module = importlib.import_module(COMMANDS[name][0])
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    module.configure(parser)
    add_common_flags(parser)
    parser.set_defaults(_run=module.run)


def setup_logging(args: argparse.Namespace) -> None:
    """Logging from the flags: WARNING by default, INFO with ``-v``, DEBUG with ``-vv``,
    ERROR with ``-q``. The daemon configures its own (journal-aware) logging and gets the
    level as its ``--log-level`` instead, unless that was given."""
    import logging  # here: it (and traceback, tokenize) costs --help and usage errors ~5 ms

    verbose = int(getattr(args, "verbose", 0) or 0)
    quiet = bool(getattr(args, "quiet", False))
    level = "debug" if verbose >= 2 else "info" if verbose else "error" if quiet else None
    if hasattr(args, "log_level"):
        if args.log_level is None and level is not None:
            args.log_level = level
        return
    logging.basicConfig(level=(level or "warning").upper(), stream=sys.stderr,
                        format=f"trasse {args.command}: %(levelname)s: %(name)s: %(message)s",
                        force=True)


class _VersionAction(argparse.Action):
    """argparse's ``version`` action with the version looked up only when asked for (reading
    the installed package's metadata is slow start-up for every other command)."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="show program's version number and exit")

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        import trasse

        print(f"trasse {trasse.__version__}")  # stdout, as argparse's own version action
        parser.exit()


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="trasse",
        description=(
            "Record CAN and GNSS into MCAP, replay it, and match the drive to the road network "
            "by heading and curvature profiles (Czommer 2000)."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, (_module, help_text) in COMMANDS.items():
        sub_parser = sub.add_parser(name, help=help_text, description=help_text,
                                    formatter_class=argparse.RawDescriptionHelpFormatter)
        if name == wanted:
            configure_command(name, sub_parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    setup_logging(args)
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
