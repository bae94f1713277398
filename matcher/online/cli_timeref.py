"""`trasse timeref`: clock offset and scale between the streams of a recording (diss. §8.1).

Every yaw-rate stream (CAN gyro, differential odometer, GNSS course on host and receiver time)
is related to the first one by the profile fit; ``other`` time = ``reference`` time +
``offset_s`` (near ``t0_s``), scale = d t_other / d t_ref.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from vehicle.errors import TrasseError
from vehicle.input_file import check_input_file

if TYPE_CHECKING:  # the reader and the fits (numpy, scipy, mcap) load when it runs
    from replay.reader import ReplayReport


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = (
        "Sign: OTHER = REFERENCE + offset, i.e. a positive offset means the other stream's "
        "clock reads later than the reference's for the same motion (near t0).\n\n"
        "Damaged input: a recording that is cut short or has unreadable parts is estimated "
        "from what can be read, with a warning on stderr naming the span used. The exit "
        "status is 0 only when the estimate can be trusted: every stream pair converged and "
        "no data inside the span was lost (a file merely cut off at the end, as a killed "
        "logger leaves it, is fine: the estimate holds for the span it covers); lost chunks "
        "or undecodable messages inside the span exit 1.\n\n"
        "examples:\n"
        "  trasse timeref drive.mcap\n"
        "  trasse timeref drive.mcap --profile vehicle/profiles/bench.toml --json")
    parser.add_argument("file", type=Path, metavar="FILE.mcap", help="a trasse recording")
    parser.add_argument("--profile", type=Path, default=None,
                        help="vehicle profile TOML to decode CAN with (default: the one stored "
                             "in the recording)")
    parser.add_argument("--max-offset", type=float, default=5.0, metavar="S",
                        help="search offsets within ±S seconds (default 5)")
    parser.add_argument("--json", action="store_true",
                        help="print a JSON list, one object per stream pair")


def _damage(report: ReplayReport) -> tuple[str, bool]:
    """(one-line warning, whether the lost data lies inside the span read) of a damaged read."""
    lost_inside = False
    parts = []
    for f in report.files:
        if not f.damaged:
            continue
        lost_inside |= bool(f.chunks_lost or f.undecodable)
        what = []
        if f.chunks_lost:
            what.append(f"{f.chunks_lost} unreadable chunks")
        if f.undecodable:
            what.append(f"{f.undecodable.total()} undecodable messages skipped")
        if not what:
            what.append("cut short" if f.problems else "damaged")
        parts.append(f"{f.path}: {', '.join(what)}; estimated from the {f.messages} messages "
                     "that could be read")
    return "; ".join(parts), lost_inside


def run(args: argparse.Namespace) -> int:
    from matcher.online.source import TIMEREF_TOPICS, iter_recording, profile_for
    from matcher.online.timeref import reference_clocks, yaw_rate_streams
    from replay.reader import ReplayReport
    from vehicle.progress import working

    check_input_file(args.file, "recording (MCAP file)")
    profile = profile_for(args.file, args.profile)
    report = ReplayReport()
    with working(f"timeref {args.file.name}", quiet=args.quiet):
        streams = yaw_rate_streams(iter_recording(args.file, report, topics=TIMEREF_TOPICS),
                                   profile)
    warning, lost_inside = _damage(report) if report.damaged else ("", False)
    if warning:
        span = [s.t_s for s in streams if s.t_s.size]
        if span:
            lo, hi = min(float(t[0]) for t in span), max(float(t[-1]) for t in span)
            warning += f" (streams span {hi - lo:.1f} s)"
        print(f"trasse timeref: warning: {warning}", file=sys.stderr)
    if len(streams) < 2:
        raise TrasseError(f"{args.file}: needs two yaw-rate streams (gyro, wheel pulses or GNSS "
                          f"course), found {[s.name for s in streams] or 'none'}")
    with working(f"timeref {args.file.name}: estimating", quiet=args.quiet):
        relations = reference_clocks(streams, args.max_offset)
    trusted = not lost_inside and all(r.converged for r in relations)
    status = 0 if trusted or not warning else 1
    if args.json:
        print(json.dumps([r.to_json() for r in relations]))
        return status
    for r in relations:
        if not r.converged:
            print(f"{r.other} vs {r.reference}: no estimate ({r.message})")
            continue
        scale = (f"scale {r.scale:.6f} (σ {r.scale_sigma:.2e})" if r.scale_sigma > 0
                 else "scale not estimated (overlap too short; taken as 1)")
        print(f"{r.other} = {r.reference} + {r.offset_s:+.4f} s (σ {r.offset_sigma_s:.4f} s), "
              f"{scale}, {r.samples} samples")
    return status
