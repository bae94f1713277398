"""The engine's decision (§8.4.3): which method matches, which alternatives survive.

The method (curvature image with an unknown gyro bias, heading image otherwise, coordinates
while the window holds too few curves, ch. 6); exclusion by the relative accuracy
p = (σ0(i) − σ0(min)) / σ0(min) at 30 % (coordinates) or 50 % (profiles) and by implausible
parameters; the junction doubt; dead reckoning only, the global test of the best hypothesis.
"""

from __future__ import annotations

import math

import numpy as np

from matcher.online.alternatives import Alternative
from matcher.online.fitting import _ProfileResult
from matcher.online.state import Part
from vehicle.records import Diagnostic


class Decision(Part):
    """The method, and which alternatives survive (§8.4.3)."""

    def _coordinate_decide(self, alts: list[Alternative],
                           bury: bool = True) -> list[Alternative]:
        """Exclude by relative accuracy of the coordinate residuals, p ≥ 30 % (§8.4.3).
        GNSS only, the excluded ones are remembered (``bury``) for a revival when the
        route kept is lost (:meth:`Hypotheses._revive`)."""
        st = self.state
        cfg = st.config
        for a in alts:
            a.profile = None
        best = alts[0].sigma0  # sorted: finite σ0 first
        if not math.isfinite(best):
            return alts[: st._cap]  # nothing measured yet: nothing to exclude
        sigma_min = max(best, st._sigma_floor)
        if st._has_can:
            threshold, evidence = cfg.coordinate_exclusion_p, st._min_evidence_m
        else:
            threshold, evidence = cfg.gnss_only_exclusion_p, cfg.gnss_only_min_evidence_m
        # alternatives without residuals yet (σ0 = ∞) have no evidence against them
        keep = [a for a in alts if a.evidence_m < evidence
                or not (s0 := a.sigma0) < math.inf or (s0 - best) / sigma_min < threshold]
        if bury and len(keep) < len(alts) and not st._has_can and \
                st._tuning.gnss_only_revive_m > 0.0:
            kept = set(map(id, keep))
            self.hyp._bury(keep, [a for a in alts if id(a) not in kept])
        return keep[: st._cap]

    def _profile_decide(self, alts: list[Alternative], method: str) -> list[Alternative]:
        """Match every plausible alternative's profile; exclude at p ≥ 50 % of the profile σ0
        or on implausible parameters (§8.4.3); order by profile σ0."""
        st = self.state
        cfg = st.config
        # the measured profile ends a half window behind the car (two-sided smoothing), so a
        # branch's own evidence in it starts that much later than on the coordinates
        evidence = st._min_evidence_m + cfg.half_window_m
        # alternatives hopeless on coordinates are not worth a profile fit; of the others,
        # fit those whose route (or the route they branched from) matched best last time:
        # routes that share their fixes, behind a junction or while the fixes are refused,
        # have equal coordinate residuals, and that order would pick among them blindly
        survivors = sorted(self._coordinate_decide(alts),
                           key=lambda a: (a.profile_rank, a.sigma0))
        # routes that are one up to the car and differ only in the junctions looked ahead
        # match the window alike (it lies behind the car): one fit serves them all
        groups: dict[int, list[Alternative]] = {}
        for a in survivors:
            groups.setdefault(id(a.link_at(a.s)), []).append(a)
        ordered = list(groups.values())
        budget = cfg.start_profile_fits if st.dead_reckoning_only \
            else st._tuning.max_profile_fits
        cand = [a for group in ordered[:budget] for a in group]
        # a branch not fitted yet has no verdict against it: it waits for its turn
        waiting = [a for group in ordered[budget:] for a in group
                   if a.evidence_m < evidence]
        for a in waiting:
            a.profile = None
        fitted: list[Alternative] = []
        unfitted: list[Alternative] = []
        measured: list[tuple[np.ndarray, np.ndarray] | None] = []  # made on first need
        for group in ordered[:budget]:
            head = group[0]
            self.fit._fit_or_carry(head, method, measured)
            for a in group:
                if a is not head:
                    a.profile, a.last_fit, a.fit_start = head.profile, head.last_fit, \
                        head.fit_start
                if a.profile is not None:
                    a.profile_rank = a.profile.sigma0
                if a.profile is not None and a.profile.plausible:
                    fitted.append(a)
                elif a.profile is None or not a.profile.converged or a.evidence_m < evidence:
                    # no verdict from the profile (too short, no convergence, or a young
                    # branch): the coordinates, which it passed, decide alone
                    unfitted.append(a)
        if not fitted:
            return cand + waiting
        if st.dead_reckoning_only:
            self.hyp._place_by_profile(fitted)
        fitted.sort(key=lambda a: a.profile.sigma0)
        floor = st._tuning.profile_sigma_floor[method]
        s_min = max(fitted[0].profile.sigma0, floor)
        keep = [a for a in fitted
                if a.evidence_m < evidence
                or (a.profile.sigma0 - fitted[0].profile.sigma0) / s_min
                < cfg.profile_exclusion_p]
        return self._recent_fit_first(keep + unfitted + waiting)

    def _recent_fit_first(self, alts: list[Alternative]) -> list[Alternative]:
        """Put first an alternative whose fixes over the last ``recent_m`` fit far better
        than the profile's best. Just past a junction the branches share their window and
        the profile still sees only the shared part (it ends a half window behind the car),
        while the latest fixes already tell the branches apart."""
        st = self.state
        if len(alts) < 2:
            return alts
        recent = [a.recent_rms(st._s_meas - st._tuning.recent_m) for a in alts]
        k = int(np.argmin(recent))
        if k and recent[k] * st._tuning.recent_ratio < recent[0] \
                and recent[0] - recent[k] > st._tuning.recent_min_m:
            alts.insert(0, alts.pop(k))
        return alts

    def _choose_method(self, best: Alternative) -> str:
        """Dissertation ch. 6: curvature image when the yaw sensor has a bias, heading image
        otherwise, coordinates while the window holds fewer than two curves or no CAN."""
        st = self.state
        if not st._has_can or len(st._samples) < 20 or \
                st._samples.span() < 3 * st.config.half_window_m:
            return "coordinates"
        forced = st.config.method
        if forced == "coordinates":
            return forced
        if forced == "auto":
            route = self.fit._route_profile(best)
            # dead reckoning only, one curve will do: the hypotheses are placed already (the
            # ambiguity two curves resolve is among them), the scale's prior holds m, and
            # nothing else corrects the odometer's along-track drift
            # (the same with uncorrected fixes whose offset is removed: they do not place
            # the car along the road either)
            need = 1 if st.dead_reckoning_only or best.fit_offset is not None else 2
            if route is None or self.fit._curves(route, best.s) < need:
                return "coordinates"
        if forced != "auto":
            return forced
        # a bias measured at standstill is removed from the heading; one that is not known
        # (no standstill yet) may be there: the curvature image absorbs it (b)
        return "curvature" if st.yaw_bias_rad_s is None else "heading"

    def _dr_fits(self, best: Alternative, method: str, prof: _ProfileResult | None,
                 t_ns: int) -> bool:
        """Dead reckoning only: does the best hypothesis still fit the drive? Its profile
        must be plausible whenever one is matched and its position must have been placed by
        a fit to within ``dr_decided_sigma_m`` and its last fit must pass the global test
        (σ0 below ``dr_decided_sigma0_heading`` / ``_curvature``, §8.4.3: with no rival left
        the relative p cannot tell a look-alike road); ``dr_lost_fits`` implausible fits in a row
        mean no road near the start fits the drive (counted in ``lost_epochs``)."""
        st = self.state
        if method in ("heading", "curvature"):
            if prof is not None and prof.plausible:
                st._dr_bad_fits = 0
            else:
                st._dr_bad_fits += 1
        if st._dr_bad_fits >= st._tuning.dr_lost_fits:
            st.lost_epochs += 1
            if (st._dr_bad_fits - st._tuning.dr_lost_fits) % (4 * st._tuning.dr_lost_fits) \
                    == 0:
                self.hyp._relocalise_dead_reckoning(best, t_ns)
            if st.lost_epochs == 1 or st.lost_epochs % 100 == 0:
                st.diagnostics.append(Diagnostic(
                    t_ns, "matcher", "start_mismatch",
                    f"the best road near the start has not fitted the measured profile for "
                    f"{st._dr_bad_fits} epochs ({st.lost_epochs} epochs so far): the start "
                    "position is wrong or the map is missing the road"))
            return False
        limit = st._tuning.dr_decided_sigma0_curvature if method == "curvature" else \
            st._tuning.dr_decided_sigma0_heading
        decided = best.along_sigma <= st._tuning.dr_decided_sigma_m and \
            best.profile_rank <= limit
        if decided:
            st.calibration.learn(st, prof, method)
        return decided

    def _just_past_junction(self, alt: Alternative, s: float, offset: float,
                            sigma_along: float) -> bool:
        """Within the along-track uncertainty past a junction where the route could have
        branched, the road itself is in doubt (the car may not have reached the junction
        yet), whatever the alternatives say."""
        st = self.state
        if offset >= max(st._tuning.junction_sigmas * sigma_along, st._tuning.junction_min_m):
            return False
        parent = alt.link_at(s).parent
        return parent is not None and len(st.net.successors(parent.edge,
                                                            u_turn=st.config.u_turns)) > 1
