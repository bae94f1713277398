"""Verdicts of the start without GNSS that must not drop the right road too early.

The lost-road rule (``dr_lost_fits`` implausible fits of the best in a row start a
relocalisation): which of the best's profile fits count against it. A heading-image fit that
did not converge (a straight window: the shift is free) but fits the road as closely as the
global test of §8.4.3 asks is no evidence either way; on Krems seed 0 such fits along a
straight had counted as lost and relocalised a right road (benchmarks/README.md). So is a
converged curvature-image fit implausible in its value scale a alone (Krems seed 0 on a
highway had relocalised its right road after five of them).

The same fit, when it fits better than every plausible one, is no verdict against its road
in the decision (:meth:`Decision._implausible_but_best`): on a short start window a of the
curvature image trades against the unknown offset b (Monaco seed 0: a = 0.35 on the road
3 m from the truth, the best σ0 of all, had dropped it). An implausible arclength scale m
still excludes.

A route held aside by the turn test is held again while the car still turns (a turning
bulb, the swing of a U-turn at a dead end), up to ``dr_turn_hold_m`` since first held
(:meth:`Hypotheses._turn_consistent`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.fitting import _ProfileResult
from matcher.online.tuning import EngineTuning


@pytest.fixture(scope="module")
def monaco_net(shared_data):
    from matcher.roadmap import load_map

    return load_map(shared_data / "osm" / "monaco.osm.gz")


def _engine(net, **tuning) -> OnlineMatcher:
    x, y = float(net.node_xy[100, 0]), float(net.node_xy[100, 1])
    lon, lat = (float(np.ravel(v)[0]) for v in net.projection.to_lonlat(x, y))
    config = EngineConfig(start=(lat, lon, 30.0),
                          tuning=dataclasses.replace(EngineTuning(), **tuning))
    engine = OnlineMatcher(net, config)
    assert engine.alternatives and engine.dead_reckoning_only
    return engine


def _fit(sigma0: float, converged: bool, plausible: bool = False) -> _ProfileResult:
    return _ProfileResult(s=10.0, sigma_s=1.0, sigma0=sigma0, plausible=plausible,
                          converged=converged)


def _bad_after(engine: OnlineMatcher, method: str, prof: _ProfileResult | None) -> int:
    engine.state._dr_bad_fits = 2
    best = engine.alternatives[0]
    best.along_sigma, best.profile_rank = 1.0, math.inf
    engine.decide._dr_fits(best, method, prof, 0)
    return engine.state._dr_bad_fits


def test_an_unconverged_heading_fit_that_fits_the_road_is_no_evidence(monaco_net):
    engine = _engine(monaco_net)
    limit = engine.state._tuning.dr_decided_sigma0_heading
    assert _bad_after(engine, "heading", _fit(0.5 * limit, converged=False)) == 2
    # a plausible fit resets the count, as before
    assert _bad_after(engine, "heading", _fit(0.5 * limit, True, plausible=True)) == 0


@pytest.mark.parametrize("method, prof", [
    ("heading", _fit(0.01, converged=True)),      # converged, implausible parameters
    ("heading", _fit(0.2, converged=False)),      # fails the global test
    ("heading", None),                            # no fit at all
    ("curvature", _fit(0.001, converged=False)),  # the wheels' drifting heading
])
def test_every_other_failed_fit_counts_against_the_best(monaco_net, method, prof):
    assert _bad_after(_engine(monaco_net), method, prof) == 3


def test_the_rule_off_counts_it_as_before(monaco_net):
    engine = _engine(monaco_net, dr_unconverged_neutral=False)
    assert _bad_after(engine, "heading", _fit(0.01, converged=False)) == 3


def _fit_a(sigma0: float, plausible: bool, scale_plausible: bool = True,
         converged: bool = True) -> _ProfileResult:
    return _ProfileResult(s=10.0, sigma_s=1.0, sigma0=sigma0, plausible=plausible,
                          converged=converged, scale=1.0, scale_sigma=0.01,
                          scale_plausible=scale_plausible)


def _verdict(engine: OnlineMatcher, profiles: list[_ProfileResult],
             evidence: float = 100.0) -> list[int]:
    """Indices of the alternatives (one per profile) kept without a verdict; the plausible
    ones are the fitted ones."""
    alts = engine.alternatives[: len(profiles)]
    assert len(alts) == len(profiles)
    for a, prof in zip(alts, profiles, strict=True):
        a.profile, a.evidence_m = prof, evidence
    fitted = [a for a in alts if a.profile.plausible]
    kept = engine.decide._implausible_but_best(alts, fitted, 60.0)
    return [alts.index(a) for a in kept]


def test_an_implausible_value_scale_that_fits_best_is_no_verdict(monaco_net):
    engine = _engine(monaco_net)
    profiles = [_fit_a(0.0016, True), _fit_a(0.0011, False), _fit_a(0.0020, False),
                _fit_a(0.0012, False, converged=False)]
    # the best-fitting implausible one is kept; one fitting worse than the best plausible
    # one and an unconverged one (no verdict anyway, the caller keeps it) are not
    assert _verdict(engine, profiles) == [1]


def test_an_implausible_arclength_scale_still_excludes(monaco_net):
    engine = _engine(monaco_net)
    assert _verdict(engine, [_fit_a(0.0016, True), _fit_a(0.0011, False, False)]) == []
    # ...unless the rule is told to look at a alone
    engine = _engine(monaco_net, best_fit_value_scale_only=False)
    assert _verdict(engine, [_fit_a(0.0016, True), _fit_a(0.0011, False, False)]) == [1]


def test_young_branches_and_the_rule_off_keep_the_old_verdict(monaco_net):
    engine = _engine(monaco_net)
    assert _verdict(engine, [_fit_a(0.0016, True), _fit_a(0.0011, False)], evidence=10.0) == []
    engine = _engine(monaco_net, best_fit_no_implausible=False)
    assert _verdict(engine, [_fit_a(0.0016, True), _fit_a(0.0011, False)]) == []


def _turning_window(engine: OnlineMatcher, turn_per_m: float) -> None:
    """A measured window of 100 m: 40 m straight, then a turn of ``turn_per_m`` rad/m."""
    st = engine.state
    s = np.arange(0.0, 100.5, 0.5)
    phi = np.where(s < 40.0, 0.0, (s - 40.0) * turn_per_m)
    for sk, pk in zip(s, phi, strict=True):
        st._samples.append(float(sk), float(sk) / 5.0, float(pk), float(pk))
    st._s_meas = float(s[-1])
    st._has_can = True  # (the odometry such a window comes from)


def _held_again(engine: OnlineMatcher, since: float) -> bool:
    """Hold the first alternative aside (first held at measured arclength ``since``), run
    the turn test once, and say whether it is held aside again."""
    st = engine.state
    hyp = engine.hyp
    held = engine.alternatives[0]
    held.origin_s = held.s - 200.0
    base = st._tuning.turn_base_m
    k = int(np.searchsorted(st._samples.s, st._s_meas - base, side="right")) - 1
    turned = float(st._samples.phi_gyro[-1] - st._samples.phi_gyro[k])
    assert not hyp._turns_like_near(held, base, turned, None)  # it fails the turn test
    st._turn_held = [(held, st._s_meas, since)]
    hyp._turn_consistent(engine.alternatives[1:])
    assert all(a is not held for a, _s, _first in st._turn_held)  # (the test ran: revived)
    # (a route held afresh at this epoch is first held now, not at ``since``)
    return any(first == since for _a, _s, first in st._turn_held)


def test_a_held_route_is_held_again_while_the_car_still_turns(monaco_net):
    engine = _engine(monaco_net)
    _turning_window(engine, 0.08)  # 4.6° a metre: a turning bulb
    assert abs(engine.hyp._recent_turn(10.0) - 0.8) < 1e-9
    assert _held_again(engine, since=engine.state._s_meas - 20.0)


def test_a_held_route_goes_once_held_long_enough_or_the_turn_ended(monaco_net):
    engine = _engine(monaco_net)
    _turning_window(engine, 0.08)
    assert not _held_again(engine, since=engine.state._s_meas - 70.0)  # held 70 m: gone
    engine = _engine(monaco_net, dr_turn_hold_m=0.0)  # one epoch only, as before
    _turning_window(engine, 0.08)
    assert not _held_again(engine, since=engine.state._s_meas - 20.0)
    engine = _engine(monaco_net)
    st = engine.state
    _turning_window(engine, 0.08)
    # the car has come out of the turn: the last 10 m straight
    s_end = st._s_meas
    for sk in np.arange(s_end + 0.5, s_end + 15.0, 0.5):
        st._samples.append(float(sk), float(sk) / 5.0, 4.8, 4.8)
    st._s_meas = float(sk)
    assert abs(engine.hyp._recent_turn(10.0)) < 1e-9 and not math.isnan(st._s_meas)
    assert not _held_again(engine, since=st._s_meas - 20.0)


def test_a_curvature_fit_implausible_in_a_alone_is_neutral_in_the_lost_rule(monaco_net):
    engine = _engine(monaco_net)
    limit = engine.state._tuning.dr_decided_sigma0_curvature
    assert _bad_after(engine, "curvature", _fit_a(0.5 * limit, False)) == 2
    # an implausible m, a σ0 failing the global test, the heading image's a: they count
    assert _bad_after(engine, "curvature", _fit_a(0.5 * limit, False, False)) == 3
    assert _bad_after(engine, "curvature", _fit_a(2.0 * limit, False)) == 3
    assert _bad_after(engine, "heading", _fit_a(0.001, False)) == 3
    engine = _engine(monaco_net, dr_value_scale_neutral=False)
    assert _bad_after(engine, "curvature", _fit_a(0.5 * limit, False)) == 3
