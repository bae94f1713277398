"""``trasse decode``: DBC signals added to a recording by cantools through the profile, every
input message copied byte for byte, the output discipline kept (never the input, an existing
output only with --force, no stub after a failure); on the real comma2k19 RAV4 log (comma.ai,
MIT; DBC commaai/opendbc, MIT) the decoded wheel speeds are comma's own array."""

from __future__ import annotations

import json
from collections import Counter

import cantools
import numpy as np
import pytest

from replay.decode import decode_recording
from replay.reader import iter_timed
from trasse.cli import main
from vehicle.profile import PROFILES_DIR, load_profile
from vehicle.recording import RecordingMetadata, RecordingWriter, iter_raw, read_metadata
from vehicle.records import CanFrame, Diagnostic

BENCH = load_profile()


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    path = tmp_path_factory.mktemp("decode") / "sim.mcap"
    assert main(["simulate", "--duration", "12", "--seed", "4", "-o", str(path)]) == 0
    return path


def _raw(path) -> Counter:
    return Counter((ch.topic, m.log_time, m.publish_time, bytes(m.data))
                   for ch, m in iter_raw(path))


def test_bench_signals_are_cantools_decodes_and_the_rest_is_copied(sim, tmp_path, capsys):
    out = tmp_path / "sim-signals.mcap"
    assert main(["decode", str(sim), "--profile", str(BENCH.path), "-o", str(out),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    before, after = _raw(sim), _raw(out)
    signals = Counter({k: n for k, n in after.items() if k[0].endswith("/signals")})
    had = Counter({k: n for k, n in before.items() if k[0].endswith("/signals")})
    assert after - signals == before - had  # every other input message, unchanged
    assert signals == had  # the simulator decodes as trasse decode does, byte for byte
    frames = [r for _t, _tp, r in iter_timed(sim, ["/can/*/raw"])]
    db = cantools.database.load_file(str(BENCH.can.dbc_path), strict=False)
    expected = [(f.t_ns, db.get_message_by_frame_id(f.arbitration_id).name,
                 db.decode_message(f.arbitration_id, f.data, decode_choices=False))
                for f in frames]
    got = [(t, obj["message"], obj["signals"]) for t, _tp, (_topic, obj)
           in iter_timed(out, ["/can/*/signals"])]
    assert got == expected and len(got) == summary["signals"] == len(frames)
    assert summary["messages"] == dict(sorted(Counter(n for _t, n, _s in expected).items()))
    meta = read_metadata(out)
    assert meta.vehicle_profile == BENCH.text and meta.source == "simulator"
    assert meta.extra["decoded_from"] == "sim.mcap"
    assert meta.dbc_files[0]["name"] == "trasse_bench.dbc"
    # decoding the decoded file again replaces its signals instead of doubling them
    again = decode_recording(out, tmp_path / "again.mcap", BENCH, quiet=True)
    assert again.replaced == len(frames) and again.signals == len(frames)
    assert _raw(tmp_path / "again.mcap") == after


def test_output_discipline(sim, tmp_path, capsys):
    args = ["decode", str(sim), "--profile", str(BENCH.path), "-q"]
    assert main([*args, "-o", str(sim)]) == 2  # the input: refused
    assert "same file as the input" in capsys.readouterr().err
    out = tmp_path / "out.mcap"
    out.write_bytes(b"earlier good output")
    assert main([*args, "-o", str(out)]) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert out.read_bytes() == b"earlier good output"
    bad = tmp_path / "no-can.toml"
    bad.write_text("[vehicle]\nname = 'x'\n[geometry]\nhalf_track_m = 0.8\nwheelbase_m = 2.6\n"
                   "instrumented_axle = 'rear'\ntyre_circumference_m = 2.0\n"
                   "pulses_per_revolution = 48\n")
    assert main(["decode", str(sim), "--profile", str(bad), "-o", str(out), "--force"]) != 0
    assert out.read_bytes() == b"earlier good output"  # a failed run leaves it as it was
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(bytes(range(256)) * 8)
    assert main(["decode", str(garbage), "--profile", str(BENCH.path), "-o", str(out),
                 "--force", "-q"]) == 1  # nothing readable: no stub replaces the earlier file
    assert out.read_bytes() == b"earlier good output"
    assert "nothing to decode" in capsys.readouterr().err
    assert main([*args, "-o", str(out), "--force"]) == 0
    assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"


def test_undecodable_frames_are_reported_once_and_counted(tmp_path):
    src = tmp_path / "short.mcap"
    with RecordingWriter(src, RecordingMetadata(source="test")) as w:
        for k in range(5):  # WHEEL_PULSES (0x1A0) is 8 bytes in the bench DBC
            w.write(CanFrame(1_700_000_000_000_000_000 + k, "chassis", 0x1A0, bytes(3)))
        w.write(CanFrame(1_700_000_000_000_000_010, "chassis", 0x7FF, bytes(8)))  # not in DBC
    result = decode_recording(src, tmp_path / "out.mcap", BENCH, quiet=True)
    assert result.signals == 0 and result.copied == 6
    assert result.undecodable == {"bus chassis 0x1A0": 5}
    diags = [r for _t, _tp, r in iter_timed(tmp_path / "out.mcap")
             if isinstance(r, Diagnostic)]
    assert len(diags) == 1 and diags[0].kind == "undecodable_frame"
    assert "undecodable: bus chassis 0x1A0: 5 frames" in result.summary()


@pytest.mark.shared
@pytest.mark.slow
def test_rav4_wheel_speeds_are_commas_own(shared_data, tmp_path):
    folder = shared_data / "comma2k19/rav4_2018-08-02_segment40"
    imported = tmp_path / "rav4.mcap"
    assert main(["import", "comma2k19", str(folder), "-o", str(imported)]) == 0
    profile = load_profile(PROFILES_DIR / "toyota_rav4.toml")
    out = tmp_path / "rav4-signals.mcap"
    result = decode_recording(imported, out, profile, quiet=True)
    assert result.buses == ["0", "1", "128", "129"] and not result.undecodable
    offset = int(read_metadata(out).extra["clock_offset_ns"])
    times, speeds = [], []
    for t, topic, (_tp, obj) in iter_timed(out, ["/can/*/signals"]):
        assert topic == "/can/0/signals"  # the profile's bus only
        if obj["message"] == "WHEEL_SPEEDS":
            s = obj["signals"]
            times.append(t - offset)
            speeds.append([s["WHEEL_SPEED_FL"], s["WHEEL_SPEED_FR"], s["WHEEL_SPEED_RL"],
                           s["WHEEL_SPEED_RR"]])
    comma_t = np.load(folder / "CAN/wheel_speed/t")
    comma_v = np.load(folder / "CAN/wheel_speed/value")
    assert times == np.round(comma_t * 1e9).astype(np.int64).tolist()
    np.testing.assert_allclose(np.array(speeds) / 3.6, comma_v, rtol=0, atol=1e-9)
    assert result.by_message["KINEMATICS"] > 4000
