"""comma2k19 (comma.ai, MIT): the RAV4 segment imported, decoded with the Toyota DBC (opendbc,
MIT) from the recording, reproduces comma's own ``wheel_speed`` array sample for sample."""

from __future__ import annotations

import cantools
import numpy as np
import pytest

from replay.importers import import_log
from replay.reader import iter_timed
from vehicle.recording import read_metadata
from vehicle.records import CanFrame, GnssFix

SEGMENT = "comma2k19/rav4_2018-08-02_segment40"


@pytest.fixture(scope="module")
def imported(shared_data, tmp_path_factory):
    out = tmp_path_factory.mktemp("comma") / "rav4.mcap"
    result = import_log("comma2k19", shared_data / SEGMENT, out)
    return shared_data / SEGMENT, out, result


@pytest.mark.shared
@pytest.mark.slow
def test_all_frames_and_fixes_are_imported(imported):
    folder, out, result = imported
    assert result.counts["CAN frames"] == 135_468
    assert result.counts["fixes"] == 579
    assert result.counts["/vehicle/imu/signals"] == 6256
    assert not result.problems
    offset = int(read_metadata(out).extra["clock_offset_ns"])
    t = np.load(folder / "CAN/raw_can/t")
    data = np.load(folder / "CAN/raw_can/data")
    frames = [r for _t, _topic, r in iter_timed(out, ["/can/*/raw"])]
    assert sorted(f.t_ns - offset for f in frames) == np.round(t * 1e9).astype(np.int64).tolist()
    assert {f.bus for f in frames} == {"0", "1", "128", "129"}
    # NUL padding only ever appends zero bytes to what comma stored
    by_time = {}
    for f in frames:
        by_time.setdefault(f.t_ns - offset, []).append(f.data)
    first = np.round(t[0] * 1e9).astype(np.int64)
    assert any(d.rstrip(b"\x00") == data[0] for d in by_time[int(first)])


@pytest.mark.shared
@pytest.mark.slow
def test_toyota_wheel_speeds_reproduce_commas_array(imported, shared_data):
    folder, out, _result = imported
    db = cantools.database.load_file(shared_data / "dbc/_toyota_2017.dbc", strict=False)
    msg = db.get_message_by_frame_id(0xAA)
    offset = int(read_metadata(out).extra["clock_offset_ns"])
    times, speeds = [], []
    for _t, _topic, frame in iter_timed(out, ["/can/0/raw"]):
        if isinstance(frame, CanFrame) and frame.arbitration_id == 0xAA:
            assert len(frame.data) == msg.length
            s = msg.decode(frame.data)
            times.append(frame.t_ns - offset)
            speeds.append([s["WHEEL_SPEED_FL"], s["WHEEL_SPEED_FR"], s["WHEEL_SPEED_RL"],
                           s["WHEEL_SPEED_RR"]])
    comma_t = np.load(folder / "CAN/wheel_speed/t")
    comma_v = np.load(folder / "CAN/wheel_speed/value")
    assert times == np.round(comma_t * 1e9).astype(np.int64).tolist()
    np.testing.assert_allclose(np.array(speeds) / 3.6, comma_v, rtol=0, atol=1e-9)


@pytest.mark.shared
@pytest.mark.slow
def test_gnss_fixes_keep_utc_and_anchor_the_clock(imported):
    folder, out, _result = imported
    fixes = [r for _t, _topic, r in iter_timed(out, ["/gnss/*/fix"])]
    value = np.load(folder / "GNSS/live_gnss_ublox/value")
    assert all(isinstance(f, GnssFix) and f.utc_has_date for f in fixes)
    np.testing.assert_allclose([f.lat for f in fixes], value[:, 0])
    np.testing.assert_allclose([f.lon for f in fixes], value[:, 1])
    lag_ms = np.array([(f.t_ns - f.utc_ns) / 1e6 for f in fixes])
    assert abs(np.median(lag_ms)) < 0.01  # anchored on the median UTC difference
    assert np.ptp(lag_ms) < 100  # receive latency jitter, not a clock error


def test_without_a_dbc_the_import_says_to_give_one(tmp_path, monkeypatch, capsys):
    """Installed, the developer default (opendbc's DBC beside a checkout) is absent: exit 2 and
    a line naming --dbc, and no output file."""
    from replay.importers import comma2k19
    from trasse.cli import main

    segment = tmp_path / "segment"
    (segment / "CAN" / "raw_can").mkdir(parents=True)
    monkeypatch.setattr(comma2k19, "DEV_DBC", tmp_path / "absent.dbc")
    out = tmp_path / "out.mcap"
    assert main(["import", "comma2k19", str(segment), "-o", str(out)]) == 2
    assert "comma2k19: give --dbc FILE" in capsys.readouterr().err
    assert main(["import", "comma2k19", str(segment), "--dbc", str(tmp_path / "no.dbc"),
                 "-o", str(out)]) == 2
    assert f"--dbc {tmp_path / 'no.dbc'}: no such file" in capsys.readouterr().err
    assert not out.exists()
