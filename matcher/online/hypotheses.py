"""The engine's hypotheses: the route alternatives, placed, extended, tested and merged.

Candidate start positions (§6.3) at a given start or around the first fix, candidates
around a fix, branching at every junction ahead (§6.3 online form), the bridging test
against the GNSS-anchored dead reckoning (8.2.4), the turn test, one hypothesis per position,
the fix as one more observation of each (fix_mode "dr"), placement by each one's own profile
fit, and relocalisation when the best no longer fits (GNSS only, the fresh candidates' routes
then begin with the way the car drove from the route given up: a U-turn on the road, a gap in
the fixes).
"""

from __future__ import annotations

import math

import numpy as np

from matcher.online.alternatives import (
    Alternative,
    RouteLink,
    extend_alternatives,
    match_gnss_only,
    route_edges,
)
from matcher.online.gating import CORRECTED, GatedFix
from matcher.online.start import start_alternatives
from matcher.online.state import Part
from vehicle.records import Diagnostic


class Hypotheses(Part):
    """The route alternatives: placed, extended, tested, merged, relocalised."""

    def _place_start(self, lat: float, lon: float, radius_m: float) -> None:
        """The candidate start positions of §6.3 around (lat, lon)."""
        st = self.state
        cfg = st.config
        x, y = st._plane.to_xy(lon, lat)
        heading = None if cfg.start_heading_deg is None else \
            math.radians(90.0 - cfg.start_heading_deg)
        self._place_start_xy(x, y, radius_m, heading)
        if not st.alternatives:
            st.start_off_map = True
            st.diagnostics.append(Diagnostic(0, "matcher", "start_off_map",
                                             f"no road within {radius_m:.0f} m of the start "
                                             f"{lat:.6f},{lon:.6f}: nothing to match from"))

    def _place_start_xy(self, x: float, y: float, radius_m: float,
                        heading: float | None) -> None:
        st = self.state
        cfg = st.config
        st.alternatives = start_alternatives(st.net, x, y, radius_m, heading,
                                             cfg.start_step_m, cfg.start_max_alternatives)
        st._dr_started = bool(st.alternatives)
        st._start_radius = radius_m

    def _init_alternatives(self, g: GatedFix) -> None:
        st = self.state
        moving = st._displacement is not None and \
            math.hypot(*st._displacement) >= st._tuning.min_displacement_m
        if st.config.fix_mode == "dr" and st._has_can and not st._dr_started:
            # dead reckoning first: start positions around the first fix, as from a start
            radius = st.config.search_radius_m if _corrected(g) else \
                st._tuning.fix_start_uncorrected_m
            self._place_start_xy(g.x, g.y, radius, g.heading if moving else None)
            if st.alternatives:
                return
        self._place_alternatives(g.x, g.y, g.heading if moving else None)

    def _place_alternatives(self, x: float, y: float, heading: float | None,
                            ahead_m: float = 0.0,
                            offset: tuple[float, float, int] | None = None) -> None:
        """A fresh candidate set on the roads around (x, y), pointing within 75° of
        ``heading`` when it is known (with odometry: all of them when none does),
        ``ahead_m`` further along than (x, y), each with the uncorrected fixes' ``offset``
        when one was learnt (§6.2 translation); the best alternative's route so far is kept
        for :meth:`route` (GNSS only: up to its last fitting fix, ``gnss_only_fit_gate_m``,
        :meth:`_fitted_end`; the fresh candidates' routes begin with the way on from it,
        :meth:`_bridged`)."""
        st = self.state
        cfg = st.config
        hits = st.net.index.query(x, y, cfg.search_radius_m)
        if hits.edge.size == 0:
            hits = st.net.index.query(x, y, 3 * cfg.search_radius_m)
        order = np.argsort(hits.distance)[: cfg.max_alternatives]
        if heading is not None:
            fits = np.array([abs(math.remainder(float(hits.heading[k]) - heading, math.tau))
                             <= math.radians(75) for k in order], dtype=bool)
            # no road near points the car's way: with odometry the car is turning across
            # them (a U-turn at a dead end, placed mid-turn in an outage), every road near is
            # where it may be (with none the epochs went without output until the next
            # accepted fix). GNSS only, the next fix is a second away and places it better
            # (taking every road there measured worse on Kubicka: 99.05 against 99.10 %)
            if fits.any() or not st._has_can:
                order = order[fits]
        alts = []
        for k in order:
            e = int(hits.edge[k])
            length = float(st.net.edge_length[e])
            alt = Alternative(RouteLink(e, 0.0, length, None),
                              min(float(hits.offset[k]) + ahead_m, length))
            alt.fit_offset = offset
            alts.append(alt)
        st._excluded.clear()  # rivals of the routes given up: not to be revived
        if st.alternatives:
            best = min(st.alternatives, key=lambda a: a.sigma0)
            # GNSS only: up to its last fitting fix (past it, a road the fixes had left)
            cut = best.s if st._has_can else self._fitted_end(best)
            piece = _edges_up_to(best, cut)
            if not st._has_can and not st._finished_routes and len(piece) == 1 and \
                    st._tuning.gnss_only_drop_first_edge:
                # the first candidate set given up before its best left the edge it was
                # placed on: placed by the first fixes alone, without a heading (a standing
                # car, a car park between two roads fits either), it is no evidence of a road
                # driven, and bridging on from it adds the way round from a road not driven
                piece = []
            st._finished_routes.append(piece)
            if not st._has_can and piece and st._tuning.gnss_only_bridge_m > 0.0:
                alts = self._bridged(best, cut, piece, alts)
        st.alternatives = alts

    def _fitted_end(self, alt: Alternative) -> float:
        """GNSS only, where the alternative's route is cut when it is given up: its last
        fitting fix (``fitted_s``), or the end of the edge before when that fix lay within
        ``gnss_only_fitted_entry_m`` of its edge's start (a junction's fixes lie on every
        road that leaves it: that is no evidence the car took this one)."""
        st = self.state
        s = alt.fitted_s
        link = alt.link_at(s)
        if link.parent is not None and s - link.start_s < \
                st._tuning.gnss_only_fitted_entry_m and \
                link.parent.end_s > alt.origin_s + 1.0:
            return link.start_s - 1e-6
        return s

    def _bridged(self, lost: Alternative, cut: float, piece: list[int],
                 alts: list[Alternative]) -> list[Alternative]:
        """GNSS only, a fresh candidate set after the route ``piece`` of the ``lost`` best
        alternative: a candidate's route begins with the shortest legal way from the piece's
        end to its edge (:meth:`RoadNetwork.paths_from`), so the route reported goes on from
        the piece through the stretch the fixes no longer fitted, where that way is one of:

        - a way back with a U-turn (at ``gnss_only_u_turn_cost_m``): on two-way roads the
          candidate set is often started afresh because the car turned back on the road
          (the routes never go back: a fix behind them is not matched), and the reverse
          edges are what the shortest connection without a U-turn cannot reach;
        - a way on at most ``gnss_only_bridge_detour`` times the straight line from the
          lost route's last fitting fix to the candidate (a gap in the fixes: the car drove
          the road between, not a loop).

        Candidates on an edge the route drove over its last ``bridge_max_m`` are left alone
        (:meth:`OnlineMatcher.route` joins the route there), and so are the others (it
        bridges them by the shortest connection without a U-turn, as far as ``bridge_max_m``)."""
        st = self.state
        net = st.net
        lengths = net.edge_length
        recent: set[int] = set()
        back = 0.0
        for e in (e for p in reversed(st._finished_routes) for e in reversed(p)):
            recent.add(e)
            back += float(lengths[e])
            if back > st._tuning.bridge_max_m:
                break
        targets = {a.link.edge for a in alts} - recent
        if not targets:
            return alts
        paths = net.paths_from(piece[-1], targets, st._tuning.gnss_only_bridge_m,
                               st._tuning.gnss_only_u_turn_cost_m)
        reverse = net.edge_reverse
        geometry = st._geometry
        left = max(lost.link_at(cut).end_s - cut, 0.0)  # of the piece's last edge
        x0, y0, _h = geometry.position(*lost.locate(cut))
        for a in alts:
            path = paths.get(a.link.edge)
            if not path:
                continue
            turned = any(int(reverse[e]) == f for e, f in
                         zip([piece[-1], *path], [*path, a.link.edge], strict=True))
            if not turned:
                x, y, _h = geometry.position(*a.locate(a.s))
                driven = left + float(lengths[path].sum()) + a.s
                if driven > st._tuning.gnss_only_bridge_detour * math.hypot(x - x0, y - y0):
                    continue
            start = first = -float(lengths[path].sum())
            parent = None
            for e in path:
                length = float(lengths[e])
                parent = RouteLink(e, start, length, parent)
                start += length
            a.link = RouteLink(a.link.edge, 0.0, a.link.length, parent)
            # (the route reported from the first bridge edge on: route_edges keeps the edges
            # that end after origin_s + 1 m)
            a.origin_s = first - 1.0
        return alts

    def _match_gnss_only(self, alt: Alternative, gx: float, gy: float, d: float,
                         disp: tuple[float, float] | None, disp_len: float,
                         s_meas: float) -> None:
        """GNSS only: the fix (gx, gy) against the alternative's route, ``d`` metres of fix
        increments after the last one, as one more residual of its window
        (:func:`~matcher.online.alternatives.match_gnss_only`, §8.4.3)."""
        st = self.state
        cfg = st.config
        match_gnss_only(st._geometry, [alt], (
            gx, gy, d, disp, disp_len, s_meas, cfg.window_m,
            st._tuning.gnss_only_transition_weight, cfg.displacement_weight,
            st._tuning.gnss_only_fit_gate_m), False)

    def _bury(self, kept: list[Alternative], out: list[Alternative]) -> None:
        """GNSS only: alternatives the relative accuracy excluded (``out``) that put the car
        on another edge than every one kept, remembered with the fix of their exclusion."""
        st = self.state
        on = {a.locate(a.s)[0] for a in kept}
        excluded = st._excluded
        for a in out:
            if a.locate(a.s)[0] not in on:
                excluded.append((st._fix_count, a))
        while len(excluded) > st._tuning.gnss_only_revive_max:
            excluded.popleft()

    def _revive(self, hard_gate: float, lost_gate: float) -> list[Alternative]:
        """GNSS only, no alternative fits the fix any more: the rivals excluded over the
        window of recent fixes, each carried from its exclusion through the fixes since by
        the same residuals, gates and decision as the epoch's (one matching core), the
        survivors when one of them fits the latest fix ([] when none does). The fixes can lean
        towards a parallel road for hundreds of metres (multipath, a biased receiver); where
        that road then leads away from them, the one driven is the rival whose route fits on.
        A revived alternative carries its own history, so the route reported behind the car
        is revised back to where the two parted."""
        st = self.state
        excluded = list(st._excluded)
        st._excluded.clear()
        if not excluded:
            return []
        reach_ahead = st._tuning.lookahead_m
        fixes = st._recent_fixes
        alts: list[Alternative] = []
        k, prev_s = 0, None
        for count, s_meas, x, y, disp in fixes:
            if count <= excluded[0][0]:
                prev_s = s_meas
                continue
            while k < len(excluded) and excluded[k][0] < count:
                alts.append(excluded[k][1])
                k += 1
            d = s_meas - prev_s
            prev_s = s_meas
            alts = self._extend(alts, max(d, 0.0) + reach_ahead)
            disp_len = math.hypot(*disp) if disp is not None else 0.0
            for alt in alts:
                alt.evidence_m += d
                self._match_gnss_only(alt, x, y, d, disp, disp_len, s_meas)
            alts = [a for a in alts if a.residuals[-1][1] <= hard_gate ** 2]
            if alts:
                alts = self.decide._coordinate_decide(self._merge(alts), bury=False)
        # revived only where it fits the latest fixes as the right road does (its window
        # still holds the stretch where the fixes leant towards the other road)
        if not alts or alts[0].sigma0 > lost_gate or alts[0].recent_rms(
                st._s_meas - st.config.gnss_only_min_evidence_m) > \
                st._tuning.gnss_only_revive_fit_m:
            return []
        return alts

    def _extend(self, alts: list[Alternative], reach: float) -> list[Alternative]:
        """Branch every alternative whose route ends before ``reach`` metres ahead of it."""
        st = self.state
        return extend_alternatives(st.net, alts, reach, st.config.u_turns, st._cap)

    def _dead_reckoning_consistent(self, alts: list[Alternative], t_ns: int,
                                   gate_m: float) -> list[Alternative]:
        """Between accepted fixes (an outage, or fixes the gate refuses) the GNSS-anchored
        dead reckoning stands in for them (8.2.4: bridging): a route whose position is further
        from it than the dead reckoning can have drifted, or than the hard gate, is not
        where the car is. Without this the coordinate residuals, frozen at the last fix,
        cannot tell the branches passed during the bridge apart. When no route passes, the
        candidate set starts afresh around the dead-reckoned position (and the epoch has
        no output)."""
        st = self.state
        gate = st.gate
        if not gate.heading_known:
            return alts
        x, y, phi = gate.dead_reckoned
        # the gate's dead reckoning runs the queue's length behind the wheels
        queued = st._history.first_queued_t(t_ns)
        lag = st._s_meas - self.predict._s_at(queued)
        limit = max(gate_m, gate.dead_reckoning_tolerance_m(queued))
        keep = []
        for a in alts:
            px, py, _h = st._geometry.position(*a.locate(a.s - lag))
            if a.fit_offset is not None and not st._fixes_observed:
                # the dead reckoning is anchored on uncorrected fixes: their offset with it
                px, py = px + a.fit_offset[0], py + a.fit_offset[1]
            if math.hypot(px - x, py - y) <= limit:
                keep.append(a)
        if keep:
            return keep
        if gate.accepted < st._tuning.dr_relocalise_after_fixes:
            return alts  # a dead reckoning anchored on a handful of fixes is no evidence
        # no route is where the dead reckoning is: start afresh there, as on a fix (anchored
        # on uncorrected fixes: less their offset, which the new routes keep)
        st.diagnostics.append(Diagnostic(t_ns, "matcher", "relocalise",
                                         "no route alternative near the dead-reckoned "
                                         "position: re-initialising the candidate set"))
        offset = self._anchor_offset()
        if offset is not None:
            x, y = x - offset[0], y - offset[1]
        self._place_alternatives(x, y, phi, ahead_m=lag, offset=offset)
        return []

    def _anchor_offset(self) -> tuple[float, float, int] | None:
        """The offset of the uncorrected fixes the gate's dead reckoning is anchored on, as
        the best route estimated it (§6.2 translation); None when the last accepted fix was
        corrected, the fixes are observations (fix_mode "dr"), or nothing was learnt."""
        st = self.state
        last = st.gate.last_accepted
        if not st.alternatives or st._fixes_observed or last is None or \
                _corrected(last) or not st._has_can:
            return None
        return st.alternatives[0].fit_offset

    def _fix_update(self, alts: list[Alternative], g: GatedFix) -> list[Alternative]:
        """fix_mode "dr": the accepted fix as one more observation of every hypothesis.

        Per hypothesis a Kalman filter over (translation offset x, y of the fixes against the
        route — the slowly varying SA or multipath error, §6.2's translation — and the shift
        of the along-track position): the innovation is the fix minus the route's point at
        the fix's epoch, observed as offset + tangent · shift + white noise. The shift moves
        the hypothesis along its road (and narrows its along-track σ), the normalised
        innovation is its residual for the road decision (hypotheses beyond
        ``fix_gate_sigmas`` are excluded at once, the others by ``fix_exclusion_p``)."""
        st = self.state
        corrected = _corrected(g)
        bias = g.sigma_m if corrected else max(st._tuning.fix_uncorrected_bias_m, 4.0 * g.sigma_m)
        white2 = (st._tuning.fix_white_fraction * g.sigma_m) ** 2
        lag = st._lag_m
        cap = st._start_radius if math.isfinite(st._start_radius) else \
            st.config.search_radius_m
        keep: list[tuple[Alternative, float]] = []
        for a in alts:
            state = a.fix_state
            # a change between corrected and uncorrected fixes (a DGPS dropout, its return) is
            # a new error regime: the offset learnt before says nothing about it
            if state is None or state[9] != corrected:
                ox = oy = p01 = p02 = p12 = 0.0
                p00 = p11 = bias * bias
            else:
                ox, oy, p00, p01, p02, p11, p12, _p22, t_last, _c = state
                dt = max((g.t_ns - t_last) * 1e-9, 0.0)
                decay = math.exp(-dt / st._tuning.fix_bias_time_s)
                q = bias * bias * (1.0 - decay * decay)
                ox, oy = ox * decay, oy * decay
                p00, p01, p11 = p00 * decay * decay + q, p01 * decay * decay, \
                    p11 * decay * decay + q
                p02, p12 = p02 * decay, p12 * decay
            sig = a.along_sigma if math.isfinite(a.along_sigma) else cap
            p22 = sig * sig
            # the profile fits narrow the shift's σ without the filter: keep the cross terms
            # consistent with it
            # (and keep the covariance positive through rounding)
            p00, p11 = max(p00, 1e-4), max(p11, 1e-4)
            c01 = 0.99 * math.sqrt(p00 * p11)
            c02, c12 = 0.99 * math.sqrt(p00 * p22), 0.99 * math.sqrt(p11 * p22)
            p01 = max(min(p01, c01), -c01)
            p02 = max(min(p02, c02), -c02)
            p12 = max(min(p12, c12), -c12)
            px, py, h = st._geometry.position(*a.locate(a.s - lag))
            tx, ty = math.cos(h), math.sin(h)
            yx, yy = g.x - px - ox, g.y - py - oy
            # H = [[1, 0, tx], [0, 1, ty]]; HP (2×3) and S = HPHᵀ + R
            h0 = (p00 + tx * p02, p01 + tx * p12, p02 + tx * p22)
            h1 = (p01 + ty * p02, p11 + ty * p12, p12 + ty * p22)
            s00 = h0[0] + tx * h0[2] + white2
            s01 = h0[1] + ty * h0[2]
            s11 = h1[1] + ty * h1[2] + white2
            det = s00 * s11 - s01 * s01
            if det <= 0.0:
                keep.append((a, 0.0))
                continue
            i00, i01, i11 = s11 / det, -s01 / det, s00 / det
            d2 = yx * (i00 * yx + i01 * yy) + yy * (i01 * yx + i11 * yy)
            if d2 > st._tuning.fix_gate_sigmas ** 2:
                continue
            # K = (HP)ᵀ S⁻¹ (3×2); state += K y; P -= K HP
            k = [(h0[j] * i00 + h1[j] * i01, h0[j] * i01 + h1[j] * i11) for j in range(3)]
            dx = [k[j][0] * yx + k[j][1] * yy for j in range(3)]
            ox, oy = ox + dx[0], oy + dx[1]
            # (never before the route's first edge: nothing is known behind it)
            a.s = max(min(a.s + dx[2], a.link.end_s), a.link_at(-math.inf).start_s)
            (k0x, k0y), (k1x, k1y), (k2x, k2y) = k
            p00, p01, p02, p11, p12, p22 = (p00 - (k0x * h0[0] + k0y * h1[0]),
                                            p01 - (k0x * h0[1] + k0y * h1[1]),
                                            p02 - (k0x * h0[2] + k0y * h1[2]),
                                            p11 - (k1x * h0[1] + k1y * h1[1]),
                                            p12 - (k1x * h0[2] + k1y * h1[2]),
                                            p22 - (k2x * h0[2] + k2y * h1[2]))
            a.along_sigma = math.sqrt(max(p22, 1e-4))
            a.fix_state = (ox, oy, p00, p01, p02, p11, p12, p22, g.t_ns, corrected)
            a.add_residual(st._s_meas, d2, st.config.window_m)
            keep.append((a, d2))
        if not keep:
            return alts  # no hypothesis fits the fix: it says nothing the gate did not
        out = [a for a, _d2 in keep]
        finite = [a.sigma0 for a in out if math.isfinite(a.sigma0)]
        if not finite:
            return out
        best = min(finite)
        floor = max(best, 1.0)
        return [a for a in out if a.evidence_m < st.config.min_evidence_m
                or not math.isfinite(a.sigma0)
                or (a.sigma0 - best) / floor < st._tuning.fix_exclusion_p]

    def _near_any_alternative(self, gx: float, gy: float, radius: float) -> bool:
        """Cheap pre-test for the off-road check: where the fix puts the car (an uncorrected
        one less its offset) is near the best alternative's current position (then it is
        certainly near a road)."""
        st = self.state
        best = st.alternatives[0]
        x, y, _h = st._geometry.position(*best.locate(best.s))
        return math.hypot(gx - x, gy - y) < 0.5 * radius

    def _turn_consistent(self, alts: list[Alternative]) -> list[Alternative]:
        """Drop alternatives whose road turned differently from the vehicle over the last
        ``turn_base_m`` (gyro heading change vs the route's): a cheap plausibility test that
        works between fixes, e.g. against a U-turn branch at a dead end or the reverse lane."""
        st = self.state
        samples = st._samples
        if not st._has_can or (len(alts) < 2 and not st.dead_reckoning_only) or \
                len(samples) < 2 or samples.span() < st._tuning.turn_base_m:
            return alts
        sv = samples.s
        # the last sample at least the base behind (the first one if none is)
        k = max(int(np.searchsorted(sv, st._s_meas - st._tuning.turn_base_m, side="right")) - 1,
                0)
        phi, t = samples.phi_gyro, samples.t_s
        bias = st.yaw_bias_rad_s or 0.0
        base = st._s_meas - float(sv[k])
        # the gyro bias per second and the wheels' learnt drift per metre taken out
        turned = float((phi[-1] - phi[k]) - bias * (t[-1] - t[k])
                       - st.heading_drift_per_m * (sv[-1] - sv[k]))
        dr_heading = st.gate.dead_reckoned[2] if st.gate.heading_known else None
        keep = []
        if st.dead_reckoning_only:
            # every route is known behind the car from where it was placed (a branch's from
            # its parent's): test each once it has been driven for the base, not only once
            # it has been driven for the base since its last junction (in a town that is
            # hardly ever), since nothing else prunes the start positions' branches. A
            # route placed by its profile fit, whose fit passes the global test (§8.4.3),
            # that fails inside a polygon turn is held aside for one epoch (no rival to the
            # others, not fitted, not output) and tested again there: inside a junction
            # turn the car has turned part of what the polygon turns at a point (a
            # hairpin's 170° over metres), and one epoch later it has turned the rest (the
            # start positions not placed yet go at once: they are many, and nothing else
            # prunes them)
            held = self._revive_held()
            placed = st._tuning.dr_decided_sigma_m
            fits = st._tuning.dr_decided_sigma0_heading if st.yaw_bias_rad_s is not None \
                else st._tuning.dr_decided_sigma0_curvature
            aside: list[tuple[Alternative, float, float]] = []
            for a in alts:
                if a.s - a.origin_s < base or self._turns_like_near(a, base, turned, None):
                    keep.append(a)
                elif st._tuning.dr_turn_hold and a.along_sigma <= placed and \
                        a.profile_rank <= fits and self._in_turn(a):
                    aside.append((a, st._s_meas, st._s_meas))
            # a held route that fails again while the car is still turning (a turning bulb,
            # a roundabout, the swing of a U-turn at a dead end: tens of metres of turn the
            # polygon makes at a point or two) is held again, up to ``dr_turn_hold_m`` since
            # it was first held: the turns compare only once the car is out of its turn
            turning = st._tuning.dr_turn_hold_m > 0.0 and \
                abs(self._recent_turn(st._tuning.dr_turning_base_m)) > \
                st._tuning.dr_turning_rad
            for a, since in held:
                if self._turns_like_near(a, base, turned, None):
                    keep.append(a)
                elif turning and st._s_meas - since < st._tuning.dr_turn_hold_m:
                    aside.append((a, st._s_meas, since))
            st._turn_held = aside
        else:
            for a in alts:
                if a.evidence_m < base or self._turns_like_near(a, base, turned, dr_heading):
                    keep.append(a)
        return keep or alts

    def _revive_held(self) -> list[tuple[Alternative, float]]:
        """The routes held aside at the last epoch, advanced by the distance driven since
        (and branched at the junctions they reached) as every other route was, each with
        the measured arclength where it was first held."""
        st = self.state
        out: list[tuple[Alternative, float]] = []
        for a, s_meas, since in st._turn_held:
            d = max(st._s_meas - s_meas, 0.0)
            s = a.s + d
            for b in self._extend([a], d + st._tuning.lookahead_m):
                b.s = min(s, b.link.end_s)
                b.evidence_m += d
                out.append((b, since))
        st._turn_held = []
        return out

    def _recent_turn(self, base: float) -> float:
        """The vehicle's heading change (rad) over the last ``base`` metres driven, the
        gyro bias and the wheels' learnt drift taken out."""
        st = self.state
        samples = st._samples
        sv = samples.s
        k = max(int(np.searchsorted(sv, st._s_meas - base, side="right")) - 1, 0)
        phi, t = samples.phi_gyro, samples.t_s
        bias = st.yaw_bias_rad_s or 0.0
        return float((phi[-1] - phi[k]) - bias * (t[-1] - t[k])
                     - st.heading_drift_per_m * (sv[-1] - sv[k]))

    def _in_turn(self, alt: Alternative) -> bool:
        """The route turns by more than the turn test's tolerance within the slacks around
        the alternative's position: the car may be inside that turn."""
        st = self.state
        slacks = st._tuning.turn_slacks_m
        h0 = st._geometry.heading(*alt.locate(alt.s + min(slacks)))
        h1 = st._geometry.heading(*alt.locate(alt.s + max(slacks)))
        return abs(math.remainder(h1 - h0, math.tau)) > st._tuning.max_turn_mismatch_dr

    def _turns_like_near(self, alt: Alternative, base: float, turned: float,
                         dr_heading: float | None) -> bool:
        """:meth:`_turns_like` at the alternative's position or a few metres off it
        (``turn_slacks_m``).

        The same tests, bit for bit, in one compiled loop (``_kernels.turns_like`` through
        :meth:`EdgeGeometryCache.turns_like`; its Python form is tests/oracles/turns.py): a
        start without GNSS asks it for hundreds of start positions at each of the first
        profile epochs, where the calls, and the walks back along the route for both ends
        of the base, were most of an epoch's time."""
        st = self.state
        tuning = st._tuning
        limit = tuning.max_turn_mismatch_dr if st.dead_reckoning_only \
            else tuning.max_turn_mismatch
        return st._geometry.turns_like(alt, base, turned, dr_heading, tuning.turn_slacks_m,
                                       limit, tuning.max_heading_mismatch)

    def _turns_like(self, alt: Alternative, s: float, base: float, turned: float,
                    dr_heading: float | None) -> bool:
        """The route at arclength s turned by ``turned`` (rad) over the last ``base`` metres,
        as the vehicle did, and points the way the dead reckoning does."""
        st = self.state
        heading = st._geometry.heading
        h1 = heading(*alt.locate(s))
        h0 = heading(*alt.locate(s - base))
        # the route's turn, unwrapped by the measured one (turns above 180° are rare)
        miss = math.remainder((h1 - h0) - turned, math.tau)
        # and the absolute direction against the GNSS-anchored dead reckoning: the reverse
        # lane turns like the right one but points the other way
        wrong_way = dr_heading is not None and abs(
            math.remainder(h1 - dr_heading, math.tau)) > st._tuning.max_heading_mismatch
        limit = st._tuning.max_turn_mismatch_dr if st.dead_reckoning_only \
            else st._tuning.max_turn_mismatch
        return abs(miss) <= limit and not wrong_way

    def _merge(self, alts: list[Alternative]) -> list[Alternative]:
        """One alternative per position: routes reaching the same edge and offset by different
        paths are the same hypothesis from here on; keep the better one."""
        st = self.state
        # dead reckoning only there are no coordinate residuals (σ0 = ∞ for all): the
        # profile's σ0 ranks them
        rank = (lambda a: (a.profile_rank, a.sigma0)) if st.dead_reckoning_only else \
            (lambda a: a.sigma0)
        best_at: dict[tuple[int, int], Alternative] = {}
        for a in alts:
            key = (a.link.edge, round(a.s - a.link.start_s))
            other = best_at.get(key)
            if other is None or rank(a) < rank(other):
                best_at[key] = a
        return sorted(best_at.values(), key=rank)

    def _place_by_profile(self, alts: list[Alternative]) -> None:
        """Dead reckoning only: each hypothesis's own profile fit places the car along its
        route (the arclength shift u of §6.1 is the position on the road); there is no
        coordinate estimate to weigh it against. However far the fit moved it: its σ0 is that
        of the position it converged to, so a hypothesis left behind would keep the σ0 of a
        place it is not at (the start positions 5 m apart converge to the same curves, and
        :meth:`_merge` then keeps one of them)."""
        st = self.state
        for a in alts:
            prof = a.profile
            if not prof.converged or not a.link_at(prof.s).start_s <= prof.s <= a.link.end_s:
                continue
            s_m, sig_m = prof.s, max(prof.sigma_s, 0.05)
            s_p, sig_p = a.s, a.along_sigma
            if math.isfinite(sig_p) and abs(s_m - s_p) <= 3.0 * math.hypot(sig_p, sig_m):
                # the dead-reckoned position and the fit's agree: combine by their variances
                # (one-dimensional Kalman update of the along-track position)
                w_p, w_m = 1.0 / sig_p ** 2, 1.0 / sig_m ** 2
                a.s = (w_p * s_p + w_m * s_m) / (w_p + w_m)
                a.along_sigma = 1.0 / math.sqrt(w_p + w_m)
            elif not math.isfinite(sig_p) or (
                    not st._fixes_observed and sig_m < sig_p
                    and abs(s_m - s_p) <= max(st._tuning.max_profile_jump_m, 3.0 * sig_p)):
                # the fit knows better: re-placed (but a fit that slid to another curve
                # further off than the dead reckoning can have drifted is no correction)
                a.s, a.along_sigma = s_m, sig_m

    def _relocalise_dead_reckoning(self, best: Alternative, t_ns: int) -> None:
        """Dead reckoning only, the best hypothesis lost (its profile no longer fits): new
        candidates (§6.3) around where it puts the car, the circle widened by its along-track
        σ, in every direction; the measured profile window is kept, so they are tested
        against the drive so far as soon as their routes are long enough."""
        st = self.state
        x, y, _h = st._geometry.position(*best.locate(best.s))
        sigma = best.along_sigma if math.isfinite(best.along_sigma) else 0.0
        radius = min(st._start_radius + 3.0 * sigma, st._tuning.dr_relocalise_max_m)
        fresh = start_alternatives(st.net, x, y, radius, None, st.config.start_step_m,
                                   st.config.start_max_alternatives)
        if not fresh:
            return
        st.relocalisations += 1
        # the hypotheses held so far stay (an implausible run on the right road, through
        # corners the car rounds, must not cost it its position); the fresh ones join them
        st.alternatives = (st.alternatives + fresh)[: st.config.start_max_alternatives]
        st.diagnostics.append(Diagnostic(t_ns, "matcher", "relocalise",
                                         "dead reckoning only: the best route no longer fits "
                                         "the measured profile; candidates placed afresh "
                                         f"within {radius:.0f} m"))


def _corrected(g: GatedFix) -> bool:
    """A differentially corrected (or RTK, PPS) fix: its error is metres, not SA's tens
    (``FixQuality.is_corrected``, as the gate counts it)."""
    return g.fix.quality in CORRECTED


def _edges_up_to(alt: Alternative, s: float) -> list[int]:
    """The alternative's edges from where it was placed up to route arclength s (its
    current position: not the branches looked ahead)."""
    return route_edges(alt.link_at(s), alt.origin_s)
