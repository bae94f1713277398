"""Whether a match can be trusted: the warnings a run ends with, and the input it refuses.

An output the user cannot tell from a good one is worse than none, so a run that matched
little says so (on stderr, in ``/diagnostics``, and with ``--strict`` as exit status 1):
the track lies outside the map, nothing was matched, most epochs are undecided, or the
given start does not fit the drive.
"""

from __future__ import annotations

from pathlib import Path

from vehicle.errors import TrasseError
from vehicle.records import Diagnostic

__all__ = ["NO_START_MESSAGE", "NoStartError", "match_warnings", "require_gnss_or_start"]

NO_START_MESSAGE = "no GNSS fixes and no --start: give --start LAT,LON[,RADIUS_M]"


class NoStartError(TrasseError):
    """Nothing could place the car: no accepted or rejected fix, and no start given."""

#: more than this share of the accepted fixes off every road: the track is not on this map
OFF_MAP_SHARE = 0.5
#: fewer decided epochs than this share: "most epochs are undecided"
MIN_DECIDED_SHARE = 0.5
#: more than this share of the epochs without a road whose profile fits the measured one
#: (dead reckoning from a start): the start does not fit the drive
MAX_LOST_SHARE = 0.1


def require_gnss_or_start(path: str | Path, start: object | None) -> None:
    """Refuse a recording without GNSS fix messages when no start is given: nothing could
    place the car. Read from the file's summary (no pass over the data); a file without
    one is left to the matcher, which raises the same error at its end."""
    if start is not None:
        return
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:  # damaged or unindexed: the matcher finds out as it reads
        return
    if summary is None or summary.statistics is None:
        return
    counts = summary.statistics.channel_message_counts
    fixes = sum(counts.get(cid, 0) for cid, ch in summary.channels.items()
                if ch.topic.startswith("/gnss/") and ch.topic.endswith("/fix"))
    if fixes == 0:
        raise NoStartError(f"{path}: {NO_START_MESSAGE}")


def match_warnings(*, epochs: int, decided: int, fixes_accepted: int, fixes_seen: int,
                   off_road: int, lost_epochs: int, start_off_map: bool,
                   relocalisations: int = 0) -> list[str]:
    """One sentence per reason not to trust the run's output (empty: none)."""
    out = []
    if start_off_map:
        out.append("the start lies outside the map: no road within its radius")
    elif fixes_accepted and off_road > OFF_MAP_SHARE * fixes_accepted:
        out.append(f"the track lies outside the map: {off_road} of {fixes_accepted} accepted "
                   "fixes were far from every road")
    elif fixes_accepted and epochs == 0:  # no accepted fix had a road near enough to start
        out.append(f"the track lies outside the map: none of the {fixes_accepted} accepted "
                   "fixes lies near a road")
    if epochs == 0:
        why = "no fix was accepted" if fixes_seen and not fixes_accepted else \
            "no epoch placed the car on a road"
        out.append(f"nothing was matched ({why})")
    elif decided < MIN_DECIDED_SHARE * epochs:
        out.append(f"most epochs are undecided: {decided} of {epochs} decided "
                   "(the road is known only for those)")
    if relocalisations:
        out.append(f"the matcher lost the road {relocalisations} time(s) without GNSS (no "
                   "route from the start fitted the measured heading profile) and searched "
                   "again around its last position: positions after that may be wrong")
    if epochs and lost_epochs > MAX_LOST_SHARE * epochs:
        out.append(f"the start does not fit the drive: at {lost_epochs} of {epochs} epochs no "
                   "road from it fitted the measured heading profile (wrong --start, or a "
                   "road missing from the map)")
    return out


def warning_diagnostics(t_ns: int, warnings: list[str]) -> list[Diagnostic]:
    """The warnings as ``/diagnostics`` records (source ``matcher``, kind ``untrusted``)."""
    return [Diagnostic(t_ns, "matcher", "untrusted", w) for w in warnings]
