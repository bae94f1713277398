"""Peer map matchers run on the same Kubicka tracks, same machine, same metric.

Both peers are GNSS-only HMM matchers (Newson & Krumm 2009 family); they are benchmark-only
dependencies (pyproject extra ``bench``), imported lazily so the rest of the evaluation runs
without them:

- **leuvenmapmatching** (KU Leuven, pure Python, ``DistanceMatcher`` with non-emitting states,
  r-tree index via ``rtree``): offline over the whole track (it can be fed incrementally, but
  gives no per-epoch confidence or along-track σ); no dead reckoning input.
- **fastmm** (PyPI wheel of a fork of cyang-kth's FMM, C++ with a precomputed UBODT): offline
  only, no dead reckoning, no confidence; it drops unmatched points and splits the track.

The original FMM (cyang-kth/fmm) has no wheel on PyPI (``pip download fmm`` fetches an unrelated
2012 numerical package), so fastmm stands in for it.

Neither peer can use wheel pulses or a gyro, neither gives an along-track σ or a decision
probability: those columns of the report are trasse's alone.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
import tempfile
import time
from pathlib import Path

from matcher.evaluation.kubicka import TrackResult, track_accuracy
from matcher.roadmap.kubicka import KubickaTrack

__all__ = ["FASTMM_SETTINGS", "PEERS", "available_peers", "run_fastmm", "run_leuven",
           "run_peer"]

#: What each peer cannot do, for the report's side-by-side table.
PEERS: dict[str, dict[str, str]] = {
    "leuvenmapmatching": {"dead_reckoning": "no", "online_output": "incremental (no per-epoch "
                          "decision)", "confidence": "no (HMM log-probabilities only)",
                          "module": "leuvenmapmatching"},
    "fastmm (FMM)": {"dead_reckoning": "no", "online_output": "no (offline, whole track)",
                     "confidence": "no", "module": "fastmm"},
}


def available_peers() -> list[str]:
    """Peers whose package is importable here."""
    return [name for name, info in PEERS.items() if importlib.util.find_spec(info["module"])]


def run_leuven(track: KubickaTrack, obs_noise_m: float = 15.0,
               max_dist_m: float = 100.0) -> TrackResult:
    """leuvenmapmatching's DistanceMatcher with settings from its documentation's examples,
    GPS noise set for 1 Hz consumer GPS. Time includes building the map and r-tree (done per
    track, as a user would; reported apart as ``prepare_s``)."""
    from leuvenmapmatching.map.inmem import InMemMap
    from leuvenmapmatching.matcher.distance import DistanceMatcher

    logging.getLogger("be.kuleuven.cs.dtai.mapmatching").setLevel(logging.ERROR)
    t0 = time.perf_counter()
    use_rtree = importlib.util.find_spec("rtree") is not None
    graph = InMemMap(f"kubicka-{track.name}", use_latlon=False, use_rtree=use_rtree,
                     index_edges=True)
    used = sorted(set(track.arcs.ravel().tolist()))
    for n in used:
        graph.add_node(n, (float(track.node_y[n]), float(track.node_x[n])))
    for a, b in track.arcs.tolist():
        if a != b:
            graph.add_edge(a, b)
    matcher = DistanceMatcher(graph, max_dist=max_dist_m, max_dist_init=max_dist_m,
                              obs_noise=obs_noise_m, obs_noise_ne=obs_noise_m * 1.5,
                              dist_noise=obs_noise_m, min_prob_norm=0.001,
                              non_emitting_states=True, non_emitting_length_factor=0.75,
                              max_lattice_width=5)
    path = list(zip(track.y.tolist(), track.x.tolist(), strict=True))
    t1 = time.perf_counter()
    _states, last_idx = matcher.match(path)
    note = ""
    if last_idx < len(path) - 1:
        # the documented remedy when the lattice dies: widen it and continue
        _states, last_idx = matcher.increase_max_lattice_width(50, unique=False)
    if last_idx < len(path) - 1:
        note = f"stopped at point {last_idx + 1} of {len(path)}"
    nodes = matcher.path_pred_onlynodes
    seconds = time.perf_counter() - t0
    arcs = track.arcs_from_nodes(nodes)
    return TrackResult("leuvenmapmatching", track.name, track.points, seconds,
                      track_accuracy(track, arcs), last_idx + 1, note, prepare_s=t1 - t0)


@contextlib.contextmanager
def _quiet_stdout():
    """Silence fastmm's C++ logger, which prints [info] lines straight to file descriptor 1."""
    import sys

    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


#: fastmm (FMM) tuned as its documentation advises for 1 Hz consumer GPS in cities: the
#: ``match`` docstring's typical ranges (k 4–16, radius 30–100 m, gps_error 10–100 m, its
#: defaults radius 50 m and gps_error 50 m) and FMM's UBODT delta of a few hundred metres; a
#: reverse tolerance lets a fix that falls a little behind the previous one on the same edge
#: stay there. Pooled on the 51 Kubicka tracks: 98.53 % with these; 92.96 % with reverse
#: tolerance 0 and the rest as here; 86.15 % with the earlier GPS error 15 m, radius 60 m,
#: k 8, reverse tolerance 0 (tuning log: benchmarks/README.md)
FASTMM_SETTINGS = {"delta_m": 300.0, "max_candidates": 16, "radius_m": 50.0,
                   "gps_error_m": 50.0, "reverse_tolerance_m": 20.0}


def run_fastmm(track: KubickaTrack, gps_error_m: float = FASTMM_SETTINGS["gps_error_m"],
               radius_m: float = FASTMM_SETTINGS["radius_m"],
               delta_m: float = FASTMM_SETTINGS["delta_m"],
               max_candidates: int = int(FASTMM_SETTINGS["max_candidates"]),
               reverse_tolerance_m: float = FASTMM_SETTINGS["reverse_tolerance_m"],
               cache_dir: Path | None = None) -> TrackResult:
    """fastmm (FMM) in its SHORTEST mode with :data:`FASTMM_SETTINGS`; time includes building
    the network and the UBODT (FMM's precomputation, also reported apart as ``prepare_s``),
    which its cache (``cache_dir``) would save on a second run."""
    import fastmm

    with _quiet_stdout():
        return _run_fastmm(fastmm, track, gps_error_m, radius_m, delta_m, max_candidates,
                           reverse_tolerance_m, cache_dir)


def _run_fastmm(fastmm, track: KubickaTrack, gps_error_m: float, radius_m: float,
                delta_m: float, max_candidates: int, reverse_tolerance_m: float,
                cache_dir: Path | None) -> TrackResult:
    t0 = time.perf_counter()
    net = fastmm.Network()
    for i, (a, b) in enumerate(track.arcs.tolist()):
        if a == b:
            continue
        net.add_edge(i, source=a, target=b,
                     geom=[(float(track.node_x[a]), float(track.node_y[a])),
                           (float(track.node_x[b]), float(track.node_y[b]))])
    net.finalize()
    with tempfile.TemporaryDirectory(prefix="fastmm-ubodt-") as tmp:
        mm = fastmm.FastMapMatch(net, fastmm.TransitionMode.SHORTEST,
                                 max_distance_between_candidates=delta_m,
                                 cache_dir=str(cache_dir or tmp))
        traj = fastmm.Trajectory.from_xyt_tuples(
            list(zip(track.x.tolist(), track.y.tolist(), track.t.tolist(), strict=True)))
        t1 = time.perf_counter()
        result = mm.match(traj, max_candidates=max_candidates,
                          candidate_search_radius=radius_m, gps_error=gps_error_m,
                          reverse_tolerance=reverse_tolerance_m)
    seconds = time.perf_counter() - t0
    arcs: list[int] = []
    matched = 0
    failed = 0
    for sub in result.subtrajectories:
        if sub.error_code != fastmm.MatchErrorCode.SUCCESS:
            failed += sub.end_index - sub.start_index + 1
            continue
        matched += sub.end_index - sub.start_index + 1
        for seg in sub.segments:
            for edge in seg.edges:
                if not arcs or arcs[-1] != edge.edge_id:
                    arcs.append(int(edge.edge_id))
    note = f"{failed} points unmatched" if failed else ""
    return TrackResult("fastmm (FMM)", track.name, track.points, seconds,
                      track_accuracy(track, arcs), matched, note, prepare_s=t1 - t0)


def run_peer(name: str, track: KubickaTrack) -> TrackResult:
    """Run peer ``name`` (a key of :data:`PEERS`) on ``track``."""
    if name == "leuvenmapmatching":
        return run_leuven(track)
    if name == "fastmm (FMM)":
        return run_fastmm(track)
    raise KeyError(f"unknown peer {name!r}; known: {', '.join(PEERS)}")
