"""trasse against its peers at their own jobs: every row of the comparison table, one command.

Run: ``./dev bench compare [--runs 3] [--quick] [--out FILE.json] [--baseline FILE.json]``
(inside the private network namespace ``./dev`` makes: the recorders need udp_multicast).

Rows (trasse vs peer, on the same data, measured in the same run and interleaved: each run
measures every row once, trasse and peer back to back in alternating order):

* record: ``trasse record`` (bench DBC: signals decoded) and ``python -m can.logger`` to BLF on
  one udp_multicast sender at once, both at the kernel's default 208 KiB socket buffer; CPU
  per frame at 20k frames/s, frames lost at 10/20/30/40k frames/s. Once per command: 40k
  frames/s for 60 s (``--quick``: 20 s) with trasse's own large buffer (its default), both
  at once and then each alone (the logger's zero-loss target).
* read: every message of the comma2k19 RAV4 segment imported, as records
  (``replay.reader.iter_batches``: a ``CanFrame`` per frame) and as columns
  (``iter_column_batches``: CAN as numpy arrays, the matcher's path), vs python-can's
  ``LogReader`` on the same frames as BLF (a ``can.Message`` per frame), in this process.
* replay: ``trasse replay --max --to null`` vs a ``can.LogReader`` loop over the BLF, each a
  fresh process (wall time).
* export: ``trasse export candump`` / ``export blf`` vs ``can.logconvert`` BLF→candump and
  ASC→BLF (fresh processes, wall time).
* match: ``trasse match`` of a simulated 600 s town drive as a fresh process, real-time
  factor at 1 Hz and 10 Hz GNSS (no peer), with trasse's bytecode kept as an install has it
  (start-up alone: ``benchmarks/bench_startup.py``).
* kubicka: GNSS-only matching of the Kubicka tracks: trasse's engine vs FMM (fastmm, tuned),
  through the evaluation's runners and scoring, matching time only (trasse's map load and
  index, FMM's network and UBODT build are timed apart and given in the note). Once per
  command.

Each value is reported as best and median over the runs; the load average before and after.
The JSON (``benchmarks/results/compare-<date>.json`` or ``--out``) holds every run's values;
``--baseline`` prints each row's change against an earlier JSON.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
COMMA = DATA / "comma2k19" / "rav4_2018-08-02_segment40"
PY = sys.executable
RATES = (10_000, 20_000, 30_000, 40_000)


# --------------------------------------------------------------------------- helpers


def _wall(cmd: list[str], env: dict[str, str] | None = None) -> float:
    """Wall time of a fresh process (its output discarded); raises if it fails."""
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if done.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed: {done.stderr.strip()[-500:]}")
    return wall


def _trasse(*args: str) -> list[str]:
    return [PY, "-m", "trasse", *args]


def _pair(first_trasse: bool, trasse: Callable[[], float], peer: Callable[[], float]
          ) -> tuple[float, float]:
    """Both measurements, in alternating order from run to run."""
    if first_trasse:
        a = trasse()
        return a, peer()
    b = peer()
    return trasse(), b


class Rows:
    """Every run's values: row name -> {"trasse": [...], "peer": [...]} plus how to read it."""

    def __init__(self) -> None:
        self.values: dict[str, dict[str, list[float]]] = {}
        self.meta: dict[str, dict[str, str]] = {}

    def add(self, row: str, trasse: float | None, peer: float | None, unit: str,
            better: str, note: str = "") -> None:
        entry = self.values.setdefault(row, {"trasse": [], "peer": []})
        if trasse is not None:
            entry["trasse"].append(trasse)
        if peer is not None:
            entry["peer"].append(peer)
        self.meta[row] = {"unit": unit, "better": better, "note": note}

    def summary(self) -> dict[str, dict]:
        out = {}
        for row, entry in self.values.items():
            better = self.meta[row]["better"]
            pick = min if better == "lower" else max
            s: dict = dict(self.meta[row])
            for who in ("trasse", "peer"):
                vals = entry[who]
                if vals:
                    s[who] = {"best": pick(vals), "median": statistics.median(vals),
                              "runs": vals}
            if "trasse" in s and "peer" in s:
                t, p = s["trasse"]["median"], s["peer"]["median"]
                # ratio > 1: trasse is better (faster, fewer losses) by that factor; None
                # where a zero leaves no ratio (the table then says who is at zero)
                num, den = (p, t) if better == "lower" else (t, p)
                s["advantage"] = num / den if den else None
            out[row] = s
        return out


# --------------------------------------------------------------------------- rows


def record_rows(rows: Rows, work: Path, duration: float) -> None:
    """CPU per frame and loss at each rate, both recorders at the kernel's default buffer."""
    from benchmarks import bench_logger

    for rate in RATES:
        result = bench_logger.run(rate, duration, ("trasse", "can.logger"), work,
                                  trasse_rcvbuf=0)
        r = result["receivers"]
        t, p = r["trasse record (MCAP)"], r["python-can can.logger (BLF)"]
        sent = result["sent"]
        rows.add(f"record: lost at {rate // 1000}k fr/s, 208 KiB buffer", 100 * t["lost"] / sent,
                 100 * p["lost"] / sent, "%", "lower",
                 "both at once on one sender; trasse with signal decoding")
        rows.add(f"record: trasse's lost frames it counted, {rate // 1000}k fr/s",
                 100 * t["drops_counted"] / t["lost"] if t["lost"] else 100.0, None, "%",
                 "higher", "its kernel drop counter as /diagnostics; 100 % = nothing silent")
        rows.add(f"record: CPU per frame at {rate // 1000}k fr/s", t["cpu_us_per_frame"],
                 p["cpu_us_per_frame"], "µs", "lower",
                 "user+system CPU / frames written; trasse with signals and 10 Hz NMEA")


def soak_row(rows: Rows, work: Path, duration: float) -> None:
    from benchmarks import bench_logger

    result = bench_logger.run(40_000, duration, ("trasse", "can.logger"), work)
    r = result["receivers"]
    t, p = r["trasse record (MCAP)"], r["python-can can.logger (BLF)"]
    rows.add(f"record: lost at 40k fr/s for {duration:g} s, own buffers", t["lost"], p["lost"],
             "frames", "lower", f"trasse's default 8 MiB buffer, can.logger the kernel's; "
             f"sent {result['sent']} at {result['achieved_rate']}/s; trasse counted "
             f"{t['drops_counted']} drops")
    # the logger's target: each alone, at its own default buffer, trasse decoding signals
    alone = {who: bench_logger.run(40_000, duration, (who,), work)
             for who in ("trasse", "can.logger")}
    t = alone["trasse"]["receivers"]["trasse record (MCAP)"]
    p = alone["can.logger"]["receivers"]["python-can can.logger (BLF)"]
    rows.add(f"record: lost at 40k fr/s for {duration:g} s, each alone", t["lost"], p["lost"],
             "frames", "lower", f"sent at {alone['trasse']['achieved_rate']}/s and "
             f"{alone['can.logger']['achieved_rate']}/s; trasse counted {t['drops_counted']} "
             f"drops; load {alone['trasse']['load_before'][0]:.2f} before trasse's run")


def prepare_files(work: Path) -> dict[str, Path]:
    """The comma2k19 segment as MCAP, and its CAN frames as BLF and ASC (trasse's export)."""
    files = {"mcap": work / "c2k.mcap", "blf": work / "c2k.blf", "asc": work / "c2k.asc"}
    _wall(_trasse("import", "comma2k19", str(COMMA), "-o", str(files["mcap"])))
    _wall(_trasse("export", "blf", "-o", str(files["blf"]), str(files["mcap"])))
    _wall(_trasse("export", "asc", "-o", str(files["asc"]), str(files["mcap"])))
    return files


def _read_trasse(path: Path, columns: bool = False) -> tuple[int, float]:
    from replay.reader import iter_batches, iter_column_batches

    read = iter_column_batches if columns else iter_batches
    t0 = time.perf_counter()
    n = sum(len(batch) for batch in read(path))
    return n, time.perf_counter() - t0


def _read_peer(path: Path) -> tuple[int, float]:
    import can

    t0 = time.perf_counter()
    n = 0
    for _msg in can.LogReader(str(path)):
        n += 1
    return n, time.perf_counter() - t0


def read_rows(rows: Rows, files: dict[str, Path], first_trasse: bool) -> None:
    counts: dict[str, int] = {}

    def trasse() -> float:
        n, s = _read_trasse(files["mcap"])
        counts["trasse"] = n
        return n / s

    def peer() -> float:
        n, s = _read_peer(files["blf"])
        counts["peer"] = n
        return n / s

    t, p = _pair(first_trasse, trasse, peer)
    rows.add("read: all messages decoded", t, p, "msg/s", "higher",
             f"comma2k19 RAV4 segment: {counts['trasse']} messages (MCAP) vs "
             f"{counts['peer']} frames (BLF), in this process")

    def columns() -> float:
        n, s = _read_trasse(files["mcap"], columns=True)
        return n / s

    t, p = _pair(not first_trasse, columns, peer)
    rows.add("read: all messages, CAN as columns", t, p, "msg/s", "higher",
             "iter_column_batches (no object per CAN frame) vs the same BLF LogReader")


def replay_rows(rows: Rows, files: dict[str, Path], work: Path, first_trasse: bool) -> None:
    loop = ("import can, sys\nn = 0\nfor m in can.LogReader(sys.argv[1]):\n    n += 1\n")
    t, p = _pair(first_trasse,
                 lambda: _wall(_trasse("replay", "--max", "--to", "null", str(files["mcap"]))),
                 lambda: _wall([PY, "-c", loop, str(files["blf"])]))
    rows.add("replay: --max --to null as a command", t, p, "s", "lower",
             "peer: a can.LogReader loop over the BLF, fresh process")

    def fresh(path: Path) -> Path:
        if path.exists():
            path.unlink()
        return path

    t, p = _pair(not first_trasse,
                 lambda: _wall(_trasse("export", "candump", "-o",
                                       str(fresh(work / "out.log")), str(files["mcap"]))),
                 lambda: _wall([PY, "-m", "can.logconvert", str(files["blf"]),
                                str(fresh(work / "peer.log"))]))
    rows.add("export candump", t, p, "s", "lower", "peer: can.logconvert BLF → candump")
    t, p = _pair(first_trasse,
                 lambda: _wall(_trasse("export", "blf", "-o", str(fresh(work / "out.blf")),
                                       str(files["mcap"]))),
                 lambda: _wall([PY, "-m", "can.logconvert", str(files["asc"]),
                                str(fresh(work / "peer.blf"))]))
    rows.add("export blf", t, p, "s", "lower", "peer: can.logconvert ASC → BLF")


def prepare_drives(work: Path) -> dict[str, tuple[Path, Path, float]]:
    from benchmarks.matcher_drives import DriveCache, DriveCase

    cache = DriveCache(work)
    town = cache.town_path()
    out = {}
    for hz in (1.0, 10.0):
        case = DriveCase("town", town, 0, 600.0, gnss_rate_hz=hz)
        out[f"{hz:g} Hz"] = (cache.recording(case), town, 600.0)
    return out


def match_rows(rows: Rows, drives: dict[str, tuple[Path, Path, float]]) -> None:
    """``trasse match`` as a user starts it: with trasse's modules compiled once (kept in a
    private cache beside the drives, warmed by an untimed run), not compiled again in every
    process as where ``PYTHONDONTWRITEBYTECODE`` is set."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    for label, (path, town, span) in drives.items():
        env["PYTHONPYCACHEPREFIX"] = str(path.parent / "pycache")
        cmd = _trasse("match", "--map", str(town), "--quiet", str(path))
        if not (path.parent / "pycache").is_dir():
            _wall(cmd, env)
        wall = _wall(cmd, env)
        rows.add(f"match: fresh-process real-time factor, {label} GNSS", span / wall, None,
                 "× real time", "higher", "simulated 600 s town drive, 50 Hz wheel pulses")


def kubicka_rows(rows: Rows, tracks: int | None, work: Path) -> None:
    """trasse's engine vs tuned FMM on the same Kubicka tracks through the evaluation's runners
    and scoring (:mod:`matcher.evaluation.kubicka`, :func:`matcher.evaluation.peers.run_fastmm`
    with :data:`~matcher.evaluation.peers.FASTMM_SETTINGS`), back to back per track in
    alternating order, matching time only: each one's one-time preparation (trasse's map
    load and index, FMM's network and UBODT) is given in the note."""
    from matcher.evaluation.kubicka import list_tracks, load_track, run_trasse, summarize_kubicka
    from matcher.evaluation.peers import FASTMM_SETTINGS, run_fastmm

    root = DATA / "kubicka"
    names = list_tracks(root)[:tracks]
    cache = work / "ubodt"
    cache.mkdir(exist_ok=True)
    runners: list[tuple[str, Callable]] = [
        ("trasse", lambda tr: run_trasse(tr, root)),
        ("FMM", lambda tr: run_fastmm(tr, cache_dir=cache))]
    out: list[dict] = []
    for i, name in enumerate(names):
        track = load_track(name, root)
        for label, run in runners[::-1] if i % 2 else runners:
            out.append({**run(track).as_dict(), "matcher": label})
    s = summarize_kubicka(out)
    me, fmm = s["trasse"], s["FMM"]
    tuned = ", ".join(f"{k} {v:g}" for k, v in FASTMM_SETTINGS.items())
    note = (f"{len(names)} tracks, {me['points']} fixes; FMM tuned ({tuned}); one-time "
            f"preparation, not in the fixes/s: trasse map load + index {me['prepare_s']:.1f} s, "
            f"FMM network + UBODT {fmm['prepare_s']:.1f} s in all")
    rows.add("kubicka: GNSS-only fixes/s, matching only", me["match_points_per_s"],
             fmm["match_points_per_s"], "fixes/s", "higher", note)
    rows.add("kubicka: pooled route accuracy", 100 * me["pooled_accuracy"],
             100 * fmm["pooled_accuracy"], "%", "higher", note)


# --------------------------------------------------------------------------- output


def _fmt(v: float | None) -> str:
    if v is None:
        return "—"
    if abs(v) >= 1000:
        return f"{v:,.0f}"
    if abs(v) >= 10:
        return f"{v:.1f}"
    return f"{v:.3g}" if v else "0"


def print_table(summary: dict[str, dict]) -> None:
    print(f"| {'row':52} | trasse best / median | peer best / median | advantage |")
    print(f"|{'-' * 54}|{'-' * 22}|{'-' * 20}|{'-' * 11}|")
    for row, s in summary.items():
        cells = []
        for who in ("trasse", "peer"):
            if who in s:
                cells.append(f"{_fmt(s[who]['best'])} / {_fmt(s[who]['median'])} {s['unit']}")
            else:
                cells.append("—")
        adv = s.get("advantage")
        if adv is not None:
            text = f"{adv:.2f}×"
        elif "trasse" in s and "peer" in s:
            text = "both 0" if s["trasse"]["median"] == s["peer"]["median"] else (
                "trasse 0" if s["trasse"]["median"] == 0 else "peer 0")
        else:
            text = "—"
        print(f"| {row:52} | {cells[0]:20} | {cells[1]:18} | {text:9} |")
    print("advantage: the peer's median over trasse's for lower-is-better rows, trasse's over "
          "the peer's otherwise (> 1: trasse is better)")


def print_deltas(summary: dict[str, dict], baseline: dict) -> None:
    old = baseline.get("summary", {})
    print(f"Against {baseline.get('date', '?')} (medians):")
    for row, s in summary.items():
        before = old.get(row)
        if not before:
            print(f"  {row}: new row")
            continue
        parts = []
        for who in ("trasse", "peer"):
            if who in s and who in before:
                a, b = before[who]["median"], s[who]["median"]
                change = f"{100 * (b - a) / a:+.1f} %" if a else "n/a"
                parts.append(f"{who} {_fmt(a)} → {_fmt(b)} {s['unit']} ({change})")
        print(f"  {row}: " + "; ".join(parts))


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="./dev bench compare", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=3, help="interleaved runs (default 3)")
    parser.add_argument("--quick", action="store_true",
                        help="short record runs (8 s), 20 s soak, 5 Kubicka tracks")
    parser.add_argument("--record-duration", type=float, help="seconds per record run "
                        "(default 20, --quick 8)")
    parser.add_argument("--kubicka-tracks", type=int, help="tracks (default all, --quick 5)")
    parser.add_argument("--skip", nargs="*", default=[],
                        choices=["record", "soak", "read", "replay", "match", "kubicka"])
    parser.add_argument("--out", type=Path, help="JSON to write (default "
                        "benchmarks/results/compare-<date>.json)")
    parser.add_argument("--baseline", type=Path, help="an earlier JSON: print the changes")
    args = parser.parse_args(argv)
    from vehicle.netns import only_loopback

    baseline = json.loads(args.baseline.read_text()) if args.baseline else None
    skip = set(args.skip)
    if not only_loopback() and not {"record", "soak"} <= skip:
        print("compare: the record rows need a private network namespace (./dev bench "
              "compare); skipping them")
        skip |= {"record", "soak"}
    if not COMMA.is_dir():
        print(f"compare: {COMMA} is absent; skipping the read/replay/export rows")
        skip |= {"read", "replay"}
    if not (DATA / "kubicka").is_dir():
        skip.add("kubicka")
    duration = args.record_duration or (8.0 if args.quick else 20.0)
    load_before = os.getloadavg()
    print(f"load average before: {load_before[0]:.2f} {load_before[1]:.2f} "
          f"{load_before[2]:.2f} on {os.cpu_count()} CPUs; {args.runs} interleaved runs")
    rows = Rows()
    work = Path(tempfile.mkdtemp(prefix="bench_compare_"))
    t_start = time.perf_counter()
    try:
        files = prepare_files(work) if skip.isdisjoint({"read", "replay"}) else {}
        drives = prepare_drives(work) if "match" not in skip else {}
        for run in range(args.runs):
            first = run % 2 == 0
            print(f"run {run + 1}/{args.runs} (load {os.getloadavg()[0]:.2f})", flush=True)
            if "record" not in skip:
                record_rows(rows, work, duration)
            if "read" not in skip:
                read_rows(rows, files, first)
            if "replay" not in skip:
                replay_rows(rows, files, work, first)
            if "match" not in skip:
                match_rows(rows, drives)
        if "soak" not in skip:
            soak_row(rows, work, 20.0 if args.quick else 60.0)
        if "kubicka" not in skip:
            kubicka_rows(rows, args.kubicka_tracks or (5 if args.quick else None), work)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    load_after = os.getloadavg()
    summary = rows.summary()
    print()
    print_table(summary)
    print(f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f} "
          f"({load_after[1]:.2f} over 5 min); {time.perf_counter() - t_start:.0f} s")
    result = {"date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
              "command": "./dev bench compare " + " ".join(argv or []),
              "runs": args.runs, "load_before": load_before, "load_after": load_after,
              "cpus": os.cpu_count(), "summary": summary}
    out = args.out or (REPO / "benchmarks" / "results" /
                       f"compare-{dt.datetime.now(dt.UTC):%Y%m%dT%H%M%SZ}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")
    if baseline is not None:
        print_deltas(summary, baseline)
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
