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
from pathlib import Path
from typing import Any

import numpy as np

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

examples:
  trasse eval --quick -o out/eval                     # under 2 minutes
  trasse eval -o out/eval-full --bench                # everything, with the benchmarks
  trasse eval --quick --no-peers --json | jq .findings
  trasse eval --quick --json-out numbers.json
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EXAMPLES
    parser.add_argument("--quick", action="store_true",
                        help="small matrix (one town drive, 3 Kubicka tracks): under 2 minutes")
    parser.add_argument("-o", "--output", type=Path, default=REPO / "out" / "eval",
                        metavar="DIR",
                        help="where report.md and the figures go (default: out/eval)")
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


def _simulated(results: dict[str, Any], series: dict[str, Any], town: Path, data: Path,
               quick: bool, seed: int, out: Path) -> None:
    from matcher.evaluation.batch import CONFIGS
    from matcher.evaluation.scenarios import (
        DriveSpec,
        hard_cases,
        junction_p_curves,
        length_curve,
        online_run,
        run_matrix,
        summarize_matrix,
        sweep_gyro_bias,
        sweep_wheel_scale,
    )

    configs = list(CONFIGS)
    specs = [DriveSpec(town, None, seed, 150.0)] if quick else \
        [DriveSpec(town, None, seed + k, 240.0) for k in range(3)]
    maps = ["town.osm (bundled synthetic town)"]
    if not quick:
        for name in FULL_OSM:
            if (data / "osm" / name).is_file():
                specs.append(DriveSpec(data / "osm" / name, None, seed, 240.0))
                maps.append(f"{name} (OpenStreetMap)")
    results["meta"]["maps"] = maps
    batch, drives = run_matrix(specs, configs, progress=_log, mcap_dir=out / "drives")
    results["matrix"] = {
        "description": (
            f"{len(specs)} simulated drive(s) ({', '.join(s.label for s in specs)}); every "
            "configuration drives the same route with the simulator's cheap-sensor errors "
            "(1 % left/right wheel scale, gyro bias 0.5 °/s, drift, noise; DGPS/GPS-2000 "
            "receiver models). Each drive is matched as a whole against its true route "
            "(as Table 8-1). Medians over drives. *est. σ*: σ0 (coordinates) or σ(u) "
            "(profiles); *true shift error*: |estimated − true| map arclength at the end; "
            "along/cross RMS over all samples. The odometer's left/right scale difference is "
            "calibrated first by a curvature-image fit (as Czommer did, L2189); the gyro bias "
            "by its standstill mean (ZUPT)."),
        "rows": summarize_matrix(batch, configs),
        "gate_pass": _gate_pass(drives),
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
    jcases = []
    for name, d in drives.items():
        if name.endswith(":gyro-wheel"):
            jcases += junction_p_curves(d, "gyro-wheel", limit=1 if quick else 3)
            _log(f"junctions {name}: {len(jcases)} curves so far")
    online_rows = []
    for spec in specs[: 1 if quick else len(specs)]:
        for config in ("wheel-dgps", "wheel-gps", "city"):
            row, ser = online_run(spec, config)
            online_rows.append(row)
            if ser and config == "city":
                evd[f"online engine ({config})"] = ser
                series.setdefault("map", {**ser["map"], "title": f"{spec.label}, {config}"})
            _log(f"online {spec.label} {config}: {row.get('epochs')} epochs, correct road "
                 f"{row.get('correct_road_rate')}")
    series["error_vs_distance"] = evd
    hard_rows, hard_j, _ = hard_cases(
        town, seed=seed, cases=["hairpins", "dual-carriageway", "slip-road", "long-straight"]
        if quick else None, progress=_log)
    jcases += hard_j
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
    base = specs[0]
    d0 = next(d for n, d in drives.items() if n.endswith(":gyro-wheel"))
    results["length_curve"] = length_curve(d0, "gyro-wheel",
                                           [200.0, 400.0, 800.0, 1600.0] if quick else
                                           [200.0, 400.0, 800.0, 1600.0, 2400.0])
    biases = [0.0, 0.5, 2.0, 5.0] if quick else [0.0, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0]
    scales = [0.0, 2.0, 5.0] if quick else [0.0, 1.0, 2.0, 5.0, 10.0, 15.0]
    results["sweeps"] = {
        "description": (f"Drive {base.label}, gyro-wheel configuration, single-error runs as "
                        "in §7.2 (L1820): the gyro with only a bias (no scale, noise or drift; "
                        "no ZUPT correction: the bias is what the matcher sees), and all four "
                        "wheels with the same scale error (tyre circumference). *true along "
                        "error*: at the end of the drive."),
        "gyro_bias": sweep_gyro_bias(base, biases),
        "wheel_scale": sweep_wheel_scale(base, scales)}
    _log("sweeps done")


def _gate_pass(drives: dict[str, Any]) -> dict[str, float | None]:
    """Share of (D)GPS fixes passing the 0.5 m increment gate (diss. 8.2.3–8.2.4: DGPS ≈ 62 %,
    GPS ≈ 40 %)."""
    from matcher.evaluation.batch import _gated_fixes

    out: dict[str, float | None] = {}
    for config, corrected in (("wheel-dgps", True), ("wheel-gps", False)):
        rates = [float(_gated_fixes(d, corrected)[0].mean()) for name, d in drives.items()
                 if name.endswith(f":{config}") and d.fix_t_s.size]
        out[config] = float(np.mean(rates)) if rates else None
    return out


def _real(results: dict[str, Any], data: Path, quick: bool, peers: bool) -> None:
    from matcher.evaluation.kubicka import list_tracks, run_kubicka, run_trasse
    from matcher.evaluation.peers import FASTMM_SETTINGS, PEERS, available_peers, run_peer
    root = data / "kubicka"
    names = list_tracks(root)
    if quick:
        names = [n for n in QUICK_KUBICKA if n in names]
    notes = []
    if names:
        matchers = {"trasse (GNSS only)": lambda tr: run_trasse(tr, root)}
        if peers:
            for name in available_peers():
                matchers[name] = lambda tr, name=name: run_peer(name, tr)
            missing = sorted(set(PEERS) - set(available_peers()))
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
        k = run_kubicka(names, matchers, root, progress=_log)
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


def _run(args: argparse.Namespace, check_findings, write_report, write_town) -> int:
    t0 = time.perf_counter()
    out: Path = args.output
    _check_outputs(args)  # before minutes of work, not after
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
    series: dict[str, Any] = {}
    _guarded(results, "simulated drives", _simulated, results, series, town, args.data,
             args.quick, args.seed, out)
    if args.data.is_dir():
        _guarded(results, "real data", _real, results, args.data, args.quick, not args.no_peers)
    else:
        results["meta"]["notes"].append(f"{args.data} absent: real-data sections skipped")
    if args.bench:
        _log("benchmarks (python -m benchmarks)")
        results["benchmarks"] = _benchmarks(out)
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
