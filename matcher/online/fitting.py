"""The engine's fits: the measured and the route profile, the profile fit, the coordinate methods.

The profile on the arclength grid (local cubic, §3.4), the 4-parameter fit of the measured
heading or curvature profile against each alternative's route (6.1.2), the curve count that
says whether the window can place the car (8.4.2); the coordinate methods of §6.2: the
Helmert similarity of the dead-reckoned window, and the translation that removes an
uncorrected fix's slowly varying offset (recursive form).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from matcher.algorithms.decision import DECISION
from matcher.localfit import LocalCubicFit, grid_over
from matcher.online.alternatives import (
    Alternative,
    RouteLink,
    project_on_links,
    route_polyline,
)
from matcher.online.corners import lane_mitres, square_corners
from matcher.online.gating import GatedFix
from matcher.online.profilefit import (
    UniformCubicPrefixes,
    fit_profile,
    fit_summary,
    last_curve_end,
    meets,
    nanmean,
    refit_from_starts,
    summary_of,
    uniform_local_cubic,
)
from matcher.online.state import Part


@dataclass(frozen=True)
class _ProfileResult:
    s: float  # route arclength of the vehicle now
    sigma_s: float
    sigma0: float
    plausible: bool
    converged: bool  # an unconverged fit says nothing about the route
    #: the fit's value offset b and its σ (§6.1: the curvature image's b is the heading's
    #: drift per metre left in the measured profile), and the measured arclength it was
    #: made at (a fit carried forward keeps it)
    offset: float = math.nan
    offset_sigma: float = math.nan
    at_s: float = math.nan
    #: the fit's arclength scale m and its σ (uninflated, the prior's included): the
    #: odometer's scale error left in the measured arclength (matcher.online.calibration)
    scale: float = math.nan
    scale_sigma: float = math.nan
    #: the arclength scale m alone is plausible (§8.4.3: on a wrong route it is off by
    #: tens of per cent; the value scale a, with the offset b free, is looser)
    scale_plausible: bool = True


class Fitting(Part):
    """Profile and coordinate fits of the measured track against an alternative."""

    def _translated_fix(self, alt: Alternative, g: GatedFix, centre: float
                        ) -> tuple[float, float]:
        """The uncorrected fix with the route's estimated offset removed. A route without an
        estimate yet (the first uncorrected fix on it) takes the fix's whole residual against
        its predicted position as the offset: one fix says nothing about which road."""
        st = self.state
        if alt.fit_offset is None:
            px, py, _h = st._geometry.position(*alt.locate(centre))
            alt.fit_offset = (g.x - px, g.y - py, g.t_ns)
        ox, oy, _t = alt.fit_offset
        return g.x - ox, g.y - oy

    def _update_translation(self, alt: Alternative, g: GatedFix, s: float) -> float:
        """Move the route's offset estimate towards this fix's residual (fix minus the matched
        point at route arclength s), exponentially over ``translation_time_s``: the recursive
        form of the window's translation. Returns the prior's share of the residual (an
        offset beyond what SA makes, relative to ``translation_prior_m``); a route that needs
        more than ``translation_max_m`` is implausible (§8.4.3) and gets a residual that
        excludes it."""
        st = self.state
        ox, oy, t_last = alt.fit_offset
        px, py, _h = st._geometry.position(*alt.locate(s))
        vx, vy = g.x - px, g.y - py
        k = 1.0 - math.exp(-max(g.t_ns - t_last, 0) * 1e-9 / st._tuning.translation_time_s)
        ox, oy = ox + k * (vx - ox), oy + k * (vy - oy)
        alt.fit_offset = (ox, oy, g.t_ns)
        size2 = ox * ox + oy * oy
        if size2 > st._tuning.translation_max_m ** 2:
            return math.inf
        return size2 / st._tuning.translation_prior_m ** 2

    def _fit_or_carry(self, alt: Alternative, method: str,
                      measured: list[tuple[np.ndarray, np.ndarray] | None]) -> None:
        """Set ``alt.profile``: its last fit carried forward when the window moved by less
        than ``profile_refit_m`` since (high-rate GNSS), else a new fit against the
        measured profile (made once per epoch into ``measured``)."""
        st = self.state
        recent = alt.last_fit
        if recent is not None and recent[0] == method and \
                st._s_meas - recent[1] < st._tuning.profile_refit_m:
            alt.profile = replace(recent[2], s=recent[2].s + st._s_meas - recent[1])
            return
        if not measured:
            measured.append(self._measured_profile(method))
        alt.profile = self._profile_fit(alt, method, measured[0]) \
            if measured[0] is not None else None
        alt.last_fit = (method, st._s_meas, alt.profile) if alt.profile is not None else None

    def _similarity_carried(self, alt: Alternative) -> tuple[float, float] | None:
        """:meth:`_similarity`, recomputed only after the vehicle moved ``profile_refit_m``
        on the same alternative and carried forward by the driven distance in between."""
        st = self.state
        cached = st._similarity_cache
        if cached is not None and cached[0] is alt and \
                st._s_meas - cached[1] < st._tuning.profile_refit_m:
            result = cached[2]
            return None if result is None else (result[0] + st._s_meas - cached[1],
                                                result[1])
        result = self._similarity(alt)
        st._similarity_cache = (alt, st._s_meas, result)
        return result

    def _similarity(self, alt: Alternative) -> tuple[float, float] | None:
        """Helmert similarity (6.2.2) of the dead-reckoned window onto the
        alternative's route, slid over all offsets (``matcher.algorithms.coordinates``); the
        current dead-reckoned point, transformed, projected onto the route gives the arclength.
        Returns (route arclength, point error) or None. Used while the window holds fewer than
        two curves, where the profile images are not unique."""
        st = self.state
        from matcher.algorithms.coordinates import (
            dead_reckoned_track,
            match_similarity,
            resample_polyline,
        )

        samples = st._samples
        if not st._has_can or len(samples) < 20 or samples.span() < st._tuning.min_similarity_m:
            return None
        sv = samples.s
        if st.yaw_bias_rad_s is None and not st.heading_drift_per_m:
            # an unknown gyro bias (or wheel drift) bends the dead-reckoned track: no Helmert
            return None
        phi = st.corrected_heading(samples.phi_gyro, sv, samples.t_s)
        xy = np.column_stack(dead_reckoned_track(sv, phi))
        span = sv[-1] - sv[0]
        links = alt.tail_edges(alt.s - span - st._tuning.similarity_margin_m)
        pts, ss = route_polyline(st.net, links)
        lo, hi = alt.s - span - st._tuning.similarity_margin_m, \
            alt.s + st._tuning.similarity_margin_m
        keep = (ss >= lo) & (ss <= hi)
        if keep.sum() < 2:
            return None
        route = resample_polyline(pts[keep], st._tuning.similarity_step_m)
        measured = resample_polyline(xy, st._tuning.similarity_step_m)
        if measured.shape[0] < 8 or route.shape[0] < measured.shape[0]:
            return None
        fit = match_similarity(measured, route, st._tuning.similarity_step_m)
        if not fit.success or fit.reflected or \
                abs(fit.scale_x - 1.0) > DECISION.max_scale_deviation:
            return None
        x_now, y_now = fit.transform(xy[-1:])[0]
        s_now, _d, _h = project_on_links(st._geometry, links, float(x_now), float(y_now),
                                         alt.s - st._tuning.max_profile_jump_m,
                                         alt.s + st._tuning.max_profile_jump_m)
        return s_now, max(fit.point_error, st._tuning.similarity_sigma_floor_m)

    def calibration_fit(self, alt: Alternative, method: str) -> _ProfileResult | None:
        """The profile fit of ``alt`` on the window with its junction corners squared to the
        map's centreline polygon (lane mitres included, :func:`square_corners`), for the
        calibration only (matcher.online.calibration): the engine's own fit, on the driven
        arclength, has m and b biased by the corners the car rounds. The alternative's
        start for its next fit is left as it was."""
        st = self.state
        net, d = st.net, st.config.lane_offset_m

        def lane(x: float) -> tuple[float, float]:
            s = alt.s + x  # (the corner's route arclength, to the metres the fit places it)
            return tuple(d if net.edge_reverse[alt.link_at(s + ds).edge] >= 0 else 0.0
                         for ds in (-5.0, 5.0))

        measured = self._measured_profile(
            method, square=True, lane=lane if d and st._tuning.calib_lane_mitres else None)
        if measured is None:
            return None
        start = alt.fit_start  # (warm from the engine's fit: the same basin, fewer steps)
        try:
            return self._profile_fit(alt, method, measured)
        finally:
            alt.fit_start = start

    def _measured_profile(self, method: str, square: bool | None = None,
                          lane: Callable[[float], tuple[float, float]] | None = None
                          ) -> tuple[np.ndarray, np.ndarray] | None:
        """(x, f1): the measured heading (or curvature) over the window at the fit grid, x
        relative to the current position, interior points only (two-sided windows)."""
        st = self.state
        cfg = st.config
        samples = st._samples
        xs = samples.s - st._s_meas
        # the standstill-estimated bias (8.2.3 ZUPT) and the learnt wheel drift removed
        phi = st.corrected_heading(samples.phi_gyro, samples.s, samples.t_s)
        step = st._tuning.fine_step_m
        if st._tuning.square_corners if square is None else square:
            # the junction corners drawn as the map draws them (matcher.online.corners)
            xs, phi, _n = square_corners(
                xs, phi, step, st._tuning.corner_straight_kappa, st._tuning.corner_min_leg_m,
                st._tuning.corner_leg_fit_m, st._tuning.corner_min_turn,
                st._tuning.corner_max_turn_m, lane)
        fine = np.arange(xs[0], xs[-1], step)
        if fine.size < 10:
            return None
        fit = uniform_local_cubic(fine[0], step, np.interp(fine, xs, phi), cfg.half_window_m)
        hw = cfg.half_window_m
        # only grid points with a two-sided window: at the current position the measured
        # profile is one-sided (the road ahead is not driven yet) while the map's is not, and
        # that mismatch biases the shift; the arclength model y = m·x − u carries the fitted
        # shift to x = 0 instead
        grid = grid_over(fine[0] + hw, -hw, cfg.profile_step_m)
        if grid.size < 30:
            return None
        f1 = fit.derivative(grid) if method == "curvature" else fit.value(grid)
        return grid, np.asarray(f1)

    def _route_profile(self, alt: Alternative) -> LocalCubicFit | None:
        """Smoothed heading of the alternative's route around the window (local cubic fit,
        3.4), cached on the alternative and rebuilt only every few tens of metres. A route
        whose profile begins at its chain's first point (a start position a few hundred
        metres from where its route begins) takes it as a prefix of the chain's
        (:class:`UniformCubicPrefixes`: the same bits, a few rows made of its own). With
        ``lane_arclength`` its grid is the lane's arclength (:meth:`_lane_arclength`;
        :func:`_lane_of` and :func:`_map_of` convert)."""
        st = self.state
        cfg = st.config
        cache = alt.route_cache
        if cache is not None and alt.s - cache[0] < st._tuning.route_cache_m:
            return cache[1]
        s_lo = alt.s - cfg.window_m - 2 * cfg.half_window_m
        s_hi = alt.s + st._tuning.route_cache_m
        links = alt.tail_edges(s_lo)
        key, (ss, heading, starts) = self._route_headings_keyed(links)
        fit = chain = lane = None
        if heading is not None:  # (long enough for a profile)
            if st._tuning.lane_arclength and st.config.lane_offset_m:
                lane = self._lane_arclength(key, links, heading, starts)
            lane_starts = starts if lane is None else lane[1]
            step = st._tuning.fine_step_m
            lo = _lane_of(lane, max(s_lo, ss[0]))
            hi = _lane_of(lane, min(s_hi, ss[-1]))
            fine = np.arange(lo, hi, step)
            if fine.size < 2:
                alt.route_cache = (alt.s, None, None, None, None)
                return None
            if s_lo <= ss[0]:
                chain = self._chain_profile(key, ss, heading, lane_starts)
                fit = chain[0].prefix(fine.size)
            else:
                steps = heading[_side_index(lane_starts, fine)]
                fit = uniform_local_cubic(fine[0], step, steps, cfg.half_window_m)
            if not np.isfinite(fit.coeffs[:, 0]).all():  # route shorter than one window
                fit = chain = None
        alt.route_cache = (alt.s, fit, None, chain, lane)
        return fit

    def _lane_arclength(self, key: tuple, links: list[RouteLink], heading: np.ndarray,
                        starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(map arclength, lane arclength) where each side of the chain starts: the
        arclength of the line ``lane_offset_m`` right of a two-way road's centreline (the
        lane the car keeps; a one-way road's centreline itself), equal at the chain's first
        point. At a vertex turning θ (left +) between sides offset d1 and d2 the lane's
        polygon is (d1 + d2)·tan(θ/2) longer than the centreline's (the mitre of the two
        offset lines): metres at every junction turn, which the measured profile's squared
        corners (:mod:`matcher.online.corners`) keep and the map's centreline would not.
        Kept per chain, as the chain's headings are."""
        memo = getattr(self, "_lane_memo", None)
        if memo is None or len(memo) >= 512:
            memo = self._lane_memo = {}
        hit = memo.get(key)
        if hit is None:
            st = self.state
            link_start = np.array([link.start_s for link in links])
            edges = np.array([link.edge for link in links])
            side_link = _side_index(link_start, starts)
            d = np.where(st.net.edge_reverse[edges[side_link]] >= 0, st.config.lane_offset_m,
                         0.0)
            mitre = lane_mitres(heading, d, st._tuning.corner_max_mitre_turn)
            # (a short side inside a turn shrinks to nothing on the lane: the offset polygon
            # would run backwards there, the lane's skips it)
            hit = (starts,
                   np.maximum.accumulate(starts + np.concatenate(([0.0], np.cumsum(mitre)))))
            memo[key] = hit
        return hit

    def _chain_profile(self, key: tuple, ss: np.ndarray, heading: np.ndarray,
                       starts: np.ndarray) -> list:
        """[the route profile of a whole chain of links from its first point, its slope
        smoothed for the curvature image (made on first need, :meth:`_route_curvature`)]:
        their prefixes are the profiles of the routes over the chain
        (:meth:`_route_profile`). Kept for the next few hundred chains, as
        :meth:`_route_headings` keeps their headings."""
        memo = getattr(self, "_chain_memo", None)
        if memo is None or len(memo) >= 256:
            memo = self._chain_memo = {}
        hit = memo.get(key)
        if hit is None:
            st = self.state
            step = st._tuning.fine_step_m
            fine = np.arange(ss[0], ss[-1], step)
            steps = heading[_side_index(starts, fine)]
            hit = memo[key] = [UniformCubicPrefixes(fine[0], step, steps,
                                                    st.config.half_window_m), None]
        return hit

    def _route_headings(self, links: list[RouteLink]
                        ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """(arclength of each point, unwrapped side headings, arclength where each side
        starts) of a route's links, sides shorter than 1 µm left out (headings None when
        the route is too short for a profile). Made once for each chain of links, kept
        for the next few hundred chains: the start positions of a start without GNSS are
        many routes over the same edges, and those rebuilding their profile at one epoch or
        a few apart often share the chain (the arrays depend on edges and arclengths only,
        so the shared ones are the same bits)."""
        return self._route_headings_keyed(links)[1]

    def _route_headings_keyed(self, links: list[RouteLink]) -> tuple[tuple, tuple]:
        """:meth:`_route_headings` with the chain's key (its links' edges and starts)."""
        st = self.state
        key = tuple((link.edge, link.start_s) for link in links)
        memo = getattr(self, "_headings_memo", None)
        if memo is None or len(memo) >= 512:
            memo = self._headings_memo = {}
        hit = memo.get(key)
        if hit is None:
            pts, ss = route_polyline(st.net, links)
            heading = starts = None
            if ss.size >= 2 and ss[-1] - ss[0] >= 2 * st.config.half_window_m:
                seg = np.diff(pts, axis=0)
                ok = np.hypot(seg[:, 0], seg[:, 1]) > 1e-6
                heading = np.unwrap(np.arctan2(seg[ok, 1], seg[ok, 0]))
                starts = ss[:-1][ok]
            hit = memo[key] = (ss, heading, starts)
        return key, hit

    def _route_curvature(self, alt: Alternative, route: LocalCubicFit) -> LocalCubicFit:
        """The curvature image's reference: the route profile's slope smoothed again
        (±4 fine steps); for a prefix of a chain's profile, a prefix of the chain's slope
        smoothed (the route's slope is the chain's shared fit's up to a half window before
        the route's end)."""
        st = self.state
        cache = alt.route_cache
        if cache[2] is None:
            chain = cache[3]
            step = st._tuning.fine_step_m
            whole = None if chain is None else chain[0]
            if whole is None or whole.coeffs is None:
                curv = uniform_local_cubic(route.grid[0], step, route.coeffs[:, 1], 4 * step)
            else:
                n = route.grid.size
                if chain[1] is None or chain[1].grid.size < n:
                    # the slopes of the shared fit's rows every longer prefix has too
                    rows = whole.coeffs.shape[0] - whole.half
                    chain[1] = UniformCubicPrefixes(whole.grid[0], step,
                                                    whole.coeffs[:rows, 1], 4 * step)
                curv = chain[1].prefix(n, route.coeffs[:, 1], n - whole.half)
            alt.route_cache = (cache[0], cache[1], curv, chain, cache[4])
            return curv
        return cache[2]

    def _profile_fit(self, alt: Alternative, method: str,
                     measured: tuple[np.ndarray, np.ndarray]) -> _ProfileResult | None:
        """4-parameter fit of the measured profile against the alternative's route (6.1.2)."""
        st = self.state
        route = self._route_profile(alt)
        if route is None:
            return None
        x, f1 = measured
        lane = alt.route_cache[4]
        s_alt = _lane_of(lane, alt.s)  # the route's grid is the lane's arclength
        # start where this alternative's previous fit ended (the window moved by one epoch):
        # two or three iterations instead of eight
        start = alt.fit_start
        dr_only = st.dead_reckoning_only
        # (dead reckoning only, an amplitude far from 1 is no start to keep: on a straight
        # window a collapses towards 0 with b taking the heading, and from there the shift
        # is unconstrained)
        warm = start is not None and start[0] == method and (
            not dr_only or abs(start[1] - 1.0) <= st._tuning.max_value_scale_error)
        if method == "curvature":
            ref = self._route_curvature(alt, route)
            b0 = 0.0
        else:
            ref = route
            if warm:  # the start is known: only whether the window meets the route at all
                if not meets(ref, x, s_alt):
                    return None
                b0 = 0.0
            else:
                rv = ref.value(s_alt + x)
                if not np.isfinite(rv).any():
                    return None
                b0 = nanmean(f1 - rv)
        scale_sigma = st._tuning.calibrated_scale_sigma if st.gate.scale_calibrated else \
            st._tuning.uncalibrated_scale_sigma
        a0, m0 = 1.0, 1.0
        if warm:
            _method, a0, b0, m0 = start
        tolerance = st._tuning.fit_tolerance_m
        # (converged, n, a, b, m, u, σ0, σa, σb, σm, σu)
        fit = fit_summary(x, f1, ref, -s_alt, b0, a0, m0, scale_sigma, tolerance)
        if fit is None:  # a reference off a uniform grid
            fit = summary_of(fit_profile(x, f1, ref, shift=-s_alt, offset=b0, amplitude=a0,
                                         scale=m0, scale_sigma=scale_sigma,
                                         tolerance=tolerance))
        max_scale, max_value = st._max_scale_error, st._tuning.max_value_scale_error

        def scale_plausible(f: tuple) -> bool:
            return bool(f[0] and f[1] >= 30 and abs(f[4] - 1.0) <= max_scale + 3.0 * f[9])

        def plausible(f: tuple) -> bool:
            # implausible only where the parameter is determined well enough to say so: on
            # a window with little heading change a and m are loose, and their scatter is no
            # evidence against the route
            return scale_plausible(f) and abs(f[2] - 1.0) <= max_value + 3.0 * f[7]

        if dr_only and fit[1] >= 30 and math.isfinite(alt.along_sigma) and \
                not plausible(fit):
            # a placed hypothesis whose fit fails from where the dead reckoning put it may
            # sit metres off a curve (the odometer drifts, the car rounds corners): the
            # fit started afresh at shifts within its along-track uncertainty
            reach = min(st._tuning.refit_sigmas * alt.along_sigma, st._tuning.refit_max_m)
            step = st._tuning.refit_step_m
            k = np.arange(1, int(reach // step) + 1) * step
            starts = s_alt + np.concatenate((-k, k))
            refit = refit_from_starts(x, f1, ref, starts, method == "curvature", scale_sigma,
                                      tolerance, lambda f: plausible(summary_of(f)))
            if refit is not None:
                fit = summary_of(refit)
        converged, n, amplitude, offset, scale, shift, sigma0, _sa, sig_b, sig_m, sig_u = fit
        if n < 30:
            if dr_only:
                # a start that led the fit off the route is no start for the next one (on
                # a straight window a collapses towards 0 with b taking the heading, and
                # from there the shift is unconstrained). With GNSS the coordinates carry
                # the position meanwhile, and there resetting measured worse
                # (benchmarks/README.md)
                alt.fit_start = None
            return None
        alt.fit_start = (method, amplitude, offset, scale) if converged else None
        # the fit grid is finer than the ±30 m smoothing, so neighbouring residuals are
        # correlated: inflate σ by √(samples per window) to keep it honest
        inflation = math.sqrt(2 * st.config.half_window_m / st.config.profile_step_m)
        s_now = -shift
        if dr_only and st._tuning.dr_anchor_last_curve:
            # the window's m is the map-to-odometer scale over its curves, where the car
            # rounds the corners the polygon turns sharply (map arclength 5–10 % longer);
            # carried over the straight from the window's last curve to the car it would
            # push the position ahead by (m − 1)·that distance at every fit. From the end
            # of the last curve (y = m·x − u there) the odometer's own scale carries it
            s_now += (scale - 1.0) * self._last_curve_end(measured, method)
        s_now = _map_of(lane, s_now)
        return _ProfileResult(s_now, sig_u * inflation, sigma0, plausible(fit), converged,
                              offset, sig_b * inflation, st._s_meas, scale, sig_m,
                              scale_plausible(fit))

    def _last_curve_end(self, measured: tuple[np.ndarray, np.ndarray], method: str) -> float:
        """:func:`last_curve_end` of the epoch's measured profile, made once for all the
        alternatives fitted against it (it depends on the measured profile only; a start
        without GNSS fits hundreds). The memo holds the profile itself, so the identity test
        cannot meet a later profile at a recycled address."""
        memo = getattr(self, "_curve_end_memo", None)
        if memo is None or memo[0] is not measured or memo[1] != method:
            x, f1 = measured
            memo = self._curve_end_memo = (measured, method,
                                           last_curve_end(x, f1, method == "curvature"))
        return memo[2]

    def _curves(self, route: LocalCubicFit, s_now: float) -> int:
        """Curves in the window behind s_now: runs of |κ| > 1/300 m (8.4.2: ≥ 2 needed).
        The running count of curve starts is made once per route profile (it is asked at
        every epoch, the profile changes every ``route_cache_m``)."""
        st = self.state
        memo = st._curve_memo
        if memo is None or memo[0] is not route:
            k = np.abs(np.nan_to_num(route.coeffs[:, 1])) > 1.0 / 300.0
            starts = np.concatenate((k[:1], k[1:] & ~k[:-1]))
            memo = st._curve_memo = (route, np.cumsum(starts))
        i = int(np.searchsorted(route.grid, s_now, side="right"))
        return int(memo[1][i - 1]) if i else 0


def _side_index(starts: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Index of the route side each arclength s lies on (the first and last beyond the
    ends): ``np.clip(np.searchsorted(starts, s, side="right") - 1, 0, starts.size - 1)``,
    the same integers without np.clip's per-call cost (bounded in place: the branch test
    asks it of dozens of routes an epoch)."""
    k = np.searchsorted(starts, s, side="right") - 1
    np.maximum(k, 0, out=k)
    np.minimum(k, starts.size - 1, out=k)
    return k


def _lane_of(lane: tuple[np.ndarray, np.ndarray] | None, s: float) -> float:
    """The lane arclength of route arclength s (:meth:`Fitting._lane_arclength`)."""
    return s if lane is None else _across(s, lane[0], lane[1])


def _map_of(lane: tuple[np.ndarray, np.ndarray] | None, sigma: float) -> float:
    """The route arclength of lane arclength σ (the inverse of :func:`_lane_of`)."""
    return sigma if lane is None else _across(sigma, lane[1], lane[0])


def _across(s: float, here: np.ndarray, there: np.ndarray) -> float:
    """s on the side it lies on by ``here`` (the sides' starts), moved to where that side
    starts by ``there``: between vertices both arclengths run alike."""
    k = min(max(int(np.searchsorted(here, s, side="right")) - 1, 0), here.size - 1)
    return s + float(there[k] - here[k])
