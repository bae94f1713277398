"""Where matched positions go: ``/match/position`` in MCAP, CSV, GeoJSON, the route list.

The MCAP output also carries Foxglove's well-known map messages (:class:`MapTopics`), so
Foxglove's Map panel draws what was matched without knowing trasse's schemas: ``/match/fix``
(``foxglove.LocationFix``) for every epoch and ``/match/route`` (``foxglove.GeoJSON``: the
matched route and the candidate roads near the car) every few seconds of host time and at the
end.

Each sink streams (constant memory however long the drive) into a temporary file beside its
target, renamed into place only when the run succeeded (``close``/``commit``); after a failure
``abort`` leaves an earlier output byte-identical (:mod:`vehicle.safe_output`). The CSV columns
are fixed: ``t_ns,lat,lon,way_id,s_m,along_sigma_m,method,p,confidence,decided,edge_id,
heading_deg`` (the last two added later, at the end, so older readers keep their columns);
the GeoJSON's point properties are the same fields with the same values.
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

from matcher.online.alternatives import shortest_connection
from vehicle import layout
from vehicle.foxglove_messages import RoadLine, matched_fix, route_geojson
from vehicle.recording import RecordingMetadata, RecordingWriter
from vehicle.records import Diagnostic, MatchedPosition
from vehicle.safe_output import PendingOutput

__all__ = ["CROSS_SIGMA_M", "CSV_COLUMNS", "CsvSink", "GeoJsonSink", "MapTopics", "MatchSink",
           "McapSink", "RouteFile", "match_row"]

CSV_COLUMNS = ("t_ns", "lat", "lon", "way_id", "s_m", "along_sigma_m", "method", "p",
               "confidence", "decided", "edge_id", "heading_deg")

#: σ across the road of a matched position (m). The matcher places the car on its driven lane
#: (``lane_offset_m`` right of a two-way road's centreline) and estimates only the along-track
#: σ (§6.1); across the road the car is anywhere in a 3.5 m lane, whose uniform distribution
#: has σ = 3.5 / √12 ≈ 1.0 m. The map's own digitising error is not in it.
CROSS_SIGMA_M = 1.0
#: ``/match/route`` at most this often (host time): the route so far changes slowly
ROUTE_INTERVAL_S = 5.0
#: candidate roads drawn around the car: the edges within this radius
CANDIDATE_RADIUS_M = 60.0
#: the periodic ``/match/route`` carries the last this many metres of the route (the message
#: at the end carries all of it), so a long drive does not repeat its whole route every 5 s
ROUTE_TAIL_M = 2000.0
#: longest detour searched to join two matched edges an epoch spacing skipped over
_GAP_MAX_M = 400.0


def match_row(m: MatchedPosition) -> tuple[Any, ...]:
    """One matched epoch as :data:`CSV_COLUMNS`, typed (``None`` where unknown); the CSV
    writes these values as text, the GeoJSON as JSON, so the two carry the same fields."""
    return (m.t_ns, round(m.lat, 8), round(m.lon, 8), m.way_id, round(m.s_m, 3),
            round(m.along_sigma_m, 3), m.method, round(m.p, 4), round(m.confidence, 3),
            m.decided, m.edge_id, None if m.heading_deg is None else round(m.heading_deg, 2))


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


class MapTopics:
    """Foxglove's map messages of a match output into ``writer``: ``/match/fix`` for every
    epoch (covariance from ``along_sigma_m`` and ``cross_sigma_m``), ``/match/route`` every
    ``interval_s`` of host time and once more on :meth:`close`.

    The route is the edges of the decided epochs in the order they reached them, the edges an
    epoch spacing skipped joined by the shortest legal connection; the candidate roads are the
    map's edges within :data:`CANDIDATE_RADIUS_M` of the car. Without a map
    (:meth:`attach_map` never called) only ``/match/fix`` is written. The daemon's companion
    file can use this class on its own writer."""

    def __init__(self, writer: RecordingWriter, net: Any = None, *,
                 cross_sigma_m: float = CROSS_SIGMA_M, interval_s: float = ROUTE_INTERVAL_S
                 ) -> None:
        self._writer = writer
        self.net = net
        self.cross_sigma_m = cross_sigma_m
        self._interval_ns = int(interval_s * 1e9)
        self._next_route_ns: int | None = None
        self._route: list[int] = []
        self._lines: dict[int, RoadLine] = {}
        self._last: MatchedPosition | None = None
        self.routes_written = 0

    def attach_map(self, net: Any) -> None:
        """The road network the edge ids refer to (needed for ``/match/route``)."""
        self.net = net

    def write(self, m: MatchedPosition) -> None:
        if m.t_ns < 0:
            return  # Foxglove time is unsigned; only a synthetic test drive starts before 1970
        self._writer.write_json(layout.MATCH_FIX_TOPIC, matched_fix(m, self.cross_sigma_m),
                                m.t_ns)
        self._last = m
        if self.net is None or m.edge_id is None:
            return
        if m.decided:  # the route holds what the matcher committed to; doubt shows as candidates
            self._extend_route(int(m.edge_id))
        if self._next_route_ns is None or m.t_ns >= self._next_route_ns:
            self._next_route_ns = m.t_ns + self._interval_ns
            self._write_route(m, self._route_tail(), self._candidates(m))

    def close(self) -> None:
        """The whole matched route, at the last epoch's time."""
        if self.net is not None and self._route and self._last is not None:
            self._write_route(self._last, self._route, [])

    def _extend_route(self, edge: int) -> None:
        route, net = self._route, self.net
        if route and route[-1] == edge:
            return
        if route and int(net.edge_reverse[route[-1]]) == edge:
            route.pop()  # the direction was in doubt, not a U-turn on the road
        recent = route[-16:]
        if edge in recent:  # a later fit moved the car back along its route
            del route[len(route) - len(recent) + recent.index(edge) + 1:]
            return
        if route and int(net.edge_to[route[-1]]) != int(net.edge_from[edge]):
            if int(net.edge_to[edge]) == int(net.edge_from[route[-1]]):
                return  # a later fit moved the car back onto the edge before: keep the route
            route.extend(shortest_connection(net, route[-1], edge, _GAP_MAX_M))
        route.append(edge)

    def _route_tail(self) -> list[int]:
        total, k = 0.0, len(self._route)
        while k > 0 and total < ROUTE_TAIL_M:
            k -= 1
            total += float(self.net.edge_length[self._route[k]])
        return self._route[k:]

    def _candidates(self, m: MatchedPosition) -> list[int]:
        """Edges near the car (one direction of each two-way road), not on the route drawn."""
        net = self.net
        x, y = net.projection.to_xy(m.lon, m.lat)
        hits = net.index.query(float(x), float(y), CANDIDATE_RADIUS_M)
        on_route = set(self._route[-64:])
        out = []
        for e in (int(e) for e in hits.edge):
            rev = int(net.edge_reverse[e])
            if e in on_route or rev in on_route or (rev >= 0 and rev < e):
                continue
            out.append(e)
        return out

    def _line(self, e: int) -> RoadLine:
        line = self._lines.get(e)
        if line is None:
            xy = self.net.edge_geometry(e)
            lon, lat = self.net.projection.to_lonlat(xy[:, 0], xy[:, 1])
            line = RoadLine(list(zip(lat.tolist(), lon.tolist(), strict=True)), edge_id=e,
                            way_id=int(self.net.edge_way_id[e]))
            if len(self._lines) > 20_000:  # bounded memory on a long drive
                self._lines.clear()
            self._lines[e] = line
        return line

    def _write_route(self, m: MatchedPosition, route: list[int], near: list[int]) -> None:
        self._writer.write_json(layout.MATCH_ROUTE_TOPIC,
                                route_geojson([self._line(e) for e in route],
                                              [self._line(e) for e in near]), m.t_ns)
        self.routes_written += 1


class McapSink(_FileSink):
    """``/match/position`` and ``/diagnostics`` (rejected fixes, relocalisations) in MCAP,
    with Foxglove's ``/match/fix`` and ``/match/route`` beside them (:class:`MapTopics`)."""

    what = "match recording"

    def __init__(self, path: str | Path, metadata: RecordingMetadata | None = None, *,
                 inputs: Iterable[str | Path] = (), replace: bool = False, net: Any = None,
                 cross_sigma_m: float = CROSS_SIGMA_M) -> None:
        super().__init__(path, inputs=inputs, replace=replace)
        self._writer = RecordingWriter(self._pending.path,
                                       metadata or RecordingMetadata(source="matcher"),
                                       replace=True)  # its own fresh temporary name
        self.map_topics = MapTopics(self._writer, net, cross_sigma_m=cross_sigma_m)

    def attach_map(self, net: Any) -> None:
        """The road network of the match (``/match/route`` draws its edges)."""
        self.map_topics.attach_map(net)

    def write(self, match: MatchedPosition) -> None:
        self._writer.write_match(match)
        self.map_topics.write(match)

    def diagnostic(self, diag: Diagnostic) -> None:
        self._writer.write_diagnostic(diag)

    def _finish(self) -> None:
        self.map_topics.close()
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
                            f"{m.confidence:.3f}", int(m.decided),
                            "" if m.edge_id is None else m.edge_id,
                            "" if m.heading_deg is None else f"{m.heading_deg:.2f}"))


class GeoJsonSink(_TextSink):
    """A FeatureCollection of Point features, one per epoch, written as it goes; the
    properties are the CSV's columns (:func:`match_row`)."""

    what = "GeoJSON"

    def __init__(self, path: str | Path, **options: Any) -> None:
        super().__init__(path, **options)
        self._file.write('{"type":"FeatureCollection","features":[\n')
        self._first = True

    def write(self, m: MatchedPosition) -> None:
        feature = {
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": [round(m.lon, 8), round(m.lat, 8)]},
            "properties": dict(zip(CSV_COLUMNS, match_row(m), strict=True)),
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
