"""GNSS plausibility gating and fusion (diss. §8.2.3–8.2.4) on hand-made fixes and odometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from matcher.online.gating import DeadReckoning, GateConfig, GnssGate, tangent_heading
from vehicle.records import FixQuality, GnssFix

M_PER_DEG = 111_320.0
LAT0 = 48.0


def to_xy(lon, lat):
    return ((lon - 9.0) * M_PER_DEG * math.cos(math.radians(LAT0)), (lat - LAT0) * M_PER_DEG)


def fix_at(t_s: float, x: float, y: float, **kw) -> GnssFix:
    lon = 9.0 + x / (M_PER_DEG * math.cos(math.radians(LAT0)))
    lat = LAT0 + y / M_PER_DEG
    args = {"quality": FixQuality.DGPS, "satellites": 8, "hdop": 1.0} | kw
    return GnssFix(round(t_s * 1e9), "gps", lat, lon, **args)


def drive_east(gate: GnssGate, seconds: int, speed: float = 10.0, jump_at: int | None = None,
               wheel_scale: float = 1.0):
    """1 Hz fixes on a straight line east, odometry at 10 Hz in between."""
    verdicts = []
    for k in range(seconds):
        if k:
            for _ in range(10):
                gate.odometry(speed * 0.1 / wheel_scale, 0.0)
        x = speed * k + (20.0 if jump_at is not None and k >= jump_at else 0.0)
        verdicts.append(gate.fix(fix_at(k, x, 0.0)))
    return verdicts


def test_increment_test_rejects_a_jump_and_says_why():
    gate = GnssGate(to_xy)
    verdicts = drive_east(gate, 20, jump_at=10)
    assert verdicts[9] is not None and verdicts[10] is None
    diag = gate.diagnostics[0]
    assert diag.kind == "gnss_increment"
    assert diag.detail["gnss_m"] == pytest.approx(30.0, abs=0.01)
    assert diag.detail["odometer_m"] == pytest.approx(10.0, abs=0.01)
    assert "rejected" in diag.message
    # the jumped solution keeps good increments but disagrees with dead reckoning: bridged
    assert all(v is None for v in verdicts[11:])
    assert {d.kind for d in gate.diagnostics[1:]} == {"gnss_dr_inconsistent"}


def test_receiver_quality_checks():
    gate = GnssGate(to_xy, GateConfig(require_correction=True))
    assert gate.fix(fix_at(0, 0, 0, quality=FixQuality.INVALID)) is None
    assert gate.fix(fix_at(1, 0, 0, satellites=3)) is None
    assert gate.fix(fix_at(2, 0, 0, hdop=9.0)) is None
    assert gate.fix(fix_at(3, 0, 0, quality=FixQuality.GPS)) is None
    assert gate.fix(fix_at(4, 0, 0, correction_age_s=120.0)) is None
    assert gate.fix(fix_at(5, 0, 0)) is not None
    assert [d.kind for d in gate.diagnostics] == [
        "gnss_invalid", "gnss_satellites", "gnss_hdop", "gnss_no_correction",
        "gnss_correction_age"]
    assert gate.rejected == 5 and gate.accepted == 1


def test_wheel_scale_calibrated_from_accepted_increments():
    gate = GnssGate(to_xy)
    # wheels read 0.3 % short (within the 0.5 m increment tolerance at 10 m per fix)
    drive_east(gate, 40, wheel_scale=1.003)
    assert gate.scale_calibrated
    assert gate.wheel_scale == pytest.approx(1.003, abs=2e-4)


def test_standstill_averages_fixes():
    gate = GnssGate(to_xy)
    gate.fix(fix_at(0, 0.0, 0.0))
    out = []
    for k, dx in enumerate([1.0, -1.0, 0.6, -0.6], start=1):
        for _ in range(10):
            gate.odometry(0.0, 0.0)  # wheels still
        out.append(gate.fix(fix_at(k, dx, 0.0)))
    assert all(g is not None and g.standstill for g in out)
    assert out[-1].x == pytest.approx(0.0, abs=1e-6)  # mean of ±1, ±0.6
    assert out[0].x == pytest.approx(1.0, abs=1e-6)


def test_tangent_from_chord_on_a_circle():
    r, alpha = 50.0, 0.4  # 0.4 rad left turn between two fixes
    p0 = (r * math.sin(0.0), r - r * math.cos(0.0))
    p1 = (r * math.sin(alpha), r - r * math.cos(alpha))
    chord = math.atan2(p1[1] - p0[1], p1[0] - p0[0])
    assert tangent_heading(chord, alpha) == pytest.approx(alpha, abs=1e-12)


def test_gate_fuses_heading_on_a_curve():
    gate = GnssGate(to_xy)
    r, w = 50.0, 0.2  # 0.2 rad per second, left
    for k in range(4):
        if k:
            for _ in range(10):
                gate.odometry(r * w * 0.1, w * 0.1)
        phi = w * k
        g = gate.fix(fix_at(k, r * math.sin(phi), r - r * math.cos(phi)))
    assert g.heading == pytest.approx(0.6, abs=1e-3)


def test_dead_reckoning_with_chord_headings_closes_a_circle():
    gate = GnssGate(to_xy)
    assert isinstance(gate._dr, DeadReckoning)
    n = 1000
    for _ in range(n):
        gate.odometry(2 * math.pi * 20.0 / n, 2 * math.pi / n)
    x, y, phi = gate.dead_reckoned
    assert math.hypot(x, y) < 1e-9 and phi == pytest.approx(2 * math.pi)
    assert gate._dr.distance == pytest.approx(2 * math.pi * 20.0)


def test_gnss_only_jump_test():
    gate = GnssGate(to_xy)
    assert gate.fix(fix_at(0, 0, 0)) is not None
    assert gate.fix(fix_at(1, 12, 0)) is not None
    assert gate.fix(fix_at(2, 800, 0)) is None  # 788 m in 1 s
    assert gate.diagnostics[-1].kind == "gnss_jump"
    # Doppler speed says 10 m/s, but 40 m in the 2 s since the last accepted fix
    assert gate.fix(fix_at(3, 52, 0, speed_mps=10.0)) is None
    assert gate.diagnostics[-1].kind == "gnss_increment"


def test_persistent_offset_reanchors_after_consistent_fixes():
    gate = GnssGate(to_xy, GateConfig(reanchor_after_s=14.0))
    verdicts = drive_east(gate, 60, jump_at=10)  # 20 m offset from fix 10 on
    accepted_again = next(k for k in range(11, 60) if verdicts[k] is not None)
    # fix 10 fails the increment test; 11… agree with each other and the odometer but not
    # with dead reckoning; the one 14 s after the first of them (the 15th) re-anchors
    assert accepted_again == 25
    assert any(d.kind == "gnss_reanchor" for d in gate.diagnostics)
    assert all(v is not None for v in verdicts[25:])


def test_reanchoring_waits_seconds_not_fixes_at_a_high_fix_rate():
    """A 15 m glitch lasting 5 s at 10 Hz is 50 consistent fixes, but shorter than the 9 s
    the gate waits after a jump: all of them are refused, and the good fixes after it taken."""
    gate = GnssGate(to_xy)
    verdicts = []
    for k in range(300):  # 30 s at 10 Hz, 10 m/s east
        if k:
            gate.odometry(1.0, 0.0)
        glitch = 15.0 if 100 <= k < 150 else 0.0
        verdicts.append(gate.fix(fix_at(k / 10, k * 1.0 + glitch, 0.0)) is not None)
    assert not any(verdicts[100:150])
    assert all(verdicts[152:])
    assert not any(d.kind == "gnss_reanchor" for d in gate.diagnostics)


def test_short_noisy_chords_do_not_swing_the_fused_heading():
    """10 Hz fixes at 3.5 m/s: the chord between fixes is 0.35 m against 0.4 m of position
    noise and points anywhere; weighted against the gyro-propagated heading and the course
    over ground, the fused heading stays within a few degrees of the true one."""
    rng = np.random.default_rng(3)
    gate = GnssGate(to_xy)
    errors = []
    for k in range(200):
        if k:
            gate.odometry(0.35, 0.0)
        noise = rng.normal(0.0, 0.4, 2)
        course = 90.0 + rng.normal(0.0, 2.0)
        gated = gate.fix(fix_at(k / 10, 0.35 * k + noise[0], noise[1], speed_mps=3.5,
                                course_deg=course))
        if gated is not None and gated.heading is not None and k >= 20:
            errors.append(abs(math.degrees(math.remainder(gated.heading, math.tau))))
    assert len(errors) >= 150
    assert max(errors) < 5.0


def test_dead_reckoning_tolerance_grows_with_unknown_heading_rate():
    """A gyro bias nobody knows yet turns the dead reckoning away from the road while the
    gate bridges a multipath episode; the tolerance grows with ½·ε·t·d, so once the fixes
    are good again they are taken back, while with a known bias (ε small) the same drifted
    dead reckoning keeps rejecting them (until re-anchoring, disabled here, as is learning
    the drift from the fixes, which would take the bias out)."""
    bias = math.radians(2.0)  # rad/s of heading drift in the odometry

    def run(rate_sigma: float) -> list[bool]:
        gate = GnssGate(to_xy, GateConfig(reanchor_after_s=1e3, reanchor_after_drift_s=1e3,
                                          drift_prior_per_m=0.0, drift_walk=0.0))
        gate.heading_rate_sigma = rate_sigma
        accepted = []
        for k in range(40):
            if k:
                for _ in range(10):
                    gate.odometry(1.0, bias * 0.1)
            # fixes 5…10: a 40 m multipath excursion; the gate bridges from fix 4 on
            offset = 40.0 if 5 <= k <= 10 else 0.0
            accepted.append(gate.fix(fix_at(k, 10.0 * k, offset)) is not None)
        return accepted

    unknown = run(bias)
    assert not any(unknown[5:11]) and all(unknown[13:])
    known = run(math.radians(0.01))
    assert not any(known[13:])


def test_odometry_many_is_odometry_step_by_step_bit_for_bit():
    """The engine's batched form (a row range of its history) leaves the gate exactly as one
    ``odometry`` call per step: the same interval sums and dead reckoning, to the last bit, and
    those of the plain-Python oracle (``tests/oracles/odometer.py``)."""
    from oracles.odometer import dead_reckoning

    rng = np.random.default_rng(4)
    ds = (rng.normal(0.2, 0.1, 400) * (rng.random(400) > 0.1)).tolist()  # some still steps
    dphi = rng.normal(0.0, 0.01, 400).tolist()
    one, many = GnssGate(to_xy), GnssGate(to_xy)
    for gate in (one, many):
        gate.wheel_scale = 1.0137
    for d, a in zip(ds, dphi, strict=True):
        one.odometry(d, a)
    many.odometry_many(ds, dphi, 0, 0)  # an empty range changes nothing
    assert not many._have_odometry
    for lo, hi in ((0, 7), (7, 150), (150, 151), (151, 400)):
        many.odometry_many(ds, dphi, lo, hi)
    assert many.dead_reckoned == one.dead_reckoned
    assert many._dr.distance == one._dr.distance
    assert (many._interval.distance, many._interval.dphi, many._interval.steps) == \
        (one._interval.distance, one._interval.dphi, one._interval.steps)
    assert many._have_odometry
    distance, turn, x, y, phi, driven, raw_turn, wheel = dead_reckoning(
        ds, dphi, 0, 400, (0.0,) * 8, 1.0137, 0.0)
    assert (x, y, phi, driven) == (*many.dead_reckoned, many._dr.distance)
    assert (distance, turn) == (many._interval.distance, many._interval.dphi)
    assert (raw_turn, wheel) == (many._odo_phi, many._odo_s) == (one._odo_phi, one._odo_s)
    # with a drift taken out: the same step by step, and the raw sums are the uncorrected ones
    one.drift.per_m = many.drift.per_m = 0.003
    for d, a in zip(ds, dphi, strict=True):
        one.odometry(d, a)
    for lo, hi in ((0, 100), (100, 400)):
        many.odometry_many(ds, dphi, lo, hi)
    assert many.dead_reckoned == one.dead_reckoned
    assert (many._odo_phi, many._odo_s) == (one._odo_phi, one._odo_s)
    ref = dead_reckoning(ds, dphi, 0, 400, (distance, turn, x, y, phi, driven, raw_turn, wheel),
                         1.0137, 0.003)
    assert ref[2:5] == many.dead_reckoned and ref[6:] == (many._odo_phi, many._odo_s)
    assert ref[6] == pytest.approx(2 * raw_turn) and ref[1] < 2 * turn


@pytest.mark.parametrize("memory", [1, 2, 7, 30])
def test_increment_sigma_is_the_median_of_the_last_differences(memory) -> None:
    """The increment noise's robust σ, kept from a sorted copy of the last ``memory``
    differences, equals 1.4826 × ``statistics.median`` of them after every new one (ties,
    repeats and evictions of equal values included)."""
    import statistics

    gate = GnssGate(to_xy, GateConfig(increment_memory=memory))
    rng = np.random.default_rng(memory)
    values = np.round(np.abs(rng.normal(0.0, 0.4, 400)), 2).tolist()  # many ties
    for k, v in enumerate(values):
        gate._add_increment_noise(v)
        window = values[max(0, k + 1 - memory):k + 1]
        assert gate._increment_sigma() == 1.4826 * statistics.median(window)
        assert list(gate._increment_noise) == window


def _winding_drive(gate: GnssGate, drift_per_m: float, outage: range, seconds: int = 90,
                   seed: int = 5) -> tuple[list[float], float]:
    """12 m/s on a road that winds (heading ±40°, period 30 s), odometry at 50 Hz whose
    heading drifts ``drift_per_m`` per metre (a left/right wheel scale difference), DGPS-like
    fixes at 1 Hz (0.3 m noise) except in ``outage``: the dead-reckoning error at each fix
    and at the end of the outage."""
    rng = np.random.default_rng(seed)
    speed, dt = 12.0, 0.02
    x = y = 0.0
    errors, gap_error = [], math.nan
    for k in range(seconds):
        for j in range(50):
            t = k + j * dt
            phi0 = math.radians(40.0) * math.sin(2 * math.pi * t / 30.0)
            phi1 = math.radians(40.0) * math.sin(2 * math.pi * (t + dt) / 30.0)
            mid = 0.5 * (phi0 + phi1)
            x, y = x + speed * dt * math.cos(mid), y + speed * dt * math.sin(mid)
            gate.odometry(speed * dt, phi1 - phi0 + drift_per_m * speed * dt)
        dr_x, dr_y, _ = gate.dead_reckoned
        if k + 1 == outage.stop:
            gap_error = math.hypot(dr_x - x, dr_y - y)
        if k + 1 in outage:
            continue
        errors.append(math.hypot(dr_x - x, dr_y - y))
        noise = rng.normal(0.0, 0.3, 2)
        gate.fix(fix_at(k + 1, x + noise[0], y + noise[1]))
    return errors, gap_error


def test_the_odometry_heading_drift_is_learnt_from_the_fixes_and_bridges_an_outage():
    """A 1 % left/right wheel scale difference on a 1.6 m track turns the wheels' heading by
    0.36°/m. Learnt from the fixes' chord headings over the first minute (TurnDrift), it is
    taken out of the dead reckoning: a 15 s outage at 12 m/s ends a few metres off, where the
    uncorrected dead reckoning (prior σ 0, no walk: nothing learnt) is tens of metres off."""
    drift = 0.01 / 1.6
    learnt = GnssGate(to_xy)
    _, gap_learnt = _winding_drive(learnt, drift, range(60, 75))
    assert learnt.drift.per_m == pytest.approx(drift, rel=0.05)
    assert learnt.drift.sigma_per_m < 0.05 * drift
    fixed = GnssGate(to_xy, GateConfig(drift_prior_per_m=0.0, drift_walk=0.0))
    _, gap_fixed = _winding_drive(fixed, drift, range(60, 75))
    assert fixed.drift.per_m == 0.0
    assert gap_learnt < 5.0
    assert gap_fixed > 30.0


def test_no_drift_is_learnt_where_the_odometry_has_none():
    """The same winding road with an exact odometer: the drift stays within a few σ of 0."""
    gate = GnssGate(to_xy)
    _winding_drive(gate, 0.0, range(0))
    assert abs(gate.drift.per_m) < 3 * gate.drift.sigma_per_m + 1e-5


def test_corrected_fixes_again_reanchor_a_dead_reckoning_that_took_uncorrected_ones():
    """A long DGPS drop-out (8.4.4.2): the uncorrected fixes are 50 m off; the gate refuses
    them until its dead reckoning could have drifted that far, then takes them. When the
    corrections come back, the first corrected fix jumps (increment test) and the second,
    with a good increment from the first, is taken at once: a corrected solution beats a
    dead reckoning anchored on an uncorrected one (before, it waited 9 s)."""
    gate = GnssGate(to_xy)
    verdicts = []
    for k in range(70):
        if k:
            for _ in range(10):
                gate.odometry(1.0, 0.0)
        uncorrected = 10 <= k < 50
        quality = FixQuality.GPS if uncorrected else FixQuality.DGPS
        verdicts.append(gate.fix(fix_at(k, 10.0 * k, 50.0 if uncorrected else 0.0,
                                        quality=quality)))
    assert verdicts[10] is None and any(v is not None for v in verdicts[11:50])
    assert verdicts[50] is None
    assert verdicts[51] is not None and verdicts[51].y == pytest.approx(0.0, abs=1e-6)
    assert all(v is not None for v in verdicts[51:])
    assert any(d.kind == "gnss_reanchor" and "corrected fixes again" in d.message
               for d in gate.diagnostics)
