"""``import_log`` with a profile: the CAN frames of the log decoded through its DBC into
``/can/<bus>/signals`` beside the raw frames (what cantools decodes), the profile stored."""

from __future__ import annotations

import json
from dataclasses import replace

import cantools
import pytest
from mcap.reader import make_reader

from replay.importers import ImportOptions, import_log
from vehicle.errors import TrasseError
from vehicle.profile import load_profile
from vehicle.recording import read_metadata


def _candump(path, db):
    lines, expected = [], []
    wheel, yaw = db.get_message_by_name("WHEEL_PULSES"), db.get_message_by_name("YAW_RATE")
    for k in range(20):
        for msg, values in ((wheel, {"CHECKSUM": 0, "COUNTER": k % 16, "QBIT_FL": 0,
                                     "QBIT_FR": 0, "QBIT_RL": 0, "QBIT_RR": 0,
                                     "WHL_PUL_FL": 7 * k, "WHL_PUL_FR": 7 * k + 1,
                                     "WHL_PUL_RL": 0, "WHL_PUL_RR": 0, "WHL_DIR_FL": 1,
                                     "WHL_DIR_FR": 1, "WHL_DIR_RL": 0, "WHL_DIR_RR": 0}),
                            (yaw, {"CHECKSUM": 0, "COUNTER": k % 16, "QBIT_YAW": 0,
                                   "YAW_RATE": 0.5 * k, "LAT_ACCEL": 0.0})):
            data = msg.encode(values)
            lines.append(f"({1700000000 + 0.02 * k:.6f}) chassis {msg.frame_id:03X}#{data.hex()}")
            expected.append((msg.name, msg.decode(data, decode_choices=False)))
    lines.append(f"({1700000001:.6f}) chassis 7FF#00")  # not in the DBC: raw only
    path.write_text("\n".join(lines) + "\n")
    return expected


def test_candump_import_with_a_profile_writes_decoded_signals(tmp_path):
    profile = load_profile()
    db = cantools.database.load_file(profile.can.dbc_path)
    src, out = tmp_path / "drive.log", tmp_path / "drive.mcap"
    expected = _candump(src, db)
    result = import_log("candump", src, out, ImportOptions("candump", profile=profile))
    assert result.counts["CAN frames"] == len(expected) + 1
    assert result.counts["CAN signal messages"] == len(expected)
    with open(out, "rb") as f:
        got = [json.loads(m.data) for _s, ch, m in make_reader(f).iter_messages(
            topics=["/can/chassis/signals"])]
    assert [(g["message"], g["signals"]) for g in got] == [
        (name, pytest.approx(values)) for name, values in expected]
    assert read_metadata(out).vehicle_profile_name == profile.name


def test_import_without_a_profile_writes_raw_frames_only(tmp_path):
    profile = load_profile()
    src, out = tmp_path / "drive.log", tmp_path / "drive.mcap"
    _candump(src, cantools.database.load_file(profile.can.dbc_path))
    result = import_log("candump", src, out, ImportOptions("candump"))
    assert "CAN signal messages" not in result.counts
    with open(out, "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert topics == {"/can/chassis/raw"}


def test_a_profile_without_can_is_refused(tmp_path):
    profile = load_profile()
    src = tmp_path / "drive.log"
    _candump(src, cantools.database.load_file(profile.can.dbc_path))
    with pytest.raises(TrasseError, match="no \\[can\\] section"):
        import_log("candump", src, tmp_path / "o.mcap",
                   ImportOptions("candump", profile=replace(profile, can=None)))


def test_trasse_import_profile_flag_decodes_signals(tmp_path):
    import subprocess
    import sys

    from vehicle.profile import BENCH_PROFILE

    profile = load_profile()
    src, out = tmp_path / "drive.log", tmp_path / "drive.mcap"
    expected = _candump(src, cantools.database.load_file(profile.can.dbc_path))
    proc = subprocess.run([sys.executable, "-m", "trasse", "import", "candump", str(src),
                           "-o", str(out), "--profile", str(BENCH_PROFILE)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    with open(out, "rb") as f:
        got = [json.loads(m.data) for _s, _ch, m in make_reader(f).iter_messages(
            topics=["/can/chassis/signals"])]
    assert len(got) == len(expected)
    bad = subprocess.run([sys.executable, "-m", "trasse", "import", "candump", str(src),
                          "-o", str(tmp_path / "x.mcap"), "--profile", str(tmp_path / "no.toml")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "no.toml" in bad.stderr and "Traceback" not in bad.stderr
