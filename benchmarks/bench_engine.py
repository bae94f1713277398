"""Online engine per-measurement cost (target: ≥ 1000× real time): ``feed`` one by one
against ``feed_run`` (the runs between fixes as columns, the file path) on the same decoded
measurements, same process, alternating runs.

Run: ``.venv/bin/python benchmarks/bench_engine.py`` (simulates the Krems 300 s ``city``
drive, seed 1, from ``../shared/data/osm/krems.osm.gz``, or the synthetic town when the shared
data is absent; ``--gnss-hz 10`` with the receiver at 10 Hz; ``--scenario gyro-wheel --map
monaco.osm.gz`` a drive without GNSS, started from a position 10–20 m off the true one as the
matcher benchmark does; ``--recording FILE --map MAP`` matches a recording instead). Reports
engine seconds (min and median of ``--repeat`` runs), the ratio, times real time, and the
epoch time mean/p50/p99 (one-by-one: the ``feed`` call that produced the epoch; batched: the
``feed`` or ``feed_run`` call per fix-to-fix run, shared by the epochs it produced), in wall
time and in the thread's CPU time (``time.thread_time``: what a shared machine's preemption
leaves out). The outputs of both paths are compared field by field as a check. Expect noise
on a shared machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from benchmarks.matcher_drives import OSM, DriveCache, DriveCase, offset_start  # noqa: E402
from matcher.online.engine import EngineConfig, OnlineMatcher  # noqa: E402
from matcher.online.inputs import MeasurementDecoder, OdometryRun, split_runs  # noqa: E402
from matcher.online.source import iter_recording, profile_for  # noqa: E402
from matcher.roadmap import load_map  # noqa: E402
from vehicle.records import Diagnostic  # noqa: E402

KREMS = REPO.parent / "shared" / "data" / "osm" / "krems.osm.gz"


def _measurements(recording: Path) -> list[object]:
    decoder = MeasurementDecoder(profile_for(recording, None))
    out: list[object] = []
    for batch in iter_recording(recording).batches():
        out.extend(m for m in decoder.decode_batch(batch) if type(m) is not Diagnostic)
    return out


def _one_by_one(net, measurements, config: EngineConfig
                ) -> tuple[float, list[float], list[float], list]:
    engine = OnlineMatcher(net, config)
    epochs, cpu, outs = [], [], []
    clock, thread = time.perf_counter, time.thread_time
    start = clock()
    for m in measurements:
        t0, c0 = clock(), thread()
        produced = engine.feed(m)
        if produced:
            cpu.append(thread() - c0)
            epochs.append(clock() - t0)
            outs.extend(produced)
    return clock() - start, epochs, cpu, outs


def _batched(net, groups, config: EngineConfig) -> tuple[float, list[float], list[float], list]:
    engine = OnlineMatcher(net, config)
    epochs, cpu, outs = [], [], []
    clock, thread = time.perf_counter, time.thread_time
    start = clock()
    for g in groups:
        t0, c0 = clock(), thread()
        produced = engine.feed_run(g) if type(g) is OdometryRun else engine.feed(g)
        if produced:
            n = len(produced)
            cpu.extend([(thread() - c0) / n] * n)
            epochs.extend([(clock() - t0) / n] * n)
            outs.extend(produced)
    return clock() - start, epochs, cpu, outs


def _start_of(recording: Path, seed: int) -> tuple[float, float, float]:
    """A start position 10–20 m off the drive's first true pose (``/truth/pose``)."""
    import json

    from mcap.reader import make_reader

    with recording.open("rb") as f:
        for _schema, _channel, message in make_reader(f).iter_messages(topics=["/truth/pose"]):
            pose = json.loads(message.data)
            return offset_start(float(pose["lat"]), float(pose["lon"]), seed)
    raise SystemExit(f"{recording}: no /truth/pose to start from")


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--recording", type=Path, default=None, help="match this MCAP file")
    parser.add_argument("--map", type=Path, default=None,
                        help="its road map (without --recording: an extract in "
                             "../shared/data/osm to simulate on, by name)")
    parser.add_argument("--gnss-hz", type=float, default=1.0,
                        help="simulated receiver rate (default 1)")
    parser.add_argument("--scenario", default="city",
                        help="simulator sensor scenario (default city; gyro-wheel and "
                             "odometer have no GNSS and start 10–20 m off)")
    parser.add_argument("--seed", type=int, default=1, help="simulation seed (default 1)")
    parser.add_argument("--repeat", type=int, default=5, help="runs per path (default 5)")
    args = parser.parse_args(argv)
    config = EngineConfig()
    with tempfile.TemporaryDirectory() as tmp:
        if args.recording is not None:
            if args.map is None:
                parser.error("--recording needs --map")
            net, recording, label = load_map(args.map), args.recording, args.recording.name
        else:
            cache = DriveCache(Path(tmp))
            map_path = (OSM / args.map.name if args.map is not None else
                        KREMS if KREMS.is_file() else cache.town_path())
            case = DriveCase(map_path.name.split(".")[0], map_path, seed=args.seed,
                             gnss_rate_hz=args.gnss_hz, scenario=args.scenario)
            net, recording, label = cache.network(map_path), cache.recording(case), case.label
        if args.scenario in ("gyro-wheel", "odometer"):
            config = EngineConfig(start=_start_of(recording, args.seed))
        measurements = _measurements(recording)
    groups = split_runs(measurements)
    span_s = (measurements[-1].t_ns - measurements[0].t_ns) * 1e-9
    times: dict[str, list[float]] = {"feed": [], "feed_run": []}
    p99: dict[str, list[float]] = {"feed": [], "feed_run": []}
    p50: dict[str, list[float]] = {"feed": [], "feed_run": []}
    mean: dict[str, list[float]] = {"feed": [], "feed_run": []}
    cpu99: dict[str, list[float]] = {"feed": [], "feed_run": []}
    cpu_max: dict[str, list[float]] = {"feed": [], "feed_run": []}
    outs = {}
    for _ in range(args.repeat):
        for name, run in (("feed", lambda: _one_by_one(net, measurements, config)),
                          ("feed_run", lambda: _batched(net, groups, config))):
            wall, epochs, cpu, outs[name] = run()
            times[name].append(wall)
            p50[name].append(float(np.percentile(epochs, 50)))
            mean[name].append(float(np.mean(epochs)))
            p99[name].append(float(np.percentile(epochs, 99)))
            cpu99[name].append(float(np.percentile(cpu, 99)))
            cpu_max[name].append(max(cpu))
    same = outs["feed"] == outs["feed_run"]
    print(f"{label}: {len(measurements)} measurements, {len(outs['feed'])} epochs, "
          f"{span_s:.0f} s of driving; outputs identical: {same}")
    result: dict = {"drive": label, "epochs": len(outs["feed"]), "identical": same}
    for name in times:
        best, median = min(times[name]), statistics.median(times[name])
        print(f"  {name:10s} engine {best:.3f} s (median {median:.3f}), "
              f"{span_s / best:.0f}x real time, epoch mean {min(mean[name]) * 1e3:.2f} ms "
              f"p50 {min(p50[name]) * 1e3:.2f} ms p99 {min(p99[name]) * 1e3:.2f} ms; CPU p99 "
              f"{statistics.median(cpu99[name]) * 1e3:.2f} ms, max "
              f"{statistics.median(cpu_max[name]) * 1e3:.2f} ms (medians over the runs)")
        result[name] = {"engine_s": best, "median_s": median, "realtime_x": span_s / best,
                        "epoch_p99_ms": min(p99[name]) * 1e3,
                        "epoch_mean_ms": min(mean[name]) * 1e3,
                        "epoch_cpu_p99_ms": statistics.median(cpu99[name]) * 1e3}
    ratio = min(times["feed"]) / min(times["feed_run"])
    print(f"  feed / feed_run: {ratio:.2f}")
    result["ratio"] = ratio
    return result


if __name__ == "__main__":
    main()
