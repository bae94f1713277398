"""Kubicka GNSS-only matching, the engine alone: speed with the map preparation apart, the
profile, and which tracks lose length where.

Run: ``.venv/bin/python benchmarks/bench_kubicka.py [--tracks N] [--profile] [--worst 12]
[--baseline]``.
Every track's map is read and indexed first (the one-time preparation, reported apart), the
fixes made into records, then fed to a fresh :class:`OnlineMatcher` per track; fixes/s are
given in CPU time (``time.process_time``, which a loaded machine disturbs far less than wall
time) and wall time. Scored as ``benchmarks/bench_matcher.py`` scores Kubicka: length-weighted
route accuracy 1 − (added + missed) / true length, arcs as multisets. ``--profile`` runs the
matching under cProfile and prints the functions by own time; the worst tracks' table splits
the missed and added length into the stretches before the first and after the last matched
true arc (tracks that begin or end off the true road) and the rest, and counts the fresh
candidate sets (re-inits) and the excluded rivals revived instead (revivals).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from matcher.evaluation.metrics import route_accuracy  # noqa: E402
from matcher.online.engine import EngineConfig, OnlineMatcher  # noqa: E402
from matcher.online.tuning import EngineTuning  # noqa: E402
from matcher.roadmap import load_map  # noqa: E402
from matcher.roadmap.kubicka import load_kubicka_track  # noqa: E402
from vehicle.records import FixQuality, GnssFix  # noqa: E402

DATA = REPO.parent / "shared" / "data" / "kubicka"


def prepare(limit: int | None) -> tuple[list[tuple], float]:
    """(name, network, track, fixes) per track and the seconds of map load + index."""
    jobs = []
    spent = 0.0
    for folder in sorted(p for p in DATA.iterdir() if p.is_dir())[:limit]:
        track = load_kubicka_track(folder)
        t0 = time.perf_counter()
        net = load_map(folder)
        net.index  # noqa: B018 (built now, not at the first fix)
        spent += time.perf_counter() - t0
        fixes = [GnssFix(round(t * 1e9), "kubicka", float(lat), float(lon), FixQuality.GPS)
                 for lon, lat, t in zip(track.lon, track.lat, track.t, strict=True)]
        jobs.append((folder.name, net, track, fixes))
    return jobs, spent


def match_all(jobs: list[tuple], baseline: bool = False) -> list[dict]:
    """One row per track. ``baseline``: each track is matched a second time right after, with
    the GNSS-only light epoch off (``EngineTuning.gnss_only_light_epoch``: every fix a full
    epoch), its CPU seconds in ``base_cpu_s`` and its route checked to be the same."""
    rows = []
    full = EngineConfig(tuning=replace(EngineTuning(), gnss_only_light_epoch=False))
    for name, net, track, fixes in jobs:
        engine = OnlineMatcher(net)
        cpu, wall = time.process_time(), time.perf_counter()
        for fix in fixes:
            engine.feed(fix)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        base_cpu = None
        if baseline:
            ref = OnlineMatcher(net, full)
            base_cpu = time.process_time()
            for fix in fixes:
                ref.feed(fix)
            base_cpu = time.process_time() - base_cpu
            if ref.route() != engine.route():
                raise SystemExit(f"{name}: the light epoch changed the route")
        got, truth = engine.route(), track.route.tolist()
        length = net.edge_length
        acc = route_accuracy(truth, got, dict(enumerate(length.tolist())))
        on_truth, in_got = set(truth), set(got)
        hit = [i for i, e in enumerate(truth) if e in in_got]
        ghit = [i for i, e in enumerate(got) if e in on_truth]
        rows.append({
            "track": name, "fixes": len(fixes), "cpu_s": cpu, "wall_s": wall, "acc": acc,
            "missed_start": float(length[truth[:hit[0]]].sum()) if hit else acc.removed_m,
            "missed_end": float(length[truth[hit[-1] + 1:]].sum()) if hit else 0.0,
            "added_start": float(length[got[:ghit[0]]].sum()) if ghit else acc.added_m,
            "added_end": float(length[got[ghit[-1] + 1:]].sum()) if ghit else 0.0,
            "reinit": sum(1 for d in engine.diagnostics if d.kind == "relocalise"),
            "revived": sum(1 for d in engine.diagnostics if d.kind == "revived"),
            "base_cpu_s": base_cpu})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="examples: bench_kubicka.py --tracks 10 --profile; "
                                            "bench_kubicka.py --baseline --worst 0")
    parser.add_argument("--tracks", type=int, help="only the first N tracks (default all)")
    parser.add_argument("--profile", action="store_true", help="run the matching in cProfile")
    parser.add_argument("--worst", type=int, default=12, help="rows of the worst-track table")
    parser.add_argument("--baseline", action="store_true",
                        help="also match each track with the GNSS-only light epoch off, in "
                             "the same process right after (same route required), and print "
                             "the CPU ratio")
    args = parser.parse_args(argv)
    if args.tracks is not None and args.tracks < 1:
        parser.error(f"--tracks {args.tracks}: must be at least 1")
    if not DATA.is_dir():
        print(f"{DATA}: no Kubicka data", file=sys.stderr)
        return 1
    jobs, prep_s = prepare(args.tracks)
    profiler = cProfile.Profile() if args.profile else None
    if profiler:
        profiler.enable()
    rows = match_all(jobs, args.baseline)
    if profiler:
        profiler.disable()
        pstats.Stats(profiler).sort_stats("tottime").print_stats(20)
    fixes = sum(r["fixes"] for r in rows)
    true_m = sum(r["acc"].true_length_m for r in rows)
    wrong_m = sum(r["acc"].added_m + r["acc"].removed_m for r in rows)
    print(f"{len(rows)} tracks, {fixes} fixes; map load + index {prep_s:.2f} s (apart); "
          f"matching {fixes / sum(r['cpu_s'] for r in rows):,.0f} fixes/s CPU, "
          f"{fixes / sum(r['wall_s'] for r in rows):,.0f} fixes/s wall; pooled "
          f"{100 * (1 - wrong_m / true_m):.3f} % ({true_m / 1000:.1f} km true, "
          f"{wrong_m:.0f} m wrong)")
    if args.baseline:
        base = sum(r["base_cpu_s"] for r in rows)
        print(f"light epoch off (same process, interleaved per track): "
              f"{fixes / base:,.0f} fixes/s CPU; on/off speed ratio "
              f"{base / sum(r['cpu_s'] for r in rows):.2f}, routes identical")
    print("missed before the first / after the last matched true arc: "
          f"{sum(r['missed_start'] for r in rows):.0f} / {sum(r['missed_end'] for r in rows):.0f}"
          " m; added before / after: "
          f"{sum(r['added_start'] for r in rows):.0f} / {sum(r['added_end'] for r in rows):.0f} m")
    print("| track | fixes | true km | accuracy | added m | missed m | missed at start / end m "
          "| added at start / end m | re-inits | revivals |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: r["acc"].accuracy)[:args.worst]:
        a = r["acc"]
        print(f"| {r['track']} | {r['fixes']} | {a.true_length_m / 1000:.1f} | "
              f"{100 * a.accuracy:.2f} % | {a.added_m:.0f} | {a.removed_m:.0f} | "
              f"{r['missed_start']:.0f} / {r['missed_end']:.0f} | {r['added_start']:.0f} / "
              f"{r['added_end']:.0f} | {r['reinit']} | {r['revived']} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
