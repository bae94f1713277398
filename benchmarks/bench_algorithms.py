"""Cost per call of the matching algorithms, with naive baselines in the same process.

Run: ``.venv/bin/python benchmarks/bench_algorithms.py`` (about 10 s). Synthetic data shaped like
the online window: 500 m of measured profile at Δs = 1 m against a 5 km route profile, 500 m of
measured track at 5 m line elements against a route with ~1000 offsets. Baselines: a Python loop
of ``numpy.polyfit`` per grid point (local cubic fit) and a loop of ``numpy.linalg.lstsq`` per
offset (coordinate methods), i.e. what the vectorised code replaces.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from matcher.algorithms import (
    correlate_profiles,
    decide_route,
    fit_profile,
    match_affine,
    match_similarity,
    match_translation,
    resample_polyline,
    update_profile_fit,
)
from matcher.localfit import fit_local_cubic, grid_over


def per_call(fn: Callable[[], object], min_time: float = 0.5) -> float:
    """Median seconds per call over repeated batches lasting at least ``min_time`` in total."""
    fn()
    n, elapsed = 1, 0.0
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        elapsed = time.perf_counter() - t0
        if elapsed > 0.05:
            break
        n *= 2
    samples = [elapsed / n]
    while sum(samples) * n < min_time:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        samples.append((time.perf_counter() - t0) / n)
    return float(np.median(samples))


def fmt(seconds: float) -> str:
    return f"{seconds * 1e6:9.1f} µs" if seconds < 1e-3 else f"{seconds * 1e3:9.2f} ms"


def road_curvature(s: np.ndarray) -> np.ndarray:
    centres = np.arange(150.0, s.max(), 230.0)
    signs = np.where(np.arange(centres.size) % 2 == 0, 1.0, -1.0)
    return sum(sg / (60 + 20 * (i % 3)) * np.exp(-0.5 * ((s - c) / 22.0) ** 2)
               for i, (c, sg) in enumerate(zip(centres, signs, strict=True)))


def main() -> None:
    rng = np.random.default_rng(0)
    print("matching algorithms: cost per call (2-core shared machine; expect noise)\n")

    # ---- local cubic fit: 500 m of 50 Hz gyro curvature at ~14 m/s (≈ 1800 samples)
    s_obs = np.sort(rng.uniform(0.0, 500.0, 1800))
    k_obs = road_curvature(s_obs) + rng.normal(0, 1e-3, s_obs.size)
    grid = grid_over(0.0, 500.0, 1.0)
    t_fit = per_call(lambda: fit_local_cubic(s_obs, k_obs, grid))

    def polyfit_loop() -> None:
        for g in grid:
            sel = np.abs(s_obs - g) <= 30.0
            np.polyfit(s_obs[sel] - g, k_obs[sel], 3)

    t_loop = per_call(polyfit_loop, min_time=0.3)
    print(f"local cubic fit, 500 m window, 1800 samples → 501 grid pts {fmt(t_fit)}"
          f"   (polyfit loop {fmt(t_loop)}, ×{t_loop / t_fit:.0f})")
    s_map = np.arange(0.0, 20_000.0, 0.5)
    t_map = per_call(lambda: fit_local_cubic(s_map, road_curvature(s_map),
                                             grid_over(0, 20_000, 1.0)), min_time=0.3)
    print(f"local cubic fit, 20 km map route, 40k samples → 20k grid pts {fmt(t_map)}")

    # ---- profiles: 5 km route curvature (value + derivative from stored coefficients)
    dense = np.arange(0.0, 5000.0, 0.25)
    route = fit_local_cubic(dense, road_curvature(dense), grid_over(0, 5000, 1.0),
                            half_window=6.0)
    true_start = 1234.0
    x = np.arange(0.0, 500.0, 1.0)
    f1 = 1.03 * route.value(1.01 * x + true_start) + 2e-4 + rng.normal(0, 5e-4, x.size)
    t_corr = per_call(lambda: correlate_profiles(f1, route.values, 1.0))
    corr = correlate_profiles(f1, route.values, 1.0)
    print(f"cross-correlation, 500 m in 5 km ({corr.scores.size} offsets)   {fmt(t_corr)}"
          f"   best shift {corr.best.arclength_shift:.0f} m, ambiguous={corr.ambiguous}")
    start = corr.best.arclength_shift

    def batch() -> object:
        return fit_profile(x, f1, route.value, route.derivative, initial_shift=start)

    t_batch = per_call(batch)
    res = batch()
    print(f"profile fit (batch), 500 samples, {res.iterations} iterations   {fmt(t_batch)}"
          f"   u_b = {res.arclength_shift:.2f} ± {res.sigma_shift:.2f} m")
    first = fit_profile(x[:400], f1[:400], route.value, route.derivative, initial_shift=start)
    for group in (10, 100):
        xs, fs = x[400:400 + group], f1[400:400 + group]
        t_upd = per_call(lambda xs=xs, fs=fs: update_profile_fit(first, xs, fs, route.value,
                                                                 route.derivative))
        print(f"profile fit (recursive), one group of {group:3d} samples       {fmt(t_upd)}")

    # ---- coordinates: 500 m measured (100 points at 5 m) along a route with ~1000 offsets
    t_route = np.arange(0.0, 5500.0, 2.0)
    road = np.column_stack((500_000 + t_route,
                            5_400_000 + 200 * np.sin(t_route / 300) + 90 * np.cos(t_route / 170)))
    route_pts = resample_polyline(road, 5.0)
    meas = route_pts[600:700] @ np.array([[0.99, -0.05], [0.05, 0.99]]).T + [12.0, -7.0]
    meas += rng.normal(0, 0.5, meas.shape)
    n_off = route_pts.shape[0] - meas.shape[0] + 1
    results = {}
    for name, fn in (("translation", match_translation), ("similarity", match_similarity),
                     ("affine", match_affine)):
        t_c = per_call(lambda fn=fn: fn(meas, route_pts))
        results[name] = fn(meas, route_pts)
        print(f"{name:11s} over {n_off} offsets (m = 100 points)       {fmt(t_c)}"
              f"   best offset {results[name].offset}, σ_pkt {results[name].point_error:.2f} m")

    def lstsq_loop() -> None:
        a = np.zeros((200, 6))
        a[0::2, 0:2], a[0::2, 2] = meas, 1.0
        a[1::2, 3:5], a[1::2, 5] = meas, 1.0
        for k in range(n_off):
            np.linalg.lstsq(a, route_pts[k:k + 100].ravel(), rcond=None)

    t_ls = per_call(lstsq_loop, min_time=0.3)
    t_aff = per_call(lambda: match_affine(meas, route_pts))
    print(f"affine baseline: lstsq per offset                   {fmt(t_ls)}"
          f"   (vectorised ×{t_ls / t_aff:.0f} faster)")

    alternatives = {f"route{i}": fit_profile(x, f1, route.value, route.derivative,
                                             initial_shift=start + d)
                    for i, d in enumerate((0.0, 230.0, -230.0, 460.0, 690.0))}
    t_dec = per_call(lambda: decide_route(alternatives))
    print(f"route decision, 5 alternatives                      {fmt(t_dec)}"
          f"   state {decide_route(alternatives).state}")


if __name__ == "__main__":
    main()
