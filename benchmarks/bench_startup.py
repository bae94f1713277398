"""Start-up of the ``trasse`` command: help, time to the first matched epoch, and the
real-time factor of ``trasse match`` as a fresh process.

Run: ``./dev bench startup`` or ``python -m benchmarks.bench_startup [--runs 3] [--json FILE]
[--against ../main/.venv/bin/python]`` (``--against``: another checkout measured in the same
runs, alternating which goes first, so a change is judged at one load).

Every row is a fresh process, wall time from launch to exit (or to the first epoch), best and
median of ``--runs`` interleaved runs (each run measures every row once, in order); the help
rows and the real-time factors also by the child's CPU time, which the load inflates less. The
baseline is ``python -c pass`` (the interpreter and site-packages, which no trasse change can
make cheaper), measured in the same runs; each help row also gives its time above it.

* ``trasse --help`` and every command's ``trasse COMMAND --help`` (:data:`trasse.cli.COMMANDS`;
  each should cost little more than the baseline: parsers only, no numpy);
* ``import numpy``: what a command that computes anything pays at least;
* time to first epoch: ``trasse match`` of the 1 Hz drive until the engine emits its first
  matched position (imports, map load, profile and DBC, first batch, first fit), taken by a
  driver that runs ``trasse.cli.main`` in the fresh process and notes that moment, with the
  CPU split into the imports (the interpreter, the reader and the engine, imported by the
  driver first), the map load, the profile with its DBC, and the rest;
* ``trasse match`` of a simulated 600 s town drive (50 Hz wheel pulses, 1 Hz and 10 Hz GNSS,
  :func:`benchmarks.compare.prepare_drives`): span / wall, and the share of the wall that is
  not matching (the engine's own timing of :func:`matcher.online.pipeline.match_records`).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from trasse.cli import COMMANDS

PY = sys.executable
#: (row label, argv) of every help row: the top level's, then each command's
HELPS = [("trasse --help", ["--help"])] + [(f"trasse {name} --help", [name, "--help"])
                                          for name in COMMANDS]
#: the children's environment (:func:`measure` sets where their bytecode goes)
_ENV: dict[str, str] = dict(os.environ)

#: runs in the fresh process: trasse's own main, with the first emitted epoch and the
#: matching wall noted (the launch time comes from the parent's clock, so imports count)
_DRIVER = """\
import json, os, sys, time
import matcher.online.pipeline as pipeline
import matcher.online.source as source
import matcher.roadmap as roadmap
import trasse.cli
seen = {"imports_cpu": time.process_time()}  # the interpreter, the reader and the engine
def timed(module, name, key):  # CPU inside module.name (looked up when the command calls it)
    inner = getattr(module, name)
    def wrapper(*args, **kwargs):
        t = time.process_time()
        try:
            return inner(*args, **kwargs)
        finally:
            seen[key] = seen.get(key, 0.0) + time.process_time() - t
    setattr(module, name, wrapper)
timed(roadmap, "load_map", "map_cpu")  # osmium, the map, its spatial index
timed(source, "profile_for", "profile_cpu")  # the vehicle profile and its DBC's tables
emit, match_records = pipeline._emit, pipeline.match_records
def first_emit(outputs, *rest):
    if outputs and "first" not in seen:
        seen["first"] = time.time()
        seen["first_cpu"] = time.process_time()  # this process's CPU since it started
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


def _run(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, float]:
    """(wall, CPU) seconds of a fresh process (output discarded); raises if it fails. CPU is
    the child's user + system time: what the machine's load does not inflate. It runs in a
    neutral directory, so each interpreter imports its own checkout's trasse (``-m`` and
    ``-c`` put the working directory first on the path)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=tempfile.gettempdir(), capture_output=True, text=True,
                          env=env or _ENV)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed: {done.stderr.strip()[-500:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def _driven(py: str, args: list[str], work: Path) -> dict[str, float]:
    """Seconds from launch to the first epoch and to exit, and the matching wall, of
    ``trasse ARGS`` run by ``py`` through :data:`_DRIVER`."""
    out = work / "driver.json"
    env = {**_ENV, "BENCH_STARTUP_OUT": str(out)}
    t0 = time.time()
    _run([py, "-c", _DRIVER, *args], env)
    seen = json.loads(out.read_text())
    return {"first_epoch_s": seen["first"] - t0, "first_epoch_cpu_s": seen["first_cpu"],
            "exit_s": seen["exit"] - t0, "match_wall_s": seen["match_wall"],
            "imports_cpu_s": seen["imports_cpu"], "map_cpu_s": seen.get("map_cpu", 0.0),
            "profile_cpu_s": seen.get("profile_cpu", 0.0)}


def _stats(values: list[float], better: str) -> dict[str, object]:
    pick = min if better == "lower" else max
    return {"best": pick(values), "median": statistics.median(values), "runs": values}


def _one_run(py: str, drives: dict[str, tuple[Path, Path, float]], work: Path,
             add: Callable[[str, float, str], None]) -> None:
    """Every row once with interpreter ``py`` (its own checkout's trasse)."""
    path_1hz, town, _span = drives["1 Hz"]
    floor, floor_cpu = _run([py, "-c", "pass"])
    add("python -c pass (baseline), s", floor, "lower")
    add("python -c 'import numpy', s", _run([py, "-c", "import numpy"])[0], "lower")
    for label, argv in HELPS:
        wall, cpu = _run([py, "-m", "trasse", *argv])
        add(f"{label}, s", wall, "lower")
        add(f"{label}, CPU s above the baseline", cpu - floor_cpu, "lower")
    timed = _driven(py, ["match", "--map", str(town), "--quiet", str(path_1hz)], work)
    add("trasse match: time to first epoch (1 Hz drive), s", timed["first_epoch_s"], "lower")
    add("trasse match: CPU to first epoch (1 Hz drive), s", timed["first_epoch_cpu_s"], "lower")
    parts = {"interpreter and imports (reader, engine)": timed["imports_cpu_s"],
             "map load (osmium, index)": timed["map_cpu_s"],
             "profile and DBC (compiled tables)": timed["profile_cpu_s"]}
    for part, cpu in parts.items():
        add(f"  of it {part}, CPU s", cpu, "lower")
    add("  of it the rest (run set-up, reading, first batches and fit), CPU s",
        timed["first_epoch_cpu_s"] - sum(parts.values()), "lower")
    add("trasse match: not matching (start-up, map, exit; 1 Hz drive), s",
        timed["exit_s"] - timed["match_wall_s"], "lower")
    for label, (path, _town, drive_span) in drives.items():
        wall, cpu = _run([py, "-m", "trasse", "match", "--map", str(town), "--quiet",
                          str(path)])
        add(f"trasse match, fresh process, {label} GNSS + 50 Hz wheels, × real time",
            drive_span / wall, "higher")
        add(f"trasse match, fresh process, {label} GNSS + 50 Hz wheels, × real time by CPU",
            drive_span / cpu, "higher")


def measure(runs: int, work: Path, against: str | None = None, bytecode: bool = True
            ) -> dict[str, dict[str, dict[str, object]]]:
    """Every row's values over ``runs`` interleaved runs: for this checkout's interpreter
    and, if given, ``against`` (another checkout's venv python), alternating which goes first.

    ``bytecode``: the children keep compiled modules (in a private ``PYTHONPYCACHEPREFIX``
    under ``work``, warmed by one untimed run each), as an installed trasse has them; without
    it they inherit the environment (where ``PYTHONDONTWRITEBYTECODE`` is set, every run
    compiles every trasse module again). Compiled DBC tables (:mod:`vehicle.dbc_tables`) go
    to a private cache under ``work`` too, filled by the untimed run (or the first timed one
    without ``bytecode``), so the user's cache neither helps nor changes.
    """
    from benchmarks.compare import prepare_drives

    drives = prepare_drives(work)
    _ENV["TRASSE_CACHE_DIR"] = str(work / "cache")
    who = {"this": PY} if against is None else {"this": PY, "against": against}
    if bytecode:
        _ENV.pop("PYTHONDONTWRITEBYTECODE", None)
        for name, py in who.items():  # one prefix each: two checkouts share module paths
            _ENV["PYTHONPYCACHEPREFIX"] = str(work / f"pycache-{name}")
            _one_run(py, drives, work, lambda *_: None)
    rows: dict[str, dict[str, list[float]]] = {name: {} for name in who}
    better: dict[str, str] = {}
    for run in range(runs):
        print(f"run {run + 1}/{runs} (load {os.getloadavg()[0]:.2f})", flush=True)
        order = list(who) if run % 2 == 0 else list(reversed(who))
        for name in order:
            if bytecode:
                _ENV["PYTHONPYCACHEPREFIX"] = str(work / f"pycache-{name}")

            def add(row: str, value: float, how: str, name: str = name) -> None:
                rows[name].setdefault(row, []).append(value)
                better[row] = how

            _one_run(who[name], drives, work, add)
    return {name: {row: _stats(values, better[row]) for row, values in by_row.items()}
            for name, by_row in rows.items()}


def main(argv: list[str] | None = None) -> dict[str, object]:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_startup",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=3, help="interleaved runs (default 3)")
    parser.add_argument("--against", metavar="PYTHON", default=None,
                        help="also measure another checkout's venv interpreter (e.g. "
                             "../main/.venv/bin/python), interleaved, and print both")
    parser.add_argument("--no-bytecode", action="store_true",
                        help="children inherit the environment's bytecode setting instead of "
                             "keeping compiled modules in a private cache")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench_startup_") as tmp:
        result = measure(args.runs, Path(tmp), args.against, not args.no_bytecode)
    load_after = os.getloadavg()
    this = result["this"]
    width = max(len(r) for r in this)
    head = f"{'row':<{width}}  {'best':>8}  {'median':>8}"
    if "against" in result:
        head += f"  {'against best':>12}  {'median':>8}"
    print("\n" + head)
    for row, s in this.items():
        line = f"{row:<{width}}  {s['best']:8.3f}  {s['median']:8.3f}"
        if "against" in result:
            o = result["against"][row]
            line += f"  {o['best']:12.3f}  {o['median']:8.3f}"
        print(line)
    print(f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f} on "
          f"{os.cpu_count()} CPUs; {args.runs} runs"
          + (f"; against {args.against}" if args.against else "")
          + ("; no bytecode kept" if args.no_bytecode else "; bytecode kept"))
    out = {"rows": result, "runs": args.runs, "against": args.against,
           "bytecode": not args.no_bytecode,
           "load_before": load_before, "load_after": load_after, "cpus": os.cpu_count()}
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
