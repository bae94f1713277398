"""Soak test of `trasse daemon`: does resident memory stay flat under sustained load?

Loopback only, bounded time. Inside a private network namespace (re-executes itself under
``unshare -n`` when it is not in one) a sender puts ``--rate`` CAN frames/s (default 5,000) on
a python-can ``udp_multicast`` bus and 10 Hz GGA + RMC into a pseudo-terminal, for
``--minutes`` (default 10). The daemon records with rotation (``--rotate-mb``) and a retention
quota (``--quota-mb``), so files are opened, closed and deleted throughout, and by default runs
the online matcher on the GNSS stream over the bundled town map. RSS of the daemon process is
sampled every 2 s; the growth reported is the median of the last minute against the median
of the first minute after warm-up (the larger of 60 s and 10 % of the run). Target: ≤ 5 %.
The result is also written to ``out/bench/soak_daemon.json``. Not a ``bench_*`` module on
purpose: ``./dev bench`` should not take ten minutes more; run it by name.

    .venv/bin/python -m benchmarks.soak_daemon [--minutes 10] [--rate 5000] [--no-matcher]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import statistics
import struct
import subprocess
import sys
import tempfile
import time
import tty
from datetime import UTC, datetime
from pathlib import Path

from vehicle.netns import only_loopback

REPO = Path(__file__).resolve().parent.parent
GROUP, PORT = "239.74.163.20", 43320


def reexec_in_netns(argv: list[str]) -> int:
    """Run this module again where only loopback exists (CAN multicast cannot leave)."""
    inner = ("ip link set lo up && ip route add 239.0.0.0/8 dev lo && exec "
             + " ".join([sys.executable, "-m", "benchmarks.soak_daemon", *argv]))
    return subprocess.call(["unshare", "-n", "bash", "-c", inner], cwd=REPO)


def nmea_epoch(i: int, town_xy_to_lonlat) -> list[str]:
    """GGA + RMC, 10 Hz, driving up and down a 600 m street of the bundled town at 15 m/s."""
    import pynmea2

    leg = (i * 1.5) % 1200.0
    x = 20.0 + (leg if leg < 600.0 else 1200.0 - leg)
    lon, lat = town_xy_to_lonlat(x, 0.0)
    t = datetime.now(UTC)
    hms = t.strftime("%H%M%S") + f".{t.microsecond // 10000:02d}"
    la = f"{int(lat):02d}{(lat - int(lat)) * 60:08.5f}"
    lo = f"{int(lon):03d}{(lon - int(lon)) * 60:08.5f}"
    course = "90.0" if leg < 600.0 else "270.0"
    return [str(pynmea2.GGA("GP", "GGA", (hms, la, "N", lo, "E", "2", "10", "0.8", "300.0",
                                          "M", "48.0", "M", "1.0", "0042"))),
            str(pynmea2.RMC("GP", "RMC", (hms, "A", la, "N", lo, "E", "29.16", course,
                                          t.strftime("%d%m%y"), "", "", "D")))]


def status(path: Path) -> dict:
    from logger.daemon.status_client import get_status

    return get_status(path, timeout_s=10)


def run(args: argparse.Namespace) -> dict:
    import can
    import psutil

    from vehicle.town import town_xy_to_lonlat, write_town

    tmp = Path(tempfile.mkdtemp(prefix="trasse-soak-"))
    master, slave = os.openpty()
    tty.setraw(slave)
    (tmp / "gps0").symlink_to(os.ttyname(slave))
    town = write_town(tmp / "town.osm")
    matcher = (f'[matcher]\nenabled = true\nmap = "{town}"\nqueue_size = 2000\n'
               if args.matcher else "")
    (tmp / "daemon.toml").write_text(f"""
[recording]
output = "rec"
rotate_bytes = {args.rotate_mb * 1_000_000}
rotate_seconds = 0
[sources]
can = ["udp_multicast:{GROUP},port={PORT},name=soak"]
nmea = ["{tmp / 'gps0'}:115200"]
[retention]
min_free_bytes = 0
max_total_bytes = {args.quota_mb * 1_000_000}
check_interval_s = 5
[status]
socket = "run/status.sock"
{matcher}""")
    daemon = subprocess.Popen([sys.executable, "-m", "trasse", "daemon", "--config",
                               str(tmp / "daemon.toml"), "--log-level", "warning"], cwd=REPO,
                              stderr=open(tmp / "daemon.log", "w"))  # noqa: SIM115
    sock = tmp / "run" / "status.sock"
    bus = can.Bus(interface="udp_multicast", channel=GROUP, port=PORT)
    proc = psutil.Process(daemon.pid)
    samples: list[tuple[float, int]] = []
    sent = 0
    try:
        deadline = time.monotonic() + 30
        while True:
            with contextlib.suppress(Exception):
                st = status(sock)
                if all(b["connected"] for b in st["recorder"]["buses"].values()):
                    break
            if time.monotonic() > deadline or daemon.poll() is not None:
                raise RuntimeError(f"daemon did not start: {(tmp / 'daemon.log').read_text()}")
            time.sleep(0.2)
        duration = args.minutes * 60.0
        warmup = max(60.0, 0.1 * duration) if duration >= 300 else 0.2 * duration
        batch = max(1, args.rate // 100)  # every 10 ms
        t0 = time.monotonic()
        next_batch = next_fix = next_sample = t0
        epoch = 0
        print(f"soak: {args.rate} frames/s + 10 Hz NMEA for {args.minutes:g} min "
              f"(warm-up {warmup:.0f} s), matcher {'on' if args.matcher else 'off'}, "
              f"logs in {tmp}", flush=True)
        while (now := time.monotonic()) - t0 < duration:
            if now >= next_batch:
                for _ in range(batch):
                    bus.send(can.Message(arbitration_id=0x100 + sent % 0x80,
                                         data=struct.pack(">Q", sent), is_extended_id=False))
                    sent += 1
                next_batch += 0.01
            if now >= next_fix:
                os.write(master, "".join(s + "\r\n" for s in
                                         nmea_epoch(epoch, town_xy_to_lonlat)).encode())
                epoch += 1
                next_fix += 0.1
            if now >= next_sample:
                samples.append((now - t0, proc.memory_info().rss))
                next_sample += 2.0
                if len(samples) % 30 == 0:
                    print(f"  {now - t0:6.0f} s  RSS {samples[-1][1] / 1e6:7.1f} MB  "
                          f"sent {sent}", flush=True)
            time.sleep(max(0.0, min(next_batch, next_fix, next_sample) - time.monotonic()))
        elapsed = time.monotonic() - t0
        cpu = proc.cpu_times()
        cpu_s = cpu.user + cpu.system
        time.sleep(2.0)  # let the recorder drain
        final = status(sock)
        daemon.send_signal(signal.SIGTERM)
        exit_code = daemon.wait(timeout=60)
    finally:
        bus.shutdown()
        if daemon.poll() is None:
            daemon.kill()
        os.close(master)
        os.close(slave)

    after = [rss for t, rss in samples if t >= warmup]
    window = max(1, int(60 / 2))  # one minute of 2 s samples
    baseline = statistics.median(after[:window])
    end = statistics.median(after[-window:])
    growth = 100.0 * (end - baseline) / baseline
    (bus_st,) = final["recorder"]["buses"].values()
    result = {
        "minutes": args.minutes, "rate_frames_per_s": args.rate,
        "achieved_send_rate": round(sent / elapsed, 1), "frames_sent": sent,
        "frames_recorded": bus_st["frames"], "drops": bus_st["drops"],
        "rss_warmup_end_mb": round(baseline / 1e6, 1), "rss_end_mb": round(end / 1e6, 1),
        "rss_max_mb": round(max(after) / 1e6, 1), "rss_growth_percent": round(growth, 2),
        "files_deleted_by_retention": final["disk"]["deleted_files"],
        "files_written": len(final["recorder"]["files"]),
        "matcher": {k: final["matcher"].get(k) for k in ("state", "matched", "dropped",
                                                          "errors")},
        "daemon_cpu_percent_of_one_core": round(100 * cpu_s / elapsed, 1),
        "daemon_cpu_us_per_frame": round(1e6 * cpu_s / max(sent, 1), 1),
        "daemon_exit_code": exit_code, "target_growth_percent": 5.0,
        "pass": growth <= 5.0 and exit_code == 0,
        "cpu_load_1min": os.getloadavg()[0],
    }
    print(json.dumps(result, indent=2))
    out = REPO / "out" / "bench"
    out.mkdir(parents=True, exist_ok=True)
    (out / "soak_daemon.json").write_text(json.dumps(result, indent=2))
    if args.keep:
        print(f"kept {tmp}")
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    return result


def main(argv: list[str] | None = None) -> dict | int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.soak_daemon",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="load duration (10)")
    parser.add_argument("--rate", type=int, default=5000, help="CAN frames/s (5000)")
    parser.add_argument("--rotate-mb", type=int, default=4, help="file size limit (4 MB)")
    parser.add_argument("--quota-mb", type=int, default=16,
                        help="retention quota of the recordings (16 MB)")
    parser.add_argument("--no-matcher", dest="matcher", action="store_false",
                        help="record only (default: online matcher on the GNSS stream)")
    parser.add_argument("--keep", action="store_true", help="keep the recordings and logs")
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(argv)
    if not only_loopback():
        if shutil.which("unshare") is None:
            parser.error("needs a private network namespace (unshare -n) for CAN multicast")
        return reexec_in_netns(argv)
    return run(args)


if __name__ == "__main__":
    outcome = main()
    sys.exit(outcome if isinstance(outcome, int) else (0 if outcome["pass"] else 1))
