"""The Kubicka et al. (2015) map-matching benchmark: real 1 Hz GPS tracks with their own road
network and a hand-corrected true route (a folder of tracks; every function takes it as
``root``: ``trasse eval --data DIR`` reads ``DIR/kubicka``).

Files per track ``N`` (tab separated, longitude first): ``N.track`` lon lat t, ``N.nodes`` lon
lat (id = line number), ``N.arcs`` from to (directed; id = line number), ``N.route`` true arc ids
in driving order. Everything is projected once into a local metric plane
(:class:`~matcher.evaluation.metrics.LocalFrame` around the track's first fix) so matchers and
metrics work in metres.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from matcher.evaluation.metrics import LocalFrame, RouteAccuracy, route_accuracy
from vehicle.errors import TrasseError

__all__ = [
    "KubickaTrack",
    "TrackResult",
    "list_tracks",
    "load_track",
    "run_kubicka",
    "summarize_kubicka",
]


def list_tracks(root: Path) -> list[str]:
    """Names of the complete tracks under ``root`` (folders with all four files), sorted;
    none when ``root`` is not a folder."""
    root = Path(root)
    if not root.is_dir():
        return []
    names = []
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        if all((d / f"{d.name}.{ext}").is_file() for ext in ("track", "nodes", "arcs", "route")):
            names.append(d.name)
    return names


def _read_table(path: Path, columns: int, dtype: type) -> NDArray:
    """Whitespace table with a fixed column count; errors name the file and line."""
    rows = []
    with path.open() as f:
        for lineno, line in enumerate(f, 1):
            parts = line.split()
            if not parts:
                continue
            if len(parts) < columns:
                raise TrasseError(f"{path}:{lineno}: expected {columns} columns, got {line!r}")
            try:
                rows.append([dtype(p) for p in parts[:columns]])
            except ValueError as exc:
                raise TrasseError(f"{path}:{lineno}: {exc}") from None
    return np.array(rows, dtype=dtype).reshape(-1, columns)


@dataclass(frozen=True)
class KubickaTrack:
    """One benchmark track in a local metric frame (x east, y north, metres)."""

    name: str
    frame: LocalFrame = field(repr=False)
    t_s: NDArray[np.float64] = field(repr=False)
    x: NDArray[np.float64] = field(repr=False)
    y: NDArray[np.float64] = field(repr=False)
    node_x: NDArray[np.float64] = field(repr=False)
    node_y: NDArray[np.float64] = field(repr=False)
    arcs: NDArray[np.int64] = field(repr=False)  # (n, 2) from, to node ids
    route: NDArray[np.int64] = field(repr=False)  # true arc ids in driving order

    @cached_property
    def arc_length_m(self) -> NDArray[np.float64]:
        a, b = self.arcs[:, 0], self.arcs[:, 1]
        return np.hypot(self.node_x[b] - self.node_x[a], self.node_y[b] - self.node_y[a])

    @cached_property
    def arc_key(self) -> dict[tuple[int, int], int]:
        """(from, to) → first arc id with these end nodes (duplicate arcs collapse onto it)."""
        keys: dict[tuple[int, int], int] = {}
        for i, (a, b) in enumerate(self.arcs.tolist()):
            keys.setdefault((a, b), i)
        return keys

    def canonical(self, arc_ids: list[int] | NDArray[np.int64]) -> list[int]:
        """Arc ids with duplicates (same end nodes) replaced by the first such arc, so a match on
        a duplicate of a true arc counts as correct."""
        return [self.arc_key[(int(self.arcs[a, 0]), int(self.arcs[a, 1]))] for a in arc_ids]

    def arcs_from_nodes(self, nodes: list[int]) -> list[int]:
        """Arc ids along a node path (consecutive duplicates dropped; unknown hops skipped)."""
        out = []
        prev = None
        for n in nodes:
            if prev is not None and n != prev:
                arc = self.arc_key.get((prev, n))
                if arc is not None:
                    out.append(arc)
            prev = n
        return out

    @property
    def points(self) -> int:
        return int(self.t_s.size)

    @property
    def route_length_m(self) -> float:
        return float(self.arc_length_m[self.route].sum())

    def accuracy_of(self, matched_arcs: list[int]) -> RouteAccuracy:
        """Route accuracy of a matched arc sequence against the true route."""
        lengths = dict(enumerate(self.arc_length_m.tolist()))
        return route_accuracy(self.canonical(self.route), self.canonical(matched_arcs), lengths)


@dataclass(frozen=True)
class TrackResult:
    """One matcher on one track: the accuracy of its matched arcs and the time it took."""

    matcher: str
    track: str
    points: int
    seconds: float
    accuracy: RouteAccuracy
    matched_points: int
    note: str = ""

    @property
    def points_per_s(self) -> float:
        return self.points / self.seconds if self.seconds > 0 else float("nan")

    def as_dict(self) -> dict[str, object]:
        return {"matcher": self.matcher, "track": self.track, "points": self.points,
                "seconds": self.seconds, "points_per_s": self.points_per_s,
                "matched_points": self.matched_points, "note": self.note,
                **self.accuracy.as_dict()}


def load_track(name: str, root: Path) -> KubickaTrack:
    """Load track ``name`` (e.g. ``"00000017"``) from the folder ``root``."""
    d = Path(root) / name
    track = _read_table(d / f"{name}.track", 3, float)
    nodes = _read_table(d / f"{name}.nodes", 2, float)
    arcs = _read_table(d / f"{name}.arcs", 2, int).astype(np.int64)
    route = _read_table(d / f"{name}.route", 1, int).astype(np.int64).ravel()
    if track.shape[0] < 2:
        raise TrasseError(f"{d / (name + '.track')}: fewer than two fixes")
    bad = (arcs < 0) | (arcs >= nodes.shape[0])
    if bad.any():
        line = int(np.flatnonzero(bad.any(axis=1))[0]) + 1
        raise TrasseError(f"{d / (name + '.arcs')}:{line}: node id out of range")
    if ((route < 0) | (route >= arcs.shape[0])).any():
        raise TrasseError(f"{d / (name + '.route')}: arc id out of range")
    frame = LocalFrame(track[0, 1], track[0, 0])
    x, y = frame.to_xy(track[:, 1], track[:, 0])
    nx, ny = frame.to_xy(nodes[:, 1], nodes[:, 0])
    return KubickaTrack(name, frame, track[:, 2], x, y, nx, ny, arcs, route)


def run_kubicka(names: list[str], matchers: dict[str, Callable[[KubickaTrack], object]],
                root: Path,
                progress: Callable[[str], None] | None = None) -> dict[str, object]:
    """Run every matcher on every named track; per-track rows and a pooled summary per matcher.

    A matcher is a callable ``track -> result`` whose result has ``as_dict()`` with ``accuracy``,
    ``true_length_m``, ``added_m``, ``removed_m``, ``points`` and ``seconds`` (e.g.
    :class:`matcher.evaluation.peers.PeerResult`). A matcher that raises on a track is recorded
    with the error and scored 0 on it, so one failure never hides the others' numbers.
    """
    rows: list[dict[str, object]] = []
    for name in names:
        track = load_track(name, root)
        for label, run in matchers.items():
            try:
                row = dict(run(track).as_dict())  # type: ignore[attr-defined]
            except Exception as exc:  # a peer's bug must not end the benchmark
                row = {"matcher": label, "track": name, "points": track.points, "seconds": 0.0,
                       "points_per_s": float("nan"), "accuracy": 0.0, "correct_fraction": 0.0,
                       "true_length_m": track.route_length_m, "added_m": 0.0,
                       "removed_m": track.route_length_m, "correct_m": 0.0,
                       "matched_points": 0, "note": f"failed: {exc!r}"[:200]}
            row["matcher"] = label
            rows.append(row)
            if progress:
                progress(f"kubicka {name} {label}: accuracy {float(row['accuracy']):.4f}, "
                         f"{float(row['seconds']):.2f} s")
    return {"tracks": rows, "summary": summarize_kubicka(rows)}


def summarize_kubicka(rows: list[dict[str, object]]) -> dict[str, dict[str, float]]:
    """Per matcher: route accuracy pooled over all tracks (length-weighted, as the published
    98.7 %), the mean and the worst per-track accuracy, and points per second overall."""
    out: dict[str, dict[str, float]] = {}
    for label in dict.fromkeys(str(r["matcher"]) for r in rows):
        mine = [r for r in rows if r["matcher"] == label]
        pooled = RouteAccuracy(sum(float(r["true_length_m"]) for r in mine),
                               sum(float(r["added_m"]) for r in mine),
                               sum(float(r["removed_m"]) for r in mine),
                               sum(float(r["correct_m"]) for r in mine))
        acc = np.array([float(r["accuracy"]) for r in mine])
        seconds = sum(float(r["seconds"]) for r in mine)
        points = sum(int(r["points"]) for r in mine)  # type: ignore[call-overload]
        out[label] = {"tracks": len(mine), "points": points, "seconds": seconds,
                      "pooled_accuracy": pooled.accuracy,
                      "pooled_correct_fraction": pooled.correct_fraction,
                      "mean_accuracy": float(acc.mean()), "median_accuracy": float(np.median(acc)),
                      "worst_accuracy": float(acc.min()),
                      "tracks_above_95": int((acc >= 0.95).sum()),
                      "points_per_s": points / seconds if seconds > 0 else float("nan")}
    return out


def run_trasse(track: KubickaTrack, root: Path) -> TrackResult:
    """trasse's online matcher on a Kubicka track, GNSS only (no CAN: the coordinate method).

    The fixes are fed one by one, as in the car (online: every epoch is output as it comes);
    the matched route is the engine's final edge history. Kubicka arc ids are the edge ids of
    :func:`matcher.roadmap.kubicka.load_kubicka`. Time includes loading and indexing the map.
    """
    import time

    from matcher.online.engine import OnlineMatcher
    from matcher.roadmap import load_map
    from vehicle.records import FixQuality, GnssFix

    root = Path(root)
    t0 = time.perf_counter()
    net = load_map(root / track.name)
    engine = OnlineMatcher(net)
    lat, lon = track.frame.to_latlon(track.x, track.y)
    outputs = 0
    for t, la, lo in zip(track.t_s.tolist(), lat.tolist(), lon.tolist(), strict=True):
        t_ns = round(t * 1e9)
        fix = GnssFix(t_ns=t_ns, port="kubicka", lat=la, lon=lo, quality=FixQuality.GPS,
                      utc_ns=t_ns, satellites=8, hdop=1.0, mode=3)
        outputs += len(engine.feed(fix))
    arcs = engine.route()
    seconds = time.perf_counter() - t0
    return TrackResult("trasse (GNSS only)", track.name, track.points, seconds,
                       track.accuracy_of(arcs), outputs)
