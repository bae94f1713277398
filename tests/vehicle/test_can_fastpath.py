"""The fast signal extractor equals cantools, and ProfileDecoder keeps every check with it."""

from __future__ import annotations

import dataclasses
import random
import sys
from pathlib import Path

import cantools
import pytest

from vehicle.can_fastpath import compile_extractor
from vehicle.can_mapping import (
    CanEncoder,
    ProfileDecoder,
    UndecodableFrame,
    encode_frames,
    xor_checksum,
)
from vehicle.profile import DBC_DIR, PROFILES_DIR, load_profile
from vehicle.records import CanFrame

sys.path.insert(0, str(Path(__file__).parent))
from test_can_mapping import _samples, _toyota_profile

SHARED_DBCS = ("vw_mqb.dbc", "_toyota_2017.dbc", "hyundai_2015_ccan.dbc",
               "tesla_model3_party.dbc")


def _assert_all_signals_match(db, payloads_per_message: int = 200) -> tuple[int, int]:
    """Every signal of every compilable message equals cantools (value and type) on random
    payloads; returns (compiled, messages)."""
    rng = random.Random(7)
    compiled = 0
    for message in db.messages:
        extractor = compile_extractor(message, [s.name for s in message.signals])
        if extractor is None:
            continue
        compiled += 1
        for _ in range(payloads_per_message):
            data = rng.randbytes(message.length)
            reference = message.decode(data, decode_choices=False, scaling=True)
            got = extractor(data)
            assert got.keys() == reference.keys(), message.name
            for name, value in reference.items():
                assert type(got[name]) is type(value) and got[name] == value, (
                    message.name, name, data.hex(), got[name], value)
    return compiled, len(db.messages)


def test_bench_dbc_every_signal_equals_cantools():
    db = cantools.database.load_file(DBC_DIR / "trasse_bench.dbc")
    compiled, total = _assert_all_signals_match(db, 2000)
    assert compiled == total == 3


@pytest.mark.parametrize("name", SHARED_DBCS)
def test_real_dbcs_every_signal_equals_cantools(shared_data, name):
    db = cantools.database.load_file(shared_data / "dbc" / name, strict=False)
    compiled, _ = _assert_all_signals_match(db)
    assert compiled == sum(map(_supported, db.messages)) > 0  # falls back only when it must


def _supported(message) -> bool:
    """Not multiplexed, no float signals, and cantools can decode it (overlapping signals in
    some opendbc messages make cantools' own unpacking fail)."""
    if message.is_multiplexed() or any(s.conversion.is_float for s in message.signals):
        return False
    try:
        message.decode(bytes(message.length))
    except cantools.database.DecodeError:
        return False
    return True


def test_big_endian_signed_and_offset_signals_equal_cantools():
    dbc = """VERSION ""
BO_ 256 ODD: 8 ECU
 SG_ BE_SIGNED : 3|13@0- (0.25,-3) [0|0] "" ECU
 SG_ BE_WIDE : 22|33@0+ (1,0) [0|0] "" ECU
 SG_ LE_SIGNED : 60|3@1- (2,1) [0|0] "" ECU
 SG_ BE_ONE : 53|1@0+ (1.0,0.0) [0|0] "" ECU
"""
    db = cantools.database.load_string(dbc, "dbc", strict=False)
    assert _assert_all_signals_match(db, 5000) == (1, 1)


def test_excess_bytes_are_ignored_like_cantools():
    db = cantools.database.load_file(DBC_DIR / "trasse_bench.dbc")
    message = db.get_message_by_name("YAW_RATE")
    extractor = compile_extractor(message, ["YAW_RATE"])
    data = bytes(range(1, message.length + 1))
    assert extractor(data + b"\xff\xff") == {
        "YAW_RATE": message.decode(data + b"\xff\xff", decode_choices=False)["YAW_RATE"]}


def test_unsupported_messages_fall_back_to_cantools():
    dbc = """VERSION ""
BO_ 512 MUX: 8 ECU
 SG_ SEL M : 0|8@1+ (1,0) [0|0] "" ECU
 SG_ A m1 : 8|16@1+ (1,0) [0|0] "" ECU
 SG_ B m2 : 8|16@1+ (1,0) [0|0] "" ECU
BO_ 513 FLT: 8 ECU
 SG_ F : 0|32@1- (1,0) [0|0] "" ECU
SIG_VALTYPE_ 513 F : 1;
"""
    db = cantools.database.load_string(dbc, "dbc", strict=False)
    assert compile_extractor(db.get_message_by_name("MUX"), ["SEL"]) is None
    assert compile_extractor(db.get_message_by_name("FLT"), ["F"]) is None
    assert compile_extractor(db.get_message_by_name("FLT"), ["NO_SUCH_SIGNAL"]) is None


def _random_frames(profile, n: int, rng: random.Random, *, valid_checksum: bool):
    """Random payloads on the mapped ids (bench: checksum fixed up so they decode)."""
    decoder = ProfileDecoder(profile)
    messages = [profile.dbc.get_message_by_frame_id(fid) for fid in sorted(decoder.frame_ids)]
    for k in range(n):
        message = messages[k % len(messages)]
        data = bytearray(rng.randbytes(message.length))
        if valid_checksum and message.name in ("WHEEL_PULSES", "YAW_RATE", "VEHICLE_SPEED"):
            data[0] = xor_checksum(bytes(data))
        yield CanFrame(t_ns=k, bus="can0", arbitration_id=message.frame_id, data=bytes(data),
                       is_extended=message.is_extended_frame, source_ts_ns=k + 5)


def _assert_decoders_agree(profile, frames) -> int:
    fast, reference = ProfileDecoder(profile), ProfileDecoder(profile, use_cantools=True)
    decoded = 0
    for frame in frames:
        try:
            expected = reference.decode_all(frame)
        except UndecodableFrame as exc:
            with pytest.raises(UndecodableFrame) as got:
                fast.decode_all(frame)
            assert str(got.value) == str(exc)
            continue
        got = fast.decode_all(frame)
        assert [dataclasses.astuple(g) for g in got] == [dataclasses.astuple(e)
                                                         for e in expected]
        decoded += 1
    return decoded


def test_fast_path_is_used_for_the_mapped_messages(shared_data):
    for profile in (load_profile(), load_profile(PROFILES_DIR / "vw_mqb.toml"),
                    _toyota_profile(shared_data)):
        decoder = ProfileDecoder(profile)
        assert all(entry[-1] is not None for entry in decoder._by_id.values()), profile.name


def test_bench_profile_decodes_exactly_as_through_cantools():
    profile = load_profile()
    rng = random.Random(3)
    frames = [*encode_frames(profile, _samples(200)),
              *_random_frames(profile, 3000, rng, valid_checksum=True),
              *_random_frames(profile, 300, rng, valid_checksum=False)]
    assert _assert_decoders_agree(profile, frames) > 3000


def test_real_profiles_decode_exactly_as_through_cantools(shared_data):
    rng = random.Random(4)
    for profile in (load_profile(PROFILES_DIR / "vw_mqb.toml"), _toyota_profile(shared_data)):
        frames = list(_random_frames(profile, 3000, rng, valid_checksum=False))
        assert _assert_decoders_agree(profile, frames) == 3000


def test_checks_are_kept_on_the_fast_path():
    profile = load_profile()
    decoder = ProfileDecoder(profile)
    (good,) = CanEncoder(profile).encode(_samples(1)[0])[:1]
    assert decoder.decode(good) is not None
    damaged = {
        "checksum": dataclasses.replace(good, data=bytes([good.data[0] ^ 1]) + good.data[1:]),
        "data bytes": dataclasses.replace(good, data=good.data[:5]),
        "remote": dataclasses.replace(good, is_remote=True),
    }
    for reason, frame in damaged.items():
        with pytest.raises(UndecodableFrame, match=reason):
            decoder.decode(frame)
    assert ProfileDecoder(profile, bus="other").decode(good) is None
