"""Files that stay valid: recovery of cut-off recordings, and a full disk."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from logger.recover import recover
from tools.bench_traffic import nmea_epoch
from vehicle.errors import RecordingError
from vehicle.recording import RecordingWriter, read_records
from vehicle.records import CanFrame, NmeaSentence

REPO = Path(__file__).resolve().parents[2]


def _write_chunked(path: Path, frames: int, per_chunk: int) -> list[int]:
    """A finished recording with a flush every ``per_chunk`` frames; returns chunk end offsets."""
    ends = []
    with open(path, "wb") as f:
        writer = RecordingWriter(f, flush_interval_s=None)
        for i in range(frames):
            writer.write_can(CanFrame(1_000_000_000 + i * 1_000_000, "bench", 0x100,
                                      i.to_bytes(4, "little")))
            if (i + 1) % per_chunk == 0:
                writer.flush()
                ends.append(f.tell())
        writer.close()
    return ends


@pytest.mark.parametrize("cut_into_chunk", [0, 1, 2, 5])
def test_recover_keeps_every_complete_chunk_and_reports_the_loss(tmp_path, cut_into_chunk):
    path = tmp_path / "full.mcap"
    ends = _write_chunked(path, 1000, 100)
    data = path.read_bytes()
    # cut inside chunk number cut_into_chunk+1 (a crash while it was being written)
    cut = ends[cut_into_chunk] + 30 if cut_into_chunk < len(ends) else len(data)
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(data[:cut])
    report = recover(broken, tmp_path / "fixed.mcap")
    kept = 100 * (cut_into_chunk + 1)
    frames = [r for r in read_records(tmp_path / "fixed.mcap") if isinstance(r, CanFrame)]
    assert [int.from_bytes(f.data, "little") for f in frames] == list(range(kept))
    assert report.messages == kept and not report.complete
    assert report.lost_bytes == cut - ends[cut_into_chunk]
    # the cut-off chunk's header (30 bytes survived) says which time span was lost
    assert report.lost_end_ns == 1_000_000_000 + (kept + 99) * 1_000_000
    assert report.lost_seconds == pytest.approx(0.1, abs=0.002)
    assert f"recovered {kept} messages" in report.describe()
    with open(tmp_path / "fixed.mcap", "rb") as f:  # complete and indexed for stock tools
        assert make_reader(f).get_summary().statistics.message_count == kept


def test_recover_a_complete_file_says_nothing_was_lost(tmp_path):
    path = tmp_path / "ok.mcap"
    _write_chunked(path, 300, 100)
    report = recover(path, tmp_path / "copy.mcap")
    assert report.complete and report.messages == 300 and report.lost_bytes == 0
    assert "nothing was lost" in report.describe()


def test_recover_skips_a_damaged_chunk_in_the_middle(tmp_path):
    path = tmp_path / "full.mcap"
    ends = _write_chunked(path, 500, 100)
    data = bytearray(path.read_bytes())
    data[ends[1] + 60] ^= 0xFF  # inside the compressed data of the third chunk
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    report = recover(damaged, tmp_path / "fixed.mcap")
    frames = [r for r in read_records(tmp_path / "fixed.mcap") if isinstance(r, CanFrame)]
    assert report.damaged_chunks == 1
    assert [int.from_bytes(f.data, "little") for f in frames] == [
        *range(200), *range(300, 500)]


def test_recover_refuses_non_mcap_and_overwriting_the_input(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        recover(bad, tmp_path / "y.mcap")
    with pytest.raises(RecordingError, match="must not be the damaged input"):
        recover(bad, bad)


def _mount_namespaces_work() -> bool:
    if shutil.which("unshare") is None:
        return False
    return subprocess.run(["unshare", "-m", "true"], capture_output=True).returncode == 0


@pytest.mark.slow
@pytest.mark.skipif(not _mount_namespaces_work(),
                    reason="needs mount namespaces (unshare -m) for a small tmpfs")
def test_disk_full_stops_with_a_clear_error_and_a_valid_file(tmp_path):
    master, slave = os.openpty()
    tty = os.ttyname(slave)
    os.close(slave)
    small = tmp_path / "small"
    small.mkdir()
    script = (f"mount -t tmpfs -o size=128k tmpfs {small} && {sys.executable} -m trasse "
              f"record --status-interval 0.1 --flush-interval 0.1 --nmea {tty}:115200 "
              f"-o {small}/x.mcap; rc=$?; cp {small}/x.mcap {tmp_path}/x.mcap; exit $rc")
    proc = subprocess.Popen(["unshare", "-m", "sh", "-c", script], cwd=REPO,
                            stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    connected = threading.Event()

    def read_stderr() -> None:
        for line in proc.stderr:  # type: ignore[union-attr]
            lines.append(line)
            if "fixes" in line and "DISCONNECTED" not in line:
                connected.set()

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    sent: list[str] = []
    stop = threading.Event()

    def feed() -> None:
        connected.wait(30)
        os.set_blocking(master, False)
        i, pending = 0, b""
        # slowly for the first half second (a few kB, several 0.1 s flushes), then as fast as
        # the pty takes it: fed at full speed from the start, the 128 kB could fill before the
        # first flush, whose chunk the full disk then gives up (a loaded CI run kept no NMEA)
        slow_until = time.monotonic() + 0.5
        while not stop.is_set():
            if not pending:
                epoch = nmea_epoch(i)
                pending = "".join(s + "\r\n" for s in epoch).encode()
                sent.extend(epoch)
                i += 1
                if time.monotonic() < slow_until:
                    stop.wait(0.01)
            try:
                pending = pending[os.write(master, pending):]  # writes may be partial
            except BlockingIOError:
                stop.wait(0.01)
            if i % 50 == 0:
                stop.wait(0.005)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    try:
        code = proc.wait(120)
    finally:
        stop.set()
        feeder.join(5)
        os.close(master)
    reader.join(5)
    stderr = "".join(lines)
    assert code == 1, stderr
    assert "disk full" in stderr and "valid MCAP file" in stderr
    # the stock reader reads the whole file without error
    with open(tmp_path / "x.mcap", "rb") as f:
        messages = list(make_reader(f).iter_messages())
    # how much made it depends on where the last flush fell before the disk filled (under a
    # loaded CI machine one flush can hold most of the traffic); that something did, and
    # all of it in order, is the point
    assert messages
    texts = [r.text for r in read_records(tmp_path / "x.mcap") if isinstance(r, NmeaSentence)]
    assert texts and texts == sent[:len(texts)]  # everything up to the stop, in order


def test_data_before_a_pause_survives_kill_9(tmp_path):
    """The writer flushes on a timer too: a crash after traffic stopped loses nothing."""
    import signal
    import time

    master, slave = os.openpty()
    tty = os.ttyname(slave)
    os.close(slave)
    out = tmp_path / "paused.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "trasse", "record", "--nmea",
                             f"{tty}:115200", "-o", str(out), "--status-interval", "0.1"],
                            cwd=REPO, stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stderr:  # type: ignore[union-attr]
            if "fixes" in line and "DISCONNECTED" not in line:
                break
        sent = [s for i in range(20) for s in nmea_epoch(i)]
        os.write(master, "".join(s + "\r\n" for s in sent).encode())
        time.sleep(1.5)  # no more traffic: only the timer can flush
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        os.close(master)
    report = recover(out, tmp_path / "fixed.mcap")
    texts = [r.text for r in read_records(tmp_path / "fixed.mcap")
             if isinstance(r, NmeaSentence)]
    assert texts == sent and not report.complete


def test_non_finite_float_signals_are_written_as_null(tmp_path):
    """IEEE-float DBC signals can decode to NaN; JSON has no NaN, the frame must not fail."""
    from logger.output import RecordingOutput
    from vehicle.recording import RecordingMetadata

    out = RecordingOutput(tmp_path / "nan.mcap", lambda _i: RecordingMetadata())
    frame = CanFrame(1_000, "bench", 0x123, bytes(8))
    out.write(frame, frame.t_ns)
    out.write_signals(frame, "FLOATS", {"a": float("nan"), "b": 1.5, "c": float("inf")})
    out.close()
    (signals,) = [r for r in read_records(tmp_path / "nan.mcap") if isinstance(r, tuple)]
    assert signals[1]["signals"] == {"a": None, "b": 1.5, "c": None}


@pytest.mark.skipif(not _mount_namespaces_work(),
                    reason="needs mount namespaces (unshare -m) for a small tmpfs")
def test_disk_full_with_no_room_for_the_footer_gives_up_the_last_chunk(tmp_path):
    """The last complete chunk ends on a page boundary of a full tmpfs: nothing to cut and no
    room for the 50-byte footer, so the file is cut back to the chunk before and stays valid
    (on tmpfs that one step always makes room: cutting a chunk of 50 bytes or more that ends
    on a boundary frees a page or leaves the room in the chunk before's page)."""
    small = tmp_path / "small"
    small.mkdir()
    sealed = tmp_path / "sealed.mcap"
    helper = Path(__file__).with_name("seal_on_full_disk.py")
    script = 'mount -t tmpfs -o size=64k tmpfs "$0" && exec "$1" "$2" "$0" "$3"'
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])}
    proc = subprocess.run(["unshare", "-m", "sh", "-c", script, str(small), sys.executable,
                           str(helper), str(sealed)],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.splitlines()[-1])
    groups, ends = result["groups"], result["ends"]
    page = os.sysconf("SC_PAGE_SIZE")
    assert ends[-1] % page == 0  # arranged: the last chunk ends on a page boundary
    with open(sealed, "rb") as f:  # the stock reader, scanning the chunks (no summary)
        kept = [json.loads(m.data)["i"] for _s, _c, m in make_reader(f).iter_messages()]
    expected = [*groups[0], *groups[1]]
    assert kept == expected  # exactly the messages of the chunks kept
    cut = ends[-2]
    assert sealed.stat().st_size == cut + 50  # cut back, then DataEnd + Footer + magic
    message = result["message"]
    lost = len(groups[2])
    assert "\n" not in message and "disk full" in message
    assert (f"cut back further to {cut} bytes, giving up {lost} messages of complete chunks "
            f"({ends[-1] - cut} bytes), keeping {len(expected)} messages, and closed as a "
            f"valid MCAP file") in message
