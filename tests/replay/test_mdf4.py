"""ASAM MDF4 (.mf4) CAN import and export: a file asammdf writes (through python-can's
MF4Writer, as CANedge-style bus logging) imports with every id, payload, flag and timestamp (µs);
an export reads back with plain asammdf, independent of python-can's reader."""

from __future__ import annotations

import random
from datetime import UTC, datetime

import can
import numpy as np
import pytest

from replay.exporters import export_recording
from replay.importers import import_log
from replay.reader import iter_messages
from trasse.cli import main
from vehicle.errors import TrasseError
from vehicle.mdf_support import mf4
from vehicle.recording import read_metadata

MF4Writer = mf4().MF4Writer  # asammdf is held back until something asks for MDF4
from asammdf import MDF  # noqa: E402  (after mf4(): see vehicle/mdf_support.py)

T0 = 1_700_000_000


def _messages(n: int, seed: int = 3) -> list[can.Message]:
    rng = random.Random(seed)
    t_us = T0 * 1_000_000 + 250_000
    out = []
    for i in range(n):
        t_us += rng.randint(1, 20_000)
        ext = rng.random() < 0.3
        fd = rng.random() < 0.2
        size = rng.choice([0, 8, 12, 16, 24, 32, 48, 64]) if fd else rng.randint(0, 8)
        out.append(can.Message(
            timestamp=t_us / 1e6, arbitration_id=rng.getrandbits(29 if ext else 11),
            is_extended_id=ext, is_fd=fd, bitrate_switch=fd and rng.random() < 0.5,
            data=bytes(rng.getrandbits(8) for _ in range(size)), channel=1 + i % 2))
    return out


def _write_mf4(path, messages: list[can.Message]) -> None:
    """An MDF4 bus-logging file as asammdf writes it, measurement start at T0 (UTC)."""
    writer = MF4Writer(path)
    writer._mdf.header.start_time = datetime.fromtimestamp(T0, UTC)
    writer._start_time = writer.last_timestamp = 0.0
    for m in messages:
        m2 = can.Message(timestamp=m.timestamp - T0, arbitration_id=m.arbitration_id,
                         is_extended_id=m.is_extended_id, is_fd=m.is_fd,
                         bitrate_switch=m.bitrate_switch, data=m.data, channel=m.channel,
                         is_remote_frame=m.is_remote_frame, dlc=m.dlc,
                         is_error_frame=m.is_error_frame)
        writer.on_message_received(m2)
    writer.stop()


def test_import_a_file_asammdf_wrote(tmp_path):
    messages = _messages(500)
    messages.append(can.Message(timestamp=T0 + 30.5, arbitration_id=0x321, is_extended_id=False,
                                is_remote_frame=True, dlc=3, channel=2))
    src = tmp_path / "canedge.mf4"
    _write_mf4(src, messages)
    mcap = tmp_path / "in.mcap"
    result = import_log("mdf4", src, mcap)
    assert result.counts["CAN frames"] == 501 and not result.problems
    frames = list(iter_messages(mcap))
    expected = sorted(messages, key=lambda m: m.timestamp)
    assert [f.t_ns for f in frames] == [round(m.timestamp * 1e6) * 1000 for m in expected]
    assert [f.arbitration_id for f in frames] == [m.arbitration_id for m in expected]
    assert [f.data for f in frames] == [bytes(m.data) for m in expected]
    assert [f.is_extended for f in frames] == [m.is_extended_id for m in expected]
    assert [f.is_fd for f in frames] == [m.is_fd for m in expected]
    assert [f.bitrate_switch for f in frames] == [m.bitrate_switch for m in expected]
    assert [f.bus for f in frames] == [str(m.channel) for m in expected]
    remote = frames[-1]
    assert remote.is_remote and remote.length == 3 and remote.arbitration_id == 0x321
    meta = read_metadata(mcap)
    assert meta.extra["mdf_start_time"] == "2023-11-14T22:13:20+00:00"


def test_export_reads_back_with_asammdf(tmp_path):
    src = tmp_path / "canedge.mf4"
    messages = _messages(300, seed=11)
    _write_mf4(src, messages)
    mcap = tmp_path / "in.mcap"
    import_log("mdf4", src, mcap)
    frames = list(iter_messages(mcap))
    out = tmp_path / "out.mf4"
    result = export_recording("mdf4", mcap, out)
    assert result.written == 300
    assert "bus 1: 150 frames as BusChannel 1" in result.details
    with MDF(out) as mdf:
        assert mdf.header.start_time == datetime.fromtimestamp(T0, UTC)
        sig = mdf.get("CAN_DataFrame", group=0)
        samples = sig.samples
        start = mdf.header.start_time.timestamp()
        t_us = np.round((sig.timestamps + start) * 1e6).astype(np.int64)
        assert t_us.tolist() == [f.t_ns // 1000 for f in frames]
        assert samples["CAN_DataFrame.ID"].tolist() == [f.arbitration_id for f in frames]
        lengths = samples["CAN_DataFrame.DataLength"].tolist()
        data = [bytes(row[:n]) for row, n in
                zip(samples["CAN_DataFrame.DataBytes"], lengths, strict=True)]
        assert data == [f.data for f in frames]
        assert samples["CAN_DataFrame.BusChannel"].tolist() == [int(f.bus) for f in frames]
        assert samples["CAN_DataFrame.IDE"].tolist() == [int(f.is_extended) for f in frames]
    # and back through our importer: the same frames
    again = tmp_path / "again.mcap"
    import_log("mdf4", out, again)
    assert list(iter_messages(again)) == frames


def test_named_buses_get_channel_numbers(tmp_path, drive):
    out = tmp_path / "drive.mf4"
    assert main(["export", "mdf4", str(drive), "-o", str(out)]) == 0
    with MDF(out) as mdf:
        sig = mdf.get("CAN_DataFrame", group=0)
        assert set(sig.samples["CAN_DataFrame.BusChannel"].tolist()) <= {1, 2, 3}
        assert len(sig) == len([f for f in iter_messages(drive, ["/can/*/raw"])
                                if not f.is_remote and not f.is_error_frame])


def test_not_an_mdf_file_is_one_error(tmp_path):
    bad = tmp_path / "bad.mf4"
    bad.write_bytes(b"MDF     4.10    " + b"\x00" * 30)
    with pytest.raises(TrasseError, match=r"bad\.mf4: not a readable MDF4 file"):
        import_log("mdf4", bad, tmp_path / "x.mcap")


def test_commands_start_without_asammdf():
    """``import can`` pulls in asammdf and pandas (a second) unless the trasse package holds
    them back; MDF4 still works afterwards in the same process."""
    import subprocess
    import sys

    for first in ("trasse.cli", "logger.can_source", "replay.sinks", "matcher.online.inputs"):
        code = (f"import sys, {first}, can; "
                "print(sys.modules.get('asammdf') is not None, 'pandas' in sys.modules); "
                "from vehicle.mdf_support import mf4; print(mf4().asammdf is not None)")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True).stdout.split()
        assert out == ["False", "False", "True"], first
