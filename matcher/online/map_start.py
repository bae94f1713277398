"""The start found on the whole map: the dead-reckoned track matched against every road.

With neither GNSS nor a given start nothing places the car but its own sensors, so the start
is searched the way §6.2's coordinate methods place a measured track on a route, only over
the whole map at once: the first metres of dead reckoning (wheel distance and gyro or wheel
heading, the gyro bias from the initial standstill, §8.2.3: the engine's own odometry, read
through an :class:`~matcher.online.engine.OnlineMatcher` without a start, which integrates and
calibrates but matches nothing) make a polyline in the car's own frame; a pose (x, y, heading)
is tried every ``pose_step_m`` along every directed road, each scored by how well the track
laid out from there lies on the road network (a truncated chamfer distance, looked up in a
distance raster of the network, so millions of track points cost one vectorised lookup); the
best are refined (position, heading, a heading drift per metre) and the best pose is accepted
only if no pose more than ``rival_distance_m`` away scores nearly as well (a ratio test). An
ambiguous track (a straight road fits everywhere along every straight road) is read further,
up to ``max_m``; still ambiguous, the search gives up and the caller keeps the one-line
"no GNSS and no start" error.

The accepted pose is an ordinary start (:func:`matcher.online.start.start_alternatives` with
its radius and heading), so the one matching core matches the whole drive from there.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from matcher.algorithms.coordinates import dead_reckoned_track

__all__ = [
    "MapStart",
    "MapStartSearch",
    "MapStartSettings",
    "RoadRaster",
    "TrackReader",
    "find_map_start",
]

@dataclass(frozen=True)
class MapStartSettings:
    """The search's numbers (measured on the benchmark drives, benchmarks/README.md)."""

    #: the track is tried after this many metres, then again every ``step_m`` up to ``max_m``
    first_m: float = 300.0
    step_m: float = 200.0
    max_m: float = 1500.0
    #: candidate poses every this many metres along every directed road
    pose_step_m: float = 5.0
    #: track points every this many metres of driven arclength
    track_step_m: float = 5.0
    #: raster cell (grown for large maps up to ``max_cells``) and the chamfer's truncation
    cell_m: float = 2.0
    max_cells: int = 60_000_000
    cap_m: float = 20.0
    #: heading offsets (degrees) tried at every pose
    headings_deg: tuple[float, ...] = (-6.0, -3.0, 0.0, 3.0, 6.0)
    #: the coarse pass: the whole track (with a gyro) or its first ``coarse_m`` (wheels only,
    #: whose drift is searched) at every pose with these heading drifts (degrees per 100 m
    #: around the expected one); its ``coarse_keep`` best (wheels only: at least
    #: ``coarse_keep_share`` of all poses) go on
    coarse_m: float = 150.0
    coarse_drifts_gyro: tuple[float, ...] = (0.0,)
    coarse_drifts_wheels: tuple[float, ...] = tuple(float(d) for d in range(-10, 11, 2))
    coarse_keep: int = 3000
    coarse_keep_share: float = 0.04
    #: the fine pass: the whole track with these drifts around each pose's coarse one; its
    #: ``keep`` best are refined
    fine_drifts_gyro: tuple[float, ...] = (-2.0, -1.0, 0.0, 1.0, 2.0)
    fine_drifts_wheels: tuple[float, ...] = (-1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5)
    #: and these heading offsets (degrees) around each one's coarse offset
    fine_headings_deg: tuple[float, ...] = (-1.5, -0.75, 0.0, 0.75, 1.5)
    keep: int = 60
    #: unique: the best pose's mean distance at most ``accept_m``, and every pose further than
    #: ``rival_distance_m`` from it scores at least ``ratio`` times as badly
    accept_m: float = 3.0
    rival_distance_m: float = 50.0
    ratio: float = 2.0
    #: the start handed to the matcher: its capture radius (m)
    radius_m: float = 50.0


@dataclass(frozen=True)
class MapStart:
    """A start found on the map: where and which way the car stood when it began to move."""

    x: float
    y: float
    heading: float  # radians, counter-clockwise from east (the plane's)
    lat: float
    lon: float
    radius_m: float
    metres: float  # the try (every step_m of dead reckoning) that found it
    score_m: float  # the best pose's mean (truncated) distance to the roads
    rival_m: float  # the best pose further than rival_distance_m
    wall_s: float

    @property
    def heading_deg(self) -> float:
        """Compass heading (clockwise from north), as ``EngineConfig.start_heading_deg``."""
        return (90.0 - math.degrees(self.heading)) % 360.0

    def describe(self) -> str:
        return (f"start found on the map at {self.lat:.6f},{self.lon:.6f} heading "
                f"{self.heading_deg:.0f}° from {self.metres:.0f} m of dead reckoning "
                f"(mean distance {self.score_m:.1f} m, best rival {self.rival_m:.1f} m, "
                f"{self.wall_s:.1f} s)")


class RoadRaster:
    """Distance from every cell of a grid over the map to the nearest road, truncated at
    ``cap_m`` (uint8 in ``cap_m / 255`` steps: a 60-million-cell grid is 60 MB).

    scipy's exact Euclidean distance transform computes it, tile by tile with a margin of
    ``cap_m`` (exact within the cap; one transform of the whole grid would need eight bytes a
    cell for its feature indices)."""

    def __init__(self, net, cell_m: float = 2.0, cap_m: float = 20.0,
                 max_cells: int = 60_000_000, tile: int = 2048) -> None:
        from scipy.ndimage import distance_transform_edt

        xy = np.asarray(net.geometry_xy, dtype=float)
        lo = xy.min(axis=0) - cap_m
        hi = xy.max(axis=0) + cap_m
        area = float(np.prod(hi - lo))
        cell = max(cell_m, math.sqrt(area / max_cells))
        shape = (math.ceil((hi[1] - lo[1]) / cell) + 1,
                 math.ceil((hi[0] - lo[0]) / cell) + 1)
        self.origin, self.cell, self.cap = lo, cell, cap_m
        road = np.zeros(shape, dtype=bool)
        px, py = _road_points(net, 0.5 * cell)
        road[((py - lo[1]) / cell).astype(np.int64), ((px - lo[0]) / cell).astype(np.int64)] = True
        self.scale = cap_m / 255.0
        out = np.empty(shape, dtype=np.uint8)
        margin = math.ceil(cap_m / cell) + 1
        for r0 in range(0, shape[0], tile):
            for c0 in range(0, shape[1], tile):
                r1, c1 = min(r0 + tile, shape[0]), min(c0 + tile, shape[1])
                ra, ca = max(r0 - margin, 0), max(c0 - margin, 0)
                rb, cb = min(r1 + margin, shape[0]), min(c1 + margin, shape[1])
                part = road[ra:rb, ca:cb]
                if not part.any():
                    out[r0:r1, c0:c1] = 255
                    continue
                d = distance_transform_edt(~part, sampling=cell)
                d = d[r0 - ra:r0 - ra + (r1 - r0), c0 - ca:c0 - ca + (c1 - c0)]
                out[r0:r1, c0:c1] = np.minimum(np.rint(d / self.scale), 255).astype(np.uint8)
        self.grid = out

    def distance(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float32]:
        """Distance (m, at most the cap) of each point to the nearest road; the cap outside."""
        r = np.floor((y - self.origin[1]) / self.cell).astype(np.int64)
        c = np.floor((x - self.origin[0]) / self.cell).astype(np.int64)
        rows, cols = self.grid.shape
        inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        d = np.full(r.shape, 255, dtype=np.uint8)
        d[inside] = self.grid[r[inside], c[inside]]
        return d.astype(np.float32) * np.float32(self.scale)


def _road_points(net, step: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Points every ``step`` metres (at most) along every segment of the map's geometry."""
    xs, ys = [], []
    geo, start = net.geometry_xy, net.geometry_start
    for e in range(net.num_edges):
        pts = geo[start[e]:start[e + 1]]
        if len(pts) < 2:
            continue
        seg = np.diff(pts, axis=0)
        n = np.maximum(np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / step).astype(np.int64), 1)
        k = np.repeat(np.arange(len(seg)), n)
        f = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
        xs.append(pts[k, 0] + f * seg[k, 0])
        ys.append(pts[k, 1] + f * seg[k, 1])
        xs.append(pts[-1:, 0])
        ys.append(pts[-1:, 1])
    return np.concatenate(xs), np.concatenate(ys)


def road_poses(net, step_m: float) -> tuple[NDArray[np.float64], ...]:
    """(x, y, heading) every ``step_m`` along every directed edge (both directions of a
    two-way road are edges of their own, a oneway's only the legal one)."""
    edges, offsets = [], []
    for e in range(net.num_edges):
        grid = np.arange(0.0, float(net.edge_length[e]), step_m)
        edges.append(np.full(grid.size, e, dtype=np.int64))
        offsets.append(grid)
    e_arr, o_arr = np.concatenate(edges), np.concatenate(offsets)
    x, y, h = net.positions(e_arr, o_arr)
    return np.asarray(x, float), np.asarray(y, float), np.asarray(h, float)


class TrackReader:
    """The drive's dead reckoning as the engine computes it: measurements fed to an
    :class:`~matcher.online.engine.OnlineMatcher` without a start (it integrates the wheel
    distance and the gyro or wheel heading and learns the gyro bias at standstill, and
    matches nothing); GNSS fixes are left out (the search is for drives without them)."""

    def __init__(self, net, max_m: float) -> None:
        from matcher.online.engine import EngineConfig, OnlineMatcher

        self.engine = OnlineMatcher(net, EngineConfig(window_m=max_m + 50.0))

    @property
    def metres(self) -> float:
        return float(self.engine.state._s_meas)

    def feed(self, measurements: Iterable[object]) -> None:
        from matcher.online.inputs import OdometryRun, OdometryStep, YawRateSample

        for m in measurements:
            kind = type(m)
            if kind is OdometryRun:
                self.engine.feed_run(m)
            elif kind is OdometryStep or kind is YawRateSample:
                self.engine.feed(m)

    @property
    def has_gyro(self) -> bool:
        return self.engine.state._yaw_t is not None

    def heading(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(s, phi): driven arclength from where the car began to move and the heading
        relative to the start there, the known errors removed (the gyro bias measured at
        standstill, :meth:`~matcher.online.state.EngineState.corrected_heading`)."""
        st = self.engine.state
        samples = st._samples
        s = np.array(samples.s)
        if s.size < 2:
            return np.zeros(1), np.zeros(1)
        phi = st.corrected_heading(np.array(samples.phi_gyro), s, np.array(samples.t_s))
        return s - s[0], phi - phi[0]


def layout(s: NDArray[np.float64], phi: NDArray[np.float64], step_m: float,
           drift: float = 0.0, upto_m: float = math.inf
           ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(u, v): the dead-reckoned track every ``step_m`` metres up to ``upto_m``, in the car's
    frame at the start (u ahead, v to the left), with a heading drift of ``drift`` rad per
    metre taken out."""
    u, v = dead_reckoned_track(s, phi - drift * s)
    grid = np.arange(0.0, min(s[-1], upto_m) + 1e-9, step_m)
    return np.interp(grid, s, u), np.interp(grid, s, v)


def straight_drift(s: NDArray[np.float64], phi: NDArray[np.float64],
                   window_m: float = 20.0) -> float:
    """The heading drift per metre the straights show (rad/m): most of a drive is on straight
    road, where the measured heading should not turn, so the most common turn rate over
    ``window_m`` pieces is the drift (wheels only: a left/right wheel scale difference turns
    their heading by tenths of a degree every metre)."""
    if s[-1] < 3 * window_m:
        return 0.0
    g = np.arange(0.0, s[-1], 1.0)
    ph = np.interp(g, s, phi)
    w = int(window_m)
    rate = (ph[w:] - ph[:-w]) / w
    bins = np.radians(np.arange(-60.0, 60.01, 0.5)) / 100.0
    hist, edges = np.histogram(rate, bins)
    j = int(np.argmax(np.convolve(hist, [1, 2, 3, 2, 1], "same")))
    centre = 0.5 * (edges[j] + edges[j + 1])
    near = rate[np.abs(rate - centre) < math.radians(1.0) / 100.0]
    return float(np.median(near)) if near.size else float(centre)


class MapStartSearch:
    """The whole map's candidate poses and distance raster, built once per map."""

    def __init__(self, net, settings: MapStartSettings | None = None) -> None:
        self.net = net
        self.settings = cfg = settings or MapStartSettings()
        self.raster = RoadRaster(net, cfg.cell_m, cfg.cap_m, cfg.max_cells)
        self.px, self.py, self.ph = road_poses(net, cfg.pose_step_m)

    def _scores(self, u: NDArray, v: NDArray, x: NDArray, y: NDArray, h: NDArray) -> NDArray:
        """Mean truncated distance of the track laid out from each pose (x, y, heading h)."""
        c, s = np.cos(h)[:, None], np.sin(h)[:, None]
        wx = x[:, None] + c * u[None, :] - s * v[None, :]
        wy = y[:, None] + s * u[None, :] + c * v[None, :]
        return self.raster.distance(wx, wy).mean(axis=1)

    def search(self, s: NDArray[np.float64], phi: NDArray[np.float64], gyro: bool
               ) -> tuple[tuple[float, float, float] | None, float, float]:
        """((x, y, heading) of the unique best pose or None, its score, the best rival's),
        for the dead-reckoned heading ``phi`` over arclength ``s`` (:meth:`TrackReader.heading`).

        Coarse to fine: every pose with a few heading offsets and drifts around the expected
        one (the straights' drift, :func:`straight_drift`, with the wheels only; 0 with a
        gyro, whose bias the standstill removed), the whole track with a gyro, its first
        ``coarse_m`` with the wheels only (their drift is large and searched); the
        ``coarse_keep`` best (wheels: at least ``coarse_keep_share`` of all) with the whole
        track and finer drift and heading grids around each one's coarse ones; the ``keep`` best
        refined locally."""
        cfg = self.settings
        centre = 0.0 if gyro else straight_drift(s, phi)
        per100 = math.radians(1.0) / 100.0
        heads = np.radians(cfg.headings_deg)
        coarse = [centre + d * per100 for d in (cfg.coarse_drifts_gyro if gyro
                                                  else cfg.coarse_drifts_wheels)]
        fine = np.array(cfg.fine_drifts_gyro if gyro else cfg.fine_drifts_wheels) * per100
        idx = np.arange(self.px.size)
        best, coarse_h, coarse_k = self._best(s, phi, idx, coarse, heads,
                                              math.inf if gyro else cfg.coarse_m)
        # (wheels only, the coarse pass saw only the track's start: more poses tie there)
        keep = cfg.coarse_keep if gyro else max(cfg.coarse_keep,
                                                int(cfg.coarse_keep_share * idx.size))
        idx = np.argsort(best, kind="stable")[:keep]
        # the whole track, with the drift and heading refined around each pose's coarse ones
        score = np.full(idx.size, np.inf, dtype=np.float32)
        dh, dk = np.zeros(idx.size), np.zeros(idx.size)
        fine_heads = np.radians(cfg.fine_headings_deg)
        pairs = np.stack([coarse_k[idx], coarse_h[idx]], axis=1)
        for k0, h0 in np.unique(pairs, axis=0):
            group = np.flatnonzero((pairs[:, 0] == k0) & (pairs[:, 1] == h0))
            score[group], dh[group], dk[group] = self._best(
                s, phi, idx[group], list(k0 + fine), h0 + fine_heads, math.inf)
        order = np.argsort(score, kind="stable")[:cfg.keep]
        refined = [self._refine(s, phi, self.px[idx[k]], self.py[idx[k]],
                                self.ph[idx[k]] + dh[k], dk[k]) for k in order]
        scores = np.array([r[3] for r in refined])
        j = int(np.argmin(scores))
        bx, by, bh, bs = refined[j]
        rivals = [r[3] for r in refined
                  if math.hypot(r[0] - bx, r[1] - by) > cfg.rival_distance_m]
        far = np.hypot(self.px[idx] - bx, self.py[idx] - by) > cfg.rival_distance_m
        # the poses the coarse pass dropped fit the track's start worse than all these
        rival = min(min(rivals, default=math.inf),
                    float(score[far].min()) if far.any() else math.inf)
        unique = bs <= cfg.accept_m and rival >= cfg.ratio * max(bs, 0.5)
        return ((bx, by, bh) if unique else None), float(bs), float(rival)

    def _best(self, s, phi, idx, drifts, heads, upto_m):
        """Each pose's best score over the drifts and heading offsets (and which)."""
        n = idx.size
        best = np.full(n, np.inf, dtype=np.float32)
        best_dh, best_dk = np.zeros(n), np.zeros(n)
        for drift in drifts:
            u, v = layout(s, phi, self.settings.track_step_m, drift, upto_m)
            chunk = max(1, 4_000_000 // max(u.size, 1))
            for dh in heads:
                for lo in range(0, n, chunk):
                    k = idx[lo:lo + chunk]
                    sc = self._scores(u, v, self.px[k], self.py[k], self.ph[k] + dh)
                    sl = slice(lo, lo + chunk)
                    better = sc < best[sl]
                    best[sl] = np.where(better, sc, best[sl])
                    best_dh[sl] = np.where(better, dh, best_dh[sl])
                    best_dk[sl] = np.where(better, drift, best_dk[sl])
        return best, best_dh, best_dk

    def _refine(self, s, phi, x, y, h, drift) -> tuple[float, float, float, float]:
        """A small local search around one pose: position ±3 m, heading ±1.5°, drift
        ±0.5°/100 m, halving the steps three times."""
        step_xy, step_h, step_k = 2.0, math.radians(1.0), math.radians(0.5) / 100.0
        tstep = self.settings.track_step_m
        u, v = layout(s, phi, tstep, drift)
        score = float(self._scores(u, v, np.array([x]), np.array([y]), np.array([h]))[0])
        d = np.array([-1.0, 0.0, 1.0])
        for _ in range(3):
            for k in drift + d * step_k:
                u, v = layout(s, phi, tstep, k)
                gx, gy, gh = (g.ravel() for g in np.meshgrid(
                    x + d * step_xy, y + d * step_xy, h + d * step_h, indexing="ij"))
                sc = self._scores(u, v, gx, gy, gh)
                j = int(np.argmin(sc))
                if sc[j] < score:
                    x, y, h, score, best_k = float(gx[j]), float(gy[j]), float(gh[j]), \
                        float(sc[j]), float(k)
                    drift_new = best_k
                else:
                    drift_new = drift
            drift = drift_new
            step_xy *= 0.5
            step_h *= 0.5
            step_k *= 0.5
        return x, y, h, score


def find_map_start(batches: Iterable[Iterable[object]], net,
                   settings: MapStartSettings | None = None,
                   search: MapStartSearch | None = None,
                   progress: Callable[[str], None] | None = None
                   ) -> tuple[MapStart | None, str]:
    """Read measurement batches (each an iterable of decoded measurements) until the start
    is unique on the map, or ``max_m`` of dead reckoning; (start, "") or (None, why not).
    ``progress`` hears each try that did not decide (an ambiguous search reads up to
    ``max_m`` and may take a minute on a large map)."""
    t0 = time.perf_counter()
    cfg = settings or (search.settings if search is not None else MapStartSettings())
    search = search or MapStartSearch(net, cfg)
    reader = TrackReader(net, cfg.max_m)
    next_try = cfg.first_m
    score = rival = math.nan
    for batch in batches:
        reader.feed(batch)
        if reader.metres < next_try:
            continue
        s_m, phi = reader.heading()
        pose, score, rival = search.search(s_m, phi, reader.has_gyro)
        if pose is not None:
            x, y, h = pose
            lon, lat = net.projection.to_lonlat(np.array([x]), np.array([y]))
            return MapStart(x, y, h, float(np.asarray(lat).ravel()[0]),
                            float(np.asarray(lon).ravel()[0]), cfg.radius_m,
                            next_try, score, rival, time.perf_counter() - t0), ""
        if progress is not None:
            progress(f"{reader.metres:.0f} m read: {_why(reader.metres, score, rival, cfg)}; "
                     "reading on")
        # the next try once ``step_m`` more than now is read (a batch may hold several steps)
        while next_try <= reader.metres:
            next_try += cfg.step_m
        if next_try > cfg.max_m:
            break
    return None, _why(reader.metres, score, rival, cfg)


def _why(metres: float, score: float, rival: float, cfg: MapStartSettings) -> str:
    if math.isnan(score):
        return f"only {metres:.0f} m of dead reckoning in the drive: too little to find it"
    if score > cfg.accept_m:
        return (f"the first {metres:.0f} m of dead reckoning fit no place on the map (best "
                f"mean distance to the roads {score:.1f} m, more than {cfg.accept_m:.0f} m)")
    return (f"the first {metres:.0f} m of dead reckoning fit the map at more than one place "
            f"(best mean distance {score:.1f} m, a pose more than {cfg.rival_distance_m:.0f} m "
            f"away {rival:.1f} m)")
