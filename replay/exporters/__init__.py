"""Exporters: a trasse recording → candump, ASC, BLF (CAN) or GPX, GeoJSON (tracks).

One module per kind, one table (python-can's pattern). Input is read through
:func:`replay.reader.iter_timed`, so a rotated set is exported as one file in host-time order
and a damaged recording exports everything readable (the result says what was lost).
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from vehicle.errors import TrasseError
from vehicle.safe_output import atomic_path

if TYPE_CHECKING:  # the reader (numpy, mcap) loads with an export, not for --help
    from replay.reader import ReplayReport
    from vehicle.progress import Progress

#: format -> (module, one-line help)
EXPORTERS: dict[str, tuple[str, str]] = {
    "candump": ("replay.exporters.can_logs", "can-utils candump -l log"),
    "asc": ("replay.exporters.can_logs", "Vector ASC log (python-can writer)"),
    "blf": ("replay.exporters.can_logs", "Vector BLF binary log (python-can writer)"),
    "mdf4": ("replay.exporters.mdf4", "ASAM MDF4 (.mf4) CAN bus logging (python-can, asammdf)"),
    "gpx": ("replay.exporters.tracks", "GPX 1.1 tracks: GNSS fixes and matched positions"),
    "geojson": ("replay.exporters.tracks", "GeoJSON LineStrings: fixes and matched positions"),
}


def _no_damage() -> ReplayReport:
    from replay.reader import ReplayReport

    return ReplayReport()


@dataclass
class ExportResult:
    fmt: str
    output: Path
    written: int = 0
    details: list[str] = field(default_factory=list)  # e.g. "track /gnss/x/fix: 579 points"
    report: ReplayReport = field(default_factory=_no_damage)

    def summary(self) -> str:
        lines = [f"exported {self.written} items to {self.output} ({self.fmt})"]
        lines.extend(f"  {d}" for d in self.details)
        if self.report.damaged:
            lines.append(self.report.summary())
        return "\n".join(lines)


def export_recording(fmt: str, paths: str | Path | Sequence[str | Path], output: str | Path,
                     topics: Iterable[str] | None = None, *,
                     replace_recordings: bool = False,
                     progress: Progress | None = None) -> ExportResult:
    """Write the recordings ``paths`` as ``fmt`` (see :data:`EXPORTERS`) to ``output``
    (an earlier export is replaced, an MCAP recording only with ``replace_recordings``);
    ``progress`` follows the messages read."""
    if fmt not in EXPORTERS:
        raise TrasseError(f"unknown export format {fmt!r}; known: {', '.join(EXPORTERS)}")
    module = importlib.import_module(EXPORTERS[fmt][0])
    result = ExportResult(fmt, Path(output))
    if progress is not None:
        progress.follow(lambda: result.report.messages)
    inputs = [paths] if isinstance(paths, str | Path) else list(paths)
    # written under a temporary name and renamed when complete: an export that fails (or is
    # interrupted) leaves an earlier file as it was, and never truncates one of its inputs
    with atomic_path(output, inputs=inputs, what=f"{fmt} export",
                     replace_recordings=replace_recordings) as tmp:
        module.export(fmt, paths, tmp, result, list(topics) if topics else None)
        if result.written == 0:
            # nothing to show for the run: never let an empty file replace an earlier export
            why = f" ({result.report.summary()})" if result.report.damaged else ""
            names = ", ".join(str(p) for p in inputs)
            raise TrasseError(f"{names}: nothing to export as {fmt}{why}")
    return result
