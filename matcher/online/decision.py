"""The engine's decision (§8.4.3): which method matches, which alternatives survive.

The method (curvature image with an unknown gyro bias, heading image otherwise, coordinates
while the window holds too few curves, ch. 6); exclusion by the relative accuracy
p = (σ0(i) − σ0(min)) / σ0(min) at 30 % (coordinates) or 50 % (profiles) and by implausible
parameters; the junction doubt; dead reckoning only, the global test of the best hypothesis.
"""

from __future__ import annotations

import math

import numpy as np

from matcher.online._kernels import branch_misfits
from matcher.online.alternatives import Alternative, RouteLink
from matcher.online.fitting import _ProfileResult
from matcher.online.gating import CORRECTED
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
        if st.dead_reckoning_only and method == "curvature":
            unfitted.extend(self._implausible_but_best(cand, fitted, evidence))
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
        out = keep + unfitted + waiting
        if st.dead_reckoning_only and method == "heading":
            out = self._branch_test(out)
        return self._recent_fit_first(out)

    def _implausible_but_best(self, cand: list[Alternative], fitted: list[Alternative],
                              evidence: float) -> list[Alternative]:
        """Dead reckoning only: the alternatives of ``cand`` old enough for a verdict whose
        converged fit fits better (smaller σ0) than every plausible one in ``fitted`` and is
        implausible in its value scale a alone. §8.4.3 judges parameters that are well
        determined; a of the curvature image is not on a short start window or round a
        lasting curve, where the curvature is nearly constant and a trades against the
        offset b (the wheels' heading drift, unknown at the start), and the polygon's vertex
        spikes, absent from the measured profile, pull it towards 0 (Monaco seed 0, 105 m
        after the start: a = 0.35 ± 0.035 on the road 3 m from the truth, the best σ0 of
        all). Such a fit is no verdict against its road: it is kept like an unfitted one,
        not excluded. An implausible arclength scale m (wrong route 23.5 % off, right
        2.3 %) still excludes, and so does the heading image's a (right 4 %, wrong
        200–500 %): the curvature image only (the caller's)."""
        st = self.state
        if not st._tuning.best_fit_no_implausible:
            return []
        best = min((a.profile.sigma0 for a in fitted), default=math.inf)
        value_only = st._tuning.best_fit_value_scale_only
        return [a for a in cand
                if (prof := a.profile) is not None and not prof.plausible and prof.converged
                and (prof.scale_plausible or not value_only)
                and a.evidence_m >= evidence and prof.sigma0 < best]

    def _branch_test(self, alts: list[Alternative]) -> list[Alternative]:
        """Dead reckoning only: exclude a route that parted from the best one at a junction
        behind the car once the raw measured heading since the branch point fits it worse
        by ``branch_exclusion_llr`` (log-likelihood ratio, the heading's errors σ
        ``branch_heading_sigma`` correlated over ``branch_correlation_m``), or the best
        itself the same way round. The relative test p (§8.4.3) compares whole-window
        profile fits that end a half window behind the car and can slide back onto the
        shared stretch, so a wrong branch survives it for a hundred metres; the heading the
        car has kept since the junction tells the branches apart as soon as it has turned
        (or not), with the offset taken from the stretch both routes share. The heading
        image only (the gyro's bias known): the wheels' heading of the curvature image
        drifts by tenths of a radian over the stretch, and with the best fit's curvature
        offset b taken out of it the test measured worse (benchmarks/README.md)."""
        st = self.state
        if len(alts) < 2 or len(st._samples) < 20:
            return alts
        best = alts[0]
        if not (best.along_sigma <= st._tuning.dr_decided_sigma_m
                and best.profile_rank <= st._tuning.dr_decided_sigma0_heading):
            return alts  # the best is not placed, or fails the global test: no evidence
        samples = st._samples
        sv = samples.s
        phi = st.corrected_heading(samples.phi_gyro, sv, samples.t_s)
        out = list(alts)
        for _ in range(3):  # the best itself may lose: then the next one is tested
            best = out[0]
            if not best.along_sigma <= st._tuning.dr_decided_sigma_m:
                return out
            gone = self._branch_losers(best, out[1:], sv, phi)
            if gone is None:
                return out
            kept = [a for a in out if id(a) not in gone]
            if not kept:
                return out
            out = kept
            if out[0] is best:
                return out
        return out

    def _branch_losers(self, best: Alternative, rivals: list[Alternative], sv: np.ndarray,
                       phi: np.ndarray) -> set[int] | None:
        """The ids of the alternatives :meth:`_branch_test` excludes against ``best`` (the
        best's own id when a rival wins), None when none."""
        st = self.state
        sigma = st._tuning.branch_heading_sigma
        lo_s = best.s - st._tuning.branch_max_m - st._tuning.branch_offset_m
        chain: dict[int, RouteLink] = {}
        link = best.link
        while link is not None and link.end_s >= lo_s:
            chain[id(link)] = link
            link = link.parent
        # each rival with the stretch it is compared over: the branch point is the end of
        # the last link the two routes share; a rival from elsewhere (another start
        # position) is compared over the last ``branch_recent_m``, each route with its own
        # offset
        compared: list[tuple[Alternative, bool, float]] = []
        over: dict[float, list[Alternative]] = {}
        for a in rivals[: st._tuning.branch_max_rivals]:
            link, child = a.link, None
            while link is not None and id(link) not in chain:
                link, child = (link.parent if link.start_s >= lo_s else None), link
            if link is not None and (child is None or link is best.link):
                continue  # the same route up to the car (branches ahead only)
            if link is None:
                past = st._tuning.branch_recent_m
            else:
                past = min(a.s, best.s) - child.start_s
                if not st._tuning.branch_min_m <= past <= st._tuning.branch_max_m:
                    continue
            compared.append((a, link is not None, past))
            over.setdefault(past, [best]).append(a)
        # the misfits over each stretch, its samples sliced once, the best's and its rivals'
        # in one call
        misfits: dict[float, dict[int, float]] = {}
        for past, alts in over.items():
            stretch = self._stretch(sv, past)
            if stretch is not None:
                values = self._misfits_of_sliced(alts, *self._sliced(sv, phi, *stretch))
                misfits[past] = {id(a): v for a, v in zip(alts, values, strict=True)}
        scale = 1.0 / (2.0 * sigma * sigma * st._tuning.branch_correlation_m)
        gone: set[int] = set()
        for a, own, past in compared:
            of = misfits.get(past)
            if of is None:
                continue  # too short a stretch to tell
            i_best, i_riv = of[id(best)], of[id(a)]
            llr = (i_riv - i_best) * scale
            limit = (st._tuning.branch_best_max_sigmas * sigma) ** 2 * max(past, 1.0)
            if llr >= st._tuning.branch_exclusion_llr and i_best <= limit:
                gone.add(id(a))
            elif own and -llr >= st._tuning.branch_exclusion_llr and i_riv <= limit:
                return {id(best)}  # (a branch of the best's own route only)
        return gone or None

    def _near_rms(self, alt: Alternative) -> float:
        """RMS (rad) of the raw measured heading about the alternative's route over the last
        ``branch_recent_m``, its offset taken from the ``branch_offset_m`` before (∞ when the
        window is too short)."""
        st = self.state
        samples = st._samples
        if len(samples) < 20:
            return math.inf
        sv = samples.s
        phi = st.corrected_heading(samples.phi_gyro, sv, samples.t_s)
        stretch = self._stretch(sv, st._tuning.branch_recent_m)
        if stretch is None:
            return math.inf
        pre, post, w = stretch
        total = self._misfits_of_sliced([alt], *self._sliced(sv, phi, pre, post, w))[0]
        return math.sqrt(total / max(float(w.sum()), 1e-9)) if math.isfinite(total) \
            else math.inf

    def _stretch(self, sv: np.ndarray, past: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The window samples of the last ``past`` metres (``post``, with their Δs weights
        ``w``) and of the ``branch_offset_m`` before them (``pre``, where the heading offset
        is taken); None when either is too short to tell."""
        st = self.state
        post = sv >= st._s_meas - past
        pre = (sv >= st._s_meas - past - st._tuning.branch_offset_m) & ~post
        if pre.sum() < 10 or post.sum() < 2:
            return None
        return pre, post, np.diff(sv[post], append=st._s_meas)

    def _sliced(self, sv: np.ndarray, phi: np.ndarray, pre: np.ndarray, post: np.ndarray,
                w: np.ndarray) -> tuple[np.ndarray, ...]:
        """A stretch's samples as :meth:`_misfits_of_sliced` reads them: the measured heading
        and the distance behind the car of the samples ``pre`` and ``post``, and the weights."""
        s_meas = self.state._s_meas
        return phi[pre], s_meas - sv[pre], phi[post], s_meas - sv[post], w

    def _misfits_of_sliced(self, alts: list[Alternative], phi_pre: np.ndarray,
                           back_pre: np.ndarray, phi_post: np.ndarray, back_post: np.ndarray,
                           w: np.ndarray) -> list[float]:
        """Σ Δs·(measured − route heading)² over a stretch's samples after the branch point
        (already sliced, :meth:`_sliced`: the branch test compares dozens of rivals over the
        same stretch) on each alternative's route (its sides, :meth:`_route_sides`; NaN
        without), the heading offset taken out as measured over the samples before it, the
        route heading the least off over the slacks ``branch_slacks_m`` (the car rounds the
        corner the polygon turns at a point). Compiled (``_kernels.branch_misfits``, all
        the routes in one call: a dozen numpy calls per route on a hundred samples cost more
        than the sums; its numpy form is tests/oracles/branch.py), with numpy's atan2 for
        the offsets as that form has it."""
        routes = [self._route_sides(a) for a in alts]
        known = [k for k, r in enumerate(routes) if r is not None]
        out = [math.nan] * len(alts)
        if known:
            got = branch_misfits([routes[k] for k in known], [alts[k].s for k in known],
                                 phi_pre, back_pre, phi_post, back_post, w, self._slacks(),
                                 np.arctan2)
            for k, v in zip(known, got, strict=True):
                out[k] = v
        return out

    def _slacks(self) -> np.ndarray:
        """``branch_slacks_m`` as an array, made again only when the tuning is replaced."""
        st = self.state
        given = st._tuning.branch_slacks_m
        memo = getattr(self, "_slacks_memo", None)
        if memo is None or memo[0] is not given:
            memo = self._slacks_memo = (given, np.asarray(given, dtype=float))
        return memo[1]

    def _route_sides(self, alt: Alternative) -> tuple[np.ndarray, np.ndarray] | None:
        """(heading of each side, route arclength where it starts) of the alternative's route
        polygon over the stretches the branch test reads (the route heading at arclength s:
        the side s lies on, before and after the route its first and last); None when the
        route is too short for a profile. Kept per chain of links (its last and first link:
        the links are immutable, so the two name the chain), as the fit's
        :meth:`Fitting._route_headings` keeps them per chain's edges and starts, without
        building that key for each of the dozens of rivals an epoch."""
        st = self.state
        s_from = alt.s - st._tuning.branch_max_m - 2.0 * st._tuning.branch_offset_m
        tail = first = alt.link
        while first.parent is not None and first.start_s > s_from:  # (tail_edges' first)
            first = first.parent
        memo = getattr(self, "_sides_memo", None)
        if memo is None or len(memo) >= 1024:
            memo = self._sides_memo = {}
        key = (id(tail), id(first))
        hit = memo.get(key)
        if hit is not None and hit[0] is tail and hit[1] is first:
            return hit[2]
        _ss, heading, starts = self.fit._route_headings(alt.tail_edges(s_from))
        sides = None if heading is None or heading.size == 0 else (heading, starts)
        memo[key] = (tail, first, sides)  # (holding the links: their ids stay theirs)
        return sides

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
        limit = st._tuning.dr_decided_sigma0_curvature if method == "curvature" else \
            st._tuning.dr_decided_sigma0_heading
        if method in ("heading", "curvature"):
            if prof is not None and prof.plausible:
                st._dr_bad_fits = 0
            elif method == "curvature" and prof is not None and prof.converged and \
                    prof.scale_plausible and prof.sigma0 <= limit and \
                    st._tuning.dr_value_scale_neutral:
                pass  # only a is implausible (:meth:`_implausible_but_best`): no evidence
            elif prof is None or prof.converged or not prof.sigma0 <= limit or \
                    method != "heading" or not st._tuning.dr_unconverged_neutral:
                st._dr_bad_fits += 1
            # (else, the heading image, a fit that did not converge on a window with no
            # curve to place the car by, yet fits the road as the global test asks: no
            # evidence either way. The wheels' curvature image keeps counting it: their
            # drifting heading fits a wrong start's road as closely, and the lost rule is
            # what finds the road again there, measured: benchmarks/README.md)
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
        placed = best.along_sigma <= st._tuning.dr_decided_sigma_m
        decided = placed and best.profile_rank <= limit
        if placed and not decided and method == "heading" and \
                best.profile_rank <= st._tuning.dr_decided_sigma0_heading_near:
            # the window's σ0 a little high (corners far behind the car, rounded unlike
            # the polygon), but the raw heading over the last stretch fits the road closely
            decided = self._near_rms(best) <= st._tuning.dr_near_heading_rms
        if decided:
            st.calibration.learn(st, prof, method, best, self.fit)
        # (the calibration learns from a route that fits, the verdict waits until it has
        # been driven: one a relocalisation just placed has been compared over metres; a
        # route that came through it, or a resumed start's, has been driven before)
        need = st._tuning.dr_decided_min_driven_m * (
            st.relocalisations if st._tuning.dr_decided_driven_per_relocalisation else 1)
        return decided and (not st.relocalisations or best.s - best.origin_s >= need)

    def _fixes_trust(self, best: Alternative, reported_sigma: float) -> bool:
        """With odometry and fixes leading: may the best route's position be called decided?
        Not while the last corrected fix disagrees (:meth:`_agrees_with_fix`), nor when its
        reported along-track σ is above ``decided_max_sigma_m``: known only to tens of metres
        along its road, it does not know the road. (GNSS only: the compiled output's
        verdict, ``_kernels``; without fixes: :meth:`_dr_fits`.)"""
        st = self.state
        if not st._has_can:
            return True
        return self._agrees_with_fix(best) and reported_sigma <= st._tuning.decided_max_sigma_m

    def _agrees_with_fix(self, best: Alternative) -> bool:
        """Is the best route's residual to the last accepted corrected fix (the fix's r², as
        its window counts it) within ``decided_fix_residual_sigmas`` of that fix's σ? A
        corrected fix this far off says the route is not where the car is (a look-alike road,
        a branch held after a turn), so the position is not decided until a fix agrees again
        (said once per stretch on /diagnostics)."""
        st = self.state
        last = st.gate.last_accepted
        if last is None or st._fixes_observed or not best.residuals or \
                last.fix.quality not in CORRECTED:
            return True
        bound = st._tuning.decided_fix_residual_sigmas * last.sigma_m
        r2 = best.residuals[-1][1]
        if r2 <= bound * bound:
            st._disagreeing_fix = None
            return True
        if st._disagreeing_fix is None and len(st.diagnostics) < 100_000:
            # said once per stretch of disagreeing fixes, so the undecided epochs have a reason
            st.diagnostics.append(Diagnostic(
                last.fix.t_ns, "matcher", "fix_disagrees",
                f"the accepted {last.fix.quality.name} fix's residual against the matched "
                f"route is {math.sqrt(r2):.1f} m (its position, and its displacement against "
                f"the road's; bound {bound:.1f} m = "
                f"{st._tuning.decided_fix_residual_sigmas:g}σ of the fix): positions not "
                "decided until a fix agrees again",
                {"port": last.fix.port}))
        st._disagreeing_fix = last
        return False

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
