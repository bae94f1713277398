"""Logger throughput, loss, CPU per frame and memory, side by side with python-can's own logger.

Run: ``./dev bench logger`` or, inside a private network namespace,
``.venv/bin/python -m benchmarks.bench_logger [--duration 60] [--rate 20000]
[--ramp 20000,40000,60000 --ramp-duration 10] [--memory-duration 600] [--solo]
[--target 40000x60] [--only-target]``.
Environment variables ``TRASSE_BENCH_LOGGER_DURATION`` / ``…_RATE`` / ``…_MEMORY_DURATION``
set the same when the benchmark runner calls ``main()``.

Same traffic, same run: a sender process (:mod:`tools.bench_traffic`) puts numbered frames
on a udp_multicast bus (IPv4 239.x, private namespace only) at ``rate`` per second and this
process writes 10 Hz NMEA (GGA+RMC, DGPS) into a pseudo-terminal. Two receivers run at once:

* ``trasse record --can udp_multicast:… --nmea PTY -o FILE.mcap`` (profile: bench DBC, so mapped
  frames are also decoded to signals),
* ``python -m can.logger -i udp_multicast … -f FILE.blf`` (python-can's stock logger: explicit
  ``recv`` loop into ``BLFWriter``).

Afterwards both files are read back and every sequence number checked: lost, duplicated,
reordered. CPU per frame is the process's user+system CPU time over the frames it wrote.
``--solo`` repeats each receiver alone (the 2-core machine is shared, so together they compete
with each other and with the sender). The ramp runs short bursts at rising rates to find the
highest rate each sustains with zero loss; its ceiling is also bounded by the sender. The
target run is trasse alone at 40k frames/s for 60 s with its own defaults (the logger's
zero-loss target); every run prints the load before and after it.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from vehicle.netns import only_loopback

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
NICE: list[str] = []  # ["nice", "-n", "-10"] with --nice: same priority for every process
PROFILE_ARGS = ["--profile", str(REPO / "vehicle" / "profiles" / "bench.toml")]
GROUP = "239.74.163.31"
PORT = 43131


# --------------------------------------------------------------------------- receivers


@dataclass
class Receiver:
    name: str
    proc: subprocess.Popen
    output: Path
    lines: list[str] = field(default_factory=list)
    cpu_start: float = 0.0
    cpu_end: float = 0.0
    rss_mb: list[tuple[float, float]] = field(default_factory=list)

    def cpu(self) -> float:
        import psutil

        times = psutil.Process(self.proc.pid).cpu_times()
        return times.user + times.system


def _collect(stream, lines: list[str]) -> None:
    for line in stream:
        lines.append(line.rstrip("\n"))


def start_trasse(out: Path, tty: str, extra: list[str] | None = None,
                 can_options: str = "") -> Receiver:
    proc = subprocess.Popen(
        [*NICE, PY, "-m", "trasse", "record", "--can",
         f"udp_multicast:{GROUP},port={PORT},name=bench{can_options}", "--nmea",
         f"{tty}:115200",
         *PROFILE_ARGS, "-o", str(out), "--force",  # each run of the ramp replaces it
         "--status-interval", "1", *(extra or [])],
        cwd=REPO, stderr=subprocess.PIPE, text=True)
    rec = Receiver("trasse record (MCAP)", proc, out)
    threading.Thread(target=_collect, args=(proc.stderr, rec.lines), daemon=True).start()
    _wait(lambda: any("fr/s" in line and "fixes" in line and "DISCONNECTED" not in line
                      for line in rec.lines[-2:]), proc, rec.lines)
    return rec


def start_can_logger(out: Path) -> Receiver:
    proc = subprocess.Popen(
        [*NICE, PY, "-m", "can.logger", "-i", "udp_multicast", "-c", GROUP, "--bus-kwargs",
         f"port={PORT}", "-f", str(out)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rec = Receiver("python-can can.logger (BLF)", proc, out)
    threading.Thread(target=_collect, args=(proc.stdout, rec.lines), daemon=True).start()
    _wait(lambda: any("Can Logger" in line for line in rec.lines), proc, rec.lines)
    return rec


def _wait(ready: Callable[[], bool], proc: subprocess.Popen, lines: list[str],
          timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not ready():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError("receiver did not start:\n" + "\n".join(lines[-20:]))
        time.sleep(0.05)
    time.sleep(0.3)


def stop(rec: Receiver) -> None:
    rec.cpu_end = rec.cpu()
    rec.proc.send_signal(signal.SIGINT)
    try:
        rec.proc.wait(60)
    except subprocess.TimeoutExpired:
        rec.proc.kill()
        rec.proc.wait()


# --------------------------------------------------------------------------- reading back


def mcap_sequences(path: Path) -> tuple[list[int], int, int]:
    """Sequence numbers of the CAN frames, NMEA sentences, and the drops trasse counted
    (its ``dropped`` diagnostics: every lost frame should be one of them)."""
    from tools.bench_traffic import frame_sequence
    from vehicle.recording import read_records
    from vehicle.records import CanFrame, Diagnostic, NmeaSentence

    seqs, nmea, counted = [], 0, 0
    for record in read_records(path):
        if isinstance(record, CanFrame):
            seqs.append(frame_sequence(record.data))
        elif isinstance(record, NmeaSentence):
            nmea += 1
        elif isinstance(record, Diagnostic) and record.kind == "dropped":
            counted += int(record.detail.get("count", 0))
    return seqs, nmea, counted


def blf_sequences(path: Path) -> list[int]:
    import can

    from tools.bench_traffic import frame_sequence

    with can.BLFReader(str(path)) as reader:
        return [frame_sequence(bytes(m.data)) for m in reader if len(m.data) == 8]


def loss(seqs: list[int], sent: int) -> dict[str, int]:
    unique = set(seqs)
    return {"received": len(seqs), "lost": sent - sum(1 for q in unique if 0 <= q < sent),
            "duplicated": len(seqs) - len(unique),
            "reordered": sum(1 for a, b in itertools.pairwise(seqs) if b < a)}


# --------------------------------------------------------------------------- one run


def run(rate: float, duration: float, receivers: tuple[str, ...], workdir: Path,
        sample_memory: bool = False, trasse_rcvbuf: int | None = None) -> dict:
    """Both (or one) receivers on the same traffic; returns per-receiver numbers.

    ``trasse_rcvbuf``: the socket buffer trasse asks for (0: the kernel's default, as
    can.logger gets; None: trasse's own default)."""
    from tools.bench_traffic import nmea_epoch

    for name in ("trasse.mcap", "can_logger.blf"):
        (workdir / name).unlink(missing_ok=True)
    load_before = os.getloadavg()
    can_options = "" if trasse_rcvbuf is None else f",rcvbuf={trasse_rcvbuf}"

    master, slave = os.openpty()
    tty = os.ttyname(slave)
    os.close(slave)
    started: list[Receiver] = []
    stop_nmea = threading.Event()
    epochs = [0]

    def write_nmea() -> None:
        t0 = time.perf_counter()
        while not stop_nmea.is_set():
            i = epochs[0]
            delay = t0 + i / 10.0 - time.perf_counter()
            if delay > 0 and stop_nmea.wait(delay):
                return
            with contextlib.suppress(OSError):
                os.write(master, "".join(s + "\r\n" for s in nmea_epoch(i)).encode())
            epochs[0] = i + 1

    try:
        if "trasse" in receivers:
            started.append(start_trasse(workdir / "trasse.mcap", tty,
                                        can_options=can_options))
        if "can.logger" in receivers:
            started.append(start_can_logger(workdir / "can_logger.blf"))
        for rec in started:
            rec.cpu_start = rec.cpu()
        nmea_thread = threading.Thread(target=write_nmea, daemon=True)
        nmea_thread.start()
        # The sender stands in for the bus, which costs a real logger nothing: its own
        # session, so with Linux's autogroup scheduling it does not take its CPU from the
        # receivers' share (they stay in this one, side by side).
        sender = subprocess.Popen(
            [*NICE, PY, "-m", "tools.bench_traffic", "--can", f"udp_multicast:{GROUP},port={PORT}",
             "--rate", str(rate), "--duration", str(duration)],
            cwd=REPO, stdout=subprocess.PIPE, text=True, start_new_session=True)
        t0 = time.monotonic()
        while sender.poll() is None:
            time.sleep(1.0)
            if sample_memory:
                import psutil

                for rec in started:
                    rec.rss_mb.append((time.monotonic() - t0,
                                       psutil.Process(rec.proc.pid).memory_info().rss / 2**20))
        sent = json.loads(sender.stdout.read())
        time.sleep(1.5)  # let the receivers drain their sockets
        stop_nmea.set()
        nmea_thread.join(5)
        for rec in started:
            stop(rec)
    finally:
        for rec in started:
            if rec.proc.poll() is None:
                rec.proc.kill()
        os.close(master)
    achieved = sent["frames"] / max(1e-9, sent["t_last"] - sent["t_first"])
    out: dict = {"rate": rate, "duration_s": duration, "sent": sent["frames"],
                 "achieved_rate": round(achieved), "nmea_epochs": epochs[0],
                 "sender_behind_max": sent.get("behind_max"),
                 "sender_cpu_s": sent.get("sender_cpu_s"),
                 "load_before": load_before, "load_after": os.getloadavg(), "receivers": {}}
    for rec in started:
        counted = None
        if rec.name.startswith("trasse"):
            seqs, nmea, counted = mcap_sequences(rec.output)
        else:
            seqs, nmea = blf_sequences(rec.output), None
        cpu = rec.cpu_end - rec.cpu_start
        entry = {**loss(seqs, sent["frames"]), "cpu_s": round(cpu, 2),
                 "cpu_us_per_frame": round(cpu / max(1, len(seqs)) * 1e6, 2),
                 "file_mb": round(rec.output.stat().st_size / 2**20, 2)}
        if nmea is not None:
            entry["nmea_sentences"] = nmea
        if counted is not None:
            entry["drops_counted"] = counted
        if rec.rss_mb:
            rss = [m for _t, m in rec.rss_mb]
            entry["rss_mb"] = {"first": round(rss[0], 1), "last": round(rss[-1], 1),
                               "max": round(max(rss), 1),
                               "series": [(round(t), round(m, 1)) for t, m in rec.rss_mb[::30]]}
        out["receivers"][rec.name] = entry
    return out


def _print_run(title: str, result: dict) -> None:
    load = "/".join(f"{x:.2f}" for x in result["load_before"][:1] + result["load_after"][:1])
    print(f"  {title}: {result['sent']} frames sent at {result['achieved_rate']}/s "
          f"(asked {result['rate']:.0f}/s, sender at most {result['sender_behind_max']} "
          f"frames behind, {result['sender_cpu_s']} s CPU) for {result['duration_s']:g} s, "
          f"{result['nmea_epochs']} NMEA epochs; load {load} (before/after)")
    for name, r in result["receivers"].items():
        extra = f", NMEA sentences {r['nmea_sentences']}" if "nmea_sentences" in r else ""
        if "drops_counted" in r:
            extra += f", drops counted {r['drops_counted']}"
        mem = f", RSS {r['rss_mb']['first']}→{r['rss_mb']['last']} MB (max " \
              f"{r['rss_mb']['max']})" if "rss_mb" in r else ""
        print(f"    {name:30} lost {r['lost']:6d} dup {r['duplicated']} reordered "
              f"{r['reordered']}  CPU {r['cpu_s']:6.2f} s = {r['cpu_us_per_frame']:6.2f} µs/frame"
              f"  file {r['file_mb']} MB{extra}{mem}")
        if "rss_mb" in r and result["duration_s"] > 120:
            print("      RSS MB every 30 s: " + " ".join(f"{m:g}" for _t, m in
                                                       r["rss_mb"]["series"]))


def target_run(rate: float, duration: float, work: Path) -> dict:
    """The logger's target: trasse alone (its default 8 MiB socket buffer, bench DBC signals,
    10 Hz NMEA) at ``rate`` for ``duration`` s; every lost frame must also be a counted drop."""
    result = run(rate, duration, ("trasse",), work)
    _print_run(f"target: trasse alone, {rate:.0f}/s for {duration:g} s", result)
    r = result["receivers"]["trasse record (MCAP)"]
    print(f"  target {rate / 1000:g}k fr/s for {duration:g} s: sent at "
          f"{result['achieved_rate']}/s, lost {r['lost']} of {result['sent']} "
          f"({r['drops_counted']} counted), CPU {r['cpu_us_per_frame']} µs/frame")
    return result


def _target(text: str) -> tuple[float, float]:
    rate, _, seconds = text.partition("x")
    return float(rate), float(seconds or 60)


def main(argv: list[str] | None = None) -> dict:
    env = os.environ.get
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rate", type=float, default=float(env("TRASSE_BENCH_LOGGER_RATE",
                                                                "20000")))
    parser.add_argument("--duration", type=float,
                        default=float(env("TRASSE_BENCH_LOGGER_DURATION", "60")))
    parser.add_argument("--ramp", default="20000,30000,40000,60000",
                        help="comma-separated rates for the sustainable-rate search ('' = skip)")
    parser.add_argument("--ramp-duration", type=float, default=10.0)
    parser.add_argument("--memory-duration", type=float,
                        default=float(env("TRASSE_BENCH_LOGGER_MEMORY_DURATION", "0")),
                        help="seconds of the resident-memory run (0 = skip; 600 on demand)")
    parser.add_argument("--solo", action="store_true", help="also run each receiver alone")
    parser.add_argument("--equal-buffer", default="10000,20000,30000,40000",
                        help="rates at which both run with the kernel's default 208 KiB "
                             "socket buffer, for loss side by side ('' = skip)")
    parser.add_argument("--equal-duration", type=float, default=20.0)
    parser.add_argument("--target", default="40000x60",
                        help="RATExSECONDS: trasse alone at its own default buffer, signals "
                             "on, for the zero-loss target ('' = skip)")
    parser.add_argument("--only-target", action="store_true",
                        help="run nothing but the --target run")
    parser.add_argument("--no-profile", action="store_true",
                        help="record without a vehicle profile (no /can/<bus>/signals)")
    parser.add_argument("--nice", type=int, default=int(env("TRASSE_BENCH_LOGGER_NICE", "0")),
                        help="run sender and both receivers at this nice value (negative "
                             "needs root): on a shared machine the scheduler decides loss")
    args = parser.parse_args([] if argv is None else argv)
    NICE[:] = ["nice", "-n", str(args.nice)] if args.nice else []
    if args.no_profile:
        PROFILE_ARGS.clear()
    if not only_loopback():
        print("bench_logger: needs a private network namespace (./dev bench logger); skipped")
        return {"skipped": "not in a private network namespace"}
    print(f"  load average before: {os.getloadavg()}, {os.cpu_count()} CPUs, nice "
          f"{args.nice}")
    results: dict = {"load_before": os.getloadavg()}
    work = Path(tempfile.mkdtemp(prefix="bench_logger_"))
    try:
        if args.only_target:
            results["target"] = target_run(*_target(args.target), work)
            results["load_after"] = os.getloadavg()
            return results
        both = ("trasse", "can.logger")
        results["sustained"] = run(args.rate, args.duration, both, work, sample_memory=True)
        _print_run("sustained, both at once", results["sustained"])
        if args.solo:
            for who in both:
                results[f"solo_{who}"] = run(args.rate, args.duration, (who,), work)
                _print_run(f"{who} alone", results[f"solo_{who}"])
        equal = [float(r) for r in args.equal_buffer.split(",") if r.strip()]
        if equal:
            results["equal_buffer"] = []
            for rate in equal:
                r = run(rate, args.equal_duration, both, work, trasse_rcvbuf=0)
                results["equal_buffer"].append(r)
                _print_run(f"both at the kernel's default socket buffer, {rate:.0f}/s", r)
        ramp = [float(r) for r in args.ramp.split(",") if r.strip()]
        if ramp:
            results["ramp"] = []
            for rate in ramp:
                r = run(rate, args.ramp_duration, both, work)
                results["ramp"].append(r)
                _print_run(f"ramp {rate:.0f}/s", r)
            best = {}
            for name in results["sustained"]["receivers"]:
                ok = [r["achieved_rate"] for r in results["ramp"]
                      if r["receivers"][name]["lost"] == 0]
                best[name] = max(ok, default=0)
            results["sustainable_rate"] = best
            names = list(best)
            print("  highest rate with zero loss: " + ", ".join(
                f"{n} {v}/s" for n, v in best.items()))
            if len(names) == 2 and best[names[1]]:
                print(f"  ratio trasse / can.logger: {best[names[0]] / best[names[1]]:.2f} "
                      f"(the sender's own ceiling bounds both)")
        s = results["sustained"]["receivers"]
        names = list(s)
        if len(names) == 2:
            a, b = s[names[0]]["cpu_us_per_frame"], s[names[1]]["cpu_us_per_frame"]
            print(f"  CPU per frame: trasse {a} µs (MCAP + signals + NMEA), can.logger {b} µs "
                  f"(BLF); ratio {a / b:.2f}; single-core ceilings ≈ {1e6 / a:,.0f} and "
                  f"{1e6 / b:,.0f} frames/s")
        if args.target:
            results["target"] = target_run(*_target(args.target), work)
        if args.memory_duration:
            results["memory"] = run(args.rate, args.memory_duration, ("trasse",), work,
                                    sample_memory=True)
            _print_run(f"memory run {args.memory_duration:g} s", results["memory"])
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"  load average after: {os.getloadavg()}")
    results["load_after"] = os.getloadavg()
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
