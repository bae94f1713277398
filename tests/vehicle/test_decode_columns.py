"""``ProfileDecoder.decode_columns`` (many frames as numpy columns) equals ``decode_all`` frame by
frame: the fast extractor's column form, the cantools fallback, the vectorised checks and the
errors they name, on the bench, VW MQB (Intel, sign bit) and Toyota (Motorola) mappings."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from vehicle.can_columns import ColumnBatch
from vehicle.can_mapping import (
    FORWARD,
    REVERSE,
    STANDSTILL,
    CanSample,
    ProfileDecoder,
    UndecodableFrame,
    encode_frames,
)
from vehicle.profile import PROFILES_DIR, load_profile
from vehicle.records import CanFrame

WHEELS = ("front_left", "front_right", "rear_left", "rear_right")


def _samples(n: int) -> list[CanSample]:
    return [CanSample(t_ns=1_000_000_000 + 20_000_000 * k,
                      pulse_counts={w: 37 * k + 11 * i for i, w in enumerate(WHEELS)},
                      directions={w: (FORWARD, REVERSE, STANDSTILL, FORWARD)[(i + k) % 4]
                                  for i, w in enumerate(WHEELS)},
                      yaw_rate_rad_s=math.radians(30 * math.sin(k / 5)), speed_mps=0.5 * k,
                      wheel_speeds_mps={w: 10 + math.sin(k / 7 + i) for i, w in
                                        enumerate(WHEELS)})
            for k in range(n)]


def _troubled(frames: list[CanFrame]) -> list[CanFrame]:
    out = []
    for k, f in enumerate(frames):
        if k % 17 == 3:
            f = replace(f, data=f.data[:2])  # too short
        elif k % 23 == 5:
            f = replace(f, data=bytes([f.data[0] ^ 0x11]) + f.data[1:])  # checksum if any
        elif k % 29 == 7:
            f = replace(f, is_remote=True)
        out.append(f)
    first = frames[0]
    return [*out, CanFrame(9, "x", 0x7FF, bytes(8)),  # unmapped; mapped id but extended
            CanFrame(9, "x", first.arbitration_id, first.data, is_extended=True)]


def _per_frame(decoder: ProfileDecoder, frames: list[CanFrame]) -> tuple[list, list]:
    values, errors = [], []
    for k, frame in enumerate(frames):
        try:
            values.extend((k, v) for v in decoder.decode_all(frame))
        except UndecodableFrame as exc:
            errors.append((k, str(exc)))
    return values, errors


def _columns(decoder: ProfileDecoder, frames: list[CanFrame]) -> tuple[list, list]:
    cols = ColumnBatch.from_records(frames).can
    decoded, errors = decoder.decode_columns(cols)
    values = []
    for d in decoded:
        for j, row in enumerate(d.rows.tolist()):
            fields = {}
            for name, column in d.values.items():
                if isinstance(column, dict):
                    fields[name] = {w: c[j].item() for w, c in column.items()}
                else:
                    fields[name] = column[j].item()
            values.append((int(cols.pos[row]), d.index, d.kind, fields))
    values.sort(key=lambda v: (v[0], v[1]))
    return values, sorted((int(cols.pos[row]), str(e)) for row, e in errors)


def _as_fields(kind: str, value) -> dict:
    if kind == "pulses":
        return {"t_ns": value.t_ns, "counts": value.counts, "directions": value.directions}
    if kind == "speeds":
        return {"t_ns": value.t_ns, "speeds_mps": value.speeds_mps}
    if kind == "yaw":
        return {"t_ns": value.t_ns, "rate_rad_s": value.rate_rad_s}
    return {"t_ns": value.t_ns, "speed_mps": value.speed_mps}


KIND = {"WheelPulses": "pulses", "WheelSpeeds": "speeds", "YawRate": "yaw",
        "VehicleSpeed": "speed"}


def _check(profile, use_cantools: bool) -> int:
    frames = _troubled(list(encode_frames(profile, _samples(300))))
    decoder = ProfileDecoder(profile, use_cantools=use_cantools)
    want_values, want_errors = _per_frame(decoder, frames)
    got_values, got_errors = _columns(decoder, frames)
    assert got_errors == want_errors and want_errors
    want = [(k, KIND[type(v).__name__], _as_fields(KIND[type(v).__name__], v))
            for k, v in want_values]
    got = [(k, kind, fields) for k, _i, kind, fields in got_values]
    assert len(got) == len(want)
    for a, b in zip(want, got, strict=True):
        assert a[:2] == b[:2]
        for name, value in a[2].items():  # floats to the last bit, ints as ints
            assert repr(value) == repr(b[2][name]), (a, b)
    return len(want)


@pytest.mark.parametrize("use_cantools", [False, True])
def test_bench_profile(use_cantools):
    profile = load_profile()
    assert all(e[5].vectorised for e in ProfileDecoder(profile)._columns_by_id.values())
    assert _check(profile, use_cantools) > 700


@pytest.mark.parametrize("use_cantools", [False, True])
@pytest.mark.parametrize("name", ["vw_mqb.toml", "toyota_rav4.toml"])
def test_real_car_profiles(shared_data, name, use_cantools):
    assert _check(load_profile(PROFILES_DIR / name), use_cantools) > 400


def test_column_extraction_equals_the_scalar_extractor_on_random_payloads(shared_data):
    rng = np.random.default_rng(5)
    for name in ("vw_mqb.toml", "toyota_rav4.toml"):
        decoder = ProfileDecoder(load_profile(PROFILES_DIR / name))
        for *_rest, extract in decoder._columns_by_id.values():
            assert extract is not None and extract.vectorised
            rows = rng.integers(0, 256, (500, 8), dtype=np.uint8)
            columns = extract.columns(rows)
            for k in range(len(rows)):
                scalar = extract(rows[k, :extract.length].tobytes())
                assert {n: float(v) for n, v in scalar.items()} == \
                    {n: c[k].item() for n, c in columns.items()}
