"""``trasse decode FILE --profile P -o OUT``: add DBC-decoded ``/can/<bus>/signals`` to a
recording (simulations and imports carry raw frames only)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EXAMPLES = """\
Every message of FILE is copied unchanged; signals FILE already had are replaced; the output
stores the profile, so `trasse match` on it decodes CAN with that profile by default.

examples:
  trasse decode sim.mcap --profile vehicle/profiles/bench.toml -o sim-signals.mcap
  trasse import comma2k19 ../shared/data/comma2k19/rav4_2018-08-02_segment40 -o rav4.mcap
  trasse decode rav4.mcap --profile vehicle/profiles/toyota_rav4.toml -o rav4-signals.mcap
  trasse decode drive.mcap --profile car.toml -o drive.mcap --force   # refused: the input
  trasse decode drive.mcap --profile car.toml -o out.mcap --json | jq .messages
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EXAMPLES
    parser.add_argument("file", type=Path, metavar="FILE.mcap", help="a trasse recording")
    parser.add_argument("--profile", type=Path, required=True, metavar="PROFILE.toml",
                        help="vehicle profile whose DBC decodes the frames")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.mcap",
                        help="the new recording (never the input; an existing file only "
                             "with --force)")
    parser.add_argument("--force", action="store_true", help="replace an existing OUT.mcap")
    parser.add_argument("--json", action="store_true",
                        help="print a machine-readable summary on stdout")
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="no progress and no summary on stderr (errors still)")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="also list the decoded messages with their counts (and log at "
                             "INFO; -vv at DEBUG)")


def run(args: argparse.Namespace) -> int:
    from replay.decode import decode_recording
    from vehicle.profile import load_profile

    profile = load_profile(args.profile)
    result = decode_recording(args.file, args.output, profile, force=args.force,
                              quiet=args.quiet)
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    if not args.quiet:
        print(result.summary(verbose=bool(args.verbose)), file=sys.stderr)
    return 1 if result.damaged else 0
