"""The GNSS-only fix path of the online engine in plain Python, as ``matcher/online/engine.py``,
``hypotheses.py`` and ``emit.py`` had it before ``matcher/online/_kernels.c`` (sections 8, 9
and 11: ``light_gnss_only``, ``fix_gnss_only``, ``epoch_gnss_only``) took it over: the gate
(the Python form of tests/oracles/gnss_gate.py), a still fix, the arclength and displacement,
the window of recent fixes, the light epoch, the full epoch. The oracle
``tests/online/test_gnss_fix_oracle.py`` runs an engine with it (and the other oracles)
against the compiled engine, bit for bit. Functions of an
:class:`~matcher.online.engine.OnlineMatcher`."""

from __future__ import annotations

import math

from matcher.online.engine import OnlineMatcher
from matcher.online.gating import GatedFix
from matcher.online.hypotheses import _corrected
from tests.oracles import alternatives as alt_oracle
from tests.oracles import gnss_gate, gnss_match
from vehicle.records import Diagnostic, GnssFix, MatchedPosition


def _at(out: MatchedPosition, t_ns: int) -> MatchedPosition:
    """The same output at another time."""
    return MatchedPosition(t_ns, out.lat, out.lon, out.way_id, out.s_m, out.along_sigma_m,
                           out.method, out.p, out.confidence, out.decided, out.edge_id,
                           out.heading_deg, out.alternatives)


def fix_gnss_only(engine: OnlineMatcher, fix: GnssFix) -> list[MatchedPosition]:
    """OnlineMatcher._fix_gnss_only."""
    st = engine.state
    gate, tuning = st.gate, st._tuning
    st._lag_m = 0.0
    gate.heading_rate_sigma = tuning.unknown_bias_rate_sigma if \
        st.yaw_bias_rad_s is None else tuning.known_bias_rate_sigma
    gate.learn_drift = False  # no odometry heading yet
    previous = gate.last_accepted
    gated = gnss_gate.fix_gnss_only(gate, fix)
    if gate.diagnostics:
        st.diagnostics.extend(gate.drain_diagnostics())
    if gated is None:
        return []
    x, y = gated.x, gated.y
    last_xy = st._last_xy
    if last_xy is None:
        st._displacement = None
    else:
        dx, dy = x - last_xy[0], y - last_xy[1]
        step = math.hypot(dx, dy)
        full = st._full_epoch
        if full is not None and step < tuning.gnss_only_still_m:
            st.epochs += 1
            return [_at(full[2], fix.t_ns)]
        st._displacement = (dx, dy)
        st._s_meas += step
    st._downgraded = previous is not None and _corrected(previous) and \
        not _corrected(gated)
    st._last_xy = (x, y)
    st._last_t = gated.t_ns
    st._fix_epoch_ns = t_ns = fix.t_ns
    remember_fix(engine, gated)
    light = light_epoch(engine, t_ns)
    if light is not None:
        return [light]
    return engine._epoch(t_ns, gated) if st._fixes_observed else \
        epoch_gnss_only(engine, t_ns, gated)


def remember_fix(engine: OnlineMatcher, g: GatedFix) -> None:
    """The window of recent fixes (Hypotheses._remember_fix before it was compiled)."""
    st = engine.state
    st._fix_count += 1
    disp = st._displacement
    if disp is not None and math.hypot(*disp) < st._tuning.min_displacement_m:
        disp = None
    fixes, excluded = st._recent_fixes, st._excluded
    fixes.append((st._fix_count, st._s_meas, g.x, g.y, disp))
    oldest = st._s_meas - st._tuning.gnss_only_revive_m
    while fixes[0][1] < oldest:
        fixes.popleft()
    while excluded and excluded[0][0] < fixes[0][0]:
        excluded.popleft()


def light_epoch(engine: OnlineMatcher, t_ns: int) -> MatchedPosition | None:
    """Emit._light_epoch without odometry."""
    st = engine.state
    tuning, alts = st._tuning, st.alternatives
    if not st._tuning.gnss_only_light_epoch or st._dr_started or len(alts) != 1 or \
            st._last_xy is None:
        return None
    cfg = st.config
    gx, gy = st._last_xy
    hard_gate = cfg.gnss_only_hard_gate_m
    best = alts[0]
    geometry = st._geometry
    _e, _o, bx, by, _h = alt_oracle.route_position(geometry, best, best.s)
    if not math.hypot(gx - bx, gy - by) < 0.5 * hard_gate:
        return None
    d = st._s_meas - st._s_epoch
    reach = max(d, 0.0) + tuning.lookahead_m
    link = best.link
    if link.start_s + link.length >= best.s + reach:
        alt = best
    else:
        grown = alt_oracle.extend_alternatives(st.net, alts, reach, cfg.u_turns, st._cap)
        if len(grown) != 1:
            return None
        alt = grown[0]
    disp = st._displacement
    disp_len = math.hypot(*disp) if disp is not None else 0.0
    if disp_len < tuning.min_displacement_m:
        disp = None
    s_meas = st._s_meas
    if not gnss_match.match_gnss_only(geometry, [alt], (
            gx, gy, d, disp, disp_len, s_meas, cfg.window_m,
            tuning.gnss_only_transition_weight, cfg.displacement_weight,
            tuning.gnss_only_fit_gate_m), True, hard_gate ** 2, cfg.gnss_only_lost_gate_m):
        return None
    st._full_epoch = None
    st._s_epoch = s_meas
    st.epochs += 1
    st._phi_epoch = st._phi_gyro
    alt.profile = None
    st.alternatives = [alt]
    net = st.net
    st._on_two_way = bool(net.edge_reverse[alt.link.edge] >= 0)
    s = alt.s
    sigma_along = max(alt.sigma0, 0.1) if math.isfinite(alt.sigma0) else cfg.search_radius_m
    edge, offset, x, y, heading = alt_oracle.route_position(geometry, alt, s)
    lon, lat = st._plane.to_lonlat(x, y)
    p = float(tuning.p_no_rival)
    threshold = cfg.gnss_only_exclusion_p
    decided = not engine.decide._just_past_junction(alt, s, offset, sigma_along)
    confidence = min(1.0, 0.5 + 0.5 * p / threshold) if decided else 0.5 * min(
        1.0, max(p, 0.0) / threshold)
    out = MatchedPosition(t_ns, float(lat), float(lon), int(net.edge_way_id[edge]),
                          float(s), float(sigma_along), "coordinates", p,
                          float(confidence), decided, int(edge),
                          float((90.0 - math.degrees(heading)) % 360.0), 1)
    st._full_epoch = (st._fix_epoch_ns, s_meas, out)
    return out


def epoch_gnss_only(engine: OnlineMatcher, t_ns: int, g: GatedFix) -> list[MatchedPosition]:
    """:meth:`_epoch` for an accepted fix without odometry (the fixes not mere
    observations of dead-reckoned hypotheses): every alternative's route extended, the
    fix matched against each (``alternatives.match_gnss_only``), the hard gate, the
    lost gate (a rival excluded over the last few hundred metres may be the road driven,
    the fixes biased towards the lost one until here: revived, else a fresh candidate
    set), one per position, the decision, the output."""
    st = engine.state
    cfg = st.config
    st._full_epoch = None
    if not st.alternatives:
        engine.hyp._init_alternatives(g)
        st._s_epoch = st._s_meas
        if not st.alternatives:
            return []
    d = st._s_meas - st._s_epoch
    st._s_epoch = s_meas = st._s_meas
    st.epochs += 1
    hard_gate, lost_gate = cfg.gnss_only_hard_gate_m, cfg.gnss_only_lost_gate_m
    gx, gy = g.x, g.y
    if not engine.hyp._near_any_alternative(gx, gy, hard_gate) and \
            st.net.index.query(gx, gy, hard_gate).edge.size == 0:
        return engine._off_road(t_ns, d, hard_gate)
    alts = alt_oracle.extend_alternatives(
        st.net, st.alternatives, max(d, 0.0) + st._tuning.lookahead_m, cfg.u_turns, st._cap)
    disp = st._displacement
    disp_len = math.hypot(*disp) if disp is not None else 0.0
    if disp_len < st._tuning.min_displacement_m:
        disp = None
    st._phi_epoch = st._phi_gyro
    gnss_match.match_gnss_only(st._geometry, alts, (
        gx, gy, d, disp, disp_len, s_meas, cfg.window_m,
        st._tuning.gnss_only_transition_weight, cfg.displacement_weight,
        st._tuning.gnss_only_fit_gate_m), True)
    hard2 = hard_gate ** 2  # a fix this far from a route excludes it at once
    alts = [a for a in alts if a.residuals[-1][1] <= hard2]
    if not alts or min([a.sigma0 for a in alts]) > lost_gate:
        alts = engine.hyp._revive(hard_gate, lost_gate)
        if not alts:
            st.diagnostics.append(Diagnostic(t_ns, "matcher", "relocalise",
                                             "no route alternative fits the fix: "
                                             "re-initialising the candidate set"))
            engine.hyp._init_alternatives(g)
            return []
        st.diagnostics.append(Diagnostic(t_ns, "matcher", "revived",
                                         "no route alternative fits the fix: a rival "
                                         "excluded before fits it, and replaces them"))
    alts = engine.hyp._merge(engine.hyp._turn_consistent(alts))
    if not alts:
        return []
    method = engine.decide._choose_method(alts[0])
    alts = engine.decide._profile_decide(alts, method) if method in (
        "heading", "curvature") else engine.decide._coordinate_decide(alts)
    st.alternatives = alts
    st._on_two_way = bool(st.net.edge_reverse[alts[0].link.edge] >= 0)
    out = engine.emit._output(t_ns, alts, method, standing=g.standstill)
    st._full_epoch = (st._fix_epoch_ns, st._s_meas, out)
    return [out]
