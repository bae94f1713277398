"""`trasse demo`: the whole appliance once, end to end, on bundled data.

simulate → live bench → record → replay → match → report, with the real parts a user would run:
the synthetic town goes through the real OSM loader; the simulated car's CAN frames go onto a
python-can bus and its NMEA onto a pseudo-terminal in real time; ``trasse record`` (a separate
process) captures both into MCAP; ``trasse match`` replays the recording through the matcher;
``trasse eval --quick`` writes the accuracy report. Each step says what it did and how long it
took, and the demo fails loudly if the recording lost a frame.

The bench bus is ``udp_multicast`` on an IPv4 group: run the demo through ``./dev demo``, which
puts it in a private network namespace so that no packet leaves the machine.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

from vehicle.errors import TrasseError, UsageError
from vehicle.safe_output import atomic_path

DEFAULT_OUT = Path("out") / "demo"
DEFAULT_GROUP = "239.74.163.9"
MARKER = ".trasse-demo"  # this folder is a demo's: its files may be replaced
DEMO_FILES = {MARKER, "town.osm", "drive.mcap", "drive.matched.csv", "bench.mcap",
              "matched.mcap", "matched.csv", "matched.geojson", "route.txt", "report"}


EXAMPLES = """\
Each step prints one line on stdout with the time since the start; the live bench drive shows
a progress bar on a terminal (not with -q). Run it through ./dev demo, which provides the
private network namespace the bench bus needs.

examples:
  trasse demo                                        # out/demo, 90 s live drive, report
  trasse demo --duration 20 --no-report -o /tmp/demo
  trasse demo --scenario gyro-wheel --seed 4 -o out/demo-gyro
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EXAMPLES
    parser.add_argument("-o", "--output", type=Path, default=DEFAULT_OUT, metavar="DIR",
                        help=f"folder for every file the demo writes (default {DEFAULT_OUT})")
    parser.add_argument("--out", type=Path, dest="output", default=argparse.SUPPRESS,
                        help=argparse.SUPPRESS)  # the old spelling, for scripts
    parser.add_argument("--scenario", default="city",
                        help="simulator scenario for the bench drive (default city: wheel "
                             "pulses, gyro and DGPS, all with cheap-sensor errors)")
    parser.add_argument("--seed", type=int, default=1, help="simulation seed (default 1)")
    parser.add_argument("--duration", type=float, default=90.0,
                        help="length of the live bench drive in seconds, recorded in real "
                             "time (default 90)")
    parser.add_argument("--can", default=f"udp_multicast:{DEFAULT_GROUP}",
                        help="bench CAN bus shared by simulator and recorder (default "
                             f"udp_multicast:{DEFAULT_GROUP}; only inside a private network "
                             "namespace, as ./dev demo arranges)")
    parser.add_argument("--no-report", action="store_true",
                        help="skip the evaluation report (trasse eval --quick)")
    parser.add_argument("--force", action="store_true",
                        help="write into an -o folder that holds other files than an "
                             "earlier demo's (its files of the demo's names are replaced)")


def _trasse(*args: str) -> list[str]:
    return [sys.executable, "-m", "trasse", *args]


class _Steps:
    def __init__(self, quiet: bool = False) -> None:
        self.t0 = time.perf_counter()
        self.quiet = quiet

    def say(self, step: str, text: str) -> None:
        if not self.quiet or step == "done":
            print(f"[{time.perf_counter() - self.t0:6.1f} s] {step:<8} {text}", flush=True)

    def check(self, cmd: list[str], step: str) -> str:
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise TrasseError(f"{step}: `{' '.join(cmd[2:])}` failed:\n{proc.stderr.strip()}")
        return proc.stdout + proc.stderr


def _count_recorded(path: Path) -> Counter[str]:
    from vehicle import layout
    from vehicle.recording import ReadReport, iter_raw

    report = ReadReport(str(path))
    counts = Counter(layout.topic_kind(channel.topic) for channel, _ in iter_raw(path, report))
    if report.error:
        raise TrasseError(f"record: {path} is damaged: {report.error}")
    return counts


def _bench(args: argparse.Namespace, steps: _Steps, town: Path, bench: Path) -> None:
    """Drive the simulated car live and record it with a separate `trasse record`."""

    from matcher.roadmap import load_map
    from vehicle.can_spec import open_bus, parse_can_spec
    from vehicle.profile import load_profile
    from vehicle.progress import progress  # tqdm: not for --help
    from vehicle.simulator.live import PtyPort, run_live
    from vehicle.simulator.simulate import simulate

    profile = load_profile()
    sim = simulate(load_map(town), args.scenario, seed=args.seed, duration_s=args.duration,
                   profile=profile, start_ns=time.time_ns())
    spec = parse_can_spec(args.can)
    port = PtyPort()
    try:
        bus = open_bus(spec)
    except TrasseError as exc:
        port.close()
        raise TrasseError(f"--can {args.can}: {exc} (run through ./dev demo, which provides "
                          "a private network namespace)") from None
    recorder = subprocess.Popen(
        _trasse("record", "--can", f"{args.can},name=chassis", "--nmea",
                f"{port.path}:{profile.gnss.baud}", "--profile", str(profile.path),
                "-o", str(bench), "--force", "--status-interval", "0"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(2.0)  # let the recorder open the bus and the port before the car drives
        if recorder.poll() is not None:
            raise TrasseError(f"record: exited early:\n{recorder.stderr.read().strip()}")
        steps.say("bench", f"driving {args.duration:g} s live: CAN on {args.can}, NMEA on "
                           f"{port.path}, recorded by `trasse record` (pid {recorder.pid})")
        with progress(args.duration, "bench drive", unit="s", quiet=args.quiet) as bar:
            started = time.perf_counter()
            stop = bar.follow(lambda: min(time.perf_counter() - started, args.duration))
            try:
                stats = run_live(sim.records(), bus=bus, nmea_port=port, rate=1.0)
            finally:
                stop()
        time.sleep(1.0)  # the last frames are in flight
    finally:
        recorder.send_signal(signal.SIGINT)
        try:
            _, err = recorder.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            recorder.kill()
            _, err = recorder.communicate()
        bus.shutdown()
        port.close()
    if recorder.returncode != 0:
        raise TrasseError(f"record: exit status {recorder.returncode}:\n{err.strip()}")
    counts = _count_recorded(bench)
    steps.say("record", f"{bench}: {counts['can']} of {stats.can_frames} CAN frames, "
                        f"{counts['nmea']} of {stats.nmea_sentences} NMEA sentences, "
                        f"{counts['fix']} fixes, {counts['diagnostic']} diagnostics; "
                        f"sender at most {stats.late_s * 1000:.1f} ms late")
    lost_can = stats.can_frames - counts["can"]
    lost_nmea = stats.nmea_sentences - counts["nmea"]
    if lost_can or lost_nmea:
        raise TrasseError(f"record: lost {lost_can} CAN frames and {lost_nmea} NMEA sentences")


def run(args: argparse.Namespace) -> int:
    from vehicle.netns import refuse_multicast_off_loopback
    from vehicle.town import write_town

    refuse_multicast_off_loopback(args.can.partition(":")[0], f"--can {args.can}")
    out: Path = args.output
    _claim_folder(out, args.force)
    steps = _Steps(args.quiet)
    town = out / "town.osm"
    with atomic_path(town, what="town map") as tmp:
        write_town(tmp)
    steps.say("town", f"{town}: synthetic town with every hard case (OSM XML)")

    drive = out / "drive.mcap"
    steps.check(_trasse("simulate", "--map", str(town), "--scenario", args.scenario,
                        "--seed", str(args.seed), "--duration", str(args.duration),
                        "-o", str(drive), "--force"), "simulate")
    steps.say("simulate", f"{drive}: the same drive offline, with /truth/pose and /truth/route")

    bench = out / "bench.mcap"
    _bench(args, steps, town, bench)

    csv, geojson, route = out / "matched.csv", out / "matched.geojson", out / "route.txt"
    matched = out / "matched.mcap"
    summary = steps.check(_trasse("match", str(bench), "--map", str(town), "-o", str(matched),
                                  "--csv", str(csv), "--geojson", str(geojson),
                                  "--route-out", str(route), "--force"), "match")
    steps.say("match", summary.strip().splitlines()[-1] if summary.strip() else str(csv))
    _accuracy(steps, drive, town)

    if not args.no_report:
        report = out / "report"
        steps.check(_trasse("eval", "--quick", "-o", str(report)), "report")
        steps.say("report", f"{report / 'report.md'}")
    steps.say("done", f"everything is in {out}{os.sep}")
    return 0


def _claim_folder(out: Path, force: bool) -> None:
    """The demo replaces its own files (a marker says the folder is a demo's), never a
    folder of other files without ``--force``."""
    marker = out / MARKER
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: -o/--output must be a folder, and this is a file")
    foreign = out.is_dir() and not marker.exists() and any(
        entry.name not in DEMO_FILES for entry in out.iterdir())  # an earlier demo's are fine
    if foreign and not force:
        raise UsageError(f"{out}: the folder holds files the demo did not write; give an "
                         "empty or new -o folder, or pass --force to write into it")
    try:
        out.mkdir(parents=True, exist_ok=True)
        marker.write_text("written by `trasse demo`; its files here are replaced on the "
                          "next run\n")
    except OSError as exc:
        raise TrasseError(f"{out}: cannot write the demo folder: {exc.strerror or exc}"
                          ) from None


def _accuracy(steps: _Steps, drive: Path, town: Path) -> None:
    """Match the offline copy of the drive and compare it with its ground truth."""
    import csv

    import numpy as np

    from matcher.evaluation.metrics import track_errors
    from vehicle.recording import read_records
    from vehicle.records import TruthPose

    out = drive.with_suffix(".matched.csv")
    steps.check(_trasse("match", str(drive), "--map", str(town), "--csv", str(out), "-q"),
                "match")
    truth = [r for r in read_records(drive) if isinstance(r, TruthPose)]
    with out.open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["decided"] in ("1", "True", "true")]
    if not rows:
        steps.say("truth", f"offline match of {drive.name}: no decided epoch to compare")
        return
    err = track_errors([p.t_ns for p in truth], [p.lat for p in truth], [p.lon for p in truth],
                       [p.heading_deg for p in truth], [int(r["t_ns"]) for r in rows],
                       [float(r["lat"]) for r in rows], [float(r["lon"]) for r in rows])
    along, cross = err.along(), err.cross()
    steps.say("truth", f"offline match of {drive.name} vs its truth, {len(rows)} decided epochs: "
                       f"along-track RMS {along.rms:.2f} m, cross-track RMS {cross.rms:.2f} m, "
                       f"horizontal p95 {float(np.nanpercentile(err.horizontal_m, 95)):.2f} m (the "
                       "match is on the centreline, the car in its lane)")
