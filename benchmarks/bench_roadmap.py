"""Road map layer: load + index time, candidate query cost, Kubicka candidate recall.

Run: ``.venv/bin/python benchmarks/bench_roadmap.py`` (about 30 s; ``--quick`` skips the
Kubicka sweep). Targets: loading and indexing ``andorra.osm.pbf`` ≤ 5 s, a candidate query
(edges within r of a point, with distance, offset and direction) ≤ 100 µs. Baseline in the same
process: shapely's STRtree ``dwithin`` query plus distances and offsets (``line_locate_point``;
no directions), i.e. the library one would otherwise use. The Kubicka sweep grows candidates
from the first 30 fixes of every track (from the first fix within 30 m of the ground truth's
first arc) and reports how often the hand-corrected ground-truth route is among them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import shapely

from matcher.roadmap import load_map
from matcher.roadmap.candidates import grow_along_track, initial_candidates
from matcher.roadmap.kubicka import first_fix_near, follows_truth, load_kubicka_track
from matcher.roadmap.route_profile import RouteProfile

DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data"


def timed(fn, repeat: int) -> tuple[float, float]:
    """(min, median) seconds of ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times)


def bench_load() -> dict[str, float]:
    path = DATA / "osm" / "andorra.osm.pbf"
    best, median = timed(lambda: load_map(path), 5)
    out = {"andorra_load_index_s": best}
    net = load_map(path)
    print(f"load+index andorra.osm.pbf: min {best:.3f} s, median {median:.3f} s "
          f"(target ≤ 5 s; {net.num_nodes} nodes, {net.num_edges} edges, "
          f"{net.index.num_segments} segments)")
    for name in ("north-bayreuth.osm.gz", "krems.osm.gz"):
        best, _ = timed(lambda name=name: load_map(DATA / "osm" / name), 3)
        print(f"load+index {name}: min {best:.3f} s")
    best, _ = timed(lambda: load_map(DATA / "kubicka" / "00000017"), 3)
    print(f"load+index kubicka/00000017 (76425 arcs): min {best:.3f} s")
    out["kubicka_00000017_load_index_s"] = best
    return out


def bench_query() -> dict[str, float]:
    net = load_map(DATA / "osm" / "andorra.osm.pbf")
    rng = np.random.default_rng(1)
    points = net.node_xy[rng.integers(0, net.num_nodes, 5000)] + rng.normal(0, 20, (5000, 2))
    lines = np.array([shapely.LineString(net.edge_geometry(e)) for e in range(net.num_edges)])
    tree = shapely.STRtree(lines)
    out = {}
    for radius in (30.0, 50.0):
        t0, c0 = time.perf_counter(), time.process_time()
        hits = sum(net.index.query(x, y, radius).edge.size for x, y in points)
        ours = (time.perf_counter() - t0) / len(points)
        ours_cpu = (time.process_time() - c0) / len(points)

        def shapely_query(radius=radius):
            n = 0
            for x, y in points:
                p = shapely.Point(x, y)
                found = tree.query(p, predicate="dwithin", distance=radius)
                shapely.distance(lines[found], p)
                shapely.line_locate_point(lines[found], p)
                n += found.size
            return n

        t0, c0 = time.perf_counter(), time.process_time()
        base_hits = shapely_query()
        base = (time.perf_counter() - t0) / len(points)
        base_cpu = (time.process_time() - c0) / len(points)
        print(f"query r={radius:.0f} m: {ours * 1e6:.1f} µs/query wall, {ours_cpu * 1e6:.1f} µs "
              f"CPU (target ≤ 100 µs, {hits / len(points):.1f} edges/query); shapely STRtree "
              f"dwithin+distance+offset {base * 1e6:.1f} µs wall, {base_cpu * 1e6:.1f} µs CPU "
              f"({base_hits / len(points):.1f} edges) → ratio {base_cpu / ours_cpu:.2f}× (CPU)")
        out[f"query_r{radius:.0f}_us"] = ours * 1e6
        out[f"query_r{radius:.0f}_cpu_us"] = ours_cpu * 1e6
        out[f"shapely_r{radius:.0f}_us"] = base * 1e6
        out[f"shapely_r{radius:.0f}_cpu_us"] = base_cpu * 1e6
    t0 = time.perf_counter()
    for x, y in points[:1000]:
        initial_candidates(net, x, y, sigma_m=10.0, heading=0.5)
    per_call = (time.perf_counter() - t0) / 1000
    print(f"initial_candidates σ=10 m: {per_call * 1e6:.0f} µs/call")
    out["initial_candidates_us"] = per_call * 1e6
    return out


def bench_profile() -> dict[str, float]:
    net = load_map(DATA / "kubicka" / "00000017")
    route = load_kubicka_track(DATA / "kubicka" / "00000017").route
    length = float(net.edge_length[route].sum())
    build, _ = timed(lambda: RouteProfile.from_edges(net, route), 5)
    print(f"route profile of the 00000017 ground truth ({len(route)} arcs, {length / 1000:.1f} km,"
          f" Δs = 1 m, ±30 m): {build * 1000:.1f} ms")
    prof = RouteProfile.from_edges(net, route)
    s = np.random.default_rng(2).uniform(0, length, 100_000)
    best, _ = timed(lambda: prof.heading_derivative_at(s), 5)
    print(f"heading_derivative_at, 100k arclengths: {best * 1000:.1f} ms "
          f"({best / s.size * 1e9:.0f} ns each)")
    return {"profile_19km_ms": build * 1000, "heading_derivative_ns": best / s.size * 1e9}


def kubicka_recall(fixes: int = 30, sigma_m: float = 15.0) -> dict[str, object]:
    folders = sorted(p for p in (DATA / "kubicka").iterdir() if p.is_dir())
    found, skipped, lost = 0, [], []
    t0 = time.perf_counter()
    for folder in folders:
        net = load_map(folder)
        track = load_kubicka_track(folder)
        x, y = net.projection.to_xy(track.lon, track.lat)
        k0 = first_fix_near(net, x, y, int(track.route[0]))
        if k0 < 0:
            skipped.append(folder.name)
            continue
        hyps = grow_along_track(net, x[k0:k0 + fixes], y[k0:k0 + fixes], sigma_m)
        if any(follows_truth(net, r.travelled_edges(), r.start_offset, track.route)
               for r in hyps):
            found += 1
        else:
            lost.append(folder.name)
    tried = len(folders) - len(skipped)
    print(f"Kubicka: ground truth among candidates after {fixes} fixes in {found}/{tried} tracks "
          f"({100 * found / tried:.0f} %), {time.perf_counter() - t0:.1f} s for "
          f"{len(folders)} tracks incl. loading; no fix within 30 m of the truth's first arc: "
          f"{skipped or 'none'}; lost: {lost}")
    return {"kubicka_found": found, "kubicka_tried": tried, "kubicka_lost": lost}


def main(argv: list[str] | None = None) -> dict[str, object]:
    """Run the benchmarks; ``argv`` only from the command line (the runner passes none)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip the Kubicka sweep")
    args = parser.parse_args(argv or [])
    if not DATA.is_dir():
        raise SystemExit(f"bench_roadmap: {DATA} is absent")
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: timings are "
          "noisy when the machine is shared)")
    results: dict[str, object] = {}
    results.update(bench_load())
    results.update(bench_query())
    results.update(bench_profile())
    if not args.quick:
        results.update(kubicka_recall())
    return results


if __name__ == "__main__":
    main(sys.argv[1:])
