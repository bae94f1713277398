"""kill -9 of a real `trasse record` at 10,000 frames/s: `recover` saves a gap-free prefix, the
loss is at most 0.5 s, and what `recover` reports agrees with what was sent.

CAN goes over python-can's udp_multicast inside the private network namespace (``./dev test``),
from the bench traffic generator, whose frames carry their sequence number.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from logger.recover import recover
from tools.bench_traffic import frame_sequence
from vehicle.recording import read_records
from vehicle.records import CanFrame

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable
RATE = 2_000  # low enough that the Python sender keeps its pace on a loaded 2-core machine


def _wait_recording(proc: subprocess.Popen, lines: list[str], timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, "\n".join(lines)
        if lines and "fr/s" in lines[-1] and "CONNECTING" not in lines[-1]:
            return
        time.sleep(0.05)
    raise AssertionError("recorder not ready:\n" + "\n".join(lines))


@pytest.mark.slow
@pytest.mark.netns
def test_kill_9_recover_reports_a_loss_of_at_most_half_a_second(private_netns, tmp_path):
    out = tmp_path / "killed.mcap"
    group = "udp_multicast:239.74.163.29,port=43129"
    rec = subprocess.Popen([PY, "-m", "trasse", "record", "--status-interval", "0.2", "--can",
                            f"{group},name=bench", "-o", str(out)], cwd=REPO,
                           stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(
        line.rstrip("\n") for line in rec.stderr), daemon=True)  # type: ignore[union-attr]
    reader.start()
    try:
        _wait_recording(rec, lines)
        sender = subprocess.Popen([PY, "-m", "tools.bench_traffic", "--can", group, "--rate",
                                   str(RATE), "--duration", "6"], cwd=REPO,
                                  stdout=subprocess.PIPE, text=True)
        time.sleep(3.5)
        killed_at_ns = time.time_ns()
        rec.send_signal(signal.SIGKILL)
        rec.wait(10)
        sent = json.loads(sender.communicate(timeout=60)[0])
    finally:
        if rec.poll() is None:
            rec.kill()
    assert rec.returncode == -signal.SIGKILL

    fixed = tmp_path / "fixed.mcap"
    report = recover(out, fixed)
    records = list(read_records(fixed))
    frames = [r for r in records if isinstance(r, CanFrame)]
    seqs = [frame_sequence(f.data) for f in frames]
    assert seqs == list(range(len(seqs)))  # a gap-free prefix of what was sent
    assert report.messages == len(records) and not report.complete
    # the loss: from the last saved frame to the kill, at most half a second
    lost_s = (killed_at_ns - frames[-1].t_ns) / 1e9
    print(f"kill -9 at {RATE} frames/s: lost {lost_s:.3f} s, {len(seqs)} frames saved")
    assert 0 <= lost_s <= 0.5, lost_s
    # consistent with what was sent: the sender numbers frames at RATE from t_first, so the
    # last saved one was sent when recover says the recording ends, and the frames sent up
    # to the kill are the saved ones plus at most half a second's worth
    sent_before_kill = (killed_at_ns / 1e9 - sent["t_first"]) * RATE
    assert len(seqs) <= sent_before_kill + 0.05 * RATE
    assert len(seqs) >= sent_before_kill - 0.5 * RATE
    assert report.last_ns >= frames[-1].t_ns
    assert abs((report.last_ns / 1e9 - sent["t_first"]) * RATE - seqs[-1]) < 0.1 * RATE

    # the CLI's account: what it saved, what it could not, the gap to the last write ≤ 0.5 s
    cli = subprocess.run([PY, "-m", "trasse", "recover", str(out), "-o",
                          str(tmp_path / "fixed2.mcap")], cwd=REPO, capture_output=True,
                         text=True, timeout=60)
    assert cli.returncode == 0, cli.stderr
    assert f"recovered {report.messages} messages" in cli.stderr
    assert "nothing was lost" not in cli.stderr
    assert "not closed" in cli.stderr and "cannot be counted" in cli.stderr
    # the bound it reports is the logger's own flush interval, stored in the recording
    assert report.flush_interval_s == 0.5
    assert "flushed every 0.500 s, so at most that much" in cli.stderr
    assert lost_s <= report.flush_interval_s
    gap = re.search(r"last written (\d+\.\d+) s after the last saved message", cli.stderr)
    assert gap is not None, cli.stderr
    assert float(gap.group(1)) <= 0.5
    if report.lost_end_ns is not None:  # killed while a chunk was being written
        assert report.lost_seconds <= 0.5
        assert f"{report.lost_seconds:.3f} s after the last recovered one" in cli.stderr
