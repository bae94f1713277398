"""``trasse daemon --config FILE.toml``: the logger (and optionally the matcher) as a service."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from logger.daemon.config import ConfigError, load_config, load_trusted_profile
from logger.daemon.journal import setup_logging
from vehicle.errors import TrasseError

#: exit code of a configuration the daemon refuses (the unit's RestartPreventExitStatus=)
EXIT_CONFIG = 2


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.description = (
        "Record the configured CAN buses and NMEA ports continuously into rotating MCAP\n"
        "files, with retention, optional triggers and the optional online matcher; answer\n"
        "`trasse status` on a local socket. SIGHUP re-reads the configuration and starts a\n"
        "new file; SIGTERM stops with every file finalised. See logger/daemon/example.toml\n"
        "for every key and logger/daemon/trasse.service for the systemd unit.")
    parser.epilog = (
        "examples:\n"
        "  trasse daemon --config /etc/trasse/daemon.toml --check\n"
        "  trasse daemon -c logger/daemon/example.toml -v        # log at INFO (-vv: DEBUG)\n")
    parser.add_argument("--config", "-c", type=Path, required=True, metavar="FILE.toml",
                        help="daemon configuration (TOML; see logger/daemon/example.toml)")
    parser.add_argument("--check", action="store_true",
                        help="only validate the configuration (and vehicle profile), then exit")
    parser.add_argument("--log-level", choices=("debug", "info", "warning", "error"),
                        help="override [log].level")


def _check_start_on_map(config, net) -> None:
    """``--check``: a configured start must lie within its radius of the map's extent (a
    start typed with LAT and LON swapped, or for another region, matches nothing)."""
    import numpy as np

    if config.matcher.start is None or not len(net.node_xy):
        return
    lat, lon, radius = config.matcher.start
    x, y = (float(np.ravel(v)[0]) for v in net.projection.to_xy(np.array([lon]),
                                                                  np.array([lat])))
    lo, hi = net.node_xy.min(axis=0), net.node_xy.max(axis=0)
    outside = float(np.hypot(max(lo[0] - x, 0.0, x - hi[0]), max(lo[1] - y, 0.0, y - hi[1])))
    if outside > radius:
        raise ConfigError(f"{config.path}: [matcher].start: {lat},{lon} lies {outside:.0f} m "
                          f"outside the map {config.matcher.map} (radius {radius:.0f} m)")


def run(args: argparse.Namespace) -> int:
    setup_logging(args.log_level or "info")
    log = logging.getLogger("trasse.daemon")
    try:
        config = load_config(args.config)
        if args.log_level is None:
            setup_logging(config.log_level)
        if args.check:
            from logger.daemon.triggers import RecordingTrigger

            RecordingTrigger(config.trigger, load_trusted_profile(config.recording.profile),
                             where=f"{config.path}: [trigger]")
            if config.recording.output.exists():  # as the daemon would refuse it at start
                from logger.daemon.service import check_recording_dir

                check_recording_dir(config.recording.output, str(config.path))
            if config.matcher.enabled and config.matcher.map is not None:
                from matcher.roadmap import MapError, load_map

                try:  # the map the matcher would load: a garbage map is a config error
                    net = load_map(config.matcher.map, build_index=False)
                except MapError as exc:
                    raise ConfigError(f"{config.path}: [matcher].map: {exc}") from None
                _check_start_on_map(config, net)
            print(f"{config.path}: OK")
            return 0
        from logger.daemon.service import Daemon

        return Daemon(config).run()
    except TrasseError as exc:
        if exc.exit_code == EXIT_CONFIG:  # ConfigError, ProfileError, any UsageError
            log.error("refusing to start: %s", exc)
            return EXIT_CONFIG
        log.error("cannot run: %s", exc)
        return 1


if __name__ == "__main__":  # pragma: no cover - `python -m logger.daemon.cli_daemon`
    parser = argparse.ArgumentParser(prog="trasse daemon")
    configure(parser)
    sys.exit(run(parser.parse_args()))
