"""Where matched positions go: ``/match/position`` in MCAP, CSV, GeoJSON, the route list.

Each sink streams (constant memory however long the drive) into a temporary file beside its
target, renamed into place only when the run succeeded (``close``/``commit``); after a failure
``abort`` leaves an earlier output byte-identical (:mod:`vehicle.safe_output`). The CSV columns
are fixed: ``t_ns,lat,lon,way_id,s_m,along_sigma_m,method,p,confidence,decided``.
The route file lists the matched edge ids in driving order, one per line — for a Kubicka map
the arc line numbers, directly comparable with ``N.route``.
"""

from __future__ import annotations

import contextlib
import csv
import json
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any, Protocol

from vehicle.recording import RecordingMetadata, RecordingWriter
from vehicle.records import Diagnostic, MatchedPosition
from vehicle.safe_output import PendingOutput

__all__ = ["CSV_COLUMNS", "CsvSink", "GeoJsonSink", "MatchSink", "McapSink", "RouteFile"]

CSV_COLUMNS = ("t_ns", "lat", "lon", "way_id", "s_m", "along_sigma_m", "method", "p",
               "confidence", "decided")


class MatchSink(Protocol):
    def write(self, match: MatchedPosition) -> None: ...
    def diagnostic(self, diag: Diagnostic) -> None: ...
    def close(self) -> None: ...


class _FileSink:
    """A sink's file life cycle: written under a temporary name (:class:`PendingOutput`),
    completed by :meth:`finish`, renamed onto its name by :meth:`commit`; :meth:`abort` after
    a failed run leaves an earlier file byte-identical. ``close`` = finish + commit."""

    what = "output"

    def __init__(self, path: str | Path, *, inputs: Iterable[str | Path] = (),
                 replace: bool = True, replace_recordings: bool = True) -> None:
        self._pending = PendingOutput(path, inputs=inputs, replace=replace, what=self.what,
                                      replace_recordings=replace_recordings)
        self._finished = False

    @property
    def path(self) -> Path:
        """Where the output goes (it appears there on :meth:`commit`)."""
        return self._pending.target

    def _finish(self) -> None:
        raise NotImplementedError

    def _drop(self) -> None:
        """Close the temporary file without finishing it (after a failure)."""

    def finish(self) -> None:
        if not self._finished:
            self._finished = True
            self._finish()

    def commit(self) -> Path:
        return self._pending.commit()

    def close(self) -> None:
        try:
            self.finish()
        except BaseException as exc:
            explained = self.abort(exc)
            if explained is exc:
                raise
            raise explained from None
        self.commit()

    def abort(self, exc: BaseException | None = None) -> BaseException | None:
        """Drop the unfinished output (an earlier file stays as it was); returns ``exc``
        explained (a failed write of this sink's file named after the file)."""
        if not self._finished:
            self._finished = True
            with contextlib.suppress(Exception):
                self._drop()
        self._pending.discard()
        return self._pending.explain(exc)


class McapSink(_FileSink):
    """``/match/position`` and ``/diagnostics`` (rejected fixes, relocalisations) in MCAP."""

    what = "match recording"

    def __init__(self, path: str | Path, metadata: RecordingMetadata | None = None, *,
                 inputs: Iterable[str | Path] = (), replace: bool = False) -> None:
        super().__init__(path, inputs=inputs, replace=replace)
        self._writer = RecordingWriter(self._pending.path,
                                       metadata or RecordingMetadata(source="matcher"),
                                       replace=True)  # its own fresh temporary name

    def write(self, match: MatchedPosition) -> None:
        self._writer.write_match(match)

    def diagnostic(self, diag: Diagnostic) -> None:
        self._writer.write_diagnostic(diag)

    def _finish(self) -> None:
        self._writer.close()

    def _drop(self) -> None:
        self._writer.abandon()


class _TextSink(_FileSink):
    """A text file of matched positions (no diagnostics), opened under its temporary name."""

    def __init__(self, path: str | Path, *, inputs: Iterable[str | Path] = (),
                 replace_recordings: bool = True) -> None:
        super().__init__(path, inputs=inputs, replace_recordings=replace_recordings)
        self._file: IO[str] = open(self._pending.path, "w", newline="",  # noqa: SIM115
                                   encoding="utf-8")

    def diagnostic(self, diag: Diagnostic) -> None:
        pass

    def _finish(self) -> None:
        self._file.close()

    def _drop(self) -> None:
        self._file.close()


class CsvSink(_TextSink):
    what = "CSV"

    def __init__(self, path: str | Path, **options: Any) -> None:
        super().__init__(path, **options)
        self._csv = csv.writer(self._file)
        self._csv.writerow(CSV_COLUMNS)

    def write(self, m: MatchedPosition) -> None:
        self._csv.writerow((m.t_ns, f"{m.lat:.8f}", f"{m.lon:.8f}",
                            "" if m.way_id is None else m.way_id, f"{m.s_m:.3f}",
                            f"{m.along_sigma_m:.3f}", m.method, f"{m.p:.4f}",
                            f"{m.confidence:.3f}", int(m.decided)))


class GeoJsonSink(_TextSink):
    """A FeatureCollection of Point features, one per epoch, written as it goes."""

    what = "GeoJSON"

    def __init__(self, path: str | Path, **options: Any) -> None:
        super().__init__(path, **options)
        self._file.write('{"type":"FeatureCollection","features":[\n')
        self._first = True

    def write(self, m: MatchedPosition) -> None:
        feature = {
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": [round(m.lon, 8), round(m.lat, 8)]},
            "properties": {"t_ns": m.t_ns, "way_id": m.way_id, "edge_id": m.edge_id,
                           "s_m": round(m.s_m, 3), "along_sigma_m": round(m.along_sigma_m, 3),
                           "method": m.method, "p": round(m.p, 4),
                           "confidence": round(m.confidence, 3), "decided": m.decided},
        }
        self._file.write(("" if self._first else ",\n") + json.dumps(feature,
                                                                     separators=(",", ":")))
        self._first = False

    def _finish(self) -> None:
        self._file.write("\n]}\n")
        self._file.close()


class RouteFile(_FileSink):
    """The matched edge ids in driving order, one per line; known only at the end, so it is
    written by :meth:`set_route` before :meth:`commit`."""

    what = "route list"

    def __init__(self, path: str | Path, *, inputs: Iterable[str | Path] = (),
                 replace_recordings: bool = True) -> None:
        super().__init__(path, inputs=inputs, replace_recordings=replace_recordings)
        self._edges: list[int] = []

    def set_route(self, edges: Iterable[int]) -> None:
        self._edges = list(edges)

    def write(self, match: MatchedPosition) -> None:
        pass

    def diagnostic(self, diag: Diagnostic) -> None:
        pass

    def _finish(self) -> None:
        self._pending.path.write_text("".join(f"{e}\n" for e in self._edges), encoding="utf-8")
