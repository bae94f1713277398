"""Sensor models (wheel, gyro, GNSS) and the NMEA they produce."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pynmea2
import pytest

from vehicle.nmea_out import epoch_records, epoch_sentences
from vehicle.records import FixQuality
from vehicle.sensors.gnss import GnssEpoch, hdop_for
from vehicle.sensors.gyro import GyroModel, measure_yaw_rate
from vehicle.sensors.wheel import WheelSensorModel, pulse_counts

DT = 0.02
WHEELS = ("front_left", "front_right", "rear_left", "rear_right")


def _travel(speed: np.ndarray) -> dict[str, np.ndarray]:
    cum = np.concatenate([[0.0], np.cumsum(speed[:-1] * DT)])
    return {w: cum.copy() for w in WHEELS}


def test_wheel_model_scale_resolution_and_dead_band():
    rng = np.random.default_rng(1)
    speed = np.concatenate([np.full(500, 0.5), np.full(1500, 10.0)])  # 10 s creeping, 30 s
    model = WheelSensorModel(scale={"front_left": 1.01, "front_right": 1.0},
                             dead_band_mps=0.8)
    counts, directions = pulse_counts(_travel(speed), DT, 50.0, model, rng)
    fl, fr = counts["front_left"], counts["front_right"]
    # below the inductive sensor's dead band: no pulses, direction "standstill"
    assert fl[499] == fl[0] and np.all(directions["front_left"][1:500] == 0)
    assert np.all(directions["front_left"][501:] == 1)
    driven = 1499 * 10.0 * DT
    assert fl[-1] - fl[500] == pytest.approx(50 * 1.01 * driven, abs=1)  # INT(A·m·l + c)
    assert fr[-1] - fr[500] == pytest.approx(50 * driven, abs=1)
    assert np.all(np.diff(fl) >= 0)  # edges only add up


def test_hall_sensor_counts_down_to_standstill_and_noise_keeps_counts_monotonic():
    rng = np.random.default_rng(2)
    speed = np.full(1000, 0.3)
    counts, _ = pulse_counts(_travel(speed), DT, 50.0,
                             WheelSensorModel(noise_pulses=0.5), rng)
    total = counts["rear_left"][-1] - counts["rear_left"][0]
    assert total == pytest.approx(50 * 999 * 0.3 * DT, abs=2)
    assert np.all(np.diff(counts["rear_left"]) >= 0)


def test_gyro_grades():
    rng = np.random.default_rng(3)
    t = np.arange(0, 600, DT)
    still = measure_yaw_rate(t, np.zeros_like(t), np.zeros_like(t), GyroModel.grade("cheap"),
                             rng)
    assert math.degrees(still[: 50 * 60].mean()) == pytest.approx(0.5, abs=0.03)
    turning = measure_yaw_rate(t, np.full_like(t, 0.2), np.zeros_like(t),
                               GyroModel(scale_error=0.05), rng)
    assert turning == pytest.approx(0.21)
    misaligned = measure_yaw_rate(t, np.full_like(t, 0.2), np.full_like(t, 0.1),
                                  GyroModel(misalignment_deg=10.0), rng)
    expected = 0.2 * math.cos(math.radians(10)) + 0.1 * math.sin(math.radians(10))
    assert misaligned == pytest.approx(expected)
    assert np.all(measure_yaw_rate(t, t * 0, t * 0, GyroModel.grade("perfect"), rng) == 0)
    with pytest.raises(ValueError, match="unknown gyro grade"):
        GyroModel.grade("fog9000")


def _epoch(**kw) -> GnssEpoch:
    base = dict(utc_ns=1777881612_340_000_000, host_ns=1777881612_500_000_000, valid=True,
                quality=FixQuality.DGPS, x=0.0, y=0.0, altitude_m=251.3, satellites=7,
                hdop=1.4, pdop=2.2, vdop=1.8, correction_age_s=3.5, station_id=120,
                speed_mps=13.9, course_deg=271.25, error_m=1.0)
    base.update(kw)
    return GnssEpoch(**base)


def test_nmea_carries_the_dgps_fields_and_parses():
    gga, gsa, rmc, vtg = (pynmea2.parse(s, check=True)
                          for s in epoch_sentences(_epoch(), 9.18, -48.78))
    assert gga.gps_qual == 2 and gga.age_gps_data == "3.5" and gga.ref_station_id == "0120"
    assert gga.num_sats == "07" and float(gga.horizontal_dil) == 1.4
    assert gga.latitude == pytest.approx(-48.78, abs=1e-7) and gga.lat_dir == "S"
    assert gga.longitude == pytest.approx(9.18, abs=1e-7) and gga.lon_dir == "E"
    assert gga.timestamp.strftime("%H%M%S") == "080012" and gga.timestamp.microsecond == 340000
    assert gsa.mode_fix_type == "3" and float(gsa.hdop) == 1.4
    assert rmc.status == "A" and rmc.datestamp.isoformat() == "2026-05-04"
    assert rmc.mode_indicator == "D"  # FAA mode: differential
    assert float(rmc.spd_over_grnd) * 1852 / 3600 == pytest.approx(13.9, abs=0.01)
    assert float(vtg.true_track) == pytest.approx(271.2, abs=0.06)


def test_nmea_without_fix_and_without_corrections():
    gga, gsa, rmc, _vtg = (pynmea2.parse(s, check=True) for s in epoch_sentences(
        _epoch(valid=False, quality=FixQuality.INVALID, correction_age_s=None,
               station_id=None, satellites=0), math.nan, math.nan))
    assert gga.gps_qual == 0 and gga.lat == "" and gga.age_gps_data == ""
    assert rmc.status == "V" and gsa.mode_fix_type == "1"
    gga = pynmea2.parse(epoch_sentences(_epoch(quality=FixQuality.GPS, correction_age_s=None,
                                               station_id=None), -3.5, 40.0)[0])
    assert gga.gps_qual == 1 and gga.ref_station_id == "" and gga.lon_dir == "W"


def test_sentence_host_times_follow_latency_and_baud():
    records = epoch_records(_epoch(), 9.18, 48.78, "/dev/ttyUSB0", 9600)
    assert records[0].t_ns == 1777881612_500_000_000  # latency: host_ns of the epoch
    for a, b in itertools.pairwise(records):
        assert b.t_ns - a.t_ns == pytest.approx((len(a.text) + 2) * 10 / 9600 * 1e9, abs=1)


def test_hdop_follows_the_satellites():
    values = [hdop_for(n) for n in range(4, 20)]
    assert values == sorted(values, reverse=True)
    assert 2.5 < hdop_for(4) < 4.5 and hdop_for(12) < 1.3 and hdop_for(3) > 50


def test_gnss_epochs_follow_the_receiver_clock():
    from vehicle.sensors.gnss import GnssModel, simulate_gnss

    t = np.arange(0, 120, DT)
    zeros = np.zeros_like(t)
    start = 1777881600_000_000_000
    epochs = simulate_gnss(t, zeros, zeros, zeros, zeros, zeros.astype(bool),
                           GnssModel.preset("perfect"), np.random.default_rng(0),
                           start_host_ns=start, host_minus_utc_s=0.35, host_drift_ppm=50.0)
    # fixes on whole UTC seconds; host time = UTC + 0.35 s + 50 ppm of elapsed + latency 0.1 s
    assert all(e.utc_ns % 1_000_000_000 == 0 for e in epochs)
    for e in epochs:
        elapsed = e.utc_ns - (start - 350_000_000)
        expected = e.utc_ns + 350_000_000 + elapsed * 50e-6 + 100_000_000
        assert e.host_ns == pytest.approx(expected, abs=1_000)


# ------------------------------------------------------------------ GNSS model calibration
# Statistics of the receiver presets over long seeded runs on a city-like trajectory (stops,
# 5–14 m/s, turning): the published figures the presets are calibrated against (sources in
# vehicle/sensors/gnss.py). The 0.5 m increment test is the one gate of the matcher
# (matcher.online.gating.GnssGate with the dissertation's bound, 8.2.3), fed with the true
# distance and turn between the fixes' epochs (perfect wheels; the evaluation's drives add
# cheap wheels and tunnels: tests/evaluation/test_eval_gate.py).


def _city_trajectory(hours: float, seed: int, dt: float = 0.02):
    rng = np.random.default_rng(seed)
    n = int(hours * 3600 / dt)
    per = int(20 / dt)  # a new target speed and turn rate every 20 s, smoothed over 5 s
    smooth = np.ones(int(5 / dt)) / int(5 / dt)
    v = np.convolve(np.repeat(rng.choice([0.0, 5.0, 8.0, 11.0, 14.0], n // per + 2,
                                         p=[0.15, 0.15, 0.25, 0.25, 0.2]), per)[:n],
                    smooth, "same")
    yaw = np.convolve(np.repeat(rng.normal(0.0, 0.05, n // per + 2), per)[:n], smooth, "same")
    theta = np.cumsum(yaw * dt)
    return (np.arange(n) * dt, np.cumsum(v * np.cos(theta) * dt),
            np.cumsum(v * np.sin(theta) * dt), v, theta, np.cumsum(v * dt))


def _receiver_run(preset: str, hours: float, seed: int):
    from vehicle.sensors.gnss import GnssModel, simulate_gnss

    t, x, y, v, theta, s = _city_trajectory(hours, seed)
    model = GnssModel.preset(preset)
    start = 10 ** 18
    epochs = simulate_gnss(t, x, y, v, theta, np.zeros(t.size, bool), model,
                           np.random.default_rng([seed, 7]), start_host_ns=start)
    valid = np.array([e.valid for e in epochs])
    good = valid & (np.array([int(e.quality) for e in epochs]) >= (2 if model.dgps else 1))
    error = np.array([e.error_m for e in epochs])
    ex = np.array([e.x for e in epochs]) - np.interp([e.utc_ns for e in epochs],
                                                    start + t * 1e9, x)
    return {"valid": valid, "good": good, "error": error[good], "error_x": ex,
            "gate_pass": _increment_pass_rate(epochs, t, s, theta, start, model.dgps)}


def _increment_pass_rate(epochs, t, s, theta, start: int, corrected: bool) -> float:
    """Share of the valid fixes that pass the gate's receiver checks and its 0.5 m increment
    test (the trajectory's plane is the gate's: x as "lon", y as "lat")."""
    from matcher.online.gating import GateConfig, GnssGate
    from vehicle.records import GnssFix

    gate = GnssGate(lambda lon, lat: (lon, lat),
                    GateConfig(adaptive_increment=False, require_correction=corrected))
    step_t = start + np.round(t[1:] * 1e9).astype(np.int64)
    ds, dphi = np.diff(s).tolist(), np.diff(theta).tolist()
    failed = {"gnss_invalid", "gnss_satellites", "gnss_hdop", "gnss_correction_age",
              "gnss_no_correction", "gnss_increment"}
    fed = passed = valid = 0
    for e in epochs:
        end = int(np.searchsorted(step_t, e.utc_ns, side="right"))  # up to the fix's epoch
        gate.odometry_many(ds, dphi, fed, end)
        fed = end
        gate.fix(GnssFix(e.host_ns, "gnss", e.y, e.x, e.quality, utc_ns=e.utc_ns,
                         utc_has_date=True, satellites=e.satellites, hdop=e.hdop,
                         correction_age_s=e.correction_age_s, speed_mps=e.speed_mps,
                         course_deg=e.course_deg))
        kinds = {d.kind for d in gate.drain_diagnostics()}
        if e.valid:
            valid += 1
            passed += not kinds & failed
    return passed / valid


def _autocorrelation(v: np.ndarray, lag: int) -> float:
    ok = np.isfinite(v[:-lag]) & np.isfinite(v[lag:])
    a, b = v[:-lag][ok], v[lag:][ok]
    return float(np.corrcoef(a, b)[0, 1])


@pytest.fixture(scope="module")
def sa_run():
    return _receiver_run("gps2000", 24.0, 11)


@pytest.fixture(scope="module")
def dgps_run():
    return _receiver_run("dgps", 8.0, 12)


def test_gps_with_sa_is_100_m_horizontal_at_95_percent(sa_run):
    # US DoD SPS Signal Specification 1995: ≤ 100 m 95 %, ≤ 300 m 99.99 % with SA on
    err = sa_run["error"]
    assert 85.0 <= np.percentile(err, 95) <= 115.0
    assert 35.0 <= np.median(err) <= 60.0  # a 2-D Gaussian with that R95 has its median at 47
    assert np.percentile(err, 99.99) <= 300.0


def test_gps_with_sa_is_correlated_over_minutes_with_good_increments(sa_run):
    ex = sa_run["error_x"]  # 1 Hz: lags in seconds
    assert _autocorrelation(ex, 60) >= 0.7
    assert _autocorrelation(ex, 120) >= 0.45
    assert _autocorrelation(ex, 900) <= 0.3
    # the dissertation's urban gate rate is 40 % (8.2.3); its drives also had the wheels' own
    # errors, so a perfect odometer passes a few per cent more or less
    assert 0.32 <= sa_run["gate_pass"] <= 0.45


def test_dgps_is_1_to_3_m_and_passes_the_gate_as_the_dissertation_found(dgps_run):
    err = dgps_run["error"]  # corrected fixes only (quality 2)
    assert 0.8 <= np.median(err) <= 1.8
    assert 2.0 <= np.percentile(err, 95) <= 3.0
    assert 0.55 <= dgps_run["gate_pass"] <= 0.70  # 62 % in the city (8.2.4)
    assert dgps_run["valid"].mean() >= 0.95


def test_receiver_latency_is_a_constant_with_a_small_jitter():
    from vehicle.sensors.gnss import GnssModel, simulate_gnss

    t = np.arange(0, 600, DT)
    zeros = np.zeros_like(t)
    epochs = simulate_gnss(t, zeros, zeros, zeros, zeros, zeros.astype(bool),
                           GnssModel.preset("dgps"), np.random.default_rng(5),
                           start_host_ns=10 ** 18)
    lag = np.array([e.host_ns - e.utc_ns for e in epochs]) / 1e9
    assert lag.min() >= 0.08 and lag.max() <= 0.30
    assert np.ptp(lag) <= 0.03 and 0.005 <= np.std(lag) <= 0.012  # comma2k19 u-blox: σ 9 ms
