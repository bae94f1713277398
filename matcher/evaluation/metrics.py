"""Accuracy measures against ground truth: the numbers the matcher is judged by.

The dissertation can only report *estimated* accuracies (σ0 of the coordinate fits, σ of the
arclength shift u_b, Table 8-1) because it had no ground truth better than the
method itself. With a simulator we have the truth, so every number here is a *true* error, and
the estimated σ is reported next to it to show whether the matcher's confidence is honest.

- :func:`track_errors`: along-track and cross-track error of estimated positions against the
  true trajectory at the same instant (true heading gives the along/cross axes).
- :func:`path_errors`: the along-path error: the estimate projected onto the true *driven*
  path, so an output at the true position scores 0 whatever the map's centreline does.
- :func:`sigma_calibration`: share of true errors within 1σ and 2σ of the estimated σ.
- :func:`correct_road_rate`: share of output epochs on the true road (OSM way).
- :func:`exclusion_distances`: distance driven after each junction until the matcher has
  excluded the wrong branches (§8.4.3: 75–110 m heading image, 95–130 m coordinate methods).
- :func:`route_accuracy`: Newson & Krumm's length-weighted route mismatch, as used on the
  Kubicka benchmark (published bar 98.7 %, Wöltche 2023).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Hashable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from matcher.roadmap.projection import LocalProjection

__all__ = [
    "ErrorSummary",
    "PathErrors",
    "RouteAccuracy",
    "TrackErrors",
    "correct_road_rate",
    "exclusion_distances",
    "path_errors",
    "route_accuracy",
    "sigma_calibration",
    "summarize",
    "track_errors",
]


@dataclass(frozen=True)
class ErrorSummary:
    """Statistics of one error series in metres (NaN entries ignored)."""

    n: int
    mean: float
    rms: float
    p50_abs: float
    p95_abs: float
    max_abs: float

    def as_dict(self) -> dict[str, float]:
        return {"n": self.n, "mean": self.mean, "rms": self.rms, "p50_abs": self.p50_abs,
                "p95_abs": self.p95_abs, "max_abs": self.max_abs}


def summarize(values: ArrayLike) -> ErrorSummary:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        nan = float("nan")
        return ErrorSummary(0, nan, nan, nan, nan, nan)
    a = np.abs(v)
    return ErrorSummary(int(v.size), float(v.mean()), float(np.sqrt(np.mean(v * v))),
                        float(np.percentile(a, 50)), float(np.percentile(a, 95)), float(a.max()))


@dataclass(frozen=True)
class TrackErrors:
    """Per-epoch true errors of an estimate: ``along`` positive = estimate ahead of the truth,
    ``cross`` positive = estimate left of the true direction of travel."""

    t_ns: NDArray[np.int64]
    s_true_m: NDArray[np.float64]
    along_m: NDArray[np.float64]
    cross_m: NDArray[np.float64]

    @property
    def horizontal_m(self) -> NDArray[np.float64]:
        return np.hypot(self.along_m, self.cross_m)

    def along(self) -> ErrorSummary:
        return summarize(self.along_m)

    def cross(self) -> ErrorSummary:
        return summarize(self.cross_m)


def _interp_truth(t_query: NDArray[np.int64], t_truth: NDArray[np.int64],
                  values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear interpolation in time; NaN outside the truth's time span (no extrapolation)."""
    tq = (t_query - t_truth[0]).astype(float)
    tt = (t_truth - t_truth[0]).astype(float)
    out = np.interp(tq, tt, values)
    out[(tq < tt[0]) | (tq > tt[-1])] = np.nan
    return out


def track_errors(truth_t_ns: ArrayLike, truth_lat: ArrayLike, truth_lon: ArrayLike,
                 truth_heading_deg: ArrayLike, est_t_ns: ArrayLike, est_lat: ArrayLike,
                 est_lon: ArrayLike, truth_s_m: ArrayLike | None = None) -> TrackErrors:
    """True along-/cross-track errors of estimated positions (truth interpolated to their times).

    The truth is sampled densely (≥ 50 Hz from the simulator), so linear interpolation of
    position and of the unwrapped compass heading is far below the decimetre level.
    """
    tt = np.asarray(truth_t_ns, np.int64)
    if tt.size < 2:
        raise ValueError("ground truth needs at least two poses")
    order = np.argsort(tt, kind="stable")
    tt = tt[order]
    frame = LocalProjection(float(np.asarray(truth_lon)[order][0]),
                            float(np.asarray(truth_lat)[order][0]))
    tx, ty = frame.to_xy(np.asarray(truth_lon, float)[order], np.asarray(truth_lat, float)[order])
    heading = np.unwrap(np.radians(np.asarray(truth_heading_deg, float)[order]))
    s_truth = (np.asarray(truth_s_m, float)[order] if truth_s_m is not None
               else np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(tx), np.diff(ty)))]))

    et = np.asarray(est_t_ns, np.int64)
    ex, ey = frame.to_xy(np.asarray(est_lon, float), np.asarray(est_lat, float))
    px, py = _interp_truth(et, tt, tx), _interp_truth(et, tt, ty)
    h = _interp_truth(et, tt, heading)
    dx, dy = ex - px, ey - py
    # compass heading h: tangent (east, north) = (sin h, cos h); left normal = (−cos h, sin h)
    along = dx * np.sin(h) + dy * np.cos(h)
    cross = -dx * np.cos(h) + dy * np.sin(h)
    return TrackErrors(et, _interp_truth(et, tt, s_truth), along, cross)


@dataclass(frozen=True)
class PathErrors:
    """Per-epoch along-path errors (see :func:`path_errors`), metres; NaN where no piece of the
    driven path qualifies (outside the truth's time span, or nothing within the window)."""

    t_ns: NDArray[np.int64]
    s_true_m: NDArray[np.float64]  # true driven arclength at the epoch
    s_foot_m: NDArray[np.float64]  # driven arclength of the estimate's foot on the path
    along_m: NDArray[np.float64]  # s_foot − s_true: positive = estimate ahead
    cross_m: NDArray[np.float64]  # signed distance to the foot: positive = left of the piece

    def along(self) -> ErrorSummary:
        return summarize(self.along_m)

    def cross(self) -> ErrorSummary:
        return summarize(self.cross_m)

    def select(self, keep: ArrayLike) -> PathErrors:
        """The epochs where ``keep`` is true (e.g. decided epochs after the first quarter)."""
        k = np.asarray(keep, bool)
        return PathErrors(self.t_ns[k], self.s_true_m[k], self.s_foot_m[k], self.along_m[k],
                          self.cross_m[k])


#: epochs × candidate pieces evaluated at once by :func:`path_errors` (bounds its memory)
_PATH_CHUNK = 2_000_000


def path_errors(truth_t_ns: ArrayLike, truth_lat: ArrayLike, truth_lon: ArrayLike,
                est_t_ns: ArrayLike, est_lat: ArrayLike, est_lon: ArrayLike, *,
                window_m: float = 100.0, max_angle_deg: float = 90.0) -> PathErrors:
    """Along-path error of estimated positions against the true *driven* path.

    The truth poses form a polyline whose arclength is the distance driven. Each estimate is
    projected onto the pieces of that polyline that lie within ``window_m`` of driven arclength
    of the true position at the estimate's time and whose direction is within ``max_angle_deg``
    of the direction of travel at that moment (so the way back after a U-turn, or the other
    half of an out-and-back drive, is never chosen). ``along`` = driven arclength of the foot
    minus the true arclength, ``cross`` = the signed distance to it (|cross| is the distance).
    The foot is the nearest point when the path passes the estimate once; where it passes
    near it more than once within the window (a loop), it is the orthogonal projection that
    lies nearest the truth in (along, cross). An estimate at the true position scores 0
    whatever the map's centreline does (lane offset, rounded corners), unlike
    :func:`track_errors`' heading projection.

    Vectorised over epochs and candidate pieces (in chunks of :data:`_PATH_CHUNK` pairs): the
    simulator's 50 Hz truth gives a few hundred pieces per ±100 m.
    """
    tt = np.asarray(truth_t_ns, np.int64)
    if tt.size < 2:
        raise ValueError("ground truth needs at least two poses")
    order = np.argsort(tt, kind="stable")
    tt = tt[order]
    tlat = np.asarray(truth_lat, float)[order]
    tlon = np.asarray(truth_lon, float)[order]
    frame = LocalProjection(float(tlon[0]), float(tlat[0]))
    tx, ty = frame.to_xy(tlon, tlat)
    seg_dx, seg_dy = np.diff(tx), np.diff(ty)
    seg_len = np.hypot(seg_dx, seg_dy)
    s_truth = np.concatenate([[0.0], np.cumsum(seg_len)])
    moving = seg_len > 1e-6
    # direction of travel per piece; a standing piece takes the direction of the last motion
    # (the first motion before any): the car keeps facing where it went
    idx = np.where(moving, np.arange(seg_len.size), -1)
    idx = np.maximum.accumulate(idx)
    first = int(np.argmax(moving)) if moving.any() else 0
    idx = np.where(idx < 0, first, idx)
    ux = np.where(seg_len > 0, seg_dx / np.maximum(seg_len, 1e-12), 1.0)[idx]
    uy = np.where(seg_len > 0, seg_dy / np.maximum(seg_len, 1e-12), 0.0)[idx]

    et = np.asarray(est_t_ns, np.int64)
    ex, ey = frame.to_xy(np.asarray(est_lon, float), np.asarray(est_lat, float))
    ex, ey = np.atleast_1d(ex), np.atleast_1d(ey)
    n = et.size
    s_true = _interp_truth(et, tt, s_truth)
    # the piece being driven at each epoch gives the direction of travel
    k_now = np.clip(np.searchsorted(tt, et, side="right") - 1, 0, seg_len.size - 1)
    dir_x, dir_y = ux[k_now], uy[k_now]
    # candidates: the moving pieces only (standstill adds zero-length pieces at one arclength)
    mv = np.flatnonzero(moving)
    px, py, pdx, pdy, plen = tx[mv], ty[mv], seg_dx[mv], seg_dy[mv], seg_len[mv]
    pux, puy, ps0 = ux[mv], uy[mv], s_truth[mv]
    ok = np.isfinite(s_true) & np.isfinite(ex) & np.isfinite(ey) & (mv.size > 0)
    lo = np.where(ok, np.searchsorted(ps0 + plen, s_true - window_m, side="left"), 0)
    hi = np.where(ok, np.searchsorted(ps0, s_true + window_m, side="right"), 0)
    width = np.maximum(hi - lo, 0)
    cos_max = math.cos(math.radians(max_angle_deg))
    s_foot = np.full(n, np.nan)
    cross = np.full(n, np.nan)
    w_max = int(width.max()) if n else 0
    step = max(1, _PATH_CHUNK // max(w_max, 1))
    for a in range(0, n, step):
        b = min(n, a + step)
        w = int(width[a:b].max())
        if w <= 0:
            continue
        k = lo[a:b, None] + np.arange(w)[None, :]
        valid = k < hi[a:b, None]
        k = np.minimum(k, mv.size - 1)
        dx, dy, length = pdx[k], pdy[k], plen[k]
        rx, ry = ex[a:b, None] - px[k], ey[a:b, None] - py[k]
        u = np.clip((rx * dx + ry * dy) / (length * length), 0.0, 1.0)
        fx, fy = rx - u * dx, ry - u * dy  # from the foot to the estimate
        dist = np.hypot(fx, fy)
        s_k = ps0[k] + u * length
        same_way = pux[k] * dir_x[a:b, None] + puy[k] * dir_y[a:b, None] >= cos_max - 1e-12
        valid &= same_way & (np.abs(s_k - s_true[a:b, None]) <= window_m)
        # the feet: local minima of the distance along the path (orthogonal projections, or
        # a window edge the distance falls towards). Where the path comes back near the same
        # place (a loop, a roundabout) there are several; the one nearest the truth in
        # (along, cross) is the error, not the one that merely lies a little closer to the
        # estimate 60 m further on
        d_ok = np.where(valid, dist, np.inf)
        inf = np.full((b - a, 1), np.inf)
        local = valid & (d_ok <= np.hstack([inf, d_ok[:, :-1]])) & (
            d_ok <= np.hstack([d_ok[:, 1:], inf]))
        along = s_k - s_true[a:b, None]
        key = np.where(local, along * along + dist * dist, np.inf)
        j = np.argmin(key, axis=1)
        rows = np.arange(b - a)
        found = np.isfinite(key[rows, j])
        side = dx[rows, j] * fy[rows, j] - dy[rows, j] * fx[rows, j]  # > 0: estimate left
        s_foot[a:b] = np.where(found, s_k[rows, j], np.nan)
        c = np.copysign(dist[rows, j], np.where(side == 0, 1.0, side))
        cross[a:b] = np.where(found, c, np.nan)
    return PathErrors(et, s_true, s_foot, s_foot - s_true, cross)


def sigma_calibration(errors_m: ArrayLike, sigma_m: ArrayLike) -> dict[str, float]:
    """How honest an estimated σ is: the share of true errors within 1σ and within 2σ (68 % and
    95 % for a calibrated Gaussian σ), over epochs where both are finite and σ > 0."""
    e = np.asarray(errors_m, float)
    s = np.asarray(sigma_m, float)
    ok = np.isfinite(e) & np.isfinite(s) & (s > 0)
    if not ok.any():
        return {"n": 0, "within_1_sigma": float("nan"), "within_2_sigma": float("nan")}
    z = np.abs(e[ok]) / s[ok]
    return {"n": int(ok.sum()), "within_1_sigma": float(np.mean(z <= 1.0)),
            "within_2_sigma": float(np.mean(z <= 2.0))}


def correct_road_rate(truth_t_ns: ArrayLike, truth_way: ArrayLike, est_t_ns: ArrayLike,
                      est_way: Iterable[int | None], near_change_s: float = 0.0) -> float:
    """Share of estimate epochs whose way id equals the true way at that instant.

    The truth way at an epoch is the one of the latest truth pose at or before it. Epochs within
    ``near_change_s`` seconds of a true way change are skipped (the junction itself is ambiguous
    by geometry, not by the matcher). Epochs without a way (None) count as wrong.
    """
    tt = np.asarray(truth_t_ns, np.int64)
    tw = np.asarray(truth_way)
    et = np.asarray(est_t_ns, np.int64)
    ew = np.array([-1 if w is None else int(w) for w in est_way], dtype=np.int64)
    if et.size == 0:
        return float("nan")
    idx = np.clip(np.searchsorted(tt, et, side="right") - 1, 0, tt.size - 1)
    keep = (et >= tt[0]) & (et <= tt[-1])
    if near_change_s > 0:
        changes = tt[1:][tw[1:] != tw[:-1]]
        if changes.size:
            j = np.searchsorted(changes, et)
            lo, hi = np.clip(j - 1, 0, changes.size - 1), np.clip(j, 0, changes.size - 1)
            gap = np.minimum(np.abs(et - changes[lo]), np.abs(changes[hi] - et)) / 1e9
            keep &= gap > near_change_s
    if not keep.any():
        return float("nan")
    return float(np.mean(ew[keep] == tw[idx[keep]].astype(np.int64)))


def exclusion_distances(s_m: ArrayLike, resolved: ArrayLike, junction_s_m: ArrayLike,
                        max_distance_m: float = 1000.0) -> NDArray[np.float64]:
    """Distance driven after each junction until the wrong branches are excluded (§8.4.3).

    ``s_m`` is the true arclength of each output epoch (increasing), ``resolved[i]`` True when the
    matcher at epoch i has a single remaining alternative on the correct road. For junction j the
    result is s of the first epoch after the junction from which the matcher stays resolved up to
    the next junction, minus the junction's s; NaN when that never happens within
    ``max_distance_m`` or before the next junction.
    """
    s = np.asarray(s_m, float)
    ok = np.asarray(resolved, bool)
    js = np.sort(np.asarray(junction_s_m, float))
    out = np.full(js.size, np.nan)
    for k, j0 in enumerate(js):
        j1 = js[k + 1] if k + 1 < js.size else np.inf
        end = min(j1, j0 + max_distance_m)
        inside = np.flatnonzero((s > j0) & (s <= end))
        if inside.size == 0:
            continue
        seg = ok[inside]
        if not seg[-1]:
            continue
        # last epoch in the stretch that was not resolved: resolution starts after it
        bad = np.flatnonzero(~seg)
        first = inside[0] if bad.size == 0 else inside[bad[-1] + 1]
        out[k] = s[first] - j0
    return out


@dataclass(frozen=True)
class RouteAccuracy:
    """Newson & Krumm (2009) route mismatch on arc lengths, as on the Kubicka benchmark.

    ``accuracy`` = 1 − (d₋ + d₊)/d₀: d₀ the length of the true route, d₋ the length of true arcs
    missing from the match ("erroneously subtracted"), d₊ the length of matched arcs not in the
    true route ("erroneously added"); arcs compared as multisets, so a loop driven twice counts
    twice. It can go below 0 for a wildly wrong match. ``correct_fraction`` = matched-and-true
    length / d₀ (recall) is reported beside it, since some papers call that "accuracy".
    """

    true_length_m: float
    added_m: float
    removed_m: float
    correct_m: float

    @property
    def accuracy(self) -> float:
        if self.true_length_m <= 0:
            return float("nan")
        return 1.0 - (self.added_m + self.removed_m) / self.true_length_m

    @property
    def correct_fraction(self) -> float:
        if self.true_length_m <= 0:
            return float("nan")
        return self.correct_m / self.true_length_m

    def __add__(self, other: RouteAccuracy) -> RouteAccuracy:
        """Pool two results: the pooled accuracy is weighted by true route length."""
        return RouteAccuracy(self.true_length_m + other.true_length_m,
                             self.added_m + other.added_m, self.removed_m + other.removed_m,
                             self.correct_m + other.correct_m)

    def as_dict(self) -> dict[str, float]:
        return {"accuracy": self.accuracy, "correct_fraction": self.correct_fraction,
                "true_length_m": self.true_length_m, "added_m": self.added_m,
                "removed_m": self.removed_m, "correct_m": self.correct_m}


def route_accuracy(true_arcs: Iterable[Hashable], matched_arcs: Iterable[Hashable],
                   arc_length_m: Mapping[Hashable, float]) -> RouteAccuracy:
    """Length-weighted route accuracy of a matched arc sequence (see :class:`RouteAccuracy`)."""
    true_c = Counter(true_arcs)
    match_c = Counter(matched_arcs)
    common = true_c & match_c

    def length(c: Counter) -> float:
        return float(sum(arc_length_m[a] * n for a, n in c.items()))

    return RouteAccuracy(length(true_c), length(match_c - common), length(true_c - common),
                         length(common))
