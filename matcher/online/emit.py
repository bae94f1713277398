"""The engine's output: one :class:`~vehicle.records.MatchedPosition` per epoch (§8.4.3).

The best alternative's position (combined with the profile's or the similarity's placement
by their variances), its along-track σ, the method used, p, the confidence and whether the
road is decided; at high GNSS rates the last full epoch carried forward by the odometer.
"""

from __future__ import annotations

import math

# built by pip install (pyproject.toml)
from matcher.online._kernels import compass_deg, output_gnss_only
from matcher.online.alternatives import Alternative, edge_lengths, located_edges, successors
from matcher.online.gating import CORRECTED, GatedFix
from matcher.online.gnss_offset import inverse_variance, place_along
from matcher.online.state import Part
from vehicle.records import MatchedPosition


class Emit(Part):
    """One MatchedPosition per epoch."""

    #: the last accepted fix and the measured arclength and heading at the first output
    #: after it (:meth:`_reported_sigma` grows the σ from there)
    _fix_anchor: tuple[GatedFix, float, float] | None = None

    def _light_epoch(self, t_ns: int) -> MatchedPosition | None:
        """The last full epoch carried forward by the odometer, or None when this fix needs a
        full one (``light_epoch_m``): every alternative advanced by the driven distance,
        the output moved along the best route, its verdict (σ, p, decided) kept. Never
        across an edge end (the rivals and the junction test depend on the edge).

        With odometry only: GNSS only (``gnss_only_light_epoch``), the light epoch is the
        compiled ``_kernels.light_gnss_only``, run by the engine's GNSS-only fix
        (``_kernels.fix_gnss_only``): the fix near the single alternative and its route ahead
        without a branch, the full epoch's own numbers by a short path (the coordinate
        method of §8.4.3 with no rival: projection, residual window, output), with every
        test that could lead elsewhere (hard and lost gate, branching, off the road) made
        before anything changes, so that on any of them the full epoch runs from the same
        state."""
        st = self.state
        full = st._full_epoch
        if full is None or not st._has_can or \
                st._fix_epoch_ns - full[0] >= st._tuning.light_epoch_ns or \
                st._s_meas - full[1] >= st._tuning.light_epoch_m:
            return None
        last = full[2]
        d = st._s_meas - st._s_epoch
        best = st.alternatives[0]
        edge, offset = best.locate(best.s + d)
        if edge != last.edge_id or best.s + d > best.link.end_s:
            return None
        st._s_epoch = st._s_meas
        st.epochs += 1
        for alt in st.alternatives:
            alt.evidence_m += d
            alt.s = min(alt.s + d, alt.link.end_s)
        x, y, heading = st._geometry.position(edge, offset)
        lon, lat = st._plane.to_lonlat(x, y)
        # (dataclasses.replace would cost twice this: most fixes at 10 Hz come here)
        return MatchedPosition(t_ns, float(lat), float(lon), last.way_id, float(best.s),
                               last.along_sigma_m, last.method, last.p, last.confidence,
                               last.decided, last.edge_id, _compass_deg(heading),
                               last.alternatives)

    def _light_params(self) -> tuple:
        """What the compiled GNSS-only light epoch reads besides the state (the
        configuration's numbers, the network's lookups and the parts it calls), made again
        only when the configuration or the network is replaced."""
        st = self.state
        key = getattr(self, "_light_key", None)
        if key is None or key[0] is not st.config or key[1] is not st.net:
            cfg, net = st.config, st.net
            hard = cfg.gnss_only_hard_gate_m
            self._light = (
                hard, hard ** 2, st._tuning.lookahead_m, st._tuning.min_displacement_m,
                cfg.window_m, st._tuning.gnss_only_transition_weight, cfg.displacement_weight,
                st._tuning.gnss_only_fit_gate_m, cfg.gnss_only_lost_gate_m, cfg.search_radius_m,
                float(st._tuning.p_no_rival), cfg.gnss_only_exclusion_p, cfg.u_turns,
                cfg.max_alternatives, net, edge_lengths(net), successors(net, cfg.u_turns),
                st._geometry, st._plane, self.decide._just_past_junction, MatchedPosition,
                "coordinates", net.edge_reverse, net.edge_way_id, cfg.gnss_only_sigma_floor_m)
            self._light_key = (st.config, st.net)
        return self._light

    def _output(self, t_ns: int, alts: list[Alternative], method: str,
                standing: bool = False) -> MatchedPosition:
        st = self.state
        best = alts[0]
        if method == "coordinates" and not st._has_can and best.fit_offset is None and \
                best.profile is None and not st.dead_reckoning_only:
            # GNSS only, the coordinate method (every full epoch of a GNSS-only drive):
            # compiled, the same numbers as below
            return output_gnss_only(t_ns, alts, self._light_params())
        return self._output_general(t_ns, alts, method, standing)

    def _placed(self, best: Alternative, s: float, sigma: float, sigma_along: float,
                floor: float, translated: bool) -> tuple[float, float]:
        """A placement along the road (similarity or profile: arclength s, σ ``sigma``) and
        the coordinate position combined (both σ at least ``floor``): through the route's
        offset state where it has one (uncorrected fixes, the offset's along-track part
        placed with the car), else by their variances."""
        sigma, sigma_along = max(sigma, floor), max(sigma_along, floor)
        placed = place_along(self.state, best, s, sigma, sigma_along) if translated else None
        if placed is not None:
            return placed[0], max(placed[1], floor)
        return inverse_variance(s, sigma, best.s, sigma_along)

    def _output_general(self, t_ns: int, alts: list[Alternative], method: str,
                        standing: bool) -> MatchedPosition:
        """:meth:`_output` for every method, with and without odometry."""
        st = self.state
        cfg = st.config
        best = alts[0]
        s = best.s
        # no residual yet (fresh start, dead reckoning only): σ unknown → the search radius
        sigma_along = max(best.sigma0, 0.1) if math.isfinite(best.sigma0) else \
            cfg.search_radius_m
        used = "coordinates"
        dr_only = st.dead_reckoning_only
        if dr_only:  # no coordinates: the last profile placement, grown since, or the circle
            sigma_along = best.along_sigma if math.isfinite(best.along_sigma) else \
                st._start_radius
            used = "dead_reckoning"
        # uncorrected fixes with their offset removed: along the road the odometer's σ since
        # the last placement counts, and a profile or the similarity may move the car as
        # far as that σ says (not only the few metres a fix's own error allows)
        translated = not dr_only and best.fit_offset is not None
        placed = False  # by the similarity or a profile at this epoch
        jump = st._tuning.max_profile_jump_m
        if translated:
            sigma_along = max(sigma_along, best.along_sigma)
            jump = st._tuning.translation_max_jump_m
        if method == "coordinates" and st.config.similarity and not dr_only and \
                st._has_can:  # (the similarity fits the dead-reckoned track: CAN only)
            sim = self.fit._similarity_carried(best)
            if sim is not None and abs(sim[0] - best.s) < min(
                    jump, 3.0 * math.hypot(sim[1], sigma_along) + 1.0):
                s, sigma_along = self._placed(best, sim[0], sim[1], sigma_along, 0.05,
                                              translated)
                placed = True
                best.s = s
                if translated:
                    best.along_sigma = sigma_along
                used = "similarity"
        prof = getattr(best, "profile", None)
        if not standing and prof is not None and prof.plausible and abs(prof.s - best.s) < min(
                jump, 3.0 * math.hypot(prof.sigma_s, sigma_along) + 1.0):
            used = f"{method}_image"  # the profile decided the road (p below is its)
            if dr_only:
                pass  # already placed by its own fit (_place_by_profile)
            elif prof.sigma_s \
                    < (sigma_along if translated else st._tuning.profile_position_sigma_m):
                # the profile shift and the coordinate position are independent estimates
                # of the same arclength: combine them by their variances
                s, sigma_along = self._placed(best, prof.s, prof.sigma_s, sigma_along, 0.01,
                                              translated)
                placed = True
                best.s = s
                if translated:
                    best.along_sigma = sigma_along
        edge, offset, x, y, heading = st._geometry.route_position(best, s)
        lon, lat = st._plane.to_lonlat(x, y)
        # a rival is an alternative somewhere else *now*: branches that share this edge and
        # differ only in the junctions looked ahead are one position, not a doubt about it
        rivals = [a for a, e in zip(alts[1:], located_edges(alts[1:]), strict=True)
                  if e != edge] if len(alts) > 1 else []
        if used in ("coordinates", "similarity", "dead_reckoning"):
            sigma_min = max(best.sigma0, st._sigma_floor)
            threshold = cfg.coordinate_exclusion_p if st._has_can else \
                cfg.gnss_only_exclusion_p
            ps = [(a.sigma0 - best.sigma0) / sigma_min for a in rivals]
        else:
            sigma_min = max(prof.sigma0, st._tuning.profile_sigma_floor[method])
            threshold = cfg.profile_exclusion_p
            ps = [(a.profile.sigma0 - prof.sigma0) / sigma_min for a in rivals
                  if getattr(a, "profile", None) is not None]
        ps = [v for v in ps if math.isfinite(v)]  # rivals without residuals yet say nothing
        p = float(min(min(ps, default=st._tuning.p_no_rival), st._tuning.p_no_rival))
        if dr_only and used.endswith("_image"):
            # a rival whose own profile fits far worse (p at the exclusion threshold) or not
            # plausibly is no doubt about the road, only not old enough to be excluded
            floor = st._tuning.profile_sigma_floor[method]
            rivals = [a for a in rivals if a.profile is None or (
                a.profile.plausible and (a.profile.sigma0 - prof.sigma0)
                / max(prof.sigma0, floor) < threshold)]
        # a route placed afresh with no residual yet (σ unknown) is no known road either
        decided = not rivals and math.isfinite(sigma_along) and \
            not self.decide._just_past_junction(best, s, offset, sigma_along)
        reported = self._reported_sigma(best, sigma_along, translated and not placed)
        if dr_only:
            decided = decided and self.decide._dr_fits(best, method, prof, t_ns)
        else:
            decided = decided and self.decide._fixes_trust(best, reported)
        confidence = min(1.0, 0.5 + 0.5 * p / threshold) if decided else 0.5 * min(
            1.0, max(p, 0.0) / threshold)
        return MatchedPosition(
            t_ns=t_ns, lat=float(lat), lon=float(lon),
            way_id=int(st.net.edge_way_id[edge]), s_m=float(s),
            along_sigma_m=float(reported),
            method=used, p=p,
            confidence=float(confidence), decided=decided, edge_id=int(edge),
            heading_deg=_compass_deg(heading),
            alternatives=len(alts),
        )

    def _reported_sigma(self, best: Alternative, sigma_along: float, unplaced: bool
                        ) -> float:
        """The along-track σ the output reports, from what makes the error rather than the
        σ the placements were weighed with (which this leaves alone, so the positions do
        not move); GNSS only, that σ (as the compiled GNSS-only output reports it):

        * dead reckoning only: the filter's σ times ``dr_sigma_inflation``;
        * corrected fixes (DGPS, RTK): the fix's own along-track σ
          (``corrected_along_uere_share`` of the gate's UERE for its quality);
          grown since the last accepted fix by the odometer's scale and the corners turned
          (the growth every alternative gets per epoch): drop-outs and fixes the gate
          refused leave the car dead-reckoned, however good the fix before was;
        * uncorrected fixes with their offset removed (``unplaced``: neither a profile nor
          the similarity placed the car at this epoch): the fixes' residual RMS about the
          route (the offset's error, their noise) and the odometer's along-track σ since the
          car was last placed are separate errors, so they add in quadrature (the engine
          weighs by the larger); placed, the engine's σ. Both grow by themselves while no
          fix is accepted (the alternative's own σ does)."""
        st = self.state
        if st.dead_reckoning_only:
            return sigma_along * st._tuning.dr_sigma_inflation
        last = st.gate.last_accepted
        if last is None or not st._has_can:  # (GNSS only: the compiled output's σ, the same)
            return sigma_along
        anchor = self._fix_anchor
        if anchor is None or anchor[0] is not last:  # the first output since this fix
            anchor = self._fix_anchor = (last, st._s_meas, st._phi_gyro)
        if last.fix.quality in CORRECTED:
            uere = st.gate.uere(last.fix)
            tun = st._tuning
            gap = math.hypot(tun.uncalibrated_scale_sigma * max(st._s_meas - anchor[1], 0.0),
                             tun.corner_sigma_m_per_rad * abs(st._phi_gyro - anchor[2]))
            return math.hypot(st._tuning.corrected_along_uere_share * uere, gap)
        if unplaced:
            return math.hypot(best.sigma0, best.along_sigma)
        return sigma_along


#: map-plane heading (rad, counter-clockwise from east) as a compass bearing (deg), compiled
_compass_deg = compass_deg
