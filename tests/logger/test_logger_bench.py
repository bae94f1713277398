"""The bench end to end: a sender process, `trasse record` as a subprocess, real files.

CAN goes over python-can's udp_multicast (IPv4 239.x, inside a private network namespace),
NMEA through a pseudo-terminal that the recorder opens with pyserial. Files are read back with
the stock mcap reader (protobuf decoding by mcap-protobuf-support).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from logger.recover import recover
from tools.bench_traffic import expected_frame, frame_sequence, nmea_epoch
from vehicle.recording import read_records
from vehicle.records import CanFrame, Diagnostic, GnssFix, NmeaSentence

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable


class _Recording:
    """`trasse record` in a subprocess, its stderr collected, readiness from its status line."""

    def __init__(self, args: list[str], prefix: list[str] | None = None) -> None:
        self.proc = subprocess.Popen([*(prefix or []), PY, "-m", "trasse", "record",
                                      "--status-interval", "0.2", *args],
                                     cwd=REPO, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:  # type: ignore[union-attr]
            self.lines.append(line.rstrip("\n"))

    def wait_ready(self, timeout: float = 20.0) -> None:
        """Until a status line shows every source connected."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, "\n".join(self.lines)
            if any("fr/s" in line or "fixes" in line for line in self.lines[-3:]) and not any(
                    word in self.lines[-1] for word in ("CONNECTING", "DISCONNECTED",
                                                        "UNAVAILABLE")):
                return
            time.sleep(0.05)
        raise AssertionError("recorder not ready:\n" + "\n".join(self.lines))

    def finish(self, sig: int = signal.SIGINT, timeout: float = 20.0) -> int:
        self.proc.send_signal(sig)
        code = self.proc.wait(timeout)
        self._reader.join(5)
        return code


def _send(args: list[str], pass_fds: tuple[int, ...] = ()) -> dict:
    done = subprocess.run([PY, "-m", "tools.bench_traffic", *args], cwd=REPO,
                          pass_fds=pass_fds, capture_output=True, text=True, timeout=120,
                          check=True)
    return json.loads(done.stdout)


def _stock_read(path: Path) -> tuple[list[tuple[str, int, object]], dict[str, int]]:
    """(topic, log_time, decoded) of every message, with the stock mcap reader (protobuf by
    mcap-protobuf-support, JSON by json)."""
    out = []
    protobuf = DecoderFactory()
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.message_encoding == "json":
                decoded = json.loads(message.data)
            else:
                decoded = protobuf.decoder_for(channel.message_encoding, schema)(message.data)
            out.append((channel.topic, message.log_time, decoded))
        summary = reader.get_summary()
        counts = {summary.channels[cid].topic: n
                  for cid, n in summary.statistics.channel_message_counts.items()}
    return out, counts


def _pty() -> tuple[int, str]:
    master, slave = os.openpty()
    path = os.ttyname(slave)
    os.close(slave)
    return master, path


@pytest.mark.slow
def test_bench_end_to_end_every_frame_and_sentence_in_order(private_netns, tmp_path):
    master, tty = _pty()
    out = tmp_path / "bench.mcap"
    group = "udp_multicast:239.74.163.21,port=43121"
    rec = _Recording(["--can", f"{group},name=bench", "--nmea", f"{tty}:115200",
                      "--profile", "vehicle/profiles/bench.toml", "-o", str(out)])
    try:
        rec.wait_ready()
        sent = _send(["--can", group, "--rate", "4000", "--duration", "2.5", "--nmea-fd",
                      str(master)], pass_fds=(master,))
        time.sleep(0.5)
    finally:
        code = rec.finish()
        os.close(master)
    assert code == 0, "\n".join(rec.lines)
    assert sent["frames"] == 10_000 and sent["nmea_epochs"] == 25

    messages, counts = _stock_read(out)
    can_msgs = [(t, m) for topic, t, m in messages if topic == "/can/bench/raw"]
    assert [frame_sequence(m.data) for _t, m in can_msgs] == list(range(10_000))
    assert all((m.id, bytes(m.data)) == expected_frame(i) for i, (_t, m) in enumerate(can_msgs))
    times = [t for t, _m in can_msgs]
    assert times == sorted(times)
    # plausible host times: within the sending window, close to the kernel's receive stamp
    assert sent["t_first"] * 1e9 - 0.05e9 <= times[0]
    assert times[-1] <= sent["t_last"] * 1e9 + 0.5e9
    assert all(abs(t - m.source_time_ns) < 0.2e9 for t, m in can_msgs)

    nmea = [(t, m["text"]) for topic, t, m in messages if topic.startswith("/nmea/")]
    expected_text = [s for i in range(25) for s in nmea_epoch(i)]
    assert [text for _t, text in nmea] == expected_text
    assert [t for t, _ in nmea] == sorted(t for t, _ in nmea)
    assert sent["t_first"] * 1e9 - 1e9 <= nmea[0][0] <= nmea[-1][0] <= sent["t_last"] * 1e9 \
        + 1e9

    fixes = [m for topic, _t, m in messages if topic.startswith("/gnss/")]
    assert len(fixes) == 25
    assert {f["gnss"]["quality_name"] for f in fixes} == {"DGPS"}
    assert fixes[0]["gnss"]["station_id"] == "0042" and fixes[0]["gnss"]["correction_age_s"] \
        == 1.0
    mapped = sum(1 for i in range(10_000) if expected_frame(i)[0] in (0x1A0, 0x1B0, 0x1C0))
    assert counts["/can/bench/signals"] == mapped
    assert any("fr/s" in line and "DGPS" in line for line in rec.lines)


@pytest.mark.slow
def test_kill_9_loses_at_most_the_last_second_and_recover_salvages_the_rest(private_netns,
                                                                            tmp_path):
    out = tmp_path / "crash.mcap"
    group = "udp_multicast:239.74.163.22,port=43122"
    rec = _Recording(["--can", f"{group},name=bench", "-o", str(out)])
    rec.wait_ready()
    sender = subprocess.Popen([PY, "-m", "tools.bench_traffic", "--can", group, "--rate",
                               "3000", "--duration", "6"], cwd=REPO, stdout=subprocess.PIPE)
    # kill well into the traffic: the sender's own start (importing numpy and python-can)
    # takes seconds on a loaded machine, so first wait for a status line with a rate
    deadline = time.monotonic() + 30
    while not any(re.search(r"bench [1-9]\d* fr/s", line) for line in rec.lines[-3:]):
        assert time.monotonic() < deadline, "\n".join(rec.lines)
        time.sleep(0.05)
    time.sleep(1.5)
    killed_at_ns = time.time_ns()
    rec.proc.send_signal(signal.SIGKILL)
    rec.proc.wait(10)
    sender.wait(30)
    sent = json.loads(sender.stdout.read())  # type: ignore[union-attr]

    fixed = tmp_path / "fixed.mcap"
    report = recover(out, fixed)
    assert not report.complete and report.messages > 0
    frames = [r for r in read_records(fixed) if isinstance(r, CanFrame)]
    seqs = [frame_sequence(f.data) for f in frames]
    assert seqs == list(range(len(seqs)))  # a gap-free prefix of what was sent
    assert frames[-1].t_ns >= killed_at_ns - 1_000_000_000  # lost at most the last second
    # what was sent before the kill (the sender's own start, which a loaded machine delays),
    # less at most the last second
    sent_before_kill = (killed_at_ns / 1e9 - sent["t_first"]) * 3000
    assert sent_before_kill > 3000 and len(seqs) >= sent_before_kill - 3000
    # the CLI says the same
    cli = subprocess.run([PY, "-m", "trasse", "recover", str(out), "-o",
                          str(tmp_path / "fixed2.mcap")], cwd=REPO, capture_output=True,
                         text=True)
    assert cli.returncode == 0 and f"recovered {report.messages} messages" in cli.stderr


def test_serial_port_unplugged_and_back_under_the_same_name(tmp_path):
    """A udev-style symlink to a pty vanishes (unplug) and comes back pointing at a new one."""
    from logger.recorder import Recorder

    link = tmp_path / "gps0"
    master, tty = _pty()
    link.symlink_to(tty)
    out = tmp_path / "unplug.mcap"
    recorder = Recorder([], [f"{link}:115200"], out)
    recorder.start()
    try:
        assert recorder.wait_connected()
        first = [s for i in range(5) for s in nmea_epoch(i)]
        os.write(master, "".join(s + "\r\n" for s in first).encode() + b"$GPGGA,1000")
        _wait(lambda: recorder.status()["ports"][str(link)]["sentences"] == 10)
        time.sleep(0.1)
        os.close(master)  # unplug: the read fails, the path disappears
        link.unlink()
        _wait(lambda: not recorder.status()["ports"][str(link)]["connected"])
        time.sleep(0.6)
        master, tty = _pty()
        link.symlink_to(tty)
        _wait(lambda: recorder.status()["ports"][str(link)]["connected"])
        second = [s for i in range(5, 10) for s in nmea_epoch(i)]
        os.write(master, "".join(s + "\r\n" for s in second).encode())
        _wait(lambda: recorder.status()["ports"][str(link)]["sentences"] == 20)
    finally:
        recorder.stop()
        os.close(master)
    records = list(read_records(out))
    texts = [r.text for r in records if isinstance(r, NmeaSentence)]
    assert texts == first + second
    diags = {d.kind: d for d in records if isinstance(d, Diagnostic) and d.source.startswith(
        "nmea:")}
    assert diags["incomplete"].detail["text"] == "$GPGGA,1000"
    assert "disconnected" in diags
    assert diags["gap"].detail["gap_s"] >= 0.5
    order = [r for r in records if isinstance(r, (NmeaSentence, Diagnostic))]
    kinds = [getattr(r, "kind", "sentence") for r in order]
    assert kinds.index("disconnected") > kinds.index("sentence")
    assert kinds.index("gap") < len(kinds) - 1 - kinds[::-1].index("sentence")
    assert len([r for r in records if isinstance(r, GnssFix)]) == 10


def _wait(predicate, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)
