"""Time referencing by yaw-rate profile matching (Czommer 2000 §8.1) on real and synthetic data.

Real streams are read from the raw files with numpy (no importer MCAP files exist yet):
comma2k19 RAV4 segment 40 (comma.ai, MIT) and the GENIVI Munich drive (Continental via GENIVI,
MPL-2.0), each with a known delay added to one stream.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from online_synth import path_from_curvature, write_drive

from matcher.evaluation.timeref import comma_streams, genivi_streams
from matcher.online.timeref import YawRateStream, estimate_clock
from trasse.cli import main


def _sine_streams(delay: float, scale: float = 1.0):
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 300.0, 0.02)
    f = lambda tt: 0.2 * np.sin(tt / 5.0) + 0.1 * np.sin(tt / 1.7)  # noqa: E731
    ref = YawRateStream("gyro", t, f(t) + rng.normal(0, 0.003, t.size))
    t_true = np.arange(0.3, 300.0, 0.1)
    t_other = 150.0 + scale * (t_true - 150.0) + delay
    noise = rng.normal(0, 0.01, t_true.size)
    other = YawRateStream("odo", t_other, 1.02 * f(t_true) + 0.01 + noise)
    return ref, other


def test_synthetic_offset_and_scale_recovered_within_sigma():
    ref, other = _sine_streams(0.37, scale=1.0002)
    rel = estimate_clock(ref, other, estimate_scale=True)
    assert rel.converged
    # the relation is stated about t0 = middle of the overlap
    expected_offset = 0.37 + 0.0002 * (rel.t0_s - 150.0)
    assert abs(rel.offset_s - expected_offset) < max(4 * rel.offset_sigma_s, 0.003)
    assert abs(rel.scale - 1.0002) < max(4 * rel.scale_sigma, 2e-5)
    assert rel.amplitude == pytest.approx(1.02, abs=0.01)
    assert rel.bias == pytest.approx(0.01, abs=0.002)


def test_no_overlap_reports_instead_of_raising():
    ref, other = _sine_streams(0.0)
    far = other.delayed(10_000.0)
    assert not estimate_clock(ref, far).converged


def _comma_streams(root):
    s = comma_streams(root)
    return s["imu gyro"], s["CAN yaw rate"], s["GNSS course"]


@pytest.mark.shared
def test_comma2k19_toyota_yaw_rate_vs_imu_with_known_delay(shared_data):
    imu, toyota, _gnss = _comma_streams(shared_data)
    base = estimate_clock(imu, toyota)
    delayed = estimate_clock(imu, toyota.delayed(0.250))
    assert base.converged and delayed.converged
    # one common clock: CAN yaw rate within 0.1 s of the IMU, sign convention right (a ≈ +1)
    assert abs(base.offset_s) < 0.1
    assert base.amplitude == pytest.approx(1.0, abs=0.05)
    assert base.offset_sigma_s < 0.005
    assert delayed.offset_s - base.offset_s == pytest.approx(0.250, abs=0.005)


@pytest.mark.shared
def test_comma2k19_gnss_course_closes_the_triangle(shared_data):
    imu, toyota, gnss = _comma_streams(shared_data)
    a = estimate_clock(imu, toyota)
    b = estimate_clock(toyota, gnss)
    c = estimate_clock(imu, gnss.delayed(0.4))
    assert a.converged and b.converged and c.converged
    # imu→gnss = imu→toyota + toyota→gnss (three pairwise references fix all clocks, diss. 8.1)
    sigma = math.sqrt(a.offset_sigma_s ** 2 + b.offset_sigma_s ** 2 + c.offset_sigma_s ** 2)
    assert c.offset_s - 0.4 == pytest.approx(a.offset_s + b.offset_s, abs=3 * sigma)
    assert abs(c.offset_s - 0.4) < 0.2  # u-blox output latency is well below 0.2 s


def _genivi_streams(root):
    s = genivi_streams(root)
    return s["gyro"], s["GPS course"]


@pytest.mark.shared
def test_genivi_munich_gps_heading_vs_gyro_with_known_delay(shared_data):
    gyro, gps = _genivi_streams(shared_data)
    base = estimate_clock(gyro, gps)
    delayed = estimate_clock(gyro, gps.delayed(0.5))
    assert base.converged and delayed.converged
    assert base.amplitude > 0.5  # same sense of rotation
    assert 0.0 < base.offset_s < 1.0  # GPS heading lags the gyro
    assert base.offset_sigma_s < 0.05
    assert delayed.offset_s - base.offset_s == pytest.approx(0.5, abs=0.02)
    assert abs(base.scale - 1.0) < 5 * base.scale_sigma + 1e-3


def test_cli_timeref_json_on_a_recording(tmp_path, capsys):
    # S-curves so the yaw rate has structure; GNSS sentences leave the receiver 150 ms late,
    # the receiver's UTC is 2 s behind the host clock
    p = path_from_curvature([(60, 0), (40, 1 / 40), (50, 0), (60, -1 / 30), (40, 0),
                             (50, 1 / 25), (60, 0), (40, -1 / 50), (50, 0)])
    rec = tmp_path / "drive.mcap"
    write_drive(rec, p, speed=8.0, gnss_latency_s=0.15, utc_minus_host_s=-2.0)
    assert main(["timeref", str(rec), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    by_other = {o["other"]: o for o in out}
    assert {o["reference"] for o in out} == {"can:chassis:yaw_rate"}
    assert set(out[0]) >= {"reference", "other", "offset_s", "offset_sigma_s", "scale",
                           "scale_sigma"}
    odo = by_other["can:chassis:odometer"]
    assert abs(odo["offset_s"]) < 0.03
    host = by_other["gnss:ttyUSB0:course"]
    assert host["offset_s"] == pytest.approx(0.15, abs=0.03)
    utc = by_other["gnss:ttyUSB0:course:utc"]
    assert utc["offset_s"] == pytest.approx(-2.0, abs=0.03)




@pytest.mark.shared
@pytest.mark.slow
def test_streams_from_imported_recordings(shared_data, tmp_path, capsys):
    """The same checks on MCAP files written by the replay importers."""
    from matcher.online.source import TIMEREF_TOPICS, iter_recording
    from matcher.online.timeref import yaw_rate_streams
    from replay.importers import import_log
    from vehicle.profile import PROFILES_DIR, load_profile

    comma = tmp_path / "comma.mcap"
    import_log("comma2k19", shared_data / "comma2k19" / "rav4_2018-08-02_segment40", comma)
    toyota_profile = load_profile(PROFILES_DIR / "toyota_rav4.toml")
    streams = {s.name: s for s in yaw_rate_streams(
        iter_recording(comma, topics=TIMEREF_TOPICS), toyota_profile)}
    assert {"can:0:yaw_rate", "vehicle:imu:yaw_rate", "gnss:ublox:course"} <= set(streams)
    imu, toyota = streams["vehicle:imu:yaw_rate"], streams["can:0:yaw_rate"]
    base = estimate_clock(imu, toyota)
    delayed = estimate_clock(imu, toyota.delayed(0.25))
    assert base.amplitude == pytest.approx(1.0, abs=0.05)  # the profile's sign is right
    assert delayed.offset_s - base.offset_s == pytest.approx(0.25, abs=0.005)

    munich = tmp_path / "munich.mcap"
    import_log("genivi", shared_data / "genivi" / "logfile-munich1.gvsl", munich)
    assert main(["timeref", str(munich), "--json"]) == 0
    (rel,) = json.loads(capsys.readouterr().out)
    assert (rel["reference"], rel["other"]) == ("vehicle:genivi:yaw_rate", "gnss:genivi:course")
    assert 0.0 < rel["offset_s"] < 1.0 and rel["offset_sigma_s"] < 0.05
    streams = {s.name: s for s in yaw_rate_streams(
        iter_recording(munich, topics=TIMEREF_TOPICS), None)}
    gyro, gps = streams["vehicle:genivi:yaw_rate"], streams["gnss:genivi:course"]
    shifted = estimate_clock(gyro, gps.delayed(0.5))
    assert shifted.offset_s - rel["offset_s"] == pytest.approx(0.5, abs=0.02)
