"""Importers: other tools' logs → a trasse MCAP recording. One module per format, one table.

Every importer keeps the log's own timestamps (to the microsecond, or the format's own
resolution when coarser) as host time ``t_ns``; rejected input becomes a
:class:`~vehicle.records.Diagnostic` in the recording *and* a line in the result, naming file and
line, and never stops the good data around it. A format module defines
``read(source, options) -> Iterator[record | JsonMessage]`` and may define
``metadata(source, options) -> dict[str, str]`` for facts the recording should keep (such as a
clock anchor).
"""

from __future__ import annotations

import importlib
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vehicle.errors import TrasseError
from vehicle.input_file import check_input_file
from vehicle.records import CanFrame, Diagnostic, GnssFix, NmeaSentence

if TYPE_CHECKING:  # the writer (mcap) loads with an import, not for `trasse import --help`
    from vehicle.profile import VehicleProfile
    from vehicle.progress import Progress
    from vehicle.recording import RecordingMetadata

#: format -> (module, one-line help); the CLI lists these
IMPORTERS: dict[str, tuple[str, str]] = {
    "candump": ("replay.importers.candump", "can-utils candump -l log ((ts) iface id#data)"),
    "asc": ("replay.importers.pycan", "Vector ASC log (python-can)"),
    "blf": ("replay.importers.pycan", "Vector BLF binary log (python-can)"),
    "trc": ("replay.importers.pycan", "PEAK TRC trace (python-can)"),
    "nmea": ("replay.importers.nmea", "NMEA 0183 text log, with or without time prefixes"),
    "comma2k19": ("replay.importers.comma2k19", "comma2k19 segment folder (raw CAN + GNSS)"),
    "genivi": ("replay.importers.genivi", "GENIVI positioning log: .gvsl (v1) or v4 .log"),
    "kubicka": ("replay.importers.kubicka", "Kubicka et al. map-matching track (N.track)"),
    "gpx": ("replay.importers.gpx", "GPX 1.0/1.1 tracks (gpxpy): times, elevation, segments"),
    "mdf4": ("replay.importers.mdf4", "ASAM MDF4 (.mf4) CAN bus logging (python-can, asammdf)"),
}


#: formats whose source may be a folder rather than a file
FOLDER_FORMATS = frozenset({"comma2k19", "kubicka"})


@dataclass(frozen=True, slots=True)
class JsonMessage:
    """A JSON message for a layout topic that has no record type (e.g. vehicle signals)."""

    topic: str
    t_ns: int
    obj: dict[str, Any]
    publish_ns: int | None = None


@dataclass
class ImportOptions:
    """Format options; each importer uses the ones that apply to it."""

    fmt: str
    bus: str | None = None  # CAN bus name when the log has none
    port: str | None = None  # GNSS port name for NMEA/GNSS data
    date: str | None = None  # NMEA: UTC date (YYYY-MM-DD) when the log has none; logs that
    # count from their own start (GENIVI v1, Kubicka): ISO time of that start
    dbc: Path | None = None  # comma2k19: DBC giving frame lengths
    # CAN logs: decode every frame through this profile's DBC into /can/<bus>/signals (as the
    # logger does when recording with it) and store the profile in the recording
    profile: VehicleProfile | None = None


@dataclass
class ImportResult:
    """What an import wrote and what it rejected."""

    fmt: str
    source: Path
    output: Path
    counts: Counter[str] = field(default_factory=Counter)  # record kind -> number written
    problems: list[str] = field(default_factory=list)  # rejected input, file:line: why
    notes: list[str] = field(default_factory=list)  # e.g. message types with no trasse record
    start_ns: int | None = None
    end_ns: int | None = None

    def summary(self, max_problems: int = 20) -> str:
        kinds = ", ".join(f"{n} {kind}" for kind, n in sorted(self.counts.items()))
        span = ""
        if self.start_ns is not None and self.end_ns is not None:
            span = f" spanning {(self.end_ns - self.start_ns) / 1e9:.3f} s"
        lines = [f"imported {self.source} ({self.fmt}) -> {self.output}: {kinds or 'nothing'}"
                 f"{span}"]
        lines.extend(f"note: {n}" for n in self.notes)
        if self.problems:
            lines.append(f"{len(self.problems)} input problems (kept as /diagnostics):")
            lines.extend(f"  {p}" for p in self.problems[:max_problems])
            if len(self.problems) > max_problems:
                lines.append(f"  … and {len(self.problems) - max_problems} more")
        return "\n".join(lines)


def _kind(item: object) -> str:
    if isinstance(item, CanFrame):
        return "CAN frames"
    if isinstance(item, NmeaSentence):
        return "NMEA sentences"
    if isinstance(item, GnssFix):
        return "fixes"
    if isinstance(item, Diagnostic):
        return "diagnostics"
    if isinstance(item, JsonMessage):
        return item.topic
    return type(item).__name__


def import_log(fmt: str, source: str | Path, output: str | Path,
               options: ImportOptions | None = None, *,
               progress: Progress | None = None) -> ImportResult:
    """Convert ``source`` (format ``fmt``, see :data:`IMPORTERS`) into the MCAP ``output``;
    ``progress`` (a counter) follows the records written."""
    from vehicle.recording import RecordingMetadata, RecordingWriter, sha256_file

    if fmt not in IMPORTERS:
        raise TrasseError(f"unknown import format {fmt!r}; known: {', '.join(IMPORTERS)}")
    source, output = Path(source), Path(output)
    if fmt in FOLDER_FORMATS:
        if not source.exists():
            raise TrasseError(f"{source}: no such file or folder")
    else:
        check_input_file(source, f"{fmt} log file")
    options = options or ImportOptions(fmt)
    options.fmt = fmt
    module = importlib.import_module(IMPORTERS[fmt][0])
    extra = {"import_source": source.name}
    if source.is_file():
        extra["import_source_sha256"] = sha256_file(source)
    if hasattr(module, "metadata"):
        extra.update(module.metadata(source, options))
    result = ImportResult(fmt, source, output)
    if progress is not None:
        progress.follow(lambda: sum(result.counts.values()))
    meta = RecordingMetadata(source=f"import:{fmt}", extra=extra)
    decoder = _signal_decoder(options, meta)
    with RecordingWriter(output, meta, flush_interval_s=None) as writer:
        for item in module.read(source, options):
            if isinstance(item, JsonMessage):
                writer.write_json(item.topic, item.obj, item.t_ns, item.publish_ns)
            else:
                writer.write(item)
            if decoder is not None and isinstance(item, CanFrame):
                decoded = decoder.decode(item)
                if isinstance(decoded, tuple):
                    writer.write_can_signals(item, *decoded)
                    result.counts["CAN signal messages"] += 1
                elif decoded is not None:
                    writer.write_diagnostic(decoded)
                    result.problems.append(decoded.message)
            if isinstance(item, Diagnostic):
                (result.notes if item.kind in ("import_skipped", "import_note")
                 else result.problems).append(
                    item.message)
            result.counts[_kind(item)] += 1
            t = item.t_ns
            if result.start_ns is None or t < result.start_ns:
                result.start_ns = t
            if result.end_ns is None or t > result.end_ns:
                result.end_ns = t
        if not any(n for kind, n in result.counts.items() if kind != "diagnostics"):
            # nothing but rejections: no recording to trust, so not a success
            if source.is_file() and source.stat().st_size == 0:
                why = "the file is empty"
            elif result.problems:
                why = f"{len(result.problems)} input problems, the first: {result.problems[0]}"
            else:
                why = (result.notes or ["nothing in it is a record"])[0]
            raise TrasseError(f"{source}: no {fmt} data could be read ({why})")
    return result


def _signal_decoder(options: ImportOptions, meta: RecordingMetadata):
    """The logger's DBC decoder for ``options.profile`` (None without one), the profile
    recorded in ``meta`` so ``trasse match`` decodes the import with it by default. The log's
    buses are not known before it is read, so every bus is decoded (as ``vehicle.can_signals`` does
    when no recorded bus has the profile's bus name) unless ``--bus`` names the one."""
    profile = options.profile
    if profile is None:
        return None
    if profile.can is None:
        raise TrasseError(f"{profile.path or profile.name}: the profile has no [can] section, "
                          "so there is no DBC to decode the CAN frames with")
    from vehicle.can_signals import SignalDecoder
    from vehicle.recording import RecordingMetadata

    meta.vehicle_profile, meta.vehicle_profile_name = profile.text, profile.name
    meta.dbc_files = [RecordingMetadata.dbc_entry(profile.can.dbc_path)]
    return SignalDecoder(profile, [options.bus] if options.bus else [])


def anchor_ns(options: ImportOptions) -> int:
    """Host time of a log's zero for logs that only count from their own start."""
    if not options.date:
        return 0
    text = options.date.replace("Z", "+00:00")
    try:
        when = datetime.fromisoformat(text)
    except ValueError as exc:
        raise TrasseError(f"--date {options.date!r} is not an ISO 8601 date or time") from exc
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return round(when.timestamp() * 1e6) * 1000


def rejected(t_ns: int, source: Path, line: int | None, why: str, text: str = ""
             ) -> Diagnostic:
    """The diagnostic for one rejected piece of input, naming file and line."""
    where = f"{source}:{line}" if line is not None else str(source)
    snippet = f": {text[:80]!r}" if text else ""
    return Diagnostic(t_ns, f"import:{source.name}", "import_rejected", f"{where}: {why}{snippet}",
                      {"file": str(source), "line": line})


def by_time(*streams: Iterator[Any]) -> Iterator[Any]:
    """Merge per-sensor streams that are each in time order into one (stable)."""
    import heapq

    return heapq.merge(*streams, key=lambda item: item.t_ns)
