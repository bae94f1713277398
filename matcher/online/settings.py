"""The matcher settings a user can set on the command line, shared by every command that matches.

`trasse match` and `trasse batch match` must match a drive the same way given the same flags, so
the flags, their defaults and help texts live here once and both fill :class:`EngineConfig`
from them.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from matcher.online.modes import FIX_MODES, METHODS
from vehicle.errors import UsageError

if TYPE_CHECKING:  # the engine (numpy, the fits) loads when a command runs, not for --help
    from matcher.online.engine import EngineConfig

__all__ = ["add_engine_arguments", "engine_config_from_args", "wants_map_start"]


def add_engine_arguments(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--method``, ``--window``, ``--lane-offset``, ``--start`` and ``--fix-mode``, defaults
    as in :class:`EngineConfig`."""
    parser.add_argument("--method", choices=METHODS, default="auto",
                        help="auto (default): curvature image if the gyro has a bias, heading "
                             "image otherwise, coordinates while fewer than two curves are in "
                             "the window; or force one")
    parser.add_argument("--window", type=float, default=300.0, metavar="M",
                        help="sliding window length in metres (default 300)")
    parser.add_argument("--lane-offset", type=float, default=1.75, metavar="M",
                        help="how far right of a two-way road's centreline the car drives "
                             "(default 1.75 = half a 3.5 m lane, right-hand traffic; use "
                             "-1.75 for left-hand traffic, 0 for lane-level maps)")
    parser.add_argument("--start", default=None, metavar="LAT,LON[,RADIUS_M]|auto",
                        help="where the drive begins (radius default 50 m): the car is then "
                             "matched by its own wheels and gyro against the map, with or "
                             "without GNSS; needed when the recording has no GNSS fixes, "
                             "e.g. --start 48.2095,15.6002,30. auto (trasse match only): "
                             "find it by matching the drive's first few hundred metres of "
                             "dead reckoning against the whole map, in a pass over the "
                             "recording before the match (exit 1 when that is ambiguous)")
    parser.add_argument("--fix-mode", choices=FIX_MODES, default="gnss",
                        help="gnss (default): accepted GNSS fixes drive the matching; dr: the "
                             "car stays matched by dead reckoning and profiles, each accepted "
                             "fix one more observation with its slowly varying offset "
                             "estimated and removed (experimental: measured worse with DGPS "
                             "and SA, see benchmarks/README.md)")


def engine_config_from_args(args: argparse.Namespace, auto_start: bool = False
                            ) -> EngineConfig:
    """The engine configuration the flags of :func:`add_engine_arguments` ask for (a bad
    ``--start`` is a :class:`~vehicle.errors.UsageError`). ``--start auto`` leaves the start
    unset for a caller that finds it (``auto_start``: :mod:`matcher.online.map_start`);
    any other command refuses it."""
    from matcher.online.engine import EngineConfig
    from matcher.online.start import AUTO_START, parse_start

    start = parse_start(args.start) if args.start is not None else None
    if start == AUTO_START:
        if not auto_start:
            raise UsageError("--start auto: only trasse match finds the start on the map; "
                             "give --start LAT,LON[,RADIUS_M]")
        start = None
    return EngineConfig(method=args.method, window_m=args.window, lane_offset_m=args.lane_offset,
                        start=start, fix_mode=args.fix_mode)


def wants_map_start(args: argparse.Namespace) -> bool:
    """Whether ``--start auto`` asks for the start to be found on the map."""
    from matcher.online.start import is_auto_start

    return args.start is not None and is_auto_start(args.start)
