"""The sliding-window engine end to end on a synthetic drive through a junction.

Cheap sensors as in the issue's targets: wheel scale off by 1 %, gyro bias 0.5 °/s, DGPS with
slowly wandering errors (σ 1.5 m) at 1 Hz. The network is hand-built (Kubicka format, read by
the real map loader); the recording is bench CAN through the bench DBC plus fixes.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from online_synth import JUNCTION_S, T0_NS, branch_scenario, to_lonlat, write_drive

from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.inputs import MeasurementDecoder
from matcher.online.source import iter_recording, profile_for
from matcher.roadmap import load_map


def _run(tmp_path, *, can=True, gyro_bias=0.5, method="auto", seed=1, window=300.0,
         stand_s=0.0, outage_s=None, gnss_hz=1.0):
    main, forward = branch_scenario(tmp_path / "map")
    rec = tmp_path / "drive.mcap"
    truth = write_drive(rec, main, speed=10.0, gyro_bias_dps=gyro_bias, wheel_scale=1.01,
                        gnss_sigma=1.5, gnss_hz=gnss_hz, can=can, seed=seed, stand_s=stand_s,
                        outage_s=outage_s)
    net = load_map(tmp_path / "map")
    # the synthetic car drives the centreline itself: no lane offset
    engine = OnlineMatcher(net, EngineConfig(method=method, window_m=window, lane_offset_m=0.0))
    decoder = MeasurementDecoder(profile_for(rec, None) if can else None)
    outs, alts_seen = [], []
    for record in iter_recording(rec):
        for m in decoder.decode(record):
            for out in engine.feed(m):
                outs.append(out)
                alts_seen.append(len(engine.alternatives))
    return net, engine, outs, truth, forward


def _errors(net, outs, truth):
    """(true arclength, along-track error, cross-track error) per output."""
    rows = []
    for m in outs:
        t = (m.t_ns - T0_NS) * 1e-9
        tx, ty = np.interp(t, truth["t"], truth["x"]), np.interp(t, truth["t"], truth["y"])
        ph = np.interp(t, truth["t"], truth["phi"])
        X, Y = net.projection.to_xy(*to_lonlat(np.array(tx), np.array(ty)))
        x, y = net.projection.to_xy(m.lon, m.lat)
        dx, dy = x - X, y - Y
        rows.append((np.interp(t, truth["t"], truth["s"]), dx * math.cos(ph) + dy * math.sin(ph),
                     -dx * math.sin(ph) + dy * math.cos(ph)))
    return np.array(rows)


def _check_cheap_sensor_drive(net, engine, outs, truth, forward, image):
    err = _errors(net, outs, truth)
    main_edges = set(forward[0]) | set(forward[1])
    # once two curves are in the window (after the second curve, 310 m) the profile images run
    later = err[:, 0] > 320.0
    methods = {m.method for m, keep in zip(outs, later, strict=True) if keep}
    assert image in methods
    rms = float(np.sqrt(np.mean(err[later, 1] ** 2)))
    assert rms <= 0.5, f"along-track RMS {rms:.2f} m"
    decided = [m for m in outs if m.decided]
    assert len(decided) >= 0.7 * len(outs)
    on_main = sum(m.edge_id in main_edges for m in decided) / len(decided)
    assert on_main >= 0.99
    # the side road is excluded within 75 m of the junction
    after = [(s, m) for (s, _, _), m in zip(err, outs, strict=True) if s > JUNCTION_S]
    first_decided = next(s for s, m in after if m.decided)
    assert first_decided - JUNCTION_S <= 75.0
    # calibrated from ≈ 80 accepted 10 m increments with ≈ 0.4 m noise each: ±0.5 %
    assert engine.gate.wheel_scale == pytest.approx(1 / 1.01, abs=0.006)
    route = engine.route()
    assert route[: len(forward[0])] == forward[0]
    assert route[len(forward[0]):] == forward[1][: len(route) - len(forward[0])]


@pytest.mark.slow
def test_cheap_sensors_unknown_gyro_bias_curvature_image(tmp_path):
    net, engine, outs, truth, forward = _run(tmp_path)
    assert engine.yaw_bias_rad_s is None  # never stood still: the bias stays unknown
    _check_cheap_sensor_drive(net, engine, outs, truth, forward, "curvature_image")
    assert "heading_image" not in {m.method for m in outs}


@pytest.mark.slow
def test_cheap_sensors_bias_from_standstill_heading_image(tmp_path):
    net, engine, outs, truth, forward = _run(tmp_path, stand_s=5.0)
    assert engine.yaw_bias_rad_s == pytest.approx(math.radians(0.5), abs=math.radians(0.02))
    _check_cheap_sensor_drive(net, engine, outs, truth, forward, "heading_image")
    # before the second curve (310 m) the window is matched by the Helmert similarity
    err = _errors(net, outs, truth)
    early = [m.method for (s, _, _), m in zip(err, outs, strict=True) if 100.0 < s < 300.0]
    assert early.count("similarity") >= 0.5 * len(early)


@pytest.mark.slow
def test_outage_through_the_junction_is_bridged_by_dead_reckoning(tmp_path):
    """No fixes from 60 m before the junction to 170 m past it: the GNSS-anchored dead
    reckoning stands in for them and excludes the side road once it has left the car's
    dead-reckoned position, so the car stays on the main road through the outage."""
    stand_s = 5.0
    outage = (stand_s + (JUNCTION_S - 60.0) / 10.0, stand_s + (JUNCTION_S + 170.0) / 10.0)
    net, _engine, outs, truth, forward = _run(tmp_path, stand_s=stand_s, outage_s=outage)
    err = _errors(net, outs, truth)
    side = set(forward[2])
    in_outage = [(s, m) for (s, _, _), m in zip(err, outs, strict=True)
                 if JUNCTION_S < s < JUNCTION_S + 170.0]
    assert len(in_outage) >= 15  # dead-reckoning epochs every 10 m
    assert all(m.edge_id not in side for _s, m in in_outage)
    # the side road has gone before the outage ends
    first_decided = next(s for s, m in in_outage if m.decided)
    assert first_decided - JUNCTION_S <= 100.0
    assert float(np.max(np.abs(err[(err[:, 0] > JUNCTION_S) & (err[:, 0] < JUNCTION_S + 170.0),
                                  1]))) <= 3.0


@pytest.mark.slow
def test_dead_reckoning_excludes_a_route_far_from_it(tmp_path):
    """The bridging test itself: 100 m into an outage past the junction, a route placed on
    the side road (which left the main road there) is refused, the main road kept."""
    from matcher.online.alternatives import Alternative

    main, forward = branch_scenario(tmp_path / "map")
    rec = tmp_path / "drive.mcap"
    stand_s = 5.0
    outage = (stand_s + (JUNCTION_S - 60.0) / 10.0, stand_s + (JUNCTION_S + 170.0) / 10.0)
    write_drive(rec, main, speed=10.0, gyro_bias_dps=0.5, wheel_scale=1.01, gnss_sigma=1.5,
                gnss_hz=1.0, seed=1, stand_s=stand_s, outage_s=outage)
    net = load_map(tmp_path / "map")
    engine = OnlineMatcher(net, EngineConfig(lane_offset_m=0.0))
    decoder = MeasurementDecoder(profile_for(rec, None))
    stop_ns = T0_NS + round((stand_s + (JUNCTION_S + 100.0) / 10.0) * 1e9)
    t_ns = T0_NS
    for record in iter_recording(rec):
        if record.t_ns > stop_ns:
            break
        for m in decoder.decode(record):
            engine.feed(m)
        t_ns = record.t_ns
    on_main = engine.alternatives[0]
    link = on_main.link
    while link.edge != forward[0][-1]:  # back to the last edge before the junction
        link = link.parent
    on_side = Alternative(link, on_main.s)
    for arc in forward[2]:
        on_side = on_side.branch(arc, float(net.edge_length[arc]))
    on_side.s = on_main.s
    assert on_side.locate(on_side.s)[0] in forward[2]
    kept = engine._dead_reckoning_consistent([on_main, on_side], t_ns, 20.0)
    assert kept == [on_main]
    # with no route near the dead reckoning the candidate set starts afresh around it
    assert engine._dead_reckoning_consistent([on_side], t_ns, 20.0) == []
    assert engine.diagnostics[-1].kind == "relocalise"
    main_edges = set(forward[0]) | set(forward[1])
    assert engine.alternatives and engine.alternatives[0].locate(
        engine.alternatives[0].s)[0] in main_edges


@pytest.mark.slow
def test_decided_before_the_junction_undecided_just_after(tmp_path):
    """``decided`` speaks about where the car is now: the branches the engine already looks
    ahead into (55 m before the junction) are one position, not a doubt; just past the
    junction both roads are possible until the side road is excluded."""
    net, _engine, outs, truth, _forward = _run(tmp_path)
    err = _errors(net, outs, truth)
    before = [m.decided for (s, _, _), m in zip(err, outs, strict=True)
              if JUNCTION_S - 50.0 < s < JUNCTION_S - 5.0]
    just_after = [m.decided for (s, _, _), m in zip(err, outs, strict=True)
                  if JUNCTION_S + 5.0 < s < JUNCTION_S + 20.0]
    assert before and all(before)
    assert just_after and not any(just_after)


def test_gnss_only_follows_the_road(tmp_path):
    net, engine, outs, truth, forward = _run(tmp_path, can=False)
    err = _errors(net, outs, truth)
    assert {m.method for m in outs} == {"coordinates"}
    assert len(outs) >= 90  # one epoch per accepted fix
    assert np.sqrt(np.mean(err[:, 2] ** 2)) < 0.5  # on the centreline
    assert np.sqrt(np.mean(err[:, 1] ** 2)) < 3.0  # along-track: as good as the GNSS
    route = engine.route()
    assert route[: len(forward[0])] == forward[0]
    assert set(route) <= set(forward[0]) | set(forward[1])


def test_memory_is_bounded_by_the_window(tmp_path):
    _net, engine, outs, _truth, _forward = _run(tmp_path)
    window = engine.config.window_m
    assert engine._samples.span() <= window + 1.0
    for alt in engine.alternatives:
        assert alt.residuals[-1][0] - alt.residuals[0][0] <= window
    assert max(m.alternatives for m in outs) <= engine.config.max_alternatives


def test_unknown_method_is_refused(tmp_path):
    _main, _ = branch_scenario(tmp_path / "map")
    with pytest.raises(ValueError, match="unknown method"):
        OnlineMatcher(load_map(tmp_path / "map"), EngineConfig(method="magic"))


def test_not_decided_within_the_along_uncertainty_past_a_branching_junction(tmp_path):
    """Just past a junction the car may not have reached it yet: the road is in doubt there
    (3 σ of the along-track position, at least 5 m), but not past a node that only
    continues the road."""
    from matcher.online.alternatives import Alternative, RouteLink

    _main, forward = branch_scenario(tmp_path / "map")
    net = load_map(tmp_path / "map")
    engine = OnlineMatcher(net)
    before, first, second = forward[0][-1], forward[1][0], forward[1][1]
    alt = Alternative(RouteLink(before, 0.0, float(net.edge_length[before]), None), 1.0)
    alt = alt.branch(first, float(net.edge_length[first]))
    alt = alt.branch(second, float(net.edge_length[second]))
    junction = alt.link.parent.start_s  # start of the first edge past the junction
    assert engine._just_past_junction(alt, junction + 1.0, 1.0, sigma_along=0.5)
    assert engine._just_past_junction(alt, junction + 4.0, 4.0, sigma_along=1.0)
    assert engine._just_past_junction(alt, junction + 1.0, 1.0, sigma_along=0.0)  # 5 m floor
    node = alt.link.start_s  # the node between the first and second edge: no branching
    assert not engine._just_past_junction(alt, node + 1.0, 1.0, sigma_along=0.5)


@pytest.mark.slow
def test_young_branches_beyond_the_fit_budget_wait_for_their_turn(tmp_path):
    """Only a few alternatives get a profile fit per epoch; the others are not dropped for
    want of one while they are too young to judge, and a new branch is ranked for fitting
    by the route it branched from."""
    from matcher.online.alternatives import Alternative

    _net, engine, _outs, _truth, _forward = _run(tmp_path, stand_s=5.0)
    best = engine.alternatives[0]
    assert math.isfinite(best.profile_rank)
    young = []
    for _ in range(7):
        parent = Alternative(best.link.parent, best.s)
        parent.residuals, parent.sum_r2 = best.residuals.copy(), best.sum_r2
        parent.profile_rank = best.profile_rank
        child = parent.branch(best.link.edge, best.link.length)
        child.s = best.s
        assert child.profile_rank == best.profile_rank
        young.append(child)
    kept = engine._profile_decide(young, "heading")
    assert len(kept) == len(young)


@pytest.mark.slow
def test_routes_differing_only_ahead_share_one_profile_fit(tmp_path):
    """Branches looked ahead into are one route up to the car: the window behind it matches
    them alike, so they get the same fit and spend one of the epoch's fits, not two."""
    net, engine, _outs, _truth, _forward = _run(tmp_path, stand_s=5.0)
    best = engine.alternatives[0]
    successors = [int(e) for e in net.successors(best.link.edge, u_turn=True)]
    assert len(successors) >= 2
    ahead = [best.branch(e, float(net.edge_length[e])) for e in successors[:2]]
    for a in ahead:
        a.last_fit = None  # force a fit this epoch
    kept = engine._profile_decide(ahead, "heading")
    assert len(kept) == 2
    assert ahead[0].profile is not None and ahead[0].profile is ahead[1].profile


def test_turn_test_allows_a_few_metres_of_position_error_in_a_hairpin(tmp_path):
    """In a hairpin the map's polygon turns 180° within a few metres while the car, cutting
    the corner, has turned about 90° there: the turn test looks a few metres around the
    route position before it calls the route inconsistent; a straight road still fails."""
    from online_synth import path_from_curvature, write_network

    from matcher.online.alternatives import Alternative, RouteLink

    hairpin = path_from_curvature([(100, 0), (math.pi * 12.0, 1 / 12.0), (100, 0)])
    straight = path_from_curvature([(100, 0), (150, 0)], x0=0.0, y0=-200.0)
    forward = write_network(tmp_path / "map", [np.column_stack((p.x, p.y))
                                               for p in (hairpin, straight)], node_step=20.0)
    net = load_map(tmp_path / "map")
    engine = OnlineMatcher(net)

    def route(arcs):
        link = None
        for arc in arcs:
            start = 0.0 if link is None else link.start_s + link.length
            link = RouteLink(arc, start, float(net.edge_length[arc]), link)
        return Alternative(link, 0.0)

    on_hairpin, on_straight = route(forward[0]), route(forward[1])
    # the car is 3 m before the apex, so it has turned 76°; the route position is 6 m ahead,
    # where the 20 m polygon already heads 143°
    car_s = 100.0 + math.pi * 6.0 - 3.0
    turned = (car_s - 100.0) / 12.0
    base = 40.0
    on_hairpin.s = on_straight.s = car_s + 6.0
    assert not engine._turns_like(on_hairpin, on_hairpin.s, base, turned, turned)
    assert engine._turns_like_near(on_hairpin, base, turned, turned)
    assert not engine._turns_like_near(on_straight, base, turned, turned)


def test_the_latest_fixes_decide_between_branches_the_profile_cannot_see_yet(tmp_path):
    """Past a junction both branches share the window the profile sees; when the fixes of
    the last 20 m fit a rival clearly better than the profile's best, the rival goes first."""
    from matcher.online.alternatives import Alternative, RouteLink

    _main, forward = branch_scenario(tmp_path / "map")
    net = load_map(tmp_path / "map")
    engine = OnlineMatcher(net)
    engine._s_meas = 400.0

    def alternative(edge, recent_m):
        a = Alternative(RouteLink(edge, 0.0, float(net.edge_length[edge]), None), 10.0)
        for s in np.arange(100.0, 380.0, 10.0):  # the shared history: a metre off
            a.add_residual(float(s), 1.0, 300.0)
        for s in (385.0, 392.0, 399.0):
            a.add_residual(s, recent_m ** 2, 300.0)
        return a

    profile_best, rival = alternative(forward[2][0], 6.0), alternative(forward[1][0], 1.0)
    assert engine._recent_fit_first([profile_best, rival]) == [rival, profile_best]
    close = alternative(forward[1][0], 5.0)  # not clearly better: the profile's order stays
    assert engine._recent_fit_first([profile_best, close]) == [profile_best, close]
    assert rival.recent_rms(380.0) == pytest.approx(1.0)
    assert math.isinf(rival.recent_rms(401.0))


def test_10hz_gnss_light_epochs_carry_the_full_one(tmp_path, monkeypatch):
    """10 Hz GNSS at 36 km/h puts the fixes a metre apart: a full epoch every 0.9 s of fix
    epochs (and at every edge end), the fixes in between carry it forward by the odometer (one
    output per fix all the same, with the full epoch's verdict, moved along the road by the
    driven distance)."""
    full: list[int] = []
    epoch = OnlineMatcher._epoch

    def counted(self, t_ns, g):
        full.append(t_ns)
        return epoch(self, t_ns, g)

    monkeypatch.setattr(OnlineMatcher, "_epoch", counted)
    net, engine, outs, truth, forward = _run(tmp_path, gnss_hz=10.0)
    assert len(outs) == engine.gate.accepted  # no fix without its output
    full_t = set(full)
    light = [(a, b) for a, b in itertools.pairwise(outs) if b.t_ns not in full_t]
    assert 0.7 * len(outs) < len(light) < 0.92 * len(outs)
    for a, b in light:
        assert (b.method, b.p, b.decided, b.along_sigma_m, b.edge_id) == \
            (a.method, a.p, a.decided, a.along_sigma_m, a.edge_id)
        assert 0.5 < b.s_m - a.s_m < 1.5  # 1 m between fixes
    err = _errors(net, outs, truth)
    later = err[:, 0] > 320.0  # two curves in the window: the curvature image runs
    assert "curvature_image" in {m.method for m, keep in zip(outs, later, strict=True) if keep}
    assert float(np.sqrt(np.mean(err[later, 1] ** 2))) <= 0.5
    assert engine.route()[: len(forward[0])] == forward[0]


def test_standing_still_the_profile_is_not_fused_again(tmp_path):
    """While the car stands the window does not change: the profile's shift is the one it
    had when the car stopped, no new evidence, so the output follows the averaged fixes."""
    from matcher.online.alternatives import Alternative, RouteLink
    from matcher.online.engine import _ProfileResult

    _main, forward = branch_scenario(tmp_path / "map")
    net = load_map(tmp_path / "map")
    engine = OnlineMatcher(net)
    edge = forward[0][0]
    alt = Alternative(RouteLink(edge, 0.0, float(net.edge_length[edge]), None), 20.0)
    alt.add_residual(0.0, 1.0, 300.0)
    alt.profile = _ProfileResult(s=24.0, sigma_s=0.3, sigma0=0.01, plausible=True,
                                 converged=True)
    moving = engine._output(T0_NS, [alt], "heading")
    assert moving.method == "heading_image" and moving.s_m > 23.0
    alt.s = 20.0
    standing = engine._output(T0_NS, [alt], "heading", standing=True)
    assert standing.method == "coordinates" and standing.s_m == pytest.approx(20.0)


def test_a_loose_profile_decides_the_road_but_does_not_move_the_position(tmp_path):
    """A profile fit with σ above ``profile_position_sigma_m`` still labels the epoch and
    gives p (it decided the road), but the position stays the coordinates' one: such shifts
    err by metres where the car cuts corners the map polygon does not."""
    from matcher.online.alternatives import Alternative, RouteLink
    from matcher.online.engine import _ProfileResult
    from matcher.online.tuning import EngineTuning

    position_sigma = EngineTuning().profile_position_sigma_m

    _main, forward = branch_scenario(tmp_path / "map")
    net = load_map(tmp_path / "map")
    engine = OnlineMatcher(net)
    edge = forward[0][0]
    alt = Alternative(RouteLink(edge, 0.0, float(net.edge_length[edge]), None), 20.0)
    alt.add_residual(0.0, 1.0, 300.0)  # coordinates: σ 1 m
    alt.profile = _ProfileResult(s=22.0, sigma_s=position_sigma * 1.01,
                                 sigma0=0.01, plausible=True, converged=True)
    loose = engine._output(T0_NS, [alt], "heading")
    assert loose.method == "heading_image" and loose.s_m == pytest.approx(20.0)
    assert loose.along_sigma_m == pytest.approx(1.0)
    alt.profile = _ProfileResult(s=22.0, sigma_s=position_sigma * 0.99,
                                 sigma0=0.01, plausible=True, converged=True)
    sharp = engine._output(T0_NS, [alt], "heading")
    assert 20.5 < sharp.s_m < 22.0 and sharp.along_sigma_m < 1.0
