"""`trasse eval` serially against `trasse eval --workers N` (a local Dask cluster), same work.

Run: ``.venv/bin/python benchmarks/bench_eval_cluster.py`` (or ``./dev bench eval_cluster``).
The workload is fixed: ``trasse eval --quick`` on the simulated drives only (``--data`` an
empty folder, so no real-data section: the numbers do not depend on what ``../shared/data``
holds; ``--with-real`` adds the Kubicka tracks and time referencing). Each run is the command
a user starts, a separate process, timed from start to exit: the serial run, then
``--workers`` N (default 2; cluster start and stop included), ``--repeat`` times alternating,
the fastest of each counting (the order flips each round). Reported: both wall times, the
speedup (serial / parallel), the efficiency (speedup / N), and the CPU seconds each run took
(the command and every process it started: the parallel run's extra CPU is the price of the
workers, their imports and map loads and the sweep shares' own simulations). The runs' JSON
numbers must be equal (all but the timing and the machine lines), so a fast wrong answer
cannot pass. On this 2-core machine shared with other sessions expect noise: N workers
cannot scale past the cores actually free.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

#: what differs between two runs of the same work (when, how long, on what, the command)
_RUN_FIELDS = ("created_utc", "seconds", "machine", "command", "cluster")


def _eval(out: Path, data: Path, workers: int,
          full: bool = False) -> tuple[float, float, dict[str, Any]]:
    args = ["eval", *([] if full else ["--quick"]), "-q", "-o", str(out / "report"),
            "--data", str(data), "--json-out", str(out / "results.json")]
    if workers:
        args += ["--workers", str(workers)]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "trasse", *args], capture_output=True,
                          text=True, env=env, cwd=REPO)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the workers too: all were waited for
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    if done.returncode != 0:
        raise RuntimeError(f"trasse {' '.join(args)} failed ({done.returncode}): "
                           f"{done.stderr.strip()[-2000:]}")
    return wall, cpu, json.loads((out / "results.json").read_text())


def _numbers(results: dict[str, Any]) -> str:
    meta = {k: v for k, v in results["meta"].items() if k not in _RUN_FIELDS}
    kubicka = results.get("kubicka")
    if kubicka:  # per-track times are measurements too
        from matcher.evaluation.kubicka import TIME_FIELDS

        kubicka = {**kubicka, "tracks": [{k: v for k, v in r.items() if k not in TIME_FIELDS}
                                         for r in kubicka["tracks"]],
                   "summary": {m: {k: v for k, v in s.items() if k not in TIME_FIELDS}
                               for m, s in kubicka["summary"].items()}}
    return json.dumps({**results, "meta": meta, "kubicka": kubicka}, sort_keys=True)


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=2, help="workers of the parallel run")
    parser.add_argument("--repeat", type=int, default=1,
                        help="runs of each (alternating; the fastest counts; default 1)")
    parser.add_argument("--with-real", action="store_true",
                        help="include ../shared/data (Kubicka --quick tracks, time referencing)")
    parser.add_argument("--full", action="store_true",
                        help="the full sweep (trasse eval without --quick: three 240 s town drives "
                             "(+ OSM drives with --with-real), every sweep value)")
    parser.add_argument("--json", type=Path, default=None, metavar="FILE",
                        help="also write the result as JSON to FILE")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    walls: dict[str, list[float]] = {"serial": [], "parallel": []}
    cpus: dict[str, list[float]] = {"serial": [], "parallel": []}
    reference = None
    with tempfile.TemporaryDirectory(prefix="bench-eval-cluster-") as tmp:
        empty = Path(tmp) / "no-data"
        empty.mkdir()
        data = REPO.parent / "shared" / "data" if args.with_real else empty
        for k in range(args.repeat):
            order = [("serial", 0), ("parallel", args.workers)]
            for label, workers in order if k % 2 == 0 else order[::-1]:
                out = Path(tmp) / f"{label}-{k}"
                out.mkdir()
                wall, cpu, results = _eval(out, data, workers, args.full)
                walls[label].append(wall)
                cpus[label].append(cpu)
                numbers = _numbers(results)
                if reference is None:
                    reference = numbers
                elif numbers != reference:
                    raise RuntimeError(f"{label} run {k}: the numbers differ from the first "
                                       "serial run's")
                print(f"  {label:8s} run {k + 1}: {wall:7.1f} s wall, {cpu:7.1f} s CPU "
                      f"(load {os.getloadavg()[0]:.1f})", flush=True)
    serial, parallel = min(walls["serial"]), min(walls["parallel"])
    speedup = serial / parallel
    workload = "trasse eval" + ("" if args.full else " --quick")
    result = {"workload": workload + (" (with ../shared/data)" if args.with_real
                                      else " --data EMPTY (simulated only)"),
              "workers": args.workers, "serial_s": serial, "parallel_s": parallel,
              "speedup": speedup, "efficiency": speedup / args.workers,
              "all_s": walls, "cpu_s": cpus, "load_before": load,
              "load_after": os.getloadavg()[0], "same_numbers": True,
              "cores": len(os.sched_getaffinity(0))}
    print(f"eval serial {serial:.1f} s, {args.workers} workers {parallel:.1f} s: speedup "
          f"{speedup:.2f}× (efficiency {speedup / args.workers:.0%}); CPU serial "
          f"{min(cpus['serial']):.1f} s, parallel {min(cpus['parallel']):.1f} s; numbers equal; "
          f"load {load:.1f} → {result['load_after']:.1f} on {result['cores']} cores")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
