"""``trasse eval``: measure matching accuracy against ground truth and peers; write a report.

One command runs everything and writes ``report.md`` with its figures (and, with ``--json``
on stdout or ``--json-out FILE``, the same numbers as JSON): the Table 8-1 matrix on
simulated drives with true errors, the route decision after junctions, the hard cases,
chapter 7's sensor error sweeps, the Kubicka benchmark with peer matchers, time referencing
on real drives, and (``--bench``) the performance benchmarks. Real data comes from
``../shared/data`` beside the repository; without it the bundled synthetic town is the only
map and the real-data sections say they were skipped.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from matcher.evaluation.parallel import (
    Runner,
    Unit,
    chunks,
    gyro_bias_unit,
    hard_case_unit,
    kubicka_unit,
    matrix_unit,
    online_unit,
    wheel_scale_unit,
)
from vehicle.errors import TrasseError, UsageError
from vehicle.safe_output import atomic_open, atomic_path, check_distinct, check_output

REPO = Path(__file__).resolve().parents[2]
SHARED_DATA = REPO.parent / "shared" / "data"
QUICK_KUBICKA = ("00000005", "00000046", "00000052")
FULL_OSM = ("krems.osm.gz", "north-bayreuth.osm.gz", "monaco.osm.gz")


EXAMPLES = """\
Progress goes to stderr as [eval] lines; the report and the findings to stdout (to stderr
with --json, whose JSON then is all of stdout). --report DIR and --json FILE of earlier
versions: use -o DIR (--report still works) and --json-out FILE.

--workers/--scheduler: every drive spec, online run, hard case, sweep share and Kubicka
track is one Dask task (pip install 'trasse[fleet]'); the numbers are the serial run's.
Without them (or with --workers 0) everything runs in this process, one after the other.
--bench's benchmarks always run alone, after the cluster is stopped.

examples:
  trasse eval --quick -o out/eval                     # under 2 minutes
  trasse eval -o out/eval-full --bench                # everything, with the benchmarks
  trasse eval --quick --no-peers --json | jq .findings
  trasse eval --quick --json-out numbers.json
  trasse eval -o out/eval-full --workers 2            # the units on a local Dask cluster
  dask scheduler --host 10.0.0.5 &   dask worker tcp://10.0.0.5:8786 --nthreads 1 &
  trasse eval -o /shared/eval --scheduler tcp://10.0.0.5:8786
        a cluster started apart: the workers need trasse[fleet] and the same paths
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EXAMPLES
    parser.add_argument("--quick", action="store_true",
                        help="small matrix (one town drive, 3 Kubicka tracks): under 2 minutes")
    parser.add_argument("-o", "--output", type=Path, default=Path("out") / "eval",
                        metavar="DIR",
                        help="where report.md and the figures go (default: out/eval in the "
                             "current directory)")
    parser.add_argument("--report", type=Path, dest="output", default=argparse.SUPPRESS,
                        help=argparse.SUPPRESS)  # the old spelling, for scripts
    parser.add_argument("--json", action="store_true",
                        help="print all numbers as one JSON object on stdout")
    parser.add_argument("--json-out", type=Path, metavar="FILE",
                        help="also write all numbers as JSON to FILE")
    parser.add_argument("--bench", "--with-benchmarks", dest="bench", action="store_true",
                        help="also run the benchmarks (python -m benchmarks) and copy their "
                             "results into DIR/bench")
    parser.add_argument("--no-peers", action="store_true",
                        help="skip the peer matchers on Kubicka (leuvenmapmatching, fastmm)")
    parser.add_argument("--data", type=Path, default=SHARED_DATA, metavar="DIR",
                        help="real data folder (default: ../shared/data beside the repo)")
    parser.add_argument("--seed", type=int, default=1, help="first simulation seed (default 1)")
    parser.add_argument("--force", action="store_true",
                        help="let --json-out replace an existing MCAP recording")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="run the work on a local Dask cluster of N worker processes "
                            "(default, or 0: serially in this process)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="run the work on a running Dask cluster: tcp://host:8786, or a "
                            "scheduler file")


#: set from -q: no [eval] progress lines
_QUIET = False
_STEPS: Any = None  # the run's progress counter (vehicle.progress), set by run()


def _log(msg: str) -> None:
    """One step of the evaluation done: a line on stderr, and the step counter moves."""
    if _QUIET:
        return
    if _STEPS is None:
        print(f"[eval] {msg}", file=sys.stderr, flush=True)
        return
    _STEPS.note(f"[eval] {msg}")
    _STEPS.update()


def _plain(obj: Any) -> Any:
    """JSON-safe copy: numpy → Python, NaN/inf → None, arrays dropped into lists."""
    import numpy as np  # here, not at the top: `trasse eval --help` needs no numpy

    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(float(obj)) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


@dataclass(frozen=True)
class SimulatedPlan:
    """What the simulated sections run: drive specs and sweep values (``--quick`` or full)."""

    specs: list[Any]  # DriveSpec; the first is the base of the sweeps and the length curve
    maps: list[str]
    online_specs: int  # how many of the specs the online engine runs
    hard_cases: list[str]
    junction_limit: int
    lengths_m: list[float]
    biases_dps: list[float]
    scales_pct: list[float]
    online_configs: tuple[str, ...] = ("wheel-dgps", "wheel-gps", "city")


def simulated_plan(town: Path, data: Path, quick: bool, seed: int) -> SimulatedPlan:
    from matcher.evaluation.scenarios import HARD_CASES, DriveSpec

    specs = [DriveSpec(town, None, seed, 150.0)] if quick else \
        [DriveSpec(town, None, seed + k, 240.0) for k in range(3)]
    maps = ["town.osm (bundled synthetic town)"]
    if not quick:
        for name in FULL_OSM:
            if (data / "osm" / name).is_file():
                specs.append(DriveSpec(data / "osm" / name, None, seed, 240.0))
                maps.append(f"{name} (OpenStreetMap)")
    return SimulatedPlan(
        specs=specs, maps=maps, online_specs=1 if quick else len(specs),
        hard_cases=["hairpins", "dual-carriageway", "slip-road", "long-straight"] if quick
        else list(HARD_CASES),
        junction_limit=1 if quick else 3,
        lengths_m=[200.0, 400.0, 800.0, 1600.0] if quick else
        [200.0, 400.0, 800.0, 1600.0, 2400.0],
        biases_dps=[0.0, 0.5, 2.0, 5.0] if quick else
        [0.0, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0],
        scales_pct=[0.0, 2.0, 5.0] if quick else [0.0, 1.0, 2.0, 5.0, 10.0, 15.0])


def _simulated(results: dict[str, Any], series: dict[str, Any], plan: SimulatedPlan,
               town: Path, seed: int, out: Path, runner: Runner) -> None:
    """The simulated sections: every drive spec, online run, hard case and sweep share is one
    unit (:mod:`matcher.evaluation.parallel`), run by ``runner``; assembled in plan order."""
    import numpy as np

    from matcher.evaluation.batch import CONFIGS, MATRIX_DESCRIPTION, START_OFF_M
    from matcher.evaluation.scenarios import summarize_matrix

    configs = list(CONFIGS)
    specs = plan.specs
    base = specs[0]
    results["meta"]["maps"] = plan.maps
    shares = runner.workers if runner.parallel else 1  # serial: each sweep in one go
    units = [Unit(f"matrix {s.label}", matrix_unit,
                  (s, configs, out / "drives" if i == 0 else None, plan.junction_limit,
                   plan.lengths_m if i == 0 else None)) for i, s in enumerate(specs)]
    units += [Unit(f"online {s.label} {c}", online_unit, (s, c))
              for s in specs[:plan.online_specs] for c in plan.online_configs]
    units += [Unit(f"hard case {c}", hard_case_unit, (town, seed, c)) for c in plan.hard_cases]
    units += [Unit(f"gyro bias {v}", gyro_bias_unit, (base, v))
              for v in chunks(plan.biases_dps, shares)]
    units += [Unit(f"wheel scale {v}", wheel_scale_unit, (base, v))
              for v in chunks(plan.scales_pct, shares)]
    done = iter(runner.run(units))
    matrix = [next(done) for _ in specs]
    online = [next(done) for _ in specs[:plan.online_specs] for _ in plan.online_configs]
    hard = [next(done) for _ in plan.hard_cases]
    bias_rows = [row for part in chunks(plan.biases_dps, shares) for row in next(done)]
    scale_rows = [row for part in chunks(plan.scales_pct, shares) for row in next(done)]

    batch = [r for m in matrix for r in m["batch"]]
    gate: dict[str, dict[str, float] | None] = {}
    for config in ("wheel-dgps", "wheel-gps"):
        rates = [v for m in matrix for v in m["gate"][config]]
        gate[config] = {k: float(np.mean([r[k] for r in rates])) for k in rates[0]} \
            if rates else None
    results["matrix"] = {
        "description": f"{len(specs)} simulated drive(s) ({', '.join(s.label for s in specs)}). "
        + MATRIX_DESCRIPTION.format(off=START_OFF_M),
        "rows": summarize_matrix(batch, configs),
        "gate_pass": gate,
        "all": [r.as_dict() for r in batch]}
    # figures: the profile fits of the first gyro-wheel drive
    first = next((r for r in batch if r.config == "gyro-wheel" and r.success
                  and r.method in ("heading", "curvature")), None)
    prof = {}
    for r in batch:
        if r.config == "gyro-wheel" and r.success and r.fitted and r.method not in prof \
                and (first is None or r.drive == first.drive):
            prof[r.method] = {**r.fitted, "title": f"{r.drive}: {r.method} image",
                              "sigma_shift_m": r.sigma_est_m, "shift_error_m": r.shift_error_m}
    series["profiles"] = prof
    evd = {}
    for r in batch:
        if r.drive == (first.drive if first else None) and r.method in ("heading", "affine") \
                and r.success and r.s_true is not None:
            evd[f"batch {r.method} (gyro-wheel)"] = {
                "s_m": r.s_true, "along_m": r.s_map - r.s_true, "sigma_m": None}
    # route decision: junction p curves on the gyro-wheel drives, and the online engine
    jcases = [c for m in matrix for c in m["junctions"]]
    online_rows = []
    pairs = [(s, c) for s in specs[:plan.online_specs] for c in plan.online_configs]
    for (spec, config), (row, ser) in zip(pairs, online, strict=True):
        online_rows.append(row)
        if ser and config == "city":
            evd[f"online engine ({config})"] = ser
            series.setdefault("map", {**ser["map"], "title": f"{spec.label}, {config}"})
    series["error_vs_distance"] = evd
    hard_rows = [row for rows, _ in hard for row in rows]
    # Table 8-2's rows (a hard case's variant) after all the cases, as one run lists them
    turned = "initial heading 10° off"
    hard_rows = [r for r in hard_rows if r["case"] != turned] + \
        [r for r in hard_rows if r["case"] == turned]
    jcases += [c for _, cases in hard for c in cases]
    results["hard_cases"] = hard_rows
    results["decision"] = {
        "description": (
            "Online: the engine of `trasse match` fed the decoded drive epoch by epoch; "
            "*correct road* = share of output epochs on the true OSM way (±1 s around way "
            "changes skipped), *decided* = share of epochs with one alternative left, errors "
            "are true along/cross-track errors of the output positions, exclusion = distance "
            "after a junction until the output stays decided on the right way. Junction table: "
            "the drive up to d metres after a junction (from 250 m before it) matched to the "
            "right and to the wrong branch; excluded when p = (σ_wrong − σ_right)/σ_right stays "
            "≥ 30 % (coordinates) or ≥ 50 % (profiles), §8.4.3."),
        "online": online_rows,
        "junctions": [{"case": c.get("case", c["drive"]), "method": c["method"],
                       "threshold": c["threshold"], "excluded_after_m": c["excluded_after_m"],
                       "junction_s_m": c["junction_s_m"],
                       "dissertation": "75–110 m (heading), 95–130 m (coordinates)"}
                      for c in jcases]}
    series["p_vs_distance"] = {
        f"{c.get('case', c['drive'].split(':')[1])} @{c['junction_s_m']:.0f} m {c['method']}": c
        for c in jcases[:15]}
    results["length_curve"] = matrix[0]["length_curve"]
    results["sweeps"] = {
        "description": (f"Drive {base.label}, gyro-wheel configuration, single-error runs as "
                        "in §7.2 (L1820): the gyro with only a bias (no scale, noise or drift; "
                        "no ZUPT correction: the bias is what the matcher sees), and all four "
                        "wheels with the same scale error (tyre circumference). *true along "
                        "error*: at the end of the drive."),
        "gyro_bias": bias_rows,
        "wheel_scale": scale_rows}
    _log("sweeps done")


def _real(results: dict[str, Any], data: Path, quick: bool, peers: bool,
          runner: Runner) -> None:
    from matcher.evaluation.kubicka import list_tracks, summarize_kubicka
    from matcher.evaluation.peers import FASTMM_SETTINGS, PEERS, available_peers
    root = data / "kubicka"
    names = list_tracks(root)
    if quick:
        names = [n for n in QUICK_KUBICKA if n in names]
    notes = []
    if names:
        installed = list(available_peers()) if peers else []
        if peers:
            missing = sorted(set(PEERS) - set(installed))
            if missing:
                notes.append(f"not installed here (pip install -e .[bench]): {', '.join(missing)}")
        notes.append("FMM proper (cyang-kth/fmm) has no wheel on PyPI (`pip download fmm` "
                     "fetches an unrelated 2012 package); fastmm, a maintained FMM fork with "
                     "wheels, stands in for it.")
        fmm = FASTMM_SETTINGS
        notes.append("One setting for every track, none tuned per track, each peer as its own "
                     "documentation advises: leuvenmapmatching DistanceMatcher with obs_noise "
                     "15 m, max_dist 100 m, non-emitting states, lattice width 5 (widened to 50 "
                     "when it dies); fastmm SHORTEST mode, UBODT delta "
                     f"{fmm['delta_m']:.0f} m, k {fmm['max_candidates']:.0f}, radius "
                     f"{fmm['radius_m']:.0f} m, GPS error {fmm['gps_error_m']:.0f} m, reverse "
                     f"tolerance {fmm['reverse_tolerance_m']:.0f} m (with 0 the tracks' jitter "
                     "breaks its paths); trasse the online engine with its defaults. A peer "
                     "that stops early is scored on what it matched.")
        if runner.parallel:
            notes.append("Run on a Dask cluster (--workers/--scheduler): the matchers of one "
                         "track run one after the other on one worker, so their times compare; "
                         "other tracks ran beside them, so absolute times include that load.")
        rows = runner.run([Unit(f"kubicka {n}", kubicka_unit, (n, root, installed))
                           for n in names])
        k: dict[str, Any] = {"tracks": [r for track in rows for r in track]}
        k["summary"] = summarize_kubicka(k["tracks"])
        caps = {name: info for name, info in PEERS.items()}
        caps["trasse (GNSS only)"] = {"dead_reckoning": "yes (wheels, gyro; not in this "
                                      "GNSS-only benchmark)", "online_output": "yes, every epoch",
                                      "confidence": "yes: σ along, p, decided"}
        k["capabilities"] = caps
        k["notes"] = notes
        results["kubicka"] = k
    else:
        results["meta"]["notes"].append(f"{root} absent: Kubicka benchmark skipped")
    if (data / "comma2k19").is_dir() or (data / "genivi").is_dir():
        _guarded(results, "time referencing", _timeref, results, data)


def _timeref(results: dict[str, Any], data: Path) -> None:
    from matcher.evaluation.timeref import evaluate_timeref

    results["timeref"] = evaluate_timeref(data)
    _log(f"time referencing: {len(results['timeref'])} estimates")


def _benchmarks(out: Path) -> dict[str, Any]:
    """Run ``python -m benchmarks`` as ``./dev bench`` does and copy the JSON it writes
    (``out/bench/*.json`` of the repository) into ``DIR/bench``.

    Like ``./dev bench`` it runs inside a private network namespace when this process may
    create one (the logger benchmark needs CAN multicast on loopback), and with no extra
    arguments (benchmark modules parse the command line themselves).
    """
    bench_out = out / "bench"
    bench_out.mkdir(parents=True, exist_ok=True)
    source = REPO / "out" / "bench"
    cmd = [sys.executable, "-m", "benchmarks"]
    if shutil.which("unshare") and subprocess.run(["unshare", "-n", "true"], check=False,
                                                  capture_output=True).returncode == 0:
        cmd = ["unshare", "-n", "bash", "-c", "ip link set lo up && ip route add 239.0.0.0/8 "
               'dev lo && exec "$@"', "_", *cmd]
    t0 = time.perf_counter()
    started = time.time()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, check=False)
    (bench_out / "stdout.txt").write_text(proc.stdout + proc.stderr)
    found = {}
    for p in sorted(source.glob("*.json")) if source.is_dir() else []:
        if p.stat().st_mtime >= started - 1:  # written by this run
            shutil.copy2(p, bench_out / p.name)
            found[p.stem] = json.loads(p.read_text())
    return {"returncode": proc.returncode, "seconds": time.perf_counter() - t0,
            "results": found}


def _guarded(results: dict[str, Any], name: str, fn, *fn_args) -> None:
    """Run one part; a failure is reported in the report's notes instead of ending the run
    (one broken part must not hide the other parts' numbers)."""
    try:
        fn(*fn_args)
    except Exception as exc:
        import traceback

        _log(f"{name} failed: {exc!r}\n{traceback.format_exc()}")
        results["meta"]["notes"].append(f"part '{name}' failed: {exc!r} (see stderr)")


def _check_outputs(args: argparse.Namespace) -> None:
    """The report folder is a folder (made here); --json-out is none of the report's own
    files and not a file of the data folder."""
    from matcher.evaluation.report import FIGURES

    out: Path = args.output
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: -o/--output must be a folder, and this is a file")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TrasseError(f"{out}: cannot create the report folder: {exc.strerror or exc}"
                          ) from None
    if args.json_out:
        check_output(args.json_out, inputs=[args.data], what="JSON results",
                     replace_recordings=args.force)
        check_distinct([("--json-out", args.json_out), ("-o", out / "report.md"),
                        *(("-o", out / f) for f in FIGURES),
                        ("-o", out / "town.osm")])


def run(args: argparse.Namespace) -> int:
    from matcher.evaluation.findings import check_findings
    from matcher.evaluation.report import write_report
    from vehicle.progress import progress
    from vehicle.town import write_town

    global _QUIET, _STEPS
    _QUIET = bool(args.quiet)
    with progress(None, "eval", unit="step", quiet=args.quiet) as steps:
        _STEPS = steps
        try:
            return _run(args, check_findings, write_report, write_town)
        finally:
            _STEPS = None


def _wants_cluster(args: argparse.Namespace) -> bool:
    """Whether the units go to a Dask cluster; a usage error (Dask missing, a negative count)
    before anything is written."""
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers {args.workers}: must be 0 (serial) or more")
    if not args.workers and args.scheduler is None:
        return False
    from vehicle.dask_cluster import require_dask

    require_dask("--workers/--scheduler")
    return True


def _cluster(args: argparse.Namespace, stack: ExitStack) -> Runner:
    """The runner of the units: serial, or on a Dask cluster connected here (before minutes
    of work, so a wrong address fails at once; closed by ``stack``)."""
    if not _wants_cluster(args):
        return Runner(None, _log)
    from vehicle.dask_cluster import connect, worker_count

    client = stack.enter_context(connect(args.scheduler, args.workers))
    n = worker_count(client)
    _log(f"cluster: {args.scheduler or 'local'}, {n} workers")
    return Runner(client, _log, workers=n)


def _run(args: argparse.Namespace, check_findings, write_report, write_town) -> int:
    t0 = time.perf_counter()
    out: Path = args.output
    _wants_cluster(args)
    if args.bench and not (REPO / "benchmarks" / "__main__.py").is_file():
        raise UsageError("--bench runs the repository's benchmarks/ and needs a source checkout "
                         f"of trasse (not found beside {REPO / 'matcher'})")
    _check_outputs(args)  # before minutes of work, not after
    with ExitStack() as stack:
        runner = _cluster(args, stack)
        results, series = _evaluate(args, out, runner, write_town)
    if args.bench:
        _log("benchmarks (python -m benchmarks)")
        results["benchmarks"] = _benchmarks(out)
    return _finish(args, results, series, t0, check_findings, write_report)


def _evaluate(args: argparse.Namespace, out: Path, runner: Runner, write_town
              ) -> tuple[dict[str, Any], dict[str, Any]]:
    """Every section but the benchmarks: (results, figure series)."""
    (out / "drives").mkdir(exist_ok=True)
    with atomic_path(out / "town.osm", what="town map") as tmp:
        write_town(tmp)
    town = out / "town.osm"
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    results: dict[str, Any] = {"meta": {
        "created_utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "command": "trasse eval " + " ".join(a for a in sys.argv[2:]) if len(sys.argv) > 1
        and sys.argv[1] == "eval" else "trasse eval",
        "quick": bool(args.quick),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, load {load:.1f}, "
                   f"Python {platform.python_version()}",
        "notes": []}}
    if runner.parallel:
        results["meta"]["cluster"] = (f"{args.scheduler or 'local Dask cluster'}, "
                                      f"{runner.workers} workers")
    series: dict[str, Any] = {}
    plan = simulated_plan(town, args.data, args.quick, args.seed)
    _guarded(results, "simulated drives", _simulated, results, series, plan, town, args.seed,
             out, runner)
    if args.data.is_dir():
        _guarded(results, "real data", _real, results, args.data, args.quick, not args.no_peers,
                 runner)
    else:
        results["meta"]["notes"].append(f"{args.data} absent: real-data sections skipped")
    return results, series


def _finish(args: argparse.Namespace, results: dict[str, Any], series: dict[str, Any],
            t0: float, check_findings, write_report) -> int:
    out: Path = args.output
    results["findings"] = check_findings(results)
    results["meta"]["seconds"] = time.perf_counter() - t0
    files = write_report(_plain(results), series, out)
    if args.json_out:
        with atomic_open(args.json_out, "w", inputs=[args.data], what="JSON results",
                         replace_recordings=args.force) as f:
            f.write(json.dumps(_plain(results), indent=1))
    if args.json:
        print(json.dumps(_plain(results)))
    if args.quiet and not args.json:
        return 0
    text = sys.stderr if args.json else sys.stdout  # stdout is the JSON's alone
    print(f"report: {files[0]}  ({len(files) - 1} figures, {results['meta']['seconds']:.0f} s)",
          file=text)
    for f in results["findings"]:
        mark = {True: "yes", False: "NO", None: "n/a"}[f["reproduced"]]
        print(f"  [{mark:>3}] {f['finding']}: {f['measured']}", file=text)
    return 0
