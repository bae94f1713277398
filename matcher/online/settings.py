"""The matcher settings a user can set on the command line, shared by every command that matches.

`trasse match` and `trasse batch match` must match a drive the same way given the same flags, so
the flags, their defaults and help texts live here once and both fill :class:`EngineConfig`
from them.
"""

from __future__ import annotations

import argparse

from matcher.online.engine import METHODS, EngineConfig

__all__ = ["add_engine_arguments", "engine_config_from_args"]


def add_engine_arguments(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--method``, ``--window`` and ``--lane-offset``, defaults as in :class:`EngineConfig`."""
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


def engine_config_from_args(args: argparse.Namespace) -> EngineConfig:
    """The engine configuration the flags of :func:`add_engine_arguments` ask for."""
    return EngineConfig(method=args.method, window_m=args.window, lane_offset_m=args.lane_offset)
