"""The simulated drive: a kinematic car following a route, off the centreline, with ground truth.

Set-up after Czommer 2000 §7.1 (notes ch. 4.1): the plan comes from the map polygon, the
vehicle motion is split into acceleration phases with stops, and the simulation runs at a fixed
step. Differences, each for a reason:

* The car is a kinematic vehicle (rear-axle centre, curvature held constant over each step) that
  *steers* along a target path with pure pursuit, instead of a densified map polygon. So it is
  never on the digitised centreline: it keeps its lane (lane offset), wanders, changes lanes on
  multi-lane one-ways, cuts corners at junctions and turns at dead ends in a turning bulb
  (U-turns) — the effects the matcher must absorb (arclength scale, §6.1).
* The step is the CAN cycle (20 ms) and curvature is constant within a step, so every wheel's
  travel is exact (:func:`vehicle.odometry.wheel_gains`) and error-free sensors dead-reckon the
  truth to the quantisation of the sensors.
* Speed profile: curvature (lateral acceleration limit), the ways' speed limits, stops at
  junctions, acceleration and deceleration limits (forward-backward pass), then tracked in time.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import maximum_filter1d, minimum_filter1d
from scipy.signal import lfilter

from vehicle.odometry import wheel_gains
from vehicle.simulator.driver import DriverParams
from vehicle.simulator.route import RoutePolyline, WayInfo

Array = NDArray[np.float64]
DT_S = 0.02  # simulation step = CAN cycle (50 Hz)


@dataclass
class Trajectory:
    """Ground truth at every step k (t = k·dt): pose at k, motion over k → k+1."""

    t_s: Array
    x: Array
    y: Array
    theta: Array  # heading, radians CCW from east
    v: Array  # speed at t, negative when reversing
    ds: Array  # arclength of the rear-axle centre over k → k+1 (last = 0)
    kappa: Array  # curvature over k → k+1 (left +)
    route_s: Array  # arclength along the route centreline of the car's projection
    edge_index: NDArray[np.int64]  # into route.edges
    lateral_m: Array  # signed distance from the centreline (left +)
    in_tunnel: NDArray[np.bool_]
    wheel_travel: dict[str, Array]  # cumulative |travel| of each wheel at t
    route: RoutePolyline
    stops: list[tuple[float, float]] = field(default_factory=list)  # (t start, duration)

    @property
    def yaw_rate(self) -> Array:
        """Mean yaw rate over each step (rad/s, left +)."""
        return self.kappa * self.ds / DT_S

    @property
    def moving_backward(self) -> NDArray[np.bool_]:
        """At each sample: did the car arrive there backwards (reverse gear)?"""
        return np.concatenate([[False], self.ds[:-1] < 0])

    @property
    def travelled_m(self) -> Array:
        return np.concatenate([[0.0], np.cumsum(np.abs(self.ds[:-1]))])

    def lateral_acceleration(self) -> Array:
        return self.v**2 * self.kappa

    @property
    def n(self) -> int:
        return len(self.t_s)


# --------------------------------------------------------------------------- target path


def _headings(xy: Array, smooth_m: int = 3) -> Array:
    d = np.gradient(xy, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    if smooth_m > 0 and len(heading) > 2 * smooth_m + 1:
        kernel = np.ones(2 * smooth_m + 1) / (2 * smooth_m + 1)
        padded = np.pad(heading, smooth_m, mode="edge")
        heading = np.convolve(padded, kernel, mode="valid")
    return heading


def _smooth(values: Array, half_window: int) -> Array:
    if half_window <= 0 or len(values) < 3:
        return values
    kernel = np.ones(2 * half_window + 1) / (2 * half_window + 1)
    return np.convolve(np.pad(values, half_window, mode="edge"), kernel, mode="valid")


def _gauss_markov(n: int, sigma: float, corr_steps: float, rng: np.random.Generator) -> Array:
    """First-order Gauss-Markov sequence (stationary σ, correlation length in steps)."""
    if n == 0 or sigma == 0:
        return np.zeros(n)
    phi = math.exp(-1.0 / max(corr_steps, 1e-9))
    e = rng.normal(0.0, sigma * math.sqrt(1 - phi * phi), n)
    e[0] = rng.normal(0.0, sigma)
    return lfilter([1.0], [1.0, -phi], e)


@dataclass
class TargetPath:
    xy: Array
    route_s: Array  # route centreline arclength of each target point
    edge_index: NDArray[np.int64]
    sigma: Array  # arclength along the target path


def lane_offsets(route: RoutePolyline, way_info: dict[int, WayInfo], reverse_exists: list[bool],
                 params: DriverParams, rng: np.random.Generator,
                 ring: NDArray[np.bool_] | None = None) -> Array:
    """Signed lateral offset (left +) of the intended lane at each route point.

    Two-way roads: the centre of the right-hand lane (−w/2). One-way roads with n lanes: the
    right-most lane, with lane changes every ~``lane_change_every_m``. Smoothed so that lane
    changes and transitions take ~40 m, plus the driver's wander. On a one-way lasting curve
    tighter than ``ring_radius_m`` (a roundabout's ring, a slip road's curve) they take ~8 m:
    the 40 m transition from a two-way road's right lane (−w/2) to a ring's lane (0) kept
    the car 0.5–1 m outside a 54 m ring for 20 m after its entry and before its exit.
    ``ring``: :func:`ring_points` of the route, if the caller has it already.
    """
    n = len(route.s)
    w = params.lane_width_m
    target = np.empty(n)
    lane = 0
    next_change = rng.exponential(params.lane_change_every_m)
    for i in range(n):
        k = int(route.edge_index[i])
        info = way_info.get(route.ways[k], WayInfo())
        if reverse_exists[k]:
            target[i] = -w / 2
            continue
        lanes = info.lanes
        if lanes > 1 and route.s[i] >= next_change:
            lane = (lane + 1) % lanes if lane == 0 else lane - 1
            next_change = route.s[i] + rng.exponential(params.lane_change_every_m)
        lane = min(lane, lanes - 1)
        target[i] = (-(lanes - 1) / 2 + lane) * w
    step = max(float(route.s[1] - route.s[0]), 1e-6) if n > 1 else 1.0
    smooth = _smooth(target, int(20.0 / step))
    # on a small ring the lane is the ring's own: a car enters its circulating lane on the
    # entry curve and leaves it on the exit curve, it does not drift out over 20 m of ring
    if ring is None:
        ring = ring_points(route, reverse_exists, params)
    on_ring = np.clip(_smooth(ring.astype(float), int(4.0 / step)), 0.0, 1.0)
    target = (1.0 - on_ring) * smooth + on_ring * _smooth(target, int(4.0 / step))
    # smoothed so the wander is a gentle weave, not curvature noise
    half = int(params.wander_length_m / 4 / step)
    wander = _smooth(_gauss_markov(n + 2 * half, params.wander_m, params.wander_length_m / step,
                                   rng), half)[half:half + n]
    return target + wander * params.wander_m / max(float(np.std(wander)), 1e-9) \
        if n > 10 else target


def _lasting_radius(xy: Array, step: float, gap_m: float = 4.0, reach_m: float = 10.0
                    ) -> Array:
    """Radius of the curve the line keeps turning on at *both* sides of each point (inf on a
    straight or where one side is straight): from the smaller of its segments' turns
    (whichever way) from ``gap_m`` to ``reach_m`` before and after the point. A junction
    corner between straight legs has one straight side at every point (the gap skips the few
    metres over which a lane offset's normal turns round the vertex); a roundabout's ring a
    few metres past its entry turns at both sides (the ring behind, the entry's kink counted
    too, so the ring is found from its first metres, and the ring ahead)."""
    n = len(xy)
    if n < 3:
        return np.full(n, np.inf)
    d = np.diff(xy, axis=0)
    seg_turn = np.diff(np.unwrap(np.arctan2(d[:, 1], d[:, 0])))  # at points 1..n-2, left +
    k = max(round(reach_m / step), 2)
    g = min(max(round(gap_m / step), 0), k - 1)
    i = np.arange(n)
    cum = np.concatenate([[0.0], np.cumsum(np.abs(seg_turn))])  # between segment 0 and j
    # point i lies between segment i-1 (behind) and segment i (ahead)
    ahead = cum[np.clip(i + k, 0, n - 2)] - cum[np.clip(i + g, 0, n - 2)]
    behind = cum[np.clip(i - 1 - g, 0, n - 2)] - cum[np.clip(i - 1 - k, 0, n - 2)]
    turn = np.maximum(0.0, np.minimum(ahead, behind))
    with np.errstate(divide="ignore"):
        return np.where(turn > 1e-9, (k - g) * step / np.maximum(turn, 1e-12), np.inf)


def _lasting_turn_sigma(xy: Array, step: float, max_shrink_m: float, widest_m: float,
                        keep: Array) -> Array:
    """The widest average (at most ``widest_m``) at each point that moves a lasting curve
    through it (:func:`_lasting_radius` r, where ``keep``) by at most ``max_shrink_m``: a
    Gaussian average shrinks a circle of radius r by σ²/2r, so σ = √(2·r·max_shrink_m)."""
    radius = _lasting_radius(xy, step)
    limit = np.where(keep, np.minimum(np.sqrt(2.0 * radius * max_shrink_m), widest_m), widest_m)
    # σ changes gradually (a minimum then a mean over ±3 m keep it below each point's limit)
    half = max(round(3.0 / step), 1)
    return _smooth(minimum_filter1d(limit, size=2 * half + 1, mode="nearest"), half)


def ring_points(route: RoutePolyline, reverse_exists: list[bool], params: DriverParams
                ) -> NDArray[np.bool_]:
    """Route points on a one-way lasting curve tighter than ``params.ring_radius_m`` (a
    roundabout's ring, a slip road's loop; :func:`_lasting_radius` of the centreline, the
    entry's kink counted so that the ring is found from its first metres)."""
    if len(route.s) < 3:
        return np.zeros(len(route.s), dtype=bool)
    step = max(float(route.s[1] - route.s[0]), 1e-6)
    return (_lasting_radius(route.xy, step) < params.ring_radius_m) & \
        ~np.asarray(reverse_exists, dtype=bool)[route.edge_index]


def round_corners(xy: Array, s: Array, sigma_m: float, max_shrink_m: float = math.inf,
                  centreline: Array | None = None, keep: Array | None = None) -> Array:
    """The lane line with its corners rounded the way a driver takes them.

    A driver steers into a junction turn before the corner and out of it after, on a curve
    whose curvature rises and falls smoothly, never reaching the polygon's vertex; a curve
    that lasts (a roundabout, a bend drawn with many vertices) is followed, not cut. A
    Gaussian average of the positions along the line (σ = ``sigma_m`` of arclength) rounds a
    corner so: it keeps straight legs where they are (a symmetric average of a line is the
    line), so nothing drifts from corner to corner, and cuts a 90° corner by about 0.56σ (the
    inside of a circular arc of radius ≈ 1.4σ). A lasting curve of radius r it would shrink
    by σ²/2r (1.6 m of a roundabout's 8 m), so the average is that wide only where the turn
    is a corner: where most of the heading change over ±10 m happens within ±2 m (a vertex);
    elsewhere σ falls to 1 m (the polygon's kinks smoothed, the curve kept). The ends are
    padded by point reflection so that the average keeps them in place. Without this the
    pure-pursuit driver aimed at the bare vertex and, with its steering-rate limit, swung
    metres wide of it and looped at short edges. Turns sharper than about 140° still ask for
    more than the car's lock: it swings wide there, as a car does at such a junction.

    The corner's width reaches ±10 m beyond it; where that is a lasting curve to keep (the
    points ``keep``: a small roundabout's ring behind its entry and before its exit,
    :func:`ring_points`), σ is held to what shrinks the curve by at most ``max_shrink_m``
    (:func:`_lasting_turn_sigma`), so the car keeps the ring's lane there (σ 5 m drew an
    8.6 m ring 1.5 m inside for 15 m after each entry and before each exit); every other
    corner is rounded as before. The curve is measured on ``centreline`` (the road's
    polygon at the same points) if given: a lane line offset inside a sharp corner folds
    back on itself, and its folds read as turns.
    """
    if sigma_m <= 0 or len(xy) < 3:
        return xy
    step = max(float(np.median(np.diff(s))), 1e-6)
    heading = _headings(xy, smooth_m=0)
    idx = np.arange(len(xy))

    def turned(reach_m: float) -> Array:
        k = max(round(reach_m / step), 1)
        return np.abs(heading[np.minimum(idx + k, len(xy) - 1)] - heading[np.maximum(idx - k, 0)])

    near, wide = turned(2.0), turned(10.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        corner = np.where(wide > math.radians(20.0),
                          np.clip((near / wide - 0.3) / 0.4, 0.0, 1.0), 1.0)
    corner = maximum_filter1d(corner, size=2 * round(10.0 / step) + 1)
    sigmas = np.round(sigma_m * corner / 0.5) * 0.5
    if math.isfinite(max_shrink_m) and keep is not None and keep.any():
        line = xy if centreline is None else centreline
        sigmas = np.minimum(sigmas, np.floor(_lasting_turn_sigma(line, step, max_shrink_m,
                                                                 sigma_m, keep) / 0.25) * 0.25)
    sigmas = np.maximum(1.0, sigmas)
    out = np.empty_like(xy)
    for sig in np.unique(sigmas):  # one convolution per width (steps of 0.5 m)
        half = min(math.ceil(3.0 * sig / step), len(xy) - 2)
        u = np.arange(-half, half + 1) * step
        kernel = np.exp(-0.5 * (u / sig) ** 2)
        kernel /= kernel.sum()
        padded = np.vstack([2 * xy[0] - xy[half:0:-1], xy, 2 * xy[-1] - xy[-2:-half - 2:-1]])
        rows = sigmas == sig
        for k in (0, 1):
            out[rows, k] = np.convolve(padded[:, k], kernel, mode="valid")[rows]
    return out


def build_target_path(route: RoutePolyline, offsets: Array, params: DriverParams,
                      ring: NDArray[np.bool_] | None = None) -> TargetPath:
    """Offset the centreline by the lane offsets; insert a turning bulb at every U-turn.

    The lane line is offset and rounded piece by piece between the U-turns (an average
    across the reversal would draw both legs of a dead-end stub towards each other). The
    bulb follows the stub's own line: over the 25 m before it the car swings out to the
    right along the road's normals, then turns left round a circle of ``u_turn_radius_m``
    set on the road 4 m before the dead end (reaching 2 m beyond it) into its lane back.
    A bulb built on the straight line of the stub's last metres (the earlier one) left
    the road where a short or bent stub turned within the approach, and the car, steering
    at the jump, looped up to 10 m beside the road (Monaco 2, north Bayreuth 2). ``ring``
    (:func:`ring_points`) marks the lasting curves whose radius the corner rounding keeps.
    """
    n = len(route.s)
    cuts = sorted({int(np.searchsorted(route.s, s_u)) for s_u in route.u_turn_at}
                  & set(range(1, n - 1)))
    bounds = [0, *cuts, n - 1]
    xy = np.empty_like(route.xy)
    normal = np.empty_like(route.xy)
    for a, b in itertools.pairwise(bounds):
        lo = a + 1 if a > 0 else 0  # the U-turn's node belongs to the piece that reaches it
        piece = slice(a, b + 1)
        heading = _headings(route.xy[piece])
        nrm_p = np.column_stack([-np.sin(heading), np.cos(heading)])
        line = round_corners(route.xy[piece] + offsets[piece, None] * nrm_p, route.s[piece],
                             params.corner_smoothing_m, params.lasting_curve_shrink_m,
                             centreline=route.xy[piece],
                             keep=None if ring is None else ring[piece])
        xy[lo:b + 1] = line[lo - a:]
        normal[lo:b + 1] = nrm_p[lo - a:]
    keep = np.ones(len(xy), dtype=bool)
    inserts: list[tuple[int, Array, Array]] = []
    r = params.u_turn_radius_m
    for s_u in route.u_turn_at:
        i_u = int(np.searchsorted(route.s, s_u))
        if i_u <= 0 or i_u >= len(route.s) - 1:
            continue
        delta = r - 2.0  # the bulb reaches 2 m beyond the dead end node
        approach = 25.0
        i_d = min(max(int(np.searchsorted(route.s, s_u - delta)), 0), i_u)
        nrm = normal[i_d]
        t = np.array([nrm[1], -nrm[0]])  # the stub's direction where the circle is set
        w = -float(np.mean(offsets[max(i_u - 30, 0):max(i_u - 10, 1)]))  # > 0: right of centre
        swing_to = w - 2 * r
        ramp = (route.s >= s_u - approach - delta) & (route.s < s_u - delta)
        u = (route.s[ramp] - (s_u - approach - delta)) / approach
        smooth = u * u * (3 - 2 * u)
        xy[ramp] += ((swing_to - offsets[ramp]) * smooth)[:, None] * normal[ramp]
        drop = (route.s >= s_u - delta) & (route.s < s_u + delta)
        keep &= ~drop
        centre = route.xy[i_d] + (w - r) * nrm
        # a left turn around the centre: from lateral w − 2r (heading +t) to lateral w (−t)
        angles = np.linspace(0.0, math.pi, max(8, int(math.pi * r / 0.8)))
        arc = centre + r * (np.outer(np.sin(angles), t) - np.outer(np.cos(angles), nrm))
        arc_s = np.linspace(s_u - delta, s_u + delta, len(arc))
        inserts.append((int(np.searchsorted(route.s, s_u - delta)), arc, arc_s))
    pieces_xy, pieces_s, pieces_e = [], [], []
    last = 0
    idx_all = np.arange(len(xy))
    for pos, arc, arc_s in sorted(inserts, key=lambda p: p[0]):
        sel = idx_all[last:pos][keep[last:pos]]
        pieces_xy += [xy[sel], arc]
        pieces_s += [route.s[sel], arc_s]
        e_u = route.edge_index[min(pos, len(xy) - 1)]
        pieces_e += [route.edge_index[sel], np.full(len(arc), e_u)]
        last = pos
    sel = idx_all[last:][keep[last:]]
    pieces_xy.append(xy[sel])
    pieces_s.append(route.s[sel])
    pieces_e.append(route.edge_index[sel])
    pxy = np.vstack(pieces_xy)
    sigma = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pxy, axis=0).T))])
    return TargetPath(pxy, np.concatenate(pieces_s), np.concatenate(pieces_e).astype(np.int64),
                      sigma)


# --------------------------------------------------------------------------- speed profile


def path_curvature(xy: Array, sigma: Array, half_window_m: float = 4.0) -> Array:
    """Curvature of a polyline from its smoothed heading (for speed limits, not for steering)."""
    heading = np.unwrap(np.arctan2(*np.gradient(xy, axis=0).T[::-1]))
    step = max(float(np.median(np.diff(sigma))), 1e-3) if len(sigma) > 1 else 1.0
    heading = _smooth(heading, int(half_window_m / step))
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.gradient(heading, sigma)
    return np.nan_to_num(k)


def speed_profile(path: TargetPath, route: RoutePolyline, way_info: dict[int, WayInfo],
                  stops_sigma: list[float], params: DriverParams) -> Array:
    """Allowed speed at each target point: curvature, limits, stops, then accel/decel limits."""
    kappa = np.abs(path_curvature(path.xy, path.sigma))
    limit = np.array([way_info.get(route.ways[int(e)], WayInfo()).maxspeed_kmh
                      for e in path.edge_index]) / 3.6
    limit = np.minimum(limit * params.speed_factor, params.max_speed_kmh / 3.6)
    with np.errstate(divide="ignore"):
        v = np.minimum(limit, np.sqrt(params.a_lat_max / np.maximum(kappa, 1e-9)))
    v[0] = v[-1] = 0.0
    for s_stop in stops_sigma:
        v[int(np.searchsorted(path.sigma, s_stop))] = 0.0
    ds = np.diff(path.sigma)
    for i in range(1, len(v)):  # acceleration limit forwards
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2 * params.a_acc * ds[i - 1]))
    a_dec = 0.9 * params.a_dec
    for i in range(len(v) - 2, -1, -1):  # deceleration limit backwards
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * a_dec * ds[i]))
    return v


def choose_stops(net, route: RoutePolyline, path: TargetPath, params: DriverParams,
                 rng: np.random.Generator) -> list[float]:
    """Target-path arclengths where the driver stops (junctions; more often where it turns)."""
    stops = []
    for i in range(1, len(route.edges)):
        prev_e, e = route.edges[i - 1], route.edges[i]
        node = int(net.edge_to[prev_e])
        if len(net.out_edges(node)) <= 2 or net.reverse_edge(prev_e) == e:
            continue  # no junction, or a U-turn (slow anyway)
        g0, g1 = net.edge_geometry(prev_e), net.edge_geometry(e)
        h0 = math.atan2(*(g0[-1] - g0[-2])[::-1])
        h1 = math.atan2(*(g1[1] - g1[0])[::-1])
        turn = abs((h1 - h0 + math.pi) % (2 * math.pi) - math.pi)
        p = params.stop_probability if turn > math.radians(30) else \
            params.straight_stop_probability
        if rng.random() < p:
            on_edge = np.flatnonzero(path.edge_index == i - 1)
            if len(on_edge):
                stops.append(float(path.sigma[on_edge[-1]]) - 6.0)  # before the junction
    return [s for s in stops if 10.0 < s < path.sigma[-1] - 10.0]


# --------------------------------------------------------------------------- the drive


def drive(net, route: RoutePolyline, way_info: dict[int, WayInfo], geometry, *,
          params: DriverParams | None = None, seed: int = 0, duration_s: float | None = None
          ) -> Trajectory:
    """Drive the route from standstill to standstill (or until ``duration_s``).

    ``geometry`` is the vehicle's :class:`~vehicle.profile.Geometry` (half track, wheelbase):
    the wheel travel uses it, so the profile the odometer uses is the true one.
    """
    params = params or DriverParams()
    rng = np.random.default_rng([seed, 0x7A55E])
    reverse_exists = [net.reverse_edge(e) >= 0 for e in route.edges]
    ring = ring_points(route, reverse_exists, params)
    offsets = lane_offsets(route, way_info, reverse_exists, params, rng, ring)
    path = build_target_path(route, offsets, params, ring)
    stops_sigma = choose_stops(net, route, path, params, rng)
    v_prof = speed_profile(path, route, way_info, stops_sigma, params)
    dwell = {s: float(rng.uniform(*params.stop_duration_s)) for s in stops_sigma}
    pending_stops = sorted(stops_sigma)

    n_path = len(path.xy)
    max_steps = int((duration_s if duration_s is not None else 1e7) / DT_S) + 1
    x, y = float(path.xy[0, 0]), float(path.xy[0, 1])
    d0 = path.xy[min(3, n_path - 1)] - path.xy[0]
    theta = math.atan2(d0[1], d0[0])
    v, kappa, i_near = 0.0, 0.0, 0
    hold_until = params.start_standstill_s
    a_half, b = geometry.half_track_m, geometry.wheelbase_m
    rows: list[tuple[float, ...]] = []
    stops: list[tuple[float, float]] = []
    finished_at: float | None = None
    reversing, reverse_done, reversed_m = False, params.reverse_at_end_m <= 0, 0.0
    t = 0.0
    pxy = path.xy
    for k in range(max_steps):
        t = k * DT_S
        # projection onto the target path (monotone local search)
        lo, hi = (max(i_near - 40, 0) if reversing else i_near), min(i_near + 40, n_path - 1)
        seg = pxy[lo:hi + 1]
        dist2 = (seg[:, 0] - x) ** 2 + (seg[:, 1] - y) ** 2
        i_near = lo + int(np.argmin(dist2))
        j = min(i_near, n_path - 2)
        a_pt, b_pt = pxy[j], pxy[j + 1]
        ab = b_pt - a_pt
        len2 = float(ab @ ab)
        frac = 0.0 if len2 == 0 else min(max(((x - a_pt[0]) * ab[0] + (y - a_pt[1]) * ab[1])
                                             / len2, 0.0), 1.0)
        sig = path.sigma[j] + frac * (path.sigma[j + 1] - path.sigma[j])
        route_s = path.route_s[j] + frac * (path.route_s[j + 1] - path.route_s[j])
        edge_k = int(path.edge_index[j + 1] if frac > 0.5 else path.edge_index[j])
        # speed: hold at stops, creep to the stop line, else track the profile
        holding = t < hold_until or finished_at is not None
        if not holding:
            if pending_stops and sig >= pending_stops[0] - 0.5:
                s_stop = pending_stops.pop(0)
                hold_until = t + dwell[s_stop]
                stops.append((t, dwell[s_stop]))
                holding = True
            elif sig >= path.sigma[-1] - 0.6:
                finished_at = t
                holding = True
        if finished_at is not None and not reverse_done and not reversing \
                and t >= finished_at + 1.0 and v == 0.0:
            reversing = True
        if reversing:  # straight back, slowing down for the end of the manoeuvre
            remaining = params.reverse_at_end_m - reversed_m
            v_target = -min(params.reverse_speed_mps,
                            math.sqrt(max(remaining, 0.0) * params.a_dec * 0.5))
            if remaining <= 0.02 or (remaining < 0.3 and v > -0.1):
                v_target, reversing, reverse_done, finished_at = 0.0, False, True, t
            v_next = v + min(max(v_target - v, -params.a_acc * DT_S), params.a_dec * DT_S)
            if not reversing:
                v_next = 0.0
        elif holding:
            v_next = max(v - 2 * params.a_dec * DT_S, 0.0)
        else:
            v_cmd = max(float(np.interp(sig, path.sigma, v_prof)), 0.5)
            # a driver who finds the curve tighter than planned slows down
            v_cmd = min(v_cmd, max(math.sqrt(1.2 * params.a_lat_max / max(abs(kappa), 1e-6)),
                                   0.5))
            v_next = v + min(max(v_cmd - v, -params.a_dec * DT_S), params.a_acc * DT_S)
        # steering: pure pursuit towards the lookahead point
        look = max(params.min_lookahead_m, params.lookahead_s * v)
        target_sigma = sig + look
        ti = min(int(np.searchsorted(path.sigma, target_sigma)), n_path - 1)
        tx, ty = pxy[ti]
        if ti >= n_path - 1:  # extend beyond the end of the path along its last direction
            last_dir = pxy[-1] - pxy[-2]
            last_dir = last_dir / max(float(np.hypot(*last_dir)), 1e-9)
            extra = target_sigma - path.sigma[-1]
            tx, ty = pxy[-1] + max(extra, 0.0) * last_dir
        alpha = math.atan2(ty - y, tx - x) - theta
        alpha = (alpha + math.pi) % (2 * math.pi) - math.pi
        dist = max(math.hypot(tx - x, ty - y), 1e-3)
        kappa_cmd = max(-params.kappa_max, min(params.kappa_max, 2 * math.sin(alpha) / dist))
        if reversing or v_next < 0:
            kappa_cmd = 0.0
        dk = params.kappa_rate * DT_S
        kappa = kappa + max(-dk, min(dk, kappa_cmd - kappa))
        ds = 0.5 * (v + v_next) * DT_S
        rows.append((t, x, y, theta, v, ds, kappa, route_s, edge_k))
        # exact arc update
        dphi = kappa * ds
        chord = ds * (math.sin(dphi / 2) / (dphi / 2) if abs(dphi) > 1e-12 else 1.0)
        x += chord * math.cos(theta + dphi / 2)
        y += chord * math.sin(theta + dphi / 2)
        theta += dphi
        v = v_next
        reversed_m -= min(ds, 0.0)
        if finished_at is not None and reverse_done and v == 0.0 \
                and t >= finished_at + params.start_standstill_s:
            break
    arr = np.array(rows)
    arr[-1, 5] = 0.0  # nothing after the last pose
    ds_arr, kappa_arr = arr[:, 5], arr[:, 6]
    f_l, f_r = wheel_gains(kappa_arr, a_half, b)
    rear_l, rear_r = 1.0 - a_half * kappa_arr, 1.0 + a_half * kappa_arr
    travel = {}
    for wheel, gain in (("front_left", f_l), ("front_right", f_r), ("rear_left", rear_l),
                        ("rear_right", rear_r)):
        travel[wheel] = np.concatenate([[0.0], np.cumsum(np.abs(ds_arr * gain))[:-1]])
    edge_index = arr[:, 8].astype(np.int64)
    lateral = _lateral_from_centreline(route, arr[:, 7], arr[:, 1], arr[:, 2])
    tunnel_of_edge = np.array([way_info.get(w, WayInfo()).tunnel for w in route.ways])
    return Trajectory(t_s=arr[:, 0], x=arr[:, 1], y=arr[:, 2], theta=arr[:, 3], v=arr[:, 4],
                      ds=ds_arr, kappa=kappa_arr, route_s=arr[:, 7], edge_index=edge_index,
                      lateral_m=lateral, in_tunnel=tunnel_of_edge[edge_index],
                      wheel_travel=travel, route=route, stops=stops)


def _lateral_from_centreline(route: RoutePolyline, route_s: Array, x: Array, y: Array
                             ) -> Array:
    """Signed distance (left +) of each pose from the route centreline at its route arclength."""
    i = np.clip(np.searchsorted(route.s, route_s, side="right") - 1, 0, len(route.s) - 2)
    a, b = route.xy[i], route.xy[i + 1]
    ab = b - a
    length = np.maximum(np.hypot(ab[:, 0], ab[:, 1]), 1e-9)
    return ((x - a[:, 0]) * -ab[:, 1] + (y - a[:, 1]) * ab[:, 0]) / length
