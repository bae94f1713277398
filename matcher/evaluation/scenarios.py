"""The scenario matrix on simulated drives (dissertation ch. 7 and 8.4).

Drives come from the simulator (:func:`vehicle.simulator.simulate.simulate`) on real OSM
extracts (``../shared/data/osm``) and on the bundled synthetic town (:mod:`vehicle.town`), whose
features are the dissertation's hard cases. Every configuration of one drive spec drives the
*same* route with the same driver (same seed), so the columns of the matrix differ only in
their sensors. Parts:

- :func:`run_matrix`: five sensor configurations × five methods (Table 8-1), true errors;
- :func:`junction_p_curves`: p of the wrong branch vs distance after each junction, and the
  distance at which it is excluded (§8.4.3: p ≥ 30 % coordinates, ≥ 50 % heading image);
- :func:`parallel_road`: a road 15 m beside the true one (dual carriageway) — separable?;
- :func:`hard_cases`: tunnel, tunnel junction, dual carriageway, slip road, long straight,
  U-turn, hairpins, and a 10° initial heading error (Table 8-2);
- :func:`sweep_gyro_bias`, :func:`sweep_wheel_scale`: chapter 7's sensitivity runs;
- :func:`length_curve`: accuracy vs matched length (profiles improve with length);
- :func:`online_run`: the online engine (:mod:`matcher.online.engine`) on the same drives —
  correct-road rate, true along/cross errors, exclusion distance after junctions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from matcher.algorithms.decision import DECISION
from matcher.evaluation.batch import (
    COORDINATE_STEP_M,
    ENGINE_METHODS,
    METHODS,
    PROFILE_METHODS,
    TABLE_ROW,
    BatchResult,
    EngineResult,
    Measured,
    _match_coordinates,
    _match_profile,
    calibrate_odometer,
    match_drive,
    measured_for,
    run_engine,
)
from matcher.evaluation.drives import DriveData, drive_from_recording, drive_from_simulation
from matcher.evaluation.metrics import (
    exclusion_distances,
    track_errors,
)
from matcher.roadmap.route_profile import RouteProfile

__all__ = [
    "DISSERTATION_TABLE_8_1",
    "DriveSpec",
    "hard_cases",
    "junction_p_curves",
    "length_curve",
    "online_run",
    "parallel_road",
    "run_matrix",
    "simulate_drive",
    "sweep_gyro_bias",
    "sweep_wheel_scale",
]

#: Table 8-1 (Herdweg, L ≈ 2200 m): σ0 [m] (coordinates) / σ(u) [m] (profiles).
DISSERTATION_TABLE_8_1: dict[str, dict[str, float]] = {
    "translation": {"odometer": 44.54, "gyro-wheel": 7.98, "dgps": 10.51, "wheel-dgps": 10.76,
                    "wheel-gps": 22.22},
    "similarity": {"odometer": 23.05, "gyro-wheel": 5.22, "dgps": 10.44, "wheel-dgps": 10.70,
                   "wheel-gps": 16.82},
    "affine": {"odometer": 10.21, "gyro-wheel": 3.00, "dgps": 6.30, "wheel-dgps": 6.39,
               "wheel-gps": 7.40},
    "heading": {"odometer": 0.33, "gyro-wheel": 0.40, "dgps": 0.38, "wheel-dgps": 0.29,
                "wheel-gps": 0.26},
    "curvature": {"odometer": 0.45, "gyro-wheel": 0.43, "dgps": 0.56, "wheel-dgps": 0.43,
                  "wheel-gps": 0.52},
}
#: exclusion thresholds on p of the route decision (§8.4.3, matcher.algorithms.decision)
EXCLUSION_P = {m: DECISION.exclusion_p(m) for m in METHODS}

Progress = Callable[[str], None] | None


@dataclass(frozen=True)
class DriveSpec:
    """A drive: map file, town feature (None: a random route), seed and duration cap."""

    map_path: Path
    feature: str | None = None
    seed: int = 1
    duration_s: float | None = 200.0

    @property
    def label(self) -> str:
        where = self.feature or "random"
        return f"{self.map_path.name.split('.')[0]}:{where}:seed{self.seed}"


_NETS: dict[Path, object] = {}


def network(path: Path):
    """The road network of ``path`` (loaded once per process)."""
    from matcher.roadmap import load_map

    path = Path(path)
    if path not in _NETS:
        _NETS[path] = load_map(path)
    return _NETS[path]


def _scenario(config: str, spec: DriveSpec):
    from vehicle.simulator.scenarios import get_scenario

    base = get_scenario(config)
    if spec.feature is not None:
        base = replace(base, route=spec.feature)
    return base


def simulate_drive(spec: DriveSpec, config: str, route=None, wheels=None):
    """Simulate ``spec`` with the sensors of ``config`` (optionally a given route polyline and
    wheel model) and return the :class:`~vehicle.simulator.simulate.Simulation`."""
    from vehicle.simulator.simulate import simulate

    scenario = _scenario(config, spec)
    if wheels is not None:
        scenario = replace(scenario, wheels=wheels)
    net = network(spec.map_path)
    return simulate(net, scenario, seed=spec.seed, duration_s=spec.duration_s, route=route,
                    map_path=spec.map_path)


def _drive(spec: DriveSpec, config: str, route=None, wheels=None,
           via_mcap: Path | None = None) -> tuple[DriveData, object]:
    sim = simulate_drive(spec, config, route, wheels)
    net = network(spec.map_path)
    if via_mcap is not None:
        from vehicle.safe_output import atomic_path
        from vehicle.simulator.simulate import write_mcap

        with atomic_path(via_mcap, what="evaluation drive") as tmp:  # eval's own, rewritten
            write_mcap(sim, tmp)
        return drive_from_recording(via_mcap, net, f"{spec.label}:{config}"), sim
    return drive_from_simulation(sim, net, f"{spec.label}:{config}"), sim


def _measured(d: DriveData, config: str) -> Measured | None:
    offset = calibrate_odometer(d) if config == "odometer" else 0.0
    return measured_for(d, config, offset)


# ------------------------------------------------------------------------------ matrix

def run_matrix(specs: list[DriveSpec], configs: list[str],
               methods: tuple[str, ...] = ENGINE_METHODS, progress: Progress = None,
               mcap_dir: Path | None = None) -> tuple[list[EngineResult], dict[str, DriveData]]:
    """Every spec × config × engine method, each the online engine over the whole drive
    (:func:`~matcher.evaluation.batch.run_engine`, as ``trasse match`` runs a file); returns
    the results and the drives (by label:config).

    The first configuration of the first spec goes through an MCAP file in ``mcap_dir`` (when
    given) and is read back with the stock reader, so the file path is exercised too.
    """
    results: list[EngineResult] = []
    drives: dict[str, DriveData] = {}
    for i, spec in enumerate(specs):
        route = None
        for j, config in enumerate(configs):
            via = mcap_dir / f"{spec.label.replace(':', '_')}_{config}.mcap" if (
                mcap_dir is not None and i == 0 and j == 0) else None
            d, sim = _drive(spec, config, route, via_mcap=via)
            route = sim.route  # every configuration drives the same route
            drives[d.name] = d
            for method in methods:
                results.append(run_engine(d, config, method))
            if progress:
                ok = [r for r in results[-len(methods):] if r.success]
                progress(f"matrix {d.name}: {len(ok)}/{len(methods)} methods matched "
                         f"({d.length_m:.0f} m)")
    return results, drives


def summarize_matrix(results: list[EngineResult], configs: list[str],
                     methods: tuple[str, ...] = ENGINE_METHODS) -> list[dict[str, object]]:
    """Per (config, method): medians over drives of the engine's estimated σ and the true
    along-path and cross errors, correct road and decided epochs, beside Table 8-1's figure;
    and the σ's honesty (share of epochs within 1σ and 2σ: 68 % and 95 % when calibrated),
    pooled over the drives' epochs, on the decided epochs and on all of them."""
    rows = []
    for config in configs:
        for method in methods:
            mine = [r for r in results if r.config == config and r.method == method]
            ok = [r for r in mine if r.success]

            def med(attr: str, ok=ok) -> float | None:
                v = np.array([getattr(r, attr) for r in ok], float)
                v = v[np.isfinite(v)]
                return float(np.median(v)) if v.size else None

            def pooled(share: str, count: str, ok=ok) -> float | None:
                n = np.array([getattr(r, count) for r in ok], float)
                v = np.array([getattr(r, share) for r in ok], float)
                keep = (n > 0) & np.isfinite(v)
                return float(np.sum(v[keep] * n[keep]) / np.sum(n[keep])) if keep.any() \
                    else None

            row = TABLE_ROW.get(method)
            rows.append({"config": config, "method": method, "drives": len(mine),
                         "success": f"{len(ok)}/{len(mine)}",
                         "sigma_est_m": med("sigma_est_m"),
                         "shift_error_m": med("shift_error_m"),
                         "along_rms_m": med("along_rms_m"), "cross_rms_m": med("cross_rms_m"),
                         "within_1_sigma": pooled("within_1_sigma", "sigma_n"),
                         "within_2_sigma": pooled("within_2_sigma", "sigma_n"),
                         "sigma_epochs": int(sum(r.sigma_n for r in ok)),
                         "within_1_sigma_all": pooled("within_1_sigma_all", "sigma_n_all"),
                         "within_2_sigma_all": pooled("within_2_sigma_all", "sigma_n_all"),
                         "sigma_epochs_all": int(sum(r.sigma_n_all for r in ok)),
                         "correct_road_rate": med("correct_road_rate"),
                         "decided_rate": med("decided_rate"),
                         "methods_used": sorted({m for r in ok for m in r.methods_used}),
                         "dissertation_row": row,
                         "dissertation_m": DISSERTATION_TABLE_8_1[row][config] if row else None})
    return rows


# ------------------------------------------------------------------------------ junctions

def _window(meas: Measured, t0: float, t1: float) -> Measured:
    keep = (meas.t >= t0) & (meas.t <= t1)
    return Measured(meas.config, meas.t[keep], meas.s[keep], meas.heading[keep], meas.xy[keep])


def _fit_on(d: DriveData, meas: Measured, method: str, route: RouteProfile,
            start_shift: float | None = None) -> BatchResult:
    view = replace(d, route_edges=d.route_edges)
    view.__dict__["route"] = route  # evaluate against this route (cached_property slot)
    if method in PROFILE_METHODS:
        return _match_profile(view, meas, method, start_shift)
    return _match_coordinates(view, meas, method)


def _extend(net, edges: list[int], length_m: float) -> list[int]:
    """Continue a route straight on (smallest heading change) until it is ``length_m`` long."""
    out = list(edges)
    total = float(sum(net.edge_length[e] for e in out))
    while total < length_m:
        succ = [e for e in net.successors(out[-1]) if e not in out]
        if not succ:
            break
        end = net.edge_geometry(out[-1])
        h0 = math.atan2(*(end[-1] - end[-2])[::-1])

        def turn(e: int, h0=h0) -> float:
            g = net.edge_geometry(e)
            h = math.atan2(*(g[1] - g[0])[::-1])
            return abs((h - h0 + math.pi) % (2 * math.pi) - math.pi)

        nxt = min(succ, key=turn)
        out.append(nxt)
        total += float(net.edge_length[nxt])
    return out


def junctions(d: DriveData, before_m: float = 250.0, after_m: float = 250.0
              ) -> list[tuple[float, list[int], list[int]]]:
    """Junctions on the true route with a drivable wrong branch and enough drive around them:
    (map arclength of the junction, right route edges, wrong route edges)."""
    net = d.net
    edges = d.route_edges
    starts = np.concatenate([[0.0], np.cumsum(net.edge_length[edges])[:-1]])
    s_lo, s_hi = float(np.nanmin(d.truth_s)), float(np.nanmax(d.truth_s))
    out = []
    for k in range(1, len(edges)):
        s_j = float(starts[k])
        if s_j - s_lo < before_m or s_hi - s_j < after_m:
            continue
        others = [e for e in net.successors(edges[k - 1]) if e != edges[k]]
        if not others:
            continue
        right = _extend(net, edges[: k + 1], s_j + after_m + 40.0)
        for e in others:
            wrong = _extend(net, [*edges[:k], e], s_j + after_m + 40.0)
            if sum(net.edge_length[wrong]) >= s_j + after_m:
                out.append((s_j, right, wrong))
    return out


def junction_p_curves(d: DriveData, config: str, methods: tuple[str, ...] = METHODS,
                      before_m: float = 250.0, after_m: float = 250.0, step_m: float = 10.0,
                      limit: int = 4) -> list[dict[str, object]]:
    """p of the wrong branch vs distance after each junction (up to ``limit`` junctions).

    The measured window runs from ``before_m`` ahead of the junction to ``d`` metres after it
    (selected by the true times, which only the evaluation knows); it is fitted to the right and
    to the wrong route, p = (σ_wrong − σ_right)/σ_right. The vehicle is located before the
    junction (online, every branch ahead is an alternative, 6.3): profile fits start from the
    shift of the whole drive's fit instead of a fresh cross-correlation. Excluded after: the
    first distance from which p stays ≥ the method's threshold (§8.4.3); p = ∞ when the wrong
    branch cannot be fitted at all.
    """
    meas = _measured(d, config)
    if meas is None:
        return []
    t_of_s = _time_of_true_s(d)
    cases = []
    # the whole drive's fit does not depend on the junction: once per method
    located_by = {m: match_drive(d, config, m, meas) for m in methods if m in PROFILE_METHODS}
    for s_j, right_e, wrong_e in junctions(d, before_m, after_m)[:limit]:
        right = RouteProfile.from_edges(d.net, right_e)
        wrong = RouteProfile.from_edges(d.net, wrong_e)
        dist = np.arange(step_m, after_m + 1e-9, step_m)
        t0 = t_of_s(s_j - before_m)
        for method in methods:
            located = located_by.get(method)
            u0 = None
            if located is not None and located.success and located.s_map is not None:
                k = int(np.argmin(np.abs(meas.t - t0)))
                # u with m = 1 from the located map arclength of the window's first sample
                u0 = float(meas.s[k] - located.s_map[k])
            p = np.full(dist.size, np.nan)
            for i, dd in enumerate(dist):
                window = _window(meas, t0, t_of_s(s_j + dd))
                r_ok = _fit_on(d, window, method, right, u0)
                r_bad = _fit_on(d, window, method, wrong, u0)
                if r_ok.success and r_bad.success and r_ok.sigma_est_m > 0:
                    p[i] = (r_bad.sigma_est_m - r_ok.sigma_est_m) / r_ok.sigma_est_m
                elif r_ok.success and not r_bad.success:
                    p[i] = np.inf  # the wrong branch cannot be fitted at all: excluded
            thr = EXCLUSION_P[method]
            above = np.nan_to_num(p, nan=-1.0, posinf=1e9) >= thr
            excluded = float("nan")
            if above[-1]:
                below = np.flatnonzero(~above)
                excluded = float(dist[0] if below.size == 0 else dist[below[-1] + 1]) \
                    if below.size < dist.size else float("nan")
            cases.append({"drive": d.name, "junction_s_m": s_j, "method": method,
                          "threshold": thr, "distance_m": dist, "p": p,
                          "excluded_after_m": excluded})
    return cases


def _time_of_true_s(d: DriveData) -> Callable[[float], float]:
    s = np.maximum.accumulate(np.nan_to_num(d.truth_s, nan=-np.inf))
    return lambda v: float(np.interp(v, s, d.truth_t_s))


# ------------------------------------------------------------------------------ parallel road

def parallel_road(d: DriveData, config: str, offset_m: float = 15.0,
                  methods: tuple[str, ...] = METHODS) -> list[dict[str, object]]:
    """Fit the drive to its route and to a road ``offset_m`` to the left of it (a dual
    carriageway's other side driven the same way, or a frontage road): p of the rival."""
    meas = _measured(d, config)
    if meas is None:
        return []
    xy = d.route.vertices_xy
    tangent = np.gradient(xy, axis=0)
    tangent /= np.maximum(np.hypot(tangent[:, 0], tangent[:, 1]), 1e-9)[:, None]
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    rival = RouteProfile.from_polyline(xy + offset_m * normal)
    rows = []
    for method in methods:
        r_ok = match_drive(d, config, method, meas)
        r_bad = _fit_on(d, meas, method, rival)
        p = ((r_bad.sigma_est_m - r_ok.sigma_est_m) / r_ok.sigma_est_m
             if r_ok.success and r_bad.success and r_ok.sigma_est_m > 0 else float("nan"))
        rows.append({"case": f"parallel road {offset_m:.0f} m", "method": method,
                     "length_m": r_ok.length_m,
                     "curves": r_ok.curves if r_ok.curves >= 0 else None,
                     "sigma_m": r_ok.sigma_est_m, "true_error_m": r_ok.shift_error_m,
                     "p_rival": p, "separable": bool(p >= EXCLUSION_P[method])
                     if math.isfinite(p) else False,
                     "dissertation": "not separable (15 m apart)"})
    return rows


# ------------------------------------------------------------------------------ hard cases

HARD_CASES = {
    "hairpins": "curvy: profiles best",
    "tunnel": "GNSS outage bridged by dead reckoning",
    "tunnel-junction": "wrong branch excluded 2–3 s after the junction (profiles)",
    "dual-carriageway": "parallel carriageways 15 m apart: not separable",
    "slip-road": "5° slip road: not separable",
    "long-straight": "< 2 curves: profiles unreliable",
    "u-turn": "U-turn at a dead end",
}


def hard_cases(town: Path, config: str = "gyro-wheel", seed: int = 1,
               cases: list[str] | None = None, progress: Progress = None
               ) -> tuple[list[dict[str, object]], list[dict[str, object]], dict[str, DriveData]]:
    """Each town hard case with all five methods; plus the parallel-road rival on the dual
    carriageway, junction p-curves on the slip road / tunnel junction, and a 10° initial heading
    error (Table 8-2). Returns (rows, junction cases, drives)."""
    rows: list[dict[str, object]] = []
    jcases: list[dict[str, object]] = []
    drives: dict[str, DriveData] = {}
    for name in cases or list(HARD_CASES):
        spec = DriveSpec(town, name.replace("-", "_"), seed, None)
        sim = simulate_drive(replace(spec, feature=None), name)  # the preset has the route
        d = drive_from_simulation(sim, network(town), f"town:{name}")
        drives[name] = d
        meas = _measured(d, config)
        for method in METHODS:
            r = match_drive(d, config, method, meas)
            rows.append({"case": name, "method": method, "length_m": r.length_m,
                         "curves": r.curves if r.curves >= 0 else None, "sigma_m": r.sigma_est_m,
                         "true_error_m": r.shift_error_m, "p_rival": None, "separable": None,
                         "dissertation": HARD_CASES[name], "success": r.success,
                         "message": r.message})
        if name == "dual-carriageway":
            rows += parallel_road(d, config)
        if name in ("slip-road", "tunnel-junction"):
            for c in junction_p_curves(d, config, limit=2):
                c["case"] = name
                jcases.append(c)
        if progress:
            progress(f"hard case {name}: {d.length_m:.0f} m")
    # Table 8-2: a 10° initial heading error (the measured track rotated about its start)
    d = drives.get("hairpins")
    if d is not None:
        meas = _measured(d, config)
        if meas is not None:
            rot = math.radians(10.0)
            c, s = math.cos(rot), math.sin(rot)
            p0 = meas.xy[0]
            xy = (meas.xy - p0) @ np.array([[c, s], [-s, c]]) + p0
            turned = Measured(meas.config, meas.t, meas.s, meas.heading + rot, xy)
            for method in METHODS:
                r0 = match_drive(d, config, method, meas)
                r = match_drive(d, config, method, turned)
                rows.append({"case": "initial heading 10° off", "method": method,
                             "length_m": r.length_m,
                             "curves": r.curves if r.curves >= 0 else None,
                             "sigma_m": r.sigma_est_m, "true_error_m": r.shift_error_m,
                             "p_rival": (r.sigma_est_m - r0.sigma_est_m) / r0.sigma_est_m
                             if r0.success and r.success and r0.sigma_est_m > 0 else None,
                             "separable": None,
                             "dissertation": "only translation suffers (Table 8-2)",
                             "success": r.success, "message": r.message})
    return rows, jcases, drives


# ------------------------------------------------------------------------------ sweeps

def sweep_gyro_bias(spec: DriveSpec, biases_dps: list[float],
                    methods: tuple[str, ...] = METHODS) -> list[dict[str, object]]:
    """Gyro bias sweep (chapter 7, §7.2.1.3): the gyro-wheel drive of ``spec`` with its yaw
    rate replaced by the simulator's gyro model with only a bias (the simulator's scenarios
    take a gyro *grade*, not a bias: adapter over :func:`vehicle.sensors.gyro.measure_yaw_rate`
    on the same trajectory)."""
    from vehicle.sensors.gyro import (
        GyroModel,
        measure_yaw_rate,
        roll_rate_from_lateral_acceleration,
    )

    d, sim = _drive(spec, "gyro-wheel")
    traj = sim.trajectory
    true_rate = np.concatenate([[0.0], traj.yaw_rate[:-1]])
    roll = roll_rate_from_lateral_acceleration(traj.t_s, traj.lateral_acceleration())
    rows = []
    for bias in biases_dps:
        rate = measure_yaw_rate(traj.t_s, true_rate, roll, GyroModel(bias_dps=bias),
                                np.random.default_rng([spec.seed, 3]))
        # the decoded yaw samples are the CAN frames' (one per trajectory step, same order)
        yaw = np.interp(d.yaw_t_s, traj.t_s, rate)
        db = replace(d, yaw_rate=yaw, name=f"{d.name}:bias{bias}")
        meas = measured_for(db, "gyro-wheel", calibrate_gyro=False)
        for method in methods:
            r = match_drive(db, "gyro-wheel", method, meas)
            rows.append({"value": bias, "method": method, "sigma_m": r.sigma_est_m,
                         "true_error_m": r.shift_error_m, "success": r.success})
    return rows


def sweep_wheel_scale(spec: DriveSpec, errors_pct: list[float], config: str = "gyro-wheel",
                      methods: tuple[str, ...] = METHODS) -> list[dict[str, object]]:
    """Wheel (tyre) scale error sweep: the same route and driver, all wheels scaled by
    1 + e (through the simulator's :class:`~vehicle.sensors.wheel.WheelSensorModel`)."""
    from vehicle.sensors.wheel import WheelSensorModel

    rows = []
    route = None
    for e in errors_pct:
        wheels = WheelSensorModel(scale={w: 1.0 + e / 100.0 for w in
                                         ("front_left", "front_right", "rear_left",
                                          "rear_right")})
        d, sim = _drive(spec, config, route, wheels)
        route = sim.route
        meas = _measured(d, config)
        for method in methods:
            r = match_drive(d, config, method, meas)
            rows.append({"value": e, "method": method, "sigma_m": r.sigma_est_m,
                         "true_error_m": r.shift_error_m, "success": r.success})
    return rows


def length_curve(d: DriveData, config: str, lengths_m: list[float],
                 methods: tuple[str, ...] = METHODS) -> list[dict[str, object]]:
    """Accuracy vs matched length from the drive's start (profiles improve with length)."""
    meas = _measured(d, config)
    rows = []
    if meas is None:
        return rows
    for L in lengths_m:
        for method in methods:
            r = match_drive(d, config, method, meas, s_range=(float(meas.s[0]),
                                                              float(meas.s[0]) + L))
            rows.append({"length_m": L, "method": method, "sigma_m": r.sigma_est_m,
                         "true_error_m": r.shift_error_m, "along_rms_m": r.along_rms_m,
                         "curves": r.curves, "success": r.success})
    return rows


# ------------------------------------------------------------------------------ online

def online_run(spec: DriveSpec, config: str, method: str = "auto"
               ) -> tuple[dict[str, object], dict[str, NDArray[np.float64]]]:
    """The online engine on one simulated drive (the same run as the matrix's,
    :func:`~matcher.evaluation.batch.run_engine`): true errors, correct road, decisions, and
    the distance after each junction until the output stays decided on the right road."""
    sim = simulate_drive(spec, config)
    d = drive_from_simulation(sim, network(spec.map_path), f"{spec.label}:{config}")
    r = run_engine(d, config, method)
    row: dict[str, object] = {"drive": spec.label, "config": config, "method": method,
                              "epochs": r.epochs}
    if not r.success:
        return row, {}
    truth_t_ns = np.round(d.truth_t_s * 1e9).astype(np.int64) + d.t0_ns
    err = track_errors(truth_t_ns, d.truth_lat, d.truth_lon, d.truth_heading_deg, r.t_ns,
                       r.lat, r.lon, truth_s_m=d.truth_s)
    js = [s for s, _r, _w in junctions(d, 0.0, 0.0)]
    excl = exclusion_distances(err.s_true_m, r.decided & r.right_way, sorted(set(js)))
    row.update({"correct_road_rate": r.correct_road_rate, "decided_rate": r.decided_rate,
                "along_path_rms_m": r.along_rms_m,
                "sigma_within_1": r.within_1_sigma if math.isfinite(r.within_1_sigma)
                else None,
                "sigma_within_2": r.within_2_sigma if math.isfinite(r.within_2_sigma)
                else None,
                "sigma_within_1_all": r.within_1_sigma_all
                if math.isfinite(r.within_1_sigma_all) else None,
                "sigma_within_2_all": r.within_2_sigma_all
                if math.isfinite(r.within_2_sigma_all) else None,
                "along_rms_m": err.along().rms, "cross_rms_m": err.cross().rms,
                "along_p95_m": err.along().p95_abs,
                "sigma_median_m": float(np.median(r.sigma_m)),
                "junctions": int(np.size(excl)),
                "junctions_resolved": int(np.isfinite(excl).sum()),
                "exclusion_median_m": float(np.nanmedian(excl)) if np.isfinite(excl).any()
                else None,
                "methods_used": list(r.methods_used)})
    series = {"s_m": err.s_true_m, "along_m": r.along_m, "cross_m": r.cross_m,
              "sigma_m": r.sigma_m,
              "map": drive_map(d, r.lat, r.lon, r.right_way, r.decided)}
    return row, series


def drive_map(d, lat: NDArray[np.float64], lon: NDArray[np.float64], right_way: NDArray[np.bool_],
              decided: NDArray[np.bool_], margin_m: float = 150.0) -> dict[str, object]:
    """What the report's map figure draws, in the map's metric plane: the roads near the drive
    (every edge with a geometry point within ``margin_m`` of the true track's bounding box),
    the truth, the raw fixes and the matched positions with their right-road flags."""
    net = d.net
    mx, my = (np.asarray(v, float) for v in net.projection.to_xy(lon, lat))
    x0, x1 = np.nanmin(d.truth_x) - margin_m, np.nanmax(d.truth_x) + margin_m
    y0, y1 = np.nanmin(d.truth_y) - margin_m, np.nanmax(d.truth_y) + margin_m
    g = net.geometry_xy
    near = (g[:, 0] >= x0) & (g[:, 0] <= x1) & (g[:, 1] >= y0) & (g[:, 1] <= y1)
    edges = np.unique(np.searchsorted(net.geometry_start, np.flatnonzero(near), side="right") - 1)
    return {"roads": [net.edge_geometry(int(e)) for e in edges],
            "truth_xy": np.column_stack([d.truth_x, d.truth_y]),
            "fix_xy": np.column_stack([d.fix_x, d.fix_y]),
            "matched_xy": np.column_stack([mx, my]),
            "right_way": np.asarray(right_way, bool), "decided": np.asarray(decided, bool)}


# keep the coordinate step visible for the report's description
__doc__ += f"\n\nCoordinate methods use line elements of {COORDINATE_STEP_M:.0f} m (§6.2).\n"
