"""The along-track σ the engine reports (``MatchedPosition.along_sigma_m``) with GNSS: made from
what makes the error (the fix's own along-track σ, the distance dead-reckoned since the last
accepted fix, the translated fixes' residual and the odometer's σ), reported only, so the
positions do not move; and calibrated on simulated drives, per GNSS kind, as the benchmark
scores it (decided epochs on the right road after the first quarter)."""

from __future__ import annotations

import numpy as np
import pytest

from matcher.evaluation.batch import SCORE_AFTER, run_engine
from matcher.evaluation.drives import drive_from_simulation
from matcher.evaluation.metrics import path_errors, sigma_calibration
from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.gating import GateConfig
from matcher.online.inputs import MeasurementDecoder
from matcher.online.tuning import EngineTuning
from vehicle.records import GnssFix
from vehicle.simulator.scenarios import get_scenario
from vehicle.simulator.simulate import simulate

#: the outage cut into the DGPS drive (s after its start): no fix arrives in it
OUTAGE_S = (150.0, 200.0)


def _drive(town, scenario: str, seed: int, duration_s: float = 240.0):
    path, net = town
    sim = simulate(net, get_scenario(scenario), seed=seed, duration_s=duration_s, map_path=path)
    return drive_from_simulation(sim, net, f"{scenario}-{seed}")


def _match(d, tuning: EngineTuning | None = None, outage: tuple[float, float] | None = None):
    """The engine over the drive's records (fixes inside ``outage`` dropped), every output
    with the distance driven since the last accepted fix (and, in ``_match.corrected``,
    whether that fix was a corrected one)."""
    engine = OnlineMatcher(d.net, EngineConfig(tuning=tuning or EngineTuning()))
    decoder = MeasurementDecoder(d.profile)
    out, since, corrected = [], [], []
    t0 = d.records[0].t_ns
    last, s_last = None, 0.0
    for record in d.records:
        for m in decoder.decode(record):
            if outage is not None and isinstance(m, GnssFix) and \
                    outage[0] <= (m.t_ns - t0) * 1e-9 < outage[1]:
                continue
            produced = engine.feed(m)
            st = engine.state
            if st.gate.last_accepted is not last:
                last, s_last = st.gate.last_accepted, st._s_meas
            for o in produced:
                out.append(o)
                since.append(st._s_meas - s_last)
                corrected.append(last is not None and last.fix.quality.is_corrected)
    _match.corrected = np.array(corrected)
    return out, np.array(since)


@pytest.fixture(scope="module")
def dgps(town):
    return _drive(town, "wheel-dgps", 1)


def test_the_reported_sigma_does_not_move_the_positions(dgps) -> None:
    base, _ = _match(dgps)
    wider, _ = _match(dgps, EngineTuning(corrected_along_uere_share=1.0))
    assert len(base) == len(wider) > 100
    key = [(m.t_ns, m.lat, m.lon, m.way_id, m.s_m, m.decided, m.p) for m in base]
    assert key == [(m.t_ns, m.lat, m.lon, m.way_id, m.s_m, m.decided, m.p) for m in wider]
    ratio = np.array([w.along_sigma_m / b.along_sigma_m for b, w in zip(base, wider,
                                                                          strict=True)])
    assert np.all(ratio >= 1.0 - 1e-12) and np.median(ratio) > 1.3


def test_a_corrected_fix_reports_its_own_along_track_sigma(dgps) -> None:
    out, since = _match(dgps)
    # at a fix's own epoch nothing has been dead-reckoned since it: σ is the DGPS fix's
    # along-track σ, 2/3 of the gate's UERE (1.5 m at HDOP 1), whatever the HDOP or the
    # placements' own σ (an SA fix the gate took in the correction drop-out: its own σ)
    share = EngineTuning().corrected_along_uere_share * GateConfig().uere_dgps_m
    at_fix = np.array([m.along_sigma_m for m, d, c in zip(out, since, _match.corrected,
                                                          strict=True)
                       if d == 0.0 and c and m.method != "dead_reckoning"])
    assert at_fix.size > 100
    assert np.median(at_fix) == pytest.approx(share, rel=1e-6)
    assert np.all(at_fix >= share - 1e-9)


def test_the_sigma_grows_through_an_outage_as_far_as_the_error_does(dgps) -> None:
    out, since = _match(dgps, outage=OUTAGE_S)
    t0 = dgps.records[0].t_ns
    t = np.array([(m.t_ns - t0) * 1e-9 for m in out])
    inside = (t >= OUTAGE_S[0] + 5.0) & (t < OUTAGE_S[1])
    assert inside.sum() > 10 and since[inside].max() > 200.0
    sigma = np.array([m.along_sigma_m for m in out])
    # at least the odometer's scale error over the distance since the last fix (2 %)
    assert np.all(sigma[inside] >= 0.02 * since[inside] - 1e-9)
    assert sigma[inside][-1] > 4.0
    truth_t_ns = np.round(dgps.truth_t_s * 1e9).astype(np.int64) + dgps.t0_ns
    err = path_errors(truth_t_ns, dgps.truth_lat, dgps.truth_lon,
                      np.array([m.t_ns for m in out]), np.array([m.lat for m in out]),
                      np.array([m.lon for m in out])).along_m
    ok = inside & np.isfinite(err)
    assert ok.sum() > 10
    assert np.mean(np.abs(err[ok]) <= 2.0 * sigma[ok]) >= 0.9


@pytest.fixture(scope="module")
def dgps_coverage(town) -> dict:
    """The reported σ's coverage over two short town drives with DGPS (decided epochs on the
    right way after the first quarter)."""
    e, s = [], []
    for seed in (1, 4):
        r = run_engine(_drive(town, "wheel-dgps", seed), "wheel-dgps", "auto")
        t = (r.t_ns - r.t_ns[0]).astype(float)
        keep = r.decided & r.right_way & (t >= SCORE_AFTER * t[-1])
        e.append(r.along_m[keep])
        s.append(r.sigma_m[keep])
    cal = sigma_calibration(np.concatenate(e), np.concatenate(s))
    assert cal["n"] > 300
    return cal


def test_the_sigma_is_not_overconfident_on_a_simulated_drive(dgps_coverage) -> None:
    """At least 60 % of the errors within 1σ and 93 % within 2σ (the engine's weighting σ,
    reported before session 13, gave more than the σ claims; the corrected fix's own σ is
    what makes the error). (No SA drive: on drives this short its coverage scatters from 30
    to 80 % per drive, the offset's errors being correlated over minutes; the benchmark's 12
    drives score it.)"""
    assert dgps_coverage["within_1_sigma"] >= 0.60, dgps_coverage
    assert dgps_coverage["within_2_sigma"] >= 0.93, dgps_coverage


@pytest.mark.xfail(strict=True, reason="not met on the realistic driver's town drives: 79 % "
                   "/ 99.4 % within 1σ / 2σ on seeds 1 and 4 (77 % / 98.6 % over seeds 1–5), "
                   "the σ conservative there, while the benchmark's 12 real-map drives give "
                   "72 % / 94 % (session 14): a few minutes of errors correlated over a "
                   "minute are few independent samples; remove this mark when it holds")
def test_the_sigma_is_not_overcautious_on_a_simulated_drive(dgps_coverage) -> None:
    """At most 80 % within 1σ and 99 % within 2σ: the band a little wider than the
    benchmark's 60–75 % / 93–97 %, for the few independent samples of two short drives."""
    assert dgps_coverage["within_1_sigma"] <= 0.80, dgps_coverage
    assert dgps_coverage["within_2_sigma"] <= 0.99, dgps_coverage

