"""The matcher's input path: recording file → measurement stream, before the engine.

Run: ``.venv/bin/python benchmarks/bench_inputs.py`` (about half a minute; ``--duration`` sets
the drive). Simulates the ``city`` scenario through the bundled town (bench profile: front
wheel pulses, yaw rate and speed at 50 Hz each, DGPS 1 Hz; 300 s = 45,000 CAN frames), writes
it with the project's writer, and times in the same process, interleaved, best of
``--repeats`` (so machine load hits both alike):

* old: ``iter_recording`` (replay reader, one ``CanFrame`` per message) +
  ``MeasurementDecoder.decode`` per record;
* new: ``iter_recording(...).batches()`` (CAN as numpy columns) +
  ``MeasurementDecoder.decode_batch``;
* runs: the same batches through ``MeasurementDecoder.decode_runs`` (what ``trasse match``
  feeds the engine: the odometry between fixes as columns, no object per step or sample);

and checks that all three give the same measurements. Prints µs per CAN frame all-in, the file →
measurements wall time and the ratio; the target is ≤ 0.15 s for the 300 s drive (the
engine's share of the 1000x real-time budget is the rest of 0.3 s). The load
average is printed with the numbers: on a shared machine they are noisy.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from matcher.online.inputs import MeasurementDecoder, OdometryRun, split_runs  # noqa: E402
from matcher.online.source import iter_recording, profile_for  # noqa: E402
from matcher.roadmap import load_map  # noqa: E402
from vehicle.simulator.simulate import simulate, write_mcap  # noqa: E402
from vehicle.town import write_town  # noqa: E402


def per_record(path: Path, profile) -> list[object]:
    decoder = MeasurementDecoder(profile)
    return [m for record in iter_recording(path) for m in decoder.decode(record)]


def batched(path: Path, profile) -> list[object]:
    decoder = MeasurementDecoder(profile)
    return [m for batch in iter_recording(path).batches() for m in decoder.decode_batch(batch)]


def runs(path: Path, profile) -> list[object]:
    decoder = MeasurementDecoder(profile)
    return [m for batch in iter_recording(path).batches() for m in decoder.decode_runs(batch)]


def _steps(items: list[object]) -> list[tuple]:
    """Each odometry step with the yaw sample it sees, fixes and diagnostics as they are:
    runs cut differently compare equal when they feed the engine the same."""
    out: list[tuple] = []
    yaw = None
    for m in items:
        if type(m) is not OdometryRun:
            out.append((m,))
            continue
        c = m.steps
        for k in range(m.lo, m.hi):
            seen = yaw if c.yaw_t[k] is None else (c.yaw_rate[k], c.yaw_t[k])
            out.append((c.t_ns[k], c.ds_m[k], c.dphi_rad[k], c.dt_s[k], seen))
        yaw = m.last_yaw or yaw
    return out


def stages(path: Path, profile) -> dict[str, float]:
    """Seconds of the batch path's two halves: reading the file, decoding the batches."""
    from matcher.online.source import MATCHER_TOPICS
    from replay.reader import iter_column_batches

    t0 = time.perf_counter()
    batches = list(iter_column_batches([path], MATCHER_TOPICS))
    t1 = time.perf_counter()
    decoder = MeasurementDecoder(profile)
    for batch in batches:
        decoder.decode_batch(batch)
    return {"read_s": t1 - t0, "decode_s": time.perf_counter() - t1}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=300.0, help="drive length [s]")
    parser.add_argument("--repeats", type=int, default=5, help="best of (default 5)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        town = write_town(Path(tmp) / "town.osm")
        sim = simulate(load_map(town), "city", seed=0, duration_s=args.duration, map_path=town)
        path = write_mcap(sim, Path(tmp) / "city.mcap")
        profile = profile_for(path, None)
        frames = len(sim.can_frames)
        old = per_record(path, profile)
        new = batched(path, profile)
        same = old == new and [type(m) for m in old] == [type(m) for m in new]
        same_runs = _steps(runs(path, profile)) == _steps(split_runs(new))
        best = {"old": math.inf, "new": math.inf, "runs": math.inf}
        for _ in range(args.repeats):
            for name, fn in (("old", per_record), ("new", batched), ("runs", runs)):
                t0 = time.perf_counter()
                fn(path, profile)
                best[name] = min(best[name], time.perf_counter() - t0)
        split = min((stages(path, profile) for _ in range(args.repeats)),
                    key=lambda s: s["read_s"] + s["decode_s"])
    load = os.getloadavg()
    us = {k: 1e6 * v / frames for k, v in best.items()}
    print(f"Matcher input path, simulated city drive {args.duration:.0f} s: {frames} CAN frames, "
          f"{len(sim.fixes)} fixes -> {len(new)} measurements (identical to per-record: {same})")
    print(f"  per-record (old): {best['old']:.3f} s = {us['old']:.2f} µs/frame")
    print(f"  batches    (new): {best['new']:.3f} s = {us['new']:.2f} µs/frame "
          f"(read {split['read_s']:.3f} s + decode {split['decode_s']:.3f} s)")
    print(f"  runs       (new): {best['runs']:.3f} s = {us['runs']:.2f} µs/frame "
          f"(decode_runs, identical: {same_runs})")
    print(f"  speed-up {best['old'] / best['new']:.1f}x; file -> measurements "
          f"{best['new']:.3f} s (target <= 0.15 s for 300 s); "
          f"{args.duration / best['new']:,.0f}x real time")
    print(f"  load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores")
    return {"duration_s": args.duration, "frames": frames, "measurements": len(new),
            "identical": same, "identical_runs": same_runs, "old_s": best["old"],
            "new_s": best["new"], "runs_s": best["runs"],
            "old_us_per_frame": us["old"], "new_us_per_frame": us["new"],
            "speedup": best["old"] / best["new"], **split, "loadavg": list(load)}


if __name__ == "__main__":
    main()
