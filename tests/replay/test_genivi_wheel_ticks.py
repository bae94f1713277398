"""GENIVI wheel ticks (Continental via GENIVI log-replayer, MPL-2.0) into the wheel-pulse record:
v4 ``GVSNSWHE`` ticks of the Regensburg drive give the GPS speed and course change through the
differential odometer with the log's own geometry; v1 ``GVWHTK`` counters keep their validity;
logs without a date say so, and logs with one in their header start on it."""

from __future__ import annotations

import math

import pytest

from replay.importers import ImportOptions, import_log
from replay.reader import iter_timed
from vehicle.can_mapping import FORWARD, REVERSE
from vehicle.odometry import DifferentialOdometer
from vehicle.profile import parse_profile
from vehicle.records import GnssFix
from vehicle.wheel_ticks import MODULUS, WheelTickPulses

# the Regensburg log's header: rear track 1.525 m, circumference 1.920 m, 96 ticks/revolution
REGENSBURG = parse_profile("""
[vehicle]
name = "GENIVI Regensburg (Garmin Geko log)"
[geometry]
half_track_m = 0.7625
wheelbase_m = 2.6
instrumented_axle = "rear"
tyre_circumference_m = 1.92
pulses_per_revolution = 96
""", check_dbc=False)


def _signals(path, message: str) -> list[tuple[int, dict]]:
    return [(t, obj["signals"]) for t, _tp, rec in iter_timed(path)
            if isinstance(rec, tuple) and (obj := rec[1]).get("message") == message]


@pytest.mark.shared
def test_regensburg_ticks_are_the_gps_speed_and_turn(shared_data, tmp_path):
    out = tmp_path / "regensburg.mcap"
    result = import_log("genivi", shared_data / "genivi/20100411_Geko_Regensburg_short.log",
                        out)
    assert not result.problems
    assert any("GVSNSWHE values 0 and 1 taken as the rear left and right" in n
               for n in result.notes)
    ticks = _signals(out, "GVSNSWHE")
    assert [(s["wheel_ticks_rear_left"], s["wheel_ticks_rear_right"]) for _t, s in ticks] == [
        (103.0, 0.0), (266.0, 185.0)]
    assert all(s["wheel_gap"] == 1.0 for _t, s in ticks)  # nmea2gvl sets WHEEL_STATUS_GAP
    fixes = [r for _t, _tp, r in iter_timed(out) if isinstance(r, GnssFix)]
    assert [f.t_ns for f in fixes] == [t for t, _s in ticks]  # one tick message per epoch
    # through the wheel-pulse record and the odometer: Δs and Δφ of the 2 s between epochs
    pulses, odometer = WheelTickPulses(), DifferentialOdometer(REGENSBURG)
    steps = [odometer.update(pulses.update(t, s)) for t, s in ticks]
    assert steps[0] is None  # the first message sets the counters' zero
    step = steps[1]
    assert step.ds_m == pytest.approx(fixes[1].speed_mps * 2.0, rel=0.01)  # 4.51 m vs 2.26 m/s
    course_change = fixes[1].course_deg - fixes[0].course_deg  # clockwise: 209.4° → 270.1°
    assert math.degrees(step.dphi_rad) == pytest.approx(-course_change, abs=0.5)  # left positive
    assert pulses.totals == {"rear_left": 369, "rear_right": 185}


def test_v4_wheel_config_interval_and_reverse(tmp_path):
    log = tmp_path / "whe.log"
    log.write_text(
        "0,0$GVGNSVER,4,0,0\n0,0$GVSNSVER,4,0,0\n"
        "0,1,$GVSNSWHECNF,1,2,2,48,2.0,0,0,0,0x00,0x03\n"   # data[0]: rear right
        "0,0,$GVSNSWHECNF,1,2,1,48,2.0,0,0,0,0x00,0x03\n"   # data[1]: rear left
        "1000,0,$GVGNSTIM,1000,2020,05,01,12,00,00,0,0,0,0X00000003\n"
        "1100,0,$GVSNSWHE,1090,30,32,0,0,0,0,0,0,0X0000,100000,0X103\n"
        "1200,0,$GVSNSWHE,1190,-5,-4,0,0,0,0,0,0,0X0000,100000,0X103\n"
        "1300,0,$GVSNSWHE,1290,7,6,0,0,0,0,0,0,0X0001,0X01\n"       # old form, one valid
        "1400,0,$GVSNSWHE,1390,7,6\n")                              # too short: rejected
    result = import_log("genivi", log, tmp_path / "whe.mcap")
    assert len(result.problems) == 1 and ":9: GVSNSWHE" in result.problems[0]
    ticks = _signals(tmp_path / "whe.mcap", "GVSNSWHE")
    got = [(s["wheel_ticks_rear_right"], s["wheel_ticks_rear_left"], s["measurement_interval_s"],
            s["wheel_gap"]) for _t, s in ticks]
    assert got == [(30.0, 32.0, 0.1, 0.0), (-5.0, -4.0, 0.1, 0.0), (7.0, None, None, 1.0)]
    utc0 = 1591012800_000_000_000  # 2020-06-01T12:00:00Z (GVGNSTIM months count from 0)
    assert [t for t, _s in ticks] == [utc0 + 100_000_000 * k for k in (1, 2, 3)]
    cnf = _signals(tmp_path / "whe.mcap", "GVSNSWHECNF")
    assert [s["wheel_ticks_per_revolution"] for _t, s in cnf] == [48.0, 48.0]
    pulses = WheelTickPulses()
    records = [pulses.update(t, s) for t, s in ticks]
    assert records[0].counts == {"rear_left": 32, "rear_right": 30}
    assert records[1].directions == {"rear_left": REVERSE, "rear_right": REVERSE}
    assert records[1].counts == {"rear_left": 36, "rear_right": 35}
    assert records[2].counts == {"rear_right": 42} and records[2].modulus == MODULUS
    assert records[2].directions == {"rear_right": FORWARD}


@pytest.mark.shared
def test_v1_counters_and_the_header_date(shared_data, tmp_path):
    out = tmp_path / "whtk.mcap"
    result = import_log("genivi", shared_data / "genivi/simple-whtk.gvsl", out)
    assert any("header date 2011-06-07" in n for n in result.notes)
    assert any(":28: GVWHTK: 4 fields, expected 6" in p for p in result.problems)
    counters = [s for _t, s in _signals(out, "GVWHTK")]
    assert len(counters) == 6
    assert counters[0] == {"wheel_counter_average": 20.0, "wheel_counter_front_left": None,
                           "wheel_counter_front_right": None, "wheel_counter_rear_left": None,
                           "wheel_counter_rear_right": None}
    # each test line sets one valid bit, and the value in that bit's place is the 20
    for k, name in enumerate(["average", "front_left", "front_right", "rear_left",
                              "rear_right"]):
        assert {n for n, v in counters[k].items() if v is not None} == {f"wheel_counter_{name}"}
        assert counters[k][f"wheel_counter_{name}"] == 20.0
    assert all(v == 20.0 for v in counters[5].values())  # 242: all five valid
    (conf,) = [s for _t, s in _signals(out, "GVWHTKCONF")]
    assert conf == {"wheel_ticks_per_revolution": 360.0}
    fixes = [r for _t, _tp, r in iter_timed(out) if isinstance(r, GnssFix)]
    assert fixes[0].t_ns == 1307404800_000_000_000 + 1_000_000_000  # 2011-06-07 + 1000 ms
    dated = tmp_path / "dated.mcap"
    import_log("genivi", shared_data / "genivi/simple-whtk.gvsl", dated,
               ImportOptions("genivi", date="2011-06-07T10:00:00Z"))
    fixes = [r for _t, _tp, r in iter_timed(dated) if isinstance(r, GnssFix)]
    assert fixes[0].t_ns == 1307440800_000_000_000 + 1_000_000_000  # --date wins


@pytest.mark.shared
def test_logs_without_a_date_say_so(shared_data, tmp_path):
    munich = import_log("genivi", shared_data / "genivi/logfile-munich1.gvsl",
                        tmp_path / "m.mcap")
    assert any("no date: times start at the Unix epoch (1970-01-01); give --date" in n
               for n in munich.notes)
    kubicka = import_log("kubicka", shared_data / "kubicka/00000017", tmp_path / "k.mcap")
    assert any("Kubicka tracks carry no date" in n for n in kubicka.notes)
    assert (kubicka.end_ns - kubicka.start_ns) / 1e9 == 1400.0
    placed = import_log("kubicka", shared_data / "kubicka/00000017", tmp_path / "k2.mcap",
                        ImportOptions("kubicka", date="2015-06-28T08:00:00Z"))
    assert not any("no date" in n for n in placed.notes)
    assert placed.start_ns == 1435478400_000_000_000 + 1_000_000_000


def test_v4_without_gnss_time_takes_date_or_says_it_has_none(tmp_path):
    log = tmp_path / "imu-only.log"
    log.write_text("0,0$GVGNSVER,4,0,0\n"
                   "7010,0,$GVSNSGYR,7008, 1.44, -2.88, -4.97,  7.2,0X0000000F\n")
    undated = import_log("genivi", log, tmp_path / "a.mcap")
    assert any("the log has no date" in n for n in undated.notes)
    assert undated.start_ns == 7010 * 1_000_000
    dated = import_log("genivi", log, tmp_path / "b.mcap",
                       ImportOptions("genivi", date="2016-02-09T10:00:00Z"))
    assert any("--date 2016-02-09T10:00:00Z (the log has no GVGNSTIM" in n for n in dated.notes)
    assert dated.start_ns == 1455012000_000_000_000 + 7010 * 1_000_000
