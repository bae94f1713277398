"""Kubicka et al. (IEEE IV 2015) map-matching benchmark tracks: ``N.track`` → GNSS fixes.

Lines are tab separated ``lon lat t`` — longitude first — with ``t`` in seconds from the
track's start (1 Hz, with gaps). The source is a folder ``N`` or the ``N.track`` file itself.
Host time is ``t`` (kept to the microsecond) after ``--date`` (``ImportOptions.date``, an ISO
time), since the benchmark publishes no absolute time: neither the track nor the dataset's
README has a date, so without ``--date`` the track starts at the Unix epoch and the import
says so.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

from replay.importers import ImportOptions, anchor_ns, rejected
from vehicle.errors import TrasseError
from vehicle.records import Diagnostic, FixQuality, GnssFix


def track_file(source: Path) -> Path:
    if source.is_dir():
        path = source / f"{source.name}.track"
        if not path.is_file():
            raise TrasseError(f"{source}: no {source.name}.track in this folder")
        return path
    return source


def metadata(source: Path, options: ImportOptions) -> dict[str, str]:
    return {"clock": "Kubicka track seconds" + (f" from {options.date}" if options.date
                                                else " since the Unix epoch"),
            "kubicka_track": track_file(source).stem}


def read(source: Path, options: ImportOptions) -> Iterator[GnssFix | Diagnostic]:
    path = track_file(source)
    anchor = anchor_ns(options)
    port = options.port or f"kubicka-{path.stem}"
    last_t = anchor
    undated = not options.date  # said once, at the first fix
    with open(path, encoding="ascii", errors="replace") as f:
        for number, raw in enumerate(f, 1):
            line = raw.strip()
            if not line:
                continue
            try:
                lon_text, lat_text, t_text = line.split()
                lon, lat = float(lon_text), float(lat_text)
                t_ns = anchor + round(float(t_text) * 1e6) * 1000
            except ValueError:
                yield rejected(last_t, path, number, "expected 'lon lat t'", line)
                continue
            if not (math.isfinite(lat) and math.isfinite(lon)
                    and -90 <= lat <= 90 and -180 <= lon <= 180):
                yield rejected(last_t, path, number, "coordinates out of range", line)
                continue
            last_t = t_ns
            if undated:
                undated = False
                yield Diagnostic(t_ns, f"import:{path.name}", "import_note",
                                 f"{path}: Kubicka tracks carry no date: times start at the Unix "
                                 "epoch (1970-01-01); give --date YYYY-MM-DDTHH:MM:SSZ to place "
                                 "the track", {"anchor": "unix epoch"})
            yield GnssFix(t_ns, port, lat, lon, FixQuality.GPS)
