"""Online engine per-measurement cost (target: ≥ 1000× real time): ``feed`` one by one
against ``feed_run`` (the runs between fixes as columns, the file path) on the same decoded
measurements, same process, alternating runs.

Run: ``.venv/bin/python benchmarks/bench_engine.py`` (simulates the Krems 300 s ``city``
drive, seed 1, from ``../shared/data/osm/krems.osm.gz``, or the synthetic town when the shared
data is absent; ``--recording FILE --map MAP`` matches a recording instead). Reports engine
seconds (min and median of ``--repeat`` runs), the ratio, times real time, and the epoch time
p50/p99 (one-by-one: the ``feed`` call that produced the epoch; batched: the ``feed`` or
``feed_run`` call per fix-to-fix run, shared by the epochs it produced). The outputs of both
paths are compared field by field as a check. Expect noise on a shared machine.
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

from benchmarks.matcher_drives import DriveCache, DriveCase  # noqa: E402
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


def _one_by_one(net, measurements) -> tuple[float, list[float], list]:
    engine = OnlineMatcher(net, EngineConfig())
    epochs, outs = [], []
    clock = time.perf_counter
    start = clock()
    for m in measurements:
        t0 = clock()
        produced = engine.feed(m)
        if produced:
            epochs.append(clock() - t0)
            outs.extend(produced)
    return clock() - start, epochs, outs


def _batched(net, groups) -> tuple[float, list[float], list]:
    engine = OnlineMatcher(net, EngineConfig())
    epochs, outs = [], []
    clock = time.perf_counter
    start = clock()
    for g in groups:
        t0 = clock()
        produced = engine.feed_run(g) if type(g) is OdometryRun else engine.feed(g)
        if produced:
            epochs.extend([(clock() - t0) / len(produced)] * len(produced))
            outs.extend(produced)
    return clock() - start, epochs, outs


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--recording", type=Path, default=None, help="match this MCAP file")
    parser.add_argument("--map", type=Path, default=None, help="its road map")
    parser.add_argument("--repeat", type=int, default=5, help="runs per path (default 5)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        if args.recording is not None:
            if args.map is None:
                parser.error("--recording needs --map")
            net, recording, label = load_map(args.map), args.recording, args.recording.name
        else:
            cache = DriveCache(Path(tmp))
            map_path = KREMS if KREMS.is_file() else cache.town_path()
            case = DriveCase("krems" if KREMS.is_file() else "town", map_path, seed=1)
            net, recording, label = cache.network(map_path), cache.recording(case), case.label
        measurements = _measurements(recording)
    groups = split_runs(measurements)
    span_s = (measurements[-1].t_ns - measurements[0].t_ns) * 1e-9
    times: dict[str, list[float]] = {"feed": [], "feed_run": []}
    p99: dict[str, list[float]] = {"feed": [], "feed_run": []}
    p50: dict[str, list[float]] = {"feed": [], "feed_run": []}
    outs = {}
    for _ in range(args.repeat):
        for name, run in (("feed", lambda: _one_by_one(net, measurements)),
                          ("feed_run", lambda: _batched(net, groups))):
            wall, epochs, outs[name] = run()
            times[name].append(wall)
            p50[name].append(float(np.percentile(epochs, 50)))
            p99[name].append(float(np.percentile(epochs, 99)))
    same = outs["feed"] == outs["feed_run"]
    print(f"{label}: {len(measurements)} measurements, {len(outs['feed'])} epochs, "
          f"{span_s:.0f} s of driving; outputs identical: {same}")
    result: dict = {"drive": label, "epochs": len(outs["feed"]), "identical": same}
    for name in times:
        best, median = min(times[name]), statistics.median(times[name])
        print(f"  {name:10s} engine {best:.3f} s (median {median:.3f}), "
              f"{span_s / best:.0f}x real time, epoch p50 {min(p50[name]) * 1e3:.2f} ms "
              f"p99 {min(p99[name]) * 1e3:.2f} ms")
        result[name] = {"engine_s": best, "median_s": median, "realtime_x": span_s / best,
                        "epoch_p99_ms": min(p99[name]) * 1e3}
    ratio = min(times["feed"]) / min(times["feed_run"])
    print(f"  feed / feed_run: {ratio:.2f}")
    result["ratio"] = ratio
    return result


if __name__ == "__main__":
    main()
