"""Fleet batch throughput: `trasse batch match` at 1 and 2 workers against a plain
`trasse match` loop over the same drives, in the same run.

Run: ``.venv/bin/python benchmarks/bench_batch.py`` (or ``./dev bench batch``). Simulates
``--drives`` ``city`` drives of ``--duration`` seconds (seeds 1…N; default 6 × 300 s) on
``../shared/data/osm/krems.osm.gz`` (the synthetic town when the shared data is absent), each
also as ``--copies`` − 1 byte copies (default 3 inputs per drive: 18), then times, each as
the separate process a user would start:

- ``loop``: ``trasse match DRIVE --map MAP --csv …`` once per drive (a shell loop: one
  interpreter start and one map load per drive);
- ``core``: (best of ``--repeat``, run before each pair of batches) the same matching core
  in one fresh process, map loaded once, drives one after
  another (:func:`matcher.online.pipeline.match_records` into the CSV sink): what one drive
  costs with no overhead at all;
- ``batch N``: ``trasse batch match FOLDER --workers N --json`` for N = 1, 2: the command's wall
  time (cluster start and stop included) and the batch's own (``wall_s``: from the first task
  to the last result).

Each batch runs ``--repeat`` times, alternating 1 and 2 workers; the fastest counts. Reports
drives per minute (the drives' own time, after the workers loaded the map; that and the
command's whole time are shown beside it), the scaling efficiency from 1 to 2 workers
(rate₂ / 2·rate₁), the per-drive overhead of the batch over the core at 1 worker, the matching
cost per drive-hour, and a scale-on-paper estimate for 10,000 one-hour drives. Every batch's
positions are checked against the loop's CSV (same rows), so a fast wrong answer cannot pass.
On this 2-core machine shared with other sessions expect noise; 2 workers cannot scale past
the cores actually free.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

KREMS = REPO.parent / "shared" / "data" / "osm" / "krems.osm.gz"
HOUR_S = 3600.0
PAPER_DRIVES = 10_000
PAPER_WORKERS = (2, 32, 128, 512)


def _trasse(*args: str) -> tuple[float, subprocess.CompletedProcess[str]]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "trasse", *args], capture_output=True,
                          text=True, env=env, cwd=REPO)
    return time.perf_counter() - start, done


def _make_drives(folder: Path, map_path: Path, n: int, duration: float, copies: int
                 ) -> list[Path]:
    """``n`` simulated drives (seeds 1…n), each also as ``copies - 1`` byte copies: distinct
    inputs of the same matching cost, so the batch has enough work without hours of
    simulation."""
    import shutil

    from matcher.roadmap import load_map
    from vehicle.simulator.simulate import simulate, write_mcap

    net = load_map(map_path)
    paths = []
    for seed in range(1, n + 1):
        path = folder / f"drive{seed:03d}.mcap"
        write_mcap(simulate(net, "city", seed=seed, duration_s=duration, map_path=map_path),
                   path)
        paths.append(path)
        for k in range(1, copies):
            copy = folder / f"drive{seed:03d}-copy{k}.mcap"
            shutil.copyfile(path, copy)
            paths.append(copy)
    return paths


def _core_loop(paths: list[Path], map_path: Path, out: Path) -> tuple[float, float]:
    """(seconds for all drives, recorded drive seconds) with the map loaded once, in this
    process: run it in a fresh one (:func:`_core_in_fresh_process`), as the batch's workers
    are, so neither carries the other's heap."""
    from matcher.online.engine import EngineConfig
    from matcher.online.outputs import CsvSink
    from matcher.online.pipeline import match_records
    from matcher.online.source import iter_recording, profile_for
    from matcher.roadmap import load_map
    from replay.reader import ReplayReport

    net = load_map(map_path)
    span = 0.0
    start = time.perf_counter()
    for path in paths:
        sink = CsvSink(out / f"{path.stem}.core.csv")
        try:
            summary = match_records(iter_recording(path, ReplayReport()), net,
                                    profile_for(path, None), EngineConfig(), [sink])
        finally:
            sink.close()
        span += summary.span_s
    return time.perf_counter() - start, span


def _core_in_fresh_process(paths: list[Path], map_path: Path, out: Path
                           ) -> tuple[float, float]:
    code = ("import json, sys; from pathlib import Path; "
            "from benchmarks.bench_batch import _core_loop; "
            "a = json.loads(sys.argv[1]); "
            "print(json.dumps(_core_loop([Path(p) for p in a[0]], Path(a[1]), Path(a[2]))))")
    arg = json.dumps([[str(p) for p in paths], str(map_path), str(out)])
    done = subprocess.run([sys.executable, "-c", code, arg], capture_output=True, text=True,
                          cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)})
    if done.returncode != 0:
        raise SystemExit(f"bench_batch: core loop: {done.stderr.strip()}")
    core_s, span_s = json.loads(done.stdout)
    return core_s, span_s


def _task_seconds(out: Path) -> float:
    """Σ match_s over the drive table: the workers' time inside drive tasks."""
    import pyarrow.parquet as pq

    return float(sum(pq.read_table(out / "drives.parquet").column("match_s").to_pylist()))


def _check_same(out: Path, csv_dir: Path, paths: list[Path]) -> None:
    """Every batch drive has the loop's rows (compared as the CSV writer formats them)."""
    sys.path.insert(0, str(REPO / "tests" / "fleet"))
    from fleet_helpers import as_csv, positions_by_drive

    positions = positions_by_drive(out)
    for path in paths:
        got = as_csv(positions[path.name], out / "check.csv")
        if got != (csv_dir / f"{path.stem}.csv").read_bytes():
            raise SystemExit(f"bench_batch: {path.name}: batch positions differ from "
                             "trasse match's")


def _hours(h: float) -> str:
    return f"{h * 60:.0f} min" if h < 2 else f"{h:.1f} h"


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--drives", type=int, default=6, help="simulated drives (default 6)")
    parser.add_argument("--copies", type=int, default=3,
                        help="inputs per simulated drive (byte copies; default 3)")
    parser.add_argument("--duration", type=float, default=300.0, metavar="S",
                        help="seconds per drive (default 300)")
    parser.add_argument("--map", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None, metavar="FILE",
                        help="also write the numbers as JSON to FILE")
    parser.add_argument("--repeat", type=int, default=3,
                        help="batch runs per worker count, alternating; the best counts")
    args = parser.parse_args()

    from vehicle.town import write_town

    with tempfile.TemporaryDirectory(prefix="trasse-bench-batch-") as tmp:
        tmp_path = Path(tmp)
        map_path = args.map or (KREMS if KREMS.is_file() else write_town(tmp_path / "town.osm"))
        drives = tmp_path / "drives"
        drives.mkdir()
        load_before = os.getloadavg()[0]
        t0 = time.perf_counter()
        paths = _make_drives(drives, map_path, args.drives, args.duration, args.copies)
        print(f"simulated {args.drives} drives of {args.duration:.0f} s on {map_path.name} "
              f"in {time.perf_counter() - t0:.1f} s; {len(paths)} inputs with the copies",
              flush=True)
        input_bytes = sum(p.stat().st_size for p in paths)
        csv_dir = tmp_path / "loop"
        csv_dir.mkdir()

        loop_s = 0.0
        for path in paths:
            wall, done = _trasse("match", str(path), "--map", str(map_path), "--csv",
                                 str(csv_dir / f"{path.stem}.csv"), "--quiet")
            if done.returncode != 0:
                raise SystemExit(f"bench_batch: trasse match {path}: {done.stderr.strip()}")
            loop_s += wall
        core_s, span_s = math.inf, 0.0

        batches: dict[int, dict[str, float]] = {}
        for _repeat in range(args.repeat):  # alternating, best of each: a shared machine
            once_s, span_s = _core_in_fresh_process(paths, map_path, csv_dir)
            core_s = min(core_s, once_s)
            for workers in (1, 2):
                out = tmp_path / f"batch{workers}"
                wall, done = _trasse("batch", "match", str(drives), "--map", str(map_path),
                                     "-o", str(out), "--workers", str(workers), "--json",
                                     "-q")
                if done.returncode != 0:
                    raise SystemExit(f"bench_batch: trasse batch ({workers} workers): "
                                     f"{done.stderr.strip()}")
                summary = json.loads(done.stdout)
                _check_same(out, csv_dir, paths)
                drives_s = summary["wall_s"] - summary["prepare_s"]
                parquet_bytes = sum(f.stat().st_size for f in (out / "positions").rglob("*")
                                    if f.is_file())
                run = {"command_s": wall, "batch_s": summary["wall_s"],
                       "positions_bytes": parquet_bytes,
                       "prepare_s": summary["prepare_s"], "drives_s": drives_s,
                       "map_loads": summary["map_loads"],
                       # share of the workers' wall time spent inside a drive task: near 1,
                       # Dask kept them fed, and slower drives mean a busier CPU
                       "utilisation": _task_seconds(out) / (workers * drives_s)}
                best = batches.get(workers)
                if best is None or run["drives_s"] < best["drives_s"]:
                    batches[workers] = run

    n = len(paths)
    load_after = os.getloadavg()[0]

    def per_min(seconds: float) -> float:
        return 60.0 * n / seconds

    # the drives' own throughput: from the first drive task to the last result, after the
    # workers loaded the map (a fixed cost per worker, not per drive: reported apart)
    rate1, rate2 = per_min(batches[1]["drives_s"]), per_min(batches[2]["drives_s"])
    efficiency = rate2 / (2 * rate1)
    overhead_s = (batches[1]["drives_s"] - core_s) / n
    core_per_hour_s = core_s / span_s * HOUR_S  # matching one drive-hour, no overhead
    # what a drive-hour cost as batch tasks at 1 worker, overhead and all (measured directly;
    # with 5-minute drives the per-drive overhead weighs 12× more than with one-hour drives)
    hour_drive_s = batches[1]["drives_s"] / span_s * HOUR_S
    cpu_h = PAPER_DRIVES * hour_drive_s / HOUR_S
    # one core per worker (a cluster's workers do not share cores): wall = work / workers;
    # and, pessimistic, at the efficiency measured here from 1 to 2 workers
    paper = {w: {"ideal_h": cpu_h / w, "at_measured_efficiency_h": cpu_h / (w * efficiency)}
             for w in PAPER_WORKERS}

    result = {
        "drives": n, "simulated": args.drives, "copies": args.copies,
        "drive_s": args.duration, "map": map_path.name,
        "recorded_s": span_s,
        "loop_s": loop_s, "loop_per_drive_s": loop_s / n,
        "core_s": core_s, "core_per_drive_s": core_s / n,
        "batch": batches,
        "drives_per_min_loop": per_min(loop_s),
        "drives_per_min_1": rate1, "drives_per_min_2": rate2,
        "drives_per_min_1_with_startup": per_min(batches[1]["command_s"]),
        "drives_per_min_2_with_startup": per_min(batches[2]["command_s"]),
        "scaling_efficiency": efficiency,
        "overhead_per_drive_s": overhead_s,
        "loop_overhead_per_drive_s": (loop_s - core_s) / n,
        "map_loads": {w: b["map_loads"] for w, b in batches.items()},
        "core_s_per_drive_hour": core_per_hour_s,
        "paper_hour_drive_s": hour_drive_s,
        "paper_cpu_hours": cpu_h,
        "paper_wall_hours": paper,
        "input_mb_per_drive_hour": input_bytes / 1e6 / (span_s / HOUR_S),
        "positions_mb_per_drive_hour": batches[1]["positions_bytes"] / 1e6 / (span_s / HOUR_S),
        "cores": os.cpu_count(), "load_average_1min": [load_before, load_after],
    }
    print(f"{n} drives × {args.duration:.0f} s on {map_path.name} ({span_s / 60:.0f} min "
          "recorded), same positions everywhere (checked)")
    print(f"  trasse match loop  {loop_s:7.1f} s  {per_min(loop_s):6.1f} drives/min  "
          f"({(loop_s - core_s) / n:.2f} s/drive over the core: interpreter + map load)")
    print(f"  core, map once     {core_s:7.1f} s  {per_min(core_s):6.1f} drives/min")
    for w in (1, 2):
        b = batches[w]
        print(f"  batch {w} worker{'s' if w > 1 else ' '}   {b['drives_s']:7.1f} s  "
              f"{per_min(b['drives_s']):6.1f} drives/min  (+ {b['prepare_s']:.1f} s workers "
              f"loading the map {b['map_loads']}×; command {b['command_s']:.1f} s with cluster "
              f"start and stop: {per_min(b['command_s']):.1f} drives/min; workers "
              f"{b['utilisation']:.0%} inside drive tasks)")
    print(f"  scaling 1 → 2 workers: {efficiency:.0%} efficiency; batch overhead "
          f"{overhead_s * 1000:.0f} ms/drive over the core (load average {load_before:.1f} "
          f"before, {load_after:.1f} after, on {os.cpu_count()} cores)")
    print(f"  a drive-hour is {result['input_mb_per_drive_hour']:.1f} MB of recording and "
          f"{result['positions_mb_per_drive_hour']:.2f} MB of positions")
    print(f"  one drive-hour costs {core_per_hour_s:.1f} s of matching; as batch tasks at 1 "
          f"worker {hour_drive_s:.1f} s")
    print(f"  on paper, {PAPER_DRIVES:,} one-hour drives: {cpu_h:.1f} worker-hours; wall "
          "(one core per worker / at the efficiency measured here):")
    for w, h in paper.items():
        print(f"    {w:4d} workers  {_hours(h['ideal_h'])} / "
              f"{_hours(h['at_measured_efficiency_h'])}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
