"""The online matcher without GNSS from a given start (and with it), scored on the driven path.

Quick scoring for the engine's autonomous start until the benchmark's along-path measure is
shared: simulated drives (``vehicle.simulator``) on the real OSM extracts, matched by
:func:`matcher.online.pipeline.match_records`; each decided output is scored on the true
*driven* path by :func:`matcher.evaluation.metrics.path_errors` (the benchmark's along-path
measure: the foot on the ``/truth/pose`` polyline, same direction of travel, ±100 m of driven
arclength; ``along`` = arclength of that foot minus the true arclength, ``cross`` = distance
to the foot). Scored after the
first quarter of each drive. Correct road: the output's way is the true way at that time.

Usage::

    .venv/bin/python benchmarks/autonomous_start.py --scenario gyro-wheel --seeds 1 2 3 \\
        --maps krems.osm.gz monaco.osm.gz --duration 300 --start-offset 15
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
OSM = REPO.parent / "shared" / "data" / "osm"
sys.path.insert(0, str(REPO))

@dataclass
class Score:
    label: str
    epochs: int
    decided: int
    scored: int
    correct_road: float
    along_rms: float
    along_median_abs: float
    cross_rms: float
    within_1sigma: float
    within_2sigma: float
    wall_s: float
    span_s: float


def truth_track(sim) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t_ns, lat, lon, way) of the /truth/pose records."""
    tr = sim.truth
    return (np.array([p.t_ns for p in tr], np.int64), np.array([p.lat for p in tr]),
            np.array([p.lon for p in tr]), np.array([p.way_id for p in tr], np.int64))


def start_for(sim, net, offset_m: float, rng) -> tuple[float, float]:
    """A start (lat, lon) ``offset_m`` from the car's true first position, random direction."""
    t0 = sim.truth[0]
    x, y = net.projection.to_xy(np.array([t0.lon]), np.array([t0.lat]))
    a = rng.uniform(0, 2 * math.pi)
    lon, lat = net.projection.to_lonlat(x + offset_m * math.cos(a), y + offset_m * math.sin(a))
    return float(np.asarray(lat).ravel()[0]), float(np.asarray(lon).ravel()[0])


def run_one(map_path: Path, scenario: str, seed: int, duration: float, offset_m: float,
            radius_m: float, config_kw: dict) -> Score:
    import tempfile

    from matcher.evaluation.metrics import path_errors
    from matcher.evaluation.scenarios import network
    from matcher.online.engine import EngineConfig
    from matcher.online.pipeline import match_records
    from matcher.online.source import iter_recording, profile_for
    from vehicle.simulator.simulate import simulate, write_mcap

    net = network(map_path)
    sim = simulate(net, scenario, seed=seed, duration_s=duration, map_path=map_path)
    truth_t, truth_lat, truth_lon, truth_way = truth_track(sim)
    rng = np.random.default_rng(seed + 1000)
    start = None
    if offset_m >= 0:
        lat, lon = start_for(sim, net, offset_m, rng)
        start = (lat, lon, radius_m)
    outs = []

    class Collect:
        def write(self, m):
            outs.append(m)

        def diagnostic(self, d):
            pass

        def close(self):
            pass

    with tempfile.TemporaryDirectory() as tmp:
        path = write_mcap(sim, Path(tmp) / "drive.mcap")
        profile = profile_for(path, None)
        cfg = EngineConfig(start=start, **config_kw)
        w0 = time.perf_counter()
        summary = match_records(iter_recording(path), net, profile, cfg, [Collect()])
        wall = time.perf_counter() - w0
    label = f"{map_path.name.split('.')[0]}-seed{seed}-{scenario}"
    if not outs:
        return Score(label, 0, 0, 0, math.nan, math.nan, math.nan, math.nan, math.nan,
                     math.nan, wall, summary.span_s)
    t_out = np.array([o.t_ns for o in outs], np.int64)
    lon = np.array([o.lon for o in outs])
    lat = np.array([o.lat for o in outs])
    path = path_errors(truth_t, truth_lat, truth_lon, t_out, lat, lon)
    along, cross = path.along_m, np.abs(path.cross_m)
    true_way = truth_way[np.clip(np.searchsorted(truth_t, t_out), 0, truth_t.size - 1)]
    decided = np.array([o.decided for o in outs])
    sig = np.array([o.along_sigma_m for o in outs])
    way_out = np.array([o.way_id for o in outs])
    t_true = truth_t
    late = t_out >= t_true[0] + 0.25 * (t_true[-1] - t_true[0])
    use = late & decided
    good = use & np.isfinite(along)
    right = way_out[use] == true_way[use]
    a = along[good]
    return Score(label, len(outs), int(decided.sum()), int(use.sum()),
                 float(right.mean()) if use.any() else math.nan,
                 float(np.sqrt(np.mean(a ** 2))) if a.size else math.nan,
                 float(np.median(np.abs(a))) if a.size else math.nan,
                 float(np.sqrt(np.mean(cross[good] ** 2))) if a.size else math.nan,
                 float(np.mean(np.abs(a) <= sig[good])) if a.size else math.nan,
                 float(np.mean(np.abs(a) <= 2 * sig[good])) if a.size else math.nan,
                 wall, summary.span_s)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="gyro-wheel")
    ap.add_argument("--maps", nargs="+", default=["krems.osm.gz", "monaco.osm.gz",
                                                   "north-bayreuth.osm.gz", "andorra.osm.pbf"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--start-offset", type=float, default=15.0,
                    help="metres between the given start and the true one (-1: no start)")
    ap.add_argument("--radius", type=float, default=50.0)
    ap.add_argument("--fix-mode", default=None, help="EngineConfig.fix_mode (default: its own)")
    args = ap.parse_args(argv)
    scores = []
    print(f"{'drive':36s} {'epochs':>6s} {'decided':>7s} {'road':>6s} {'alongRMS':>8s} "
          f"{'med|a|':>6s} {'cross':>6s} {'1σ':>5s} {'2σ':>5s} {'x real':>7s}")
    for m in args.maps:
        for seed in args.seeds:
            sc = run_one(OSM / m, args.scenario, seed, args.duration, args.start_offset,
                         args.radius, {} if args.fix_mode is None
                         else {"fix_mode": args.fix_mode})
            scores.append(sc)
            print(f"{sc.label:36s} {sc.epochs:6d} {sc.decided / max(sc.epochs, 1):7.1%} "
                  f"{sc.correct_road:6.1%} {sc.along_rms:8.2f} {sc.along_median_abs:6.2f} "
                  f"{sc.cross_rms:6.2f} {sc.within_1sigma:5.0%} {sc.within_2sigma:5.0%} "
                  f"{sc.span_s / max(sc.wall_s, 1e-9):7.0f}", flush=True)
    ep = sum(s.epochs for s in scores)
    dec = sum(s.decided for s in scores)
    roads = [s.correct_road * s.scored for s in scores if s.scored]
    n = sum(s.scored for s in scores)
    rms = [s.along_rms for s in scores if math.isfinite(s.along_rms)]
    print(f"pooled: decided {dec / max(ep, 1):.1%}, correct road {sum(roads) / max(n, 1):.2%}, "
          f"median drive along RMS {np.median(rms) if rms else math.nan:.2f} m, "
          f"RMS of drive RMS {math.sqrt(np.mean(np.square(rms))) if rms else math.nan:.2f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
