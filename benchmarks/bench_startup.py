"""Start-up of the ``trasse`` command: help, time to the first matched epoch, and the
real-time factor of ``trasse match`` as a fresh process.

Run: ``./dev bench startup`` or ``python -m benchmarks.bench_startup [--runs 3] [--json FILE]``.

Every row is a fresh process, wall time from launch to exit (or to the first epoch), best and
median of ``--runs`` interleaved runs (each run measures every row once, in order). The
baseline is ``python -c pass`` (the interpreter and site-packages, which no trasse change can
make cheaper), measured in the same runs; each help row also gives its time above it.

* ``trasse --help``, ``trasse match --help``;
* ``import numpy``: what a command that computes anything pays at least;
* time to first epoch: ``trasse match`` of the 1 Hz drive until the engine emits its first
  matched position (imports, map load, profile and DBC, first batch, first fit), taken by a
  driver that runs ``trasse.cli.main`` in the fresh process and notes that moment;
* ``trasse match`` of a simulated 600 s town drive (50 Hz wheel pulses, 1 Hz and 10 Hz GNSS,
  :func:`benchmarks.compare.prepare_drives`): span / wall, and the share of the wall that is
  not matching (the engine's own timing of :func:`matcher.online.pipeline.match_records`).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable

#: runs in the fresh process: trasse's own main, with the first emitted epoch and the
#: matching wall noted (the launch time comes from the parent's clock, so imports count)
_DRIVER = """\
import json, os, sys, time
import matcher.online.pipeline as pipeline
import trasse.cli
seen = {}
emit, match_records = pipeline._emit, pipeline.match_records
def first_emit(outputs, *rest):
    if outputs and "first" not in seen:
        seen["first"] = time.time()
    return emit(outputs, *rest)
def timed_match(*args, **kwargs):
    summary = match_records(*args, **kwargs)
    seen["match_wall"] = summary.wall_s
    return summary
pipeline._emit = first_emit  # both looked up in the module when called
pipeline.match_records = timed_match
rc = trasse.cli.main(sys.argv[1:])
seen["exit"] = time.time()
with open(os.environ["BENCH_STARTUP_OUT"], "w") as f:
    json.dump(seen, f)
sys.exit(rc)
"""


def _wall(cmd: list[str]) -> float:
    """Wall time of a fresh process (output discarded); raises if it fails."""
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed: {done.stderr.strip()[-500:]}")
    return wall


def _driven(args: list[str], work: Path) -> dict[str, float]:
    """Seconds from launch to the first epoch and to exit, and the matching wall, of
    ``trasse ARGS`` run through :data:`_DRIVER`."""
    out = work / "driver.json"
    env = {**os.environ, "BENCH_STARTUP_OUT": str(out)}
    t0 = time.time()
    done = subprocess.run([PY, "-c", _DRIVER, *args], cwd=REPO, env=env,
                          capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"trasse {' '.join(args)} failed: {done.stderr.strip()[-500:]}")
    seen = json.loads(out.read_text())
    return {"first_epoch_s": seen["first"] - t0, "exit_s": seen["exit"] - t0,
            "match_wall_s": seen["match_wall"]}


def _stats(values: list[float], better: str) -> dict[str, object]:
    pick = min if better == "lower" else max
    return {"best": pick(values), "median": statistics.median(values), "runs": values}


def measure(runs: int, work: Path) -> dict[str, dict[str, object]]:
    """Every row's values over ``runs`` interleaved runs."""
    from benchmarks.compare import prepare_drives

    drives = prepare_drives(work)
    path_1hz, town, _span = drives["1 Hz"]
    rows: dict[str, list[float]] = {}
    better: dict[str, str] = {}

    def add(row: str, value: float, how: str = "lower") -> None:
        rows.setdefault(row, []).append(value)
        better[row] = how

    trasse = [PY, "-m", "trasse"]
    for run in range(runs):
        print(f"run {run + 1}/{runs} (load {os.getloadavg()[0]:.2f})", flush=True)
        floor = _wall([PY, "-c", "pass"])
        add("python -c pass (baseline), s", floor)
        add("python -c 'import numpy', s", _wall([PY, "-c", "import numpy"]))
        for label, argv in (("trasse --help", ["--help"]),
                            ("trasse match --help", ["match", "--help"])):
            wall = _wall([*trasse, *argv])
            add(f"{label}, s", wall)
            add(f"{label}, s above the baseline", wall - floor)
        timed = _driven(["match", "--map", str(town), "--quiet", str(path_1hz)], work)
        add("trasse match: time to first epoch (1 Hz drive), s", timed["first_epoch_s"])
        add("trasse match: not matching (start-up, map, exit; 1 Hz drive), s",
            timed["exit_s"] - timed["match_wall_s"])
        for label, (path, _town, drive_span) in drives.items():
            wall = _wall([*trasse, "match", "--map", str(town), "--quiet", str(path)])
            add(f"trasse match, fresh process, {label} GNSS + 50 Hz wheels, × real time",
                drive_span / wall, "higher")
    return {row: _stats(values, better[row]) for row, values in rows.items()}


def main(argv: list[str] | None = None) -> dict[str, object]:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_startup",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=3, help="interleaved runs (default 3)")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench_startup_") as tmp:
        rows = measure(args.runs, Path(tmp))
    load_after = os.getloadavg()
    width = max(len(r) for r in rows)
    print(f"\n{'row':<{width}}  {'best':>9}  {'median':>9}")
    for row, s in rows.items():
        print(f"{row:<{width}}  {s['best']:9.3f}  {s['median']:9.3f}")
    print(f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f} on "
          f"{os.cpu_count()} CPUs; {args.runs} runs")
    result = {"rows": rows, "runs": args.runs, "load_before": load_before,
              "load_after": load_after, "cpus": os.cpu_count()}
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
