"""Simulated drives for the matcher benchmark and the truth-side measures it needs.

The benchmark judges the online matcher by targets stated on the *true* drive: the
along-track error "once two curves are in the window" counts curves on the ground-truth path
(:func:`truth_curves`, :func:`curves_in_window`), not the engine's own method label, and the
exclusion distance after junctions is pooled with unresolved junctions counted as failures
(:func:`exclusion_median`). Drives come from the simulator (the sensor scenarios of
:mod:`vehicle.simulator.scenarios`: cheap wheels and gyro, DGPS or SA-era GPS or none) on real
OSM extracts in ``../shared/data/osm`` and are written once per run as MCAP files
(:class:`DriveCache`), so every stage reads what the logger would have written. Every scenario
of one map and seed drives the same route. Drives without GNSS get a start position 10–20 m
off the true one (:func:`offset_start`); :func:`dual_carriageways` finds oneway pairs in a map,
:func:`dual_carriageway_case` drives one and :func:`carriageway_scores` scores the drive.
"""

from __future__ import annotations

import fcntl
import pickle
from contextlib import contextmanager
from dataclasses import dataclass, replace
from itertools import pairwise
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import savgol_filter

from vehicle.errors import UsageError
from vehicle.safe_output import atomic_open, atomic_path

REPO = Path(__file__).resolve().parent.parent
DATA = REPO.parent / "shared" / "data"
OSM = DATA / "osm"

#: city-size real networks, in order of preference; the spares are small (87 and 39 edges)
REAL_MAPS = ("krems.osm.gz", "monaco.osm.gz", "north-bayreuth.osm.gz", "andorra.osm.pbf")
SPARE_MAPS = ("bautzen.osm", "berlin-siegessaeule.osm.gz")
TOWN = "town"

#: a curve: a run of |κ| above this on the ±30 m local cubic of the heading (diss. 5.1,
#: 8.4.2; the same threshold as the engine's ``_curves``)
CURVE_MIN_CURVATURE = 1.0 / 300.0
CURVE_HALF_WINDOW_M = 30.0
CURVE_STEP_M = 0.5


# ------------------------------------------------------------------------------ truth measures

def truth_curves(s_m: ArrayLike, heading_rad: ArrayLike, step_m: float = CURVE_STEP_M,
                 half_window_m: float = CURVE_HALF_WINDOW_M,
                 min_curvature: float = CURVE_MIN_CURVATURE) -> NDArray[np.float64]:
    """Curves of a driven path as rows (s_start, s_end) in metres of arclength.

    The heading (unwrapped radians) over arclength is resampled on a uniform grid and
    differentiated with the local cubic of diss. 5.1 (a Savitzky–Golay filter is exactly that on a
    uniform grid); a curve is a run of grid points with |κ| > ``min_curvature``. Standstill
    samples (s not increasing) are dropped first.
    """
    s = np.asarray(s_m, float)
    h = np.asarray(heading_rad, float)
    ok = np.isfinite(s) & np.isfinite(h)
    s, h = s[ok], h[ok]
    if s.size < 2:
        return np.empty((0, 2))
    forward = np.concatenate([[True], s[1:] > np.maximum.accumulate(s)[:-1]])
    s, h = s[forward], h[forward]
    window = 2 * round(half_window_m / step_m) + 1
    if s.size < 2 or s[-1] - s[0] < window * step_m:
        return np.empty((0, 2))
    grid = np.arange(s[0], s[-1], step_m)
    kappa = savgol_filter(np.interp(grid, s, h), window, 3, deriv=1, delta=step_m,
                          mode="interp")
    bent = np.concatenate([[0], (np.abs(kappa) > min_curvature).astype(np.int8), [0]])
    edges = np.diff(bent)
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return np.column_stack([grid[starts], grid[ends]])


def curves_in_window(curves: NDArray[np.float64], s_query: ArrayLike,
                     window_m: float = 300.0) -> NDArray[np.int64]:
    """How many curves overlap the last ``window_m`` metres [s − window, s] behind each query
    position (a curve being driven counts, as in the engine's window)."""
    s = np.asarray(s_query, float)
    if curves.size == 0:
        return np.zeros(s.shape, np.int64)
    begun = np.searchsorted(curves[:, 0], s, side="right")  # curves starting at or before s
    gone = np.searchsorted(curves[:, 1], s - window_m, side="left")  # ended before the window
    out = (begun - gone).astype(np.int64)
    out[~np.isfinite(s)] = 0
    return out


def exclusion_median(distances_m: ArrayLike, clearance_m: ArrayLike,
                     horizon_m: float = 75.0) -> tuple[float, int]:
    """Median exclusion distance over the junctions that leave room to exclude within
    ``horizon_m``: those with at least that much drive before the next junction (or the end).

    ``distances_m`` come from :func:`matcher.evaluation.metrics.exclusion_distances` (NaN:
    never resolved before the next junction); such a junction counts as excluded beyond any
    distance, since dropping it would flatter the matcher. Returns (median, junctions used);
    the median is ∞ when more than half were never resolved, NaN when no junction qualifies.
    """
    d = np.asarray(distances_m, float)
    room = np.asarray(clearance_m, float) >= horizon_m
    if not room.any():
        return float("nan"), 0
    used = np.where(np.isfinite(d[room]), d[room], np.inf)
    return float(np.median(used)), int(used.size)


def longest_wrong_stretch(s_m: ArrayLike, decided: ArrayLike, right_way: ArrayLike
                          ) -> tuple[float, float]:
    """Longest run of consecutive epochs decided on a wrong road: (length m, true s where it
    starts); (0, NaN) when there is none. A run ends at the next epoch that is undecided or
    on the right road; its length runs to that epoch (or to the last epoch of the drive)."""
    s = np.asarray(s_m, float)
    bad = np.asarray(decided, bool) & ~np.asarray(right_way, bool)
    best, where, start = 0.0, float("nan"), None
    for k in range(s.size + 1):
        if k < s.size and bad[k]:
            start = k if start is None else start
            continue
        if start is not None:
            length = (s[k] if k < s.size else s[k - 1]) - s[start]
            if np.isfinite(length) and length > best:
                best, where = float(length), float(s[start])
            start = None
    return best, where


def centreline_feet(net, lat: ArrayLike, lon: ArrayLike, way: ArrayLike,
                    radius_m: float = 30.0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(lat, lon) of the nearest point on the true way to each true position: what a matcher
    would output that always knows the road and places the car at its foot on the map's
    centreline (NaN where the way is not within ``radius_m``). Its along-track error is the
    floor of that measure for any output on the centreline: the simulated car keeps its
    lane and rounds corners, the map is the digitised centreline."""
    x, y = net.projection.to_xy(np.asarray(lon, float), np.asarray(lat, float))
    out_x = np.full(x.size, np.nan)
    out_y = np.full(x.size, np.nan)
    for k, (px, py, w) in enumerate(zip(x, y, np.asarray(way), strict=True)):
        hits = net.index.query(float(px), float(py), radius_m)
        on_way = np.flatnonzero(net.edge_way_id[hits.edge] == w)
        if on_way.size:
            j = on_way[np.argmin(hits.distance[on_way])]
            fx, fy, _h = net.position(int(hits.edge[j]), float(hits.offset[j]))
            out_x[k], out_y[k] = fx[0], fy[0]
    flon, flat = net.projection.to_lonlat(out_x, out_y)
    return np.asarray(flat, float), np.asarray(flon, float)


# ------------------------------------------------------------------------------ drives

@dataclass(frozen=True)
class DriveCase:
    """One simulated drive: a map, a seed, a duration, the receiver's output rate, the sensor
    scenario (:mod:`vehicle.simulator.scenarios`) and optionally a fixed route (edge ids)."""

    map_label: str
    map_path: Path
    seed: int
    duration_s: float = 300.0
    gnss_rate_hz: float = 1.0
    scenario: str = "city"
    edges: tuple[int, ...] | None = None

    @property
    def label(self) -> str:
        rate = "" if self.gnss_rate_hz == 1.0 else f"-gnss{self.gnss_rate_hz:g}hz"
        what = "" if self.scenario == "city" else f"-{self.scenario}"
        fixed = "" if self.edges is None else f"-edge{self.edges[len(self.edges) // 2]}"
        return f"{self.map_label}-seed{self.seed}-{self.duration_s:.0f}s{rate}{what}{fixed}"


#: a no-GNSS drive's given start lies this far from the true one (m): issue's 10–20 m
START_OFFSET_M = (10.0, 20.0)
START_RADIUS_M = 50.0


def offset_start(lat: float, lon: float, seed: int,
                 offset_m: tuple[float, float] = START_OFFSET_M,
                 radius_m: float = START_RADIUS_M) -> tuple[float, float, float]:
    """(lat, lon, radius) of a start position given ``offset_m`` metres (uniform in that range,
    seeded) in a random direction from the true start (lat, lon): what a user types when the
    car has no GNSS."""
    from matcher.roadmap.projection import LocalProjection

    rng = np.random.default_rng([seed, 17])
    dist = float(rng.uniform(*offset_m))
    ang = float(rng.uniform(0.0, 2 * np.pi))
    frame = LocalProjection(lon, lat)
    lo, la = frame.to_lonlat([dist * np.cos(ang)], [dist * np.sin(ang)])
    return float(la[0]), float(lo[0]), radius_m


def dual_carriageways(net, gap_m: tuple[float, float] = (10.0, 20.0), min_length_m: float = 300.0,
                      step_m: float = 10.0) -> list[tuple[int, float, float]]:
    """Oneway edges with a carriageway of another way beside them, driven the other way:
    (edge, length m, median gap m), longest first. A point of the edge counts when a oneway
    edge of another way lies ``gap_m`` away with a heading more than 160° off; the edge
    qualifies when at least 80 % of its points (every ``step_m``) do."""
    out = []
    for e in np.flatnonzero(net.edge_reverse < 0):
        length = float(net.edge_length[e])
        if length < min_length_m:
            continue
        x, y, h = net.position(int(e), np.arange(5.0, length - 5.0, step_m))
        gaps = []
        for px, py, ph in zip(x, y, h, strict=True):
            hits = net.index.query(float(px), float(py), gap_m[1])
            best = np.inf
            for he, hd, ho in zip(hits.edge, hits.distance, hits.offset, strict=True):
                if net.edge_way_id[he] == net.edge_way_id[e] or net.edge_reverse[he] >= 0 \
                        or not gap_m[0] <= hd <= gap_m[1]:
                    continue
                other = float(np.atleast_1d(net.position(int(he), float(ho))[2])[0])
                if abs((other - ph + np.pi) % (2 * np.pi) - np.pi) > np.radians(160.0):
                    best = min(best, float(hd))
            gaps.append(best)
        g = np.array(gaps)
        if g.size and np.isfinite(g).mean() >= 0.8:
            out.append((int(e), length, float(np.median(g[np.isfinite(g)]))))
    return sorted(out, key=lambda r: -r[1])


def dual_carriageway_case(net, map_path: Path, scenario: str, seed: int = 0,
                          duration_s: float = 240.0) -> tuple[DriveCase, int, float, float] | None:
    """The benchmark's dual-carriageway drive on one map: the longest oneway pair of
    :func:`dual_carriageways` driven through (:func:`route_through`) in ``scenario``; (case,
    the carriageway's edge, its length m, the carriageways' gap m), None when the map has no
    pair."""
    pairs = dual_carriageways(net)
    if not pairs:
        return None
    edge, length, gap = pairs[0]
    case = DriveCase(map_path.name.split(".")[0], map_path, seed, duration_s, scenario=scenario,
                     edges=route_through(net, edge))
    return case, edge, length, gap


def carriageway_scores(net, d, outs: list, way: int) -> dict:
    """How the epochs of drive ``d`` (:func:`matcher.evaluation.drives.drive_from_recording`)
    while the car is truly on ``way`` were matched: how many there are, the share decided,
    how many of the decided ones are on another way (``wrong``) and the share of the decided
    ones on ``way`` (1 when none was decided)."""
    truth_t_ns = np.round(d.truth_t_s * 1e9).astype(np.int64) + d.t0_ns
    t_ns = np.array([m.t_ns for m in outs], dtype=np.int64)
    idx = np.clip(np.searchsorted(truth_t_ns, t_ns, side="right") - 1, 0, truth_t_ns.size - 1)
    on = np.asarray(d.truth_way)[idx] == way if outs else np.zeros(0, bool)
    decided = np.array([m.decided for m in outs], dtype=bool)
    wrong = sum(1 for m, k, o in zip(outs, decided, on, strict=True)
                if o and k and m.way_id != way)
    n_decided = int((decided & on).sum())
    return {"on_carriageway": int(on.sum()),
            "decided_share": float(decided[on].mean()) if on.any() else 0.0, "wrong": wrong,
            "decided_right": 1.0 - wrong / n_decided if n_decided else 1.0}


def separated(scores: dict) -> bool:
    """The dual-carriageway target: the car was on the carriageway, at least 80 % of those
    epochs are decided and none of them on another way."""
    return scores["on_carriageway"] > 0 and scores["decided_share"] >= 0.8 \
        and scores["wrong"] == 0


def route_through(net, edge: int, before_m: float = 400.0, after_m: float = 400.0
                  ) -> tuple[int, ...]:
    """Edge ids of a route that drives ``before_m`` up to ``edge``, the edge, and ``after_m``
    beyond it (straightest continuation at each junction, no U-turns)."""

    def straightest(options: list[int], ref: int, forward: bool) -> int | None:
        options = [o for o in options if o not in chosen and net.reverse_edge(o) != ref]
        if not options:
            return None
        return min(options, key=lambda o: abs(net.turn_angle(ref, o) if forward
                                              else net.turn_angle(o, ref)))

    chosen = [int(edge)]
    back = 0.0
    while back < before_m:
        prev = straightest(list(net.predecessors(chosen[0])), chosen[0], False)
        if prev is None:
            break
        chosen.insert(0, int(prev))
        back += float(net.edge_length[prev])
    ahead = 0.0
    while ahead < after_m:
        nxt = straightest(list(net.successors(chosen[-1])), chosen[-1], True)
        if nxt is None:
            break
        chosen.append(int(nxt))
        ahead += float(net.edge_length[nxt])
    return tuple(chosen)


def with_gnss_rate(sim, net, rate_hz: float):
    """The simulation with its receiver re-run at ``rate_hz`` on the same trajectory.

    The simulator's scenarios name a GNSS *preset* (all 1 Hz) and take no rate, so this redoes
    what ``vehicle.simulator.simulate`` does for GNSS with public pieces: the scenario's preset
    with ``rate_hz`` (``vehicle.sensors.gnss.simulate_gnss``), NMEA per epoch
    (``vehicle.nmea_out.epoch_records``) at 115200 baud and the logger's own decoder. The
    output latency is 20–30 ms (the preset's 80–300 ms is longer than a 10 Hz period, so the
    epochs' sentences would overtake each other on one serial line). CAN and truth are kept.
    """
    from vehicle.nmea_decode import decode_sentences
    from vehicle.nmea_out import epoch_records
    from vehicle.sensors.gnss import GnssModel, simulate_gnss

    scenario = sim.scenario
    model = replace(GnssModel.preset(scenario.gnss), rate_hz=rate_hz, latency_s=(0.02, 0.03))
    traj = sim.trajectory
    epochs = simulate_gnss(traj.t_s, traj.x, traj.y, traj.v, traj.theta, traj.in_tunnel, model,
                           np.random.default_rng([sim.seed, 2]), start_host_ns=sim.start_ns,
                           host_minus_utc_s=scenario.host_minus_utc_s,
                           host_drift_ppm=scenario.host_drift_ppm)
    port = sim.nmea[0].port if sim.nmea else "/dev/ttyUSB0"
    valid = np.array([e.valid for e in epochs])
    xs = np.where(valid, [e.x for e in epochs], 0.0)
    ys = np.where(valid, [e.y for e in epochs], 0.0)
    lon, lat = net.projection.to_lonlat(xs, ys)
    sentences = []
    for e, lo, la in zip(epochs, lon, lat, strict=True):
        sentences += epoch_records(e, float(lo) if e.valid else float("nan"),
                                   float(la) if e.valid else float("nan"), port, 115200)
    if any(b.t_ns < a.t_ns for a, b in pairwise(sentences)):
        raise RuntimeError(f"{rate_hz} Hz GNSS: epochs overlap on the serial line")
    sim.gnss_epochs, sim.nmea = epochs, sentences
    sim.fixes = sorted(decode_sentences(sentences, port), key=lambda f: f.t_ns)
    return sim


class DriveCache:
    """Road networks and simulated recordings of one benchmark run, made once each.

    Recordings go to ``workdir`` (a temporary directory per run) as MCAP files named by the
    drive case; asking again for the same case returns the file already written.
    """

    def __init__(self, workdir: Path, keep: bool = False) -> None:
        self.workdir = Path(workdir)
        self.keep = keep
        self._nets: dict[Path, object] = {}
        self._files: dict[DriveCase, Path] = {}
        self._routes: dict[tuple[Path, int, float], object] = {}

    def _route_file(self, case: DriveCase) -> Path:
        return self.workdir / f"{case.map_label}-seed{case.seed}-{case.duration_s:.0f}s.route"

    def town_path(self) -> Path:
        from vehicle.town import write_town

        path = self.workdir / "town.osm"
        if not path.is_file():
            write_town(path)
        return path

    def network(self, map_path: Path):
        from matcher.roadmap import load_map

        if map_path not in self._nets:
            self._nets[map_path] = load_map(map_path)
        return self._nets[map_path]

    def recording(self, case: DriveCase) -> Path:
        """The drive's MCAP file (simulated and written on first use). Every scenario of one
        map, seed and duration drives the route of the first one simulated. With
        ``keep``, a file (and its route, pickled beside it) left by an earlier run in the
        same folder is used again; without it, a recording already there is refused, never
        overwritten (simulated afresh it may not be the same drive: a scenario simulated
        first in a folder drives a route of its own)."""
        if case in self._files:
            return self._files[case]
        # two benchmark runs on one --cache folder (two scenarios at once) simulate the same
        # base drives: the second waits for the first's file and takes it, and both drive
        # the same route (one lock per map, seed and duration, as the route file is)
        with _locked(self._route_file(case).with_suffix(".lock")):
            return self._recording(case)

    def _recording(self, case: DriveCase) -> Path:
        target = self.workdir / f"{case.label}.mcap"
        if case not in self._files and not self.keep and target.exists():
            raise UsageError(f"{target}: a recording is there already; a drive cache "
                             "without keep=True never overwrites one (keep=True reuses it)")
        if case not in self._files and self.keep and target.is_file():
            self._files[case] = target
            if case.edges is None:
                route_file = self._route_file(case)
                if route_file.is_file():
                    with route_file.open("rb") as f:
                        self._routes.setdefault((case.map_path, case.seed, case.duration_s),
                                                pickle.load(f))
        if case not in self._files:
            from vehicle.simulator.route import route_polyline
            from vehicle.simulator.simulate import simulate, write_mcap

            net = self.network(case.map_path)
            key = (case.map_path, case.seed, case.duration_s)
            route_file = self._route_file(case)
            if case.edges is None and self.keep and key not in self._routes \
                    and route_file.is_file():  # the route of an earlier run, driven afresh
                with route_file.open("rb") as f:
                    self._routes[key] = pickle.load(f)
            route = (route_polyline(net, list(case.edges)) if case.edges is not None
                     else self._routes.get(key))
            sim = simulate(net, case.scenario, seed=case.seed, duration_s=case.duration_s,
                           route=route, map_path=case.map_path)
            if case.edges is None:
                self._routes.setdefault(key, sim.route)
                if self.keep and not self._route_file(case).is_file():
                    with atomic_open(self._route_file(case), "wb", replace=True) as f:
                        pickle.dump(self._routes[key], f)
            if case.gnss_rate_hz != 1.0:
                sim = with_gnss_rate(sim, net, case.gnss_rate_hz)
            # under a temporary name until complete: a run killed while writing leaves no
            # broken recording for the next run's --cache to pick up
            with atomic_path(target, replace=False, replace_recordings=False,
                             what="simulated drive") as tmp:
                write_mcap(sim, tmp)
            self._files[case] = target
        return self._files[case]


@contextmanager
def _locked(path: Path):
    """An exclusive advisory lock on ``path`` (created if missing) for the block: fcntl, as
    no library in the stack offers a file lock, and a benchmark cache is local."""
    with path.open("a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
