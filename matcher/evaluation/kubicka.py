"""The Kubicka et al. (2015) map-matching benchmark: real 1 Hz GPS tracks with their own road
network and a hand-corrected true route (a folder of tracks; every function takes it as
``root``: ``trasse eval --data DIR`` reads ``DIR/kubicka``).

Files per track ``N`` (tab separated, longitude first): ``N.track`` lon lat t, ``N.nodes`` lon
lat (id = line number), ``N.arcs`` from to (directed; id = line number), ``N.route`` true arc ids
in driving order. Everything is projected once into a local metric plane (a
:class:`~matcher.roadmap.projection.LocalProjection` centred on the track's first fix) so
matchers and metrics work in metres.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from matcher.evaluation.metrics import RouteAccuracy, route_accuracy
from matcher.roadmap.kubicka import KubickaTrack, load_kubicka_track

__all__ = [
    "TIME_FIELDS",
    "KubickaTrack",
    "TrackResult",
    "list_tracks",
    "load_track",
    "run_kubicka",
    "summarize_kubicka",
    "track_accuracy",
]


#: the keys of a track row and of a summary that are times (measurements, not results: they
#: differ from run to run and between a serial and a parallel evaluation)
TIME_FIELDS = ("seconds", "points_per_s", "prepare_s", "match_s", "match_points_per_s")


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


def track_accuracy(track: KubickaTrack, matched_arcs: list[int]) -> RouteAccuracy:
    """Route accuracy of a matched arc sequence against the track's true route, duplicate arcs
    (same end nodes) merged (:meth:`KubickaTrack.canonical`)."""
    lengths = dict(enumerate(track.arc_length_m.tolist()))
    return route_accuracy(track.canonical(track.route), track.canonical(matched_arcs), lengths)


@dataclass(frozen=True)
class TrackResult:
    """One matcher on one track: the accuracy of its matched arcs and the time it took, in all
    (``seconds``) and of that the one-time preparation of its map structures (``prepare_s``:
    map load and index, FMM's UBODT), which a daemon or a batch worker does once per map."""

    matcher: str
    track: str
    points: int
    seconds: float
    accuracy: RouteAccuracy
    matched_points: int
    note: str = ""
    prepare_s: float = 0.0

    @property
    def points_per_s(self) -> float:
        return self.points / self.seconds if self.seconds > 0 else float("nan")

    @property
    def match_s(self) -> float:
        """Matching time alone (without the preparation)."""
        return self.seconds - self.prepare_s

    def as_dict(self) -> dict[str, object]:
        return {"matcher": self.matcher, "track": self.track, "points": self.points,
                "seconds": self.seconds, "points_per_s": self.points_per_s,
                "prepare_s": self.prepare_s, "match_s": self.match_s,
                "matched_points": self.matched_points, "note": self.note,
                **self.accuracy.as_dict()}


def load_track(name: str, root: Path) -> KubickaTrack:
    """Load track ``name`` (e.g. ``"00000017"``) from the folder ``root``
    (:func:`matcher.roadmap.kubicka.load_kubicka_track`)."""
    return load_kubicka_track(Path(root) / name)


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
    98.7 %), the mean and the worst per-track accuracy, and points per second overall and of
    the matching alone (``match_points_per_s``, the preparation in ``prepare_s``)."""
    out: dict[str, dict[str, float]] = {}
    for label in dict.fromkeys(str(r["matcher"]) for r in rows):
        mine = [r for r in rows if r["matcher"] == label]
        pooled = RouteAccuracy(sum(float(r["true_length_m"]) for r in mine),
                               sum(float(r["added_m"]) for r in mine),
                               sum(float(r["removed_m"]) for r in mine),
                               sum(float(r["correct_m"]) for r in mine))
        acc = np.array([float(r["accuracy"]) for r in mine])
        seconds = sum(float(r["seconds"]) for r in mine)
        # (rows from before the preparation was timed apart count as all matching)
        match_s = sum(float(r.get("match_s", r["seconds"])) for r in mine)
        points = sum(int(r["points"]) for r in mine)  # type: ignore[call-overload]
        out[label] = {"tracks": len(mine), "points": points, "seconds": seconds,
                      "pooled_accuracy": pooled.accuracy,
                      "pooled_correct_fraction": pooled.correct_fraction,
                      "mean_accuracy": float(acc.mean()), "median_accuracy": float(np.median(acc)),
                      "worst_accuracy": float(acc.min()),
                      "tracks_above_95": int((acc >= 0.95).sum()),
                      "points_per_s": points / seconds if seconds > 0 else float("nan"),
                      "prepare_s": seconds - match_s, "match_s": match_s,
                      "match_points_per_s": points / match_s if match_s > 0 else float("nan")}
    return out


def run_trasse(track: KubickaTrack, root: Path) -> TrackResult:
    """trasse's online matcher on a Kubicka track, GNSS only (no CAN: the coordinate method).

    The fixes are fed one by one, as in the car (online: every epoch is output as it comes);
    the matched route is the engine's final edge history. Kubicka arc ids are the edge ids of
    :func:`matcher.roadmap.kubicka.load_kubicka`. The time includes loading and indexing the
    map, which is also reported apart (``prepare_s``: once per map in a daemon or a worker);
    the fixes are made from the track's columns before the clock starts (in the car they
    arrive as records).
    """
    import time

    from matcher.online.engine import OnlineMatcher
    from matcher.roadmap import load_map
    from vehicle.records import FixQuality, GnssFix

    fixes = [GnssFix(t_ns=(t_ns := round(t * 1e9)), port="kubicka", lat=la, lon=lo,
                     quality=FixQuality.GPS, utc_ns=t_ns, satellites=8, hdop=1.0, mode=3)
             for t, la, lo in zip(track.t.tolist(), track.lat.tolist(), track.lon.tolist(),
                                  strict=True)]
    t0 = time.perf_counter()
    net = load_map(Path(root) / track.name)
    net.index  # noqa: B018 (built here, not at the first fix)
    t1 = time.perf_counter()
    engine = OnlineMatcher(net)
    outputs = 0
    for fix in fixes:
        outputs += len(engine.feed(fix))
    arcs = engine.route()
    seconds = time.perf_counter() - t0
    return TrackResult("trasse (GNSS only)", track.name, track.points, seconds,
                       track_accuracy(track, arcs), outputs, prepare_s=t1 - t0)
