"""Vehicle profiles: the bundled ones load, broken ones fail naming the file and the key."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from vehicle.errors import ProfileError
from vehicle.profile import BENCH_PROFILE, PROFILES_DIR, load_profile

BENCH_TEXT = BENCH_PROFILE.read_text()


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "car.toml"
    # keep the DBC reachable from the temporary folder
    dbc = (PROFILES_DIR / "../../dbc/trasse_bench.dbc").resolve()
    path.write_text(text.replace('"../../dbc/trasse_bench.dbc"', f'"{dbc}"'))
    return path


def test_bench_profile_loads():
    p = load_profile()
    assert p.name == "trasse bench"
    assert p.geometry.instrumented_axle == "front"
    assert p.geometry.pulses_per_metre == pytest.approx(96 / 1.92)
    assert p.can.wheel_pulses.counter_modulus == 1024
    assert p.can.yaw_rate.sign == 1.0
    assert p.can.yaw_rate.unit_factor == pytest.approx(0.0174532925)
    assert p.dbc.get_message_by_name("WHEEL_PULSES").frame_id == 0x1A0


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("half_track_m = 0.775", "half_track_m = -1", r"\[geometry\]\.half_track_m: must be > 0"),
        ("half_track_m = 0.775", "half_track_m = 'wide'",
         r"\[geometry\]\.half_track_m: must be a number"),
        ('instrumented_axle = "front"', 'instrumented_axle = "middle"',
         r"\[geometry\]\.instrumented_axle: must be one of front, rear"),
        ("counter_bits = 10", "counter_bits = 99",
         r"\[can\.wheel_pulses\]\.counter_bits: must be an integer in 2\.\.32"),
        ('signal = "YAW_RATE"', 'signal = "YAW"',
         r"\[can\.yaw_rate\]\.signal: signal 'YAW' is not in message 'YAW_RATE'"),
        ('message = "WHEEL_PULSES"', 'message = "WHEELS"',
         r"\[can\.wheel_pulses\]\.front_left: message 'WHEELS' is not in trasse_bench\.dbc"),
        ("wheelbase_m = 2.65", "wheel_base_m = 2.65", r"\[geometry\]\.wheelbase_m: is required "
         r"\(found 'wheel_base_m': a typo\?\)"),
        ("rear_right = \"WHL_PUL_RR\"", "rear_right = \"WHL_PUL_RR\"\nextra = 1",
         r"\[can\.wheel_pulses\]\.extra: unknown key"),
        ('positive = "left"', 'positive = "up"', r"\[can\.yaw_rate\]\.positive: must be one of"),
        ("baud = 38400", "baud = 12", r"\[gnss\]\.baud: must be an integer"),
    ],
)
def test_errors_name_file_and_key(tmp_path, old, new, message):
    assert old in BENCH_TEXT
    path = write(tmp_path, BENCH_TEXT.replace(old, new, 1))
    with pytest.raises(ProfileError, match=re.escape(str(path)) + ".*" + message):
        load_profile(path)


def test_missing_section_and_bad_toml(tmp_path):
    path = write(tmp_path, BENCH_TEXT.replace("[geometry]", "[geometri]"))
    with pytest.raises(ProfileError, match=r"geometry: is required"):
        load_profile(path)
    path.write_text("[vehicle\nname=1")
    with pytest.raises(ProfileError, match="not valid TOML"):
        load_profile(path)


def test_missing_dbc_file(tmp_path):
    path = tmp_path / "car.toml"
    path.write_text(BENCH_TEXT.replace("../../dbc/trasse_bench.dbc", "nowhere.dbc"))
    with pytest.raises(ProfileError, match=r"\[can\]\.dbc: file not found: .*nowhere\.dbc"):
        load_profile(path)


def test_real_car_mapping_decodes_real_dbc(shared_data):
    """How a real car is mapped: VW MQB through opendbc's vw_mqb.dbc (documented example)."""
    p = load_profile(PROFILES_DIR / "vw_mqb.toml")
    msg = p.dbc.get_message_by_name(p.can.wheel_pulses.message)
    assert msg.frame_id == 0x116
    data = msg.encode({s.name: 0 for s in msg.signals} | {"ESP_Wegimpuls_HL": 517,
                                                          "ESP_Wegimpuls_HR": 1000},
                      strict=False)
    decoded = msg.decode(data)
    assert decoded[p.can.wheel_pulses.signals["rear_left"]] == 517
    assert decoded[p.can.wheel_pulses.signals["rear_right"]] == 1000
    yaw = p.dbc.get_message_by_name(p.can.yaw_rate.message)
    assert {p.can.yaw_rate.signal, p.can.yaw_rate.sign_signal} <= {s.name for s in yaw.signals}
