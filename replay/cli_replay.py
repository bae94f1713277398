"""``trasse replay FILE… [--rate R | --max] [--start T] [--end T] [--loop] [--topics P…]
[--to SINK]``: play recordings in host-time order into a sink."""

from __future__ import annotations

import argparse
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

from vehicle.errors import TrasseError

if TYPE_CHECKING:  # the reader, sinks and python-can load when a replay runs, not for --help
    from replay.sinks import McapSink


def parse_time(text: str, recording_start_ns: int | None) -> int:
    """``12.5`` = seconds after the recording's first message; ``@1700000000.5`` = Unix
    seconds; ``2026-12-13T07:00:00Z`` = ISO 8601 (UTC unless an offset is given)."""
    text = text.strip()
    try:
        if text.startswith("@"):  # exact decimal: a float would lose the nanoseconds
            sec, _, frac = text[1:].partition(".")
            if not sec.isdigit() or (frac and not frac.isdigit()):
                raise ValueError(text)
            return int(sec) * 1_000_000_000 + int(frac[:9].ljust(9, "0") or 0)
        offset = float(text)
    except ValueError:
        try:
            when = datetime.fromisoformat(text.replace("Z", "+00:00"))
        except ValueError as exc:
            raise TrasseError(f"cannot read time {text!r}: use seconds from the start, "
                              "@UNIX_SECONDS or an ISO 8601 time") from exc
        if when.tzinfo is None:
            when = when.replace(tzinfo=UTC)
        return round(when.timestamp() * 1e9)
    if recording_start_ns is None:
        raise TrasseError("the recording has no messages to count the offset from")
    return recording_start_ns + round(offset * 1e9)


def _mcap_sink(target: str, inputs: list[Path], force: bool = False) -> McapSink:
    """A recording that keeps the input's metadata (vehicle profile, DBCs) and says where it
    came from; never one of the inputs, an existing file only with ``--force``."""
    from replay.sinks import McapSink
    from vehicle.recording import RecordingMetadata, read_metadata
    from vehicle.safe_output import check_output

    out = Path(target)
    check_output(out, inputs=inputs, replace=force, what="recording")
    meta = read_metadata(inputs[0]) or RecordingMetadata()
    meta.extra = {**meta.extra, "replayed_from": ",".join(p.name for p in inputs)}
    return McapSink(out, meta, inputs=inputs, replace=force)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = (
        "sinks (--to):\n"
        "  stdout                 CAN as candump -l lines, the rest as JSON lines (default)\n"
        "  can:INTERFACE:CHANNEL[,key=value…][,name=BUS]\n"
        "                         python-can bus, e.g. can:udp_multicast:239.0.0.1; options go\n"
        "                         to can.Bus as in trasse record --can; name= sends one bus\n"
        "  pty                    NMEA to a new pseudo-terminal (its path is printed)\n"
        "  serial:PORT[:BAUD]     NMEA to a serial port\n"
        "  mcap:FILE              a new recording (cut, filter, merge; with --max); it\n"
        "                         appears when the replay ends (not after Ctrl-C or an error),\n"
        "                         never over an input, over an existing file only with --force\n"
        "  null                   discard (measure speed)\n"
        "--to stdout prints CAN frames as candump lines and every other message as one JSON\n"
        "object per line: {\"topic\", \"t_ns\", \"message\": the payload as recorded}.\n"
        "keys while playing (terminal): space pause/resume, s step, q quit\n"
        "exit status 1 when part of a file was unreadable (everything readable is played)\n\n"
        "examples:\n"
        "  trasse replay drive.mcap --max --topics '/can/*'          # candump lines\n"
        "  trasse replay drive.mcap --max --topics '/gnss/*/fix' | jq .message.latitude\n"
        "  trasse replay drive.mcap --rate 2 --to can:socketcan:vcan0\n"
        "  trasse replay drive.mcap --to pty                           # NMEA on a new pty\n"
        "  trasse replay rec/*.mcap --start 60 --end 120 --max --to mcap:cut.mcap\n")
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE",
                        help="MCAP recordings; several files (a rotated set) are merged in "
                             "host-time order")
    speed = parser.add_mutually_exclusive_group()
    speed.add_argument("--rate", type=float, default=1.0, metavar="R",
                       help="playback speed relative to real time (default 1.0)")
    speed.add_argument("--max", action="store_true",
                       help="play as fast as possible, no timing")
    parser.add_argument("--start", metavar="T",
                        help="begin at T: seconds after the first message, @UNIX_SECONDS, "
                             "or an ISO 8601 time")
    parser.add_argument("--end", metavar="T", help="stop after T (same forms as --start)")
    parser.add_argument("--loop", action="store_true", help="repeat until q or Ctrl-C")
    parser.add_argument("--topics", nargs="+", metavar="PATTERN",
                        help="only these topics; glob patterns like '/can/*' or "
                             "'/gnss/*/fix'")
    parser.add_argument("--to", default="stdout", metavar="SINK",
                        help="where messages go (default stdout; see below)")
    parser.add_argument("--force", action="store_true",
                        help="--to mcap:FILE: replace an existing FILE (without it: refused, "
                             "exit 2)")
    parser.add_argument("--realtime", action="store_true",
                        help="play with SCHED_FIFO priority where permitted: keeps the "
                             "schedule error low on a busy machine")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="progress bar on stderr (default: when stderr is a terminal "
                             "and the sink is not stdout)")


def run(args: argparse.Namespace) -> int:
    from replay.console import KeyboardControls, ProgressBar
    from replay.player import Player
    from replay.reader import recording_span
    from replay.scheduler import Controls
    from replay.sinks import McapSink, open_sink

    for path in args.files:
        if not path.is_file():
            raise TrasseError(f"{path}: no such file")
    if args.rate is not None and args.rate <= 0:
        raise TrasseError("--rate must be positive")
    span = recording_span(args.files)
    start_ns = parse_time(args.start, span.start_ns) if args.start else None
    end_ns = parse_time(args.end, span.start_ns) if args.end else None
    rate = None if args.max else args.rate
    show_progress = args.progress if args.progress is not None else (
        sys.stderr.isatty() and args.to not in ("stdout", "-") and not args.quiet)
    progress = ProgressBar(start_ns if start_ns is not None else span.start_ns,
                           end_ns if end_ns is not None else span.end_ns,
                           rate) if show_progress else None
    controls = Controls()
    sink = _mcap_sink(args.to[5:], args.files, args.force) if args.to.startswith("mcap:") \
        else open_sink(args.to)
    try:
        with KeyboardControls(controls):
            player = Player(args.files, sink, rate, topics=args.topics, start_ns=start_ns,
                            end_ns=end_ns, loop=args.loop, controls=controls,
                            progress=progress, realtime=args.realtime)
            try:
                stats = player.run()
            except KeyboardInterrupt:
                controls.quit()
                raise
    except BaseException as exc:
        if progress is not None:
            progress.close()
        if not isinstance(sink, McapSink):
            sink.close()
            raise
        explained = sink.abort(exc)  # the unfinished output goes, an earlier file stays
        if explained is exc:
            raise
        raise explained from None
    if progress is not None:
        progress.close()
    sink.close()
    if not args.quiet or stats.report.damaged:
        print(stats.summary(), file=sys.stderr)
    return 1 if stats.report.damaged else 0
