"""Online matcher: its targets measured as stated, on the true drive.

Run: ``.venv/bin/python benchmarks/bench_matcher.py`` (about 10 minutes on an idle core;
``--quick``: one real map, one seed, 5 Kubicka tracks, about a minute; ``--memory 3`` adds the
3-hour drive, about 3 minutes more; ``--table --scenario wheel-gps --map krems.osm.gz --seeds
0``: only the sensor-scenario table, narrowed down, a line per drive). Reports

* the vehicle-autonomous target table, per sensor scenario (``gyro-wheel`` and ``odometer``
  without GNSS, ``wheel-dgps``, ``wheel-gps`` with SA on): 12 drives of 450 s on four OSM
  extracts (3 seeds each), every scenario on the same routes with the same cheap sensors; the
  no-GNSS drives start from a position given 10–20 m off the true one with a 50 m radius
  (``EngineConfig(start=...)``; an engine without that field gets a "no start support" row).
  Scored: along-path RMS (:func:`matcher.evaluation.metrics.path_errors`: the output's foot
  on the true driven path, same direction, ±100 m) on decided epochs after each drive's first
  quarter, with the heading projection of the same epochs beside it; correct road of decided
  epochs; decided share (mean over drives, a silent drive counts 0); wrong branch excluded
  after (median, by the decided flag); σ calibration. PASS/FAIL per target;
* the dual carriageway: a drive along the longest oneway pair (10–20 m apart) of the first
  three extracts, ``gyro-wheel`` from a given start and ``wheel-dgps``: separated when ≥ 80 %
  of its epochs on the carriageway are decided and none decided on another way;
* simulated drives on real OSM networks (``../shared/data/osm``: Krems, Monaco, north Bayreuth,
  Andorra; a map the simulator cannot drive is skipped with its reason) and on the bundled
  synthetic town, 3 seeds × 300 s each, simulator scenario ``city`` (cheap sensors: 1 %
  left/right wheel scale difference, gyro bias 0.5 °/s; DGPS 1 Hz), written as MCAP and matched:
  along-track error RMS over the epochs whose *true* path has at least two curves in the last
  300 m (curves counted on the ground truth, :func:`benchmarks.matcher_drives.truth_curves`,
  not by the engine's method label) and over all epochs, correct road of decided epochs,
  distance after each junction until the wrong branch is excluded (median; never resolved = ∞;
  resolved = no rival that branched at or behind the car, :func:`resolved_behind`, beside the
  same measure on the engine's ``decided`` flag, which also counts the branches ahead),
  speed of the matcher alone (records read beforehand) and of the whole ``match_records``
  pipeline from the file, per-epoch time p50/p99; pooled lines PASS/FAIL against the targets;
* the speed case 50 Hz wheel pulses + 10 Hz GNSS (the simulator's receiver re-run at 10 Hz,
  :func:`benchmarks.matcher_drives.with_gnss_rate`);
* with ``--memory H``: peak resident memory of a fresh process matching an H-hour drive
  (Krems) from its file (target: ≤ 300 MB for 3 hours on a city-size map);
* CAN decoding through the bench profile: µs per frame of ``ProfileDecoder.decode_all`` with
  the fast extractor (``vehicle.can_fastpath``) against cantools for every signal, same process;
* Kubicka (GNSS only, ``../shared/data/kubicka``): length-weighted route accuracy
  1 − (added + missed length) / ground-truth length over all tracks, and fixes per second of
  the engine alone. Published best: 98.7 % (Wöltche 2023, all 100 tracks; 51 are here).
  Beside it FMM (fastmm) tuned as its docs advise, and trasse, through the evaluation's runner.

Simulated recordings are cached in a temporary directory for the run.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from benchmarks.matcher_drives import (  # noqa: E402
    OSM,
    REAL_MAPS,
    SPARE_MAPS,
    TOWN,
    DriveCache,
    DriveCase,
    carriageway_scores,
    centreline_feet,
    curves_in_window,
    dual_carriageway_case,
    exclusion_median,
    longest_wrong_stretch,
    offset_start,
    separated,
    truth_curves,
)
from matcher.evaluation.drives import drive_from_recording  # noqa: E402
from matcher.evaluation.metrics import (  # noqa: E402
    correct_road_rate,
    exclusion_distances,
    path_errors,
    route_accuracy,
    sigma_calibration,
    track_errors,
)
from matcher.evaluation.scenarios import junctions  # noqa: E402
from matcher.online.engine import EngineConfig, OnlineMatcher  # noqa: E402
from matcher.online.inputs import MeasurementDecoder  # noqa: E402
from matcher.online.pipeline import match_records  # noqa: E402
from matcher.online.source import iter_recording, profile_for  # noqa: E402
from matcher.online.tuning import EngineTuning  # noqa: E402
from matcher.roadmap import load_map  # noqa: E402
from matcher.roadmap.kubicka import load_kubicka_track  # noqa: E402
from vehicle.records import FixQuality, GnssFix  # noqa: E402

DATA = REPO.parent / "shared" / "data"


# --------------------------------------------------------------------------- Kubicka


def kubicka_track(folder: Path) -> dict:
    net = load_map(folder)
    track = load_kubicka_track(folder)
    engine = OnlineMatcher(net)
    fixes = [GnssFix(round(t * 1e9), "kubicka", float(lat), float(lon), FixQuality.GPS)
             for lon, lat, t in zip(track.lon, track.lat, track.t, strict=True)]
    t0 = time.perf_counter()
    for fix in fixes:
        engine.feed(fix)
    wall = time.perf_counter() - t0
    # arcs as multisets, as the benchmark defines it: a loop driven twice counts twice
    acc = route_accuracy(track.route.tolist(), engine.route(),
                         dict(enumerate(net.edge_length.tolist())))
    return {"track": folder.name, "fixes": len(fixes), "wall_s": wall,
            "truth_m": acc.true_length_m, "added_m": acc.added_m, "missed_m": acc.removed_m,
            "accuracy": acc.accuracy}


def bench_kubicka(limit: int | None) -> dict:
    folders = sorted(p for p in (DATA / "kubicka").iterdir() if p.is_dir())[:limit]
    rows = [kubicka_track(f) for f in folders]
    truth = sum(r["truth_m"] for r in rows)
    wrong = sum(r["added_m"] + r["missed_m"] for r in rows)
    fixes = sum(r["fixes"] for r in rows)
    wall = sum(r["wall_s"] for r in rows)
    worst = sorted(rows, key=lambda r: r["accuracy"])[:5]
    print(f"Kubicka GNSS-only, {len(rows)} tracks, {truth / 1000:.0f} km of ground truth:")
    accuracy = 1 - wrong / truth
    print(f"  length-weighted route accuracy {100 * accuracy:.2f} % (published best 98.7 %; "
          f"mean per track {100 * statistics.mean(r['accuracy'] for r in rows):.2f} %) "
          f"target ≥ {100 * TARGET_KUBICKA:.0f} % {verdict(accuracy >= TARGET_KUBICKA)}")
    print(f"  engine speed {fixes / wall:,.0f} fixes/s target ≥ {TARGET_GNSS_FIXES_S:,.0f} "
          f"{verdict(fixes / wall >= TARGET_GNSS_FIXES_S)}")
    print("  worst: " + ", ".join(f"{r['track']} {100 * r['accuracy']:.1f} %" for r in worst))
    peer = bench_kubicka_peer([f.name for f in folders])
    return {"tracks": len(rows), "weighted_accuracy": 1 - wrong / truth,
            "fixes_per_s": fixes / wall, "per_track": rows, "peer": peer}


def bench_kubicka_peer(names: list[str]) -> dict:
    """FMM (fastmm, tuned as its docs advise: :data:`matcher.evaluation.peers.FASTMM_SETTINGS`)
    and trasse on the same tracks through the evaluation's runner and scoring (duplicate arcs
    with the same end nodes merged; time includes each matcher's map building per track)."""
    import importlib.util

    if importlib.util.find_spec("fastmm") is None:
        print("  FMM peer: fastmm not installed (pip install -e .[bench]): not compared")
        return {}
    from matcher.evaluation.kubicka import run_kubicka, run_trasse
    from matcher.evaluation.peers import FASTMM_SETTINGS, run_fastmm

    root = DATA / "kubicka"
    k = run_kubicka(names, {"trasse": lambda tr: run_trasse(tr, root), "FMM": run_fastmm}, root)
    s = k["summary"]
    settings = ", ".join(f"{key} {value:g}" for key, value in FASTMM_SETTINGS.items())
    print(f"  peer, same tracks and scoring (matcher.evaluation, duplicate arcs merged; map "
          f"building included): trasse {100 * s['trasse']['pooled_accuracy']:.2f} % pooled, "
          f"{s['trasse']['points_per_s']:,.0f} fixes/s; FMM (fastmm: {settings}) "
          f"{100 * s['FMM']['pooled_accuracy']:.2f} % pooled, {s['FMM']['points_per_s']:,.0f} "
          f"fixes/s")
    return s


# --------------------------------------------------------------------------- CAN decoding


def bench_can_decoding(duration_s: float = 60.0, repeats: int = 5) -> dict:
    """µs per frame of ProfileDecoder.decode_all on a simulated drive's frames (bench profile):
    the fast extractor (vehicle.can_fastpath) against cantools for every signal, interleaved
    and best of ``repeats`` so machine load hits both alike."""
    from vehicle.can_mapping import ProfileDecoder
    from vehicle.profile import load_profile
    from vehicle.simulator.simulate import simulate
    from vehicle.town import write_town

    with tempfile.TemporaryDirectory() as tmp:
        town = write_town(Path(tmp) / "town.osm")
        frames = simulate(load_map(town), "city", seed=0, duration_s=duration_s,
                          map_path=town).can_frames
    profile = load_profile()
    decoders = {"cantools": ProfileDecoder(profile, use_cantools=True),
                "fast": ProfileDecoder(profile)}
    best = dict.fromkeys(decoders, math.inf)
    for _ in range(repeats):
        for name, decoder in decoders.items():
            t0 = time.perf_counter()
            for frame in frames:
                decoder.decode_all(frame)
            best[name] = min(best[name], (time.perf_counter() - t0) / len(frames))
    us = {k: 1e6 * v for k, v in best.items()}
    print(f"CAN decoding through the bench profile, {len(frames)} frames: cantools "
          f"{us['cantools']:.2f} µs/frame, fast path {us['fast']:.2f} µs/frame "
          f"({us['cantools'] / us['fast']:.1f}x)")
    return {"frames": len(frames), "cantools_us": us["cantools"], "fast_us": us["fast"],
            "speedup": us["cantools"] / us["fast"]}


# --------------------------------------------------------------------------- simulated

#: the matcher's targets on simulated drives and for speed
TARGET_ALONG_RMS_M = 0.5
TARGET_CORRECT_ROAD = 0.99
TARGET_EXCLUSION_M = 75.0
TARGET_REALTIME = 1000.0
#: the 10 Hz speed case runs the file pipeline this often (in a fresh process) and reports the
#: fastest run, the one least disturbed by whatever else the machine runs
PIPELINE_RUNS = 9
TARGET_EPOCH_P99_MS = 5.0
TARGET_KUBICKA = 0.98
TARGET_GNSS_FIXES_S = 10_000.0
TARGET_RSS_MB = 300.0
CURVE_WINDOW_M = 300.0
#: an along-track error beyond this is a gross error (wrong place on the route, not noise)
GROSS_M = 10.0


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def rms(values: np.ndarray) -> float:
    v = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(v * v))) if v.size else math.nan


def resolved_behind(engine: OnlineMatcher) -> bool:
    """No rival of the best alternative branched at or behind the vehicle.

    The exclusion measure beside ``MatchedPosition.decided`` (no surviving alternative on
    another edge now): a rival whose ``evidence_m`` is still negative has not reached its
    junction yet and says nothing about the junction just passed, and neither does one on
    the vehicle's current edge. (Reads the engine's alternatives; it does not change them.)
    """
    alts = getattr(engine, "alternatives", None)
    if not alts:
        return False
    best = alts[0]
    here = best.locate(best.s)[0]
    return all(a.evidence_m < 0 for a in alts[1:]
               if a.link.edge != best.link.edge and a.locate(a.s)[0] != here)


def run_matcher(records: list, net, profile, config: EngineConfig | None = None
                ) -> tuple[list, list[float], list[bool], float]:
    """Decode and match records already in memory: (epochs, seconds per epoch, resolved
    behind the vehicle per epoch, wall s). An epoch's time is that of the ``feed`` call that
    produced it (its latency); the look at the alternatives is not timed."""
    engine = OnlineMatcher(net, config or EngineConfig())
    decoder = MeasurementDecoder(profile)
    outs: list = []
    epoch_s: list[float] = []
    behind: list[bool] = []
    untimed = 0.0
    clock = time.perf_counter
    t0 = clock()
    for record in records:
        for m in decoder.decode(record):
            e0 = clock()
            produced = engine.feed(m)
            if produced:
                e1 = clock()
                epoch_s.append(e1 - e0)
                outs.extend(produced)
                behind.extend([resolved_behind(engine)] * len(produced))
                untimed += clock() - e1
    return outs, epoch_s, behind, clock() - t0 - untimed


def drive_accuracy(d, outs: list, behind: list[bool], net) -> dict:
    """The accuracy measures of one drive's epochs against its ground truth (the same
    measures as ``matcher.evaluation.scenarios.online_run``; curves counted on the truth)."""
    truth_t_ns = np.round(d.truth_t_s * 1e9).astype(np.int64) + d.t0_ns
    t_ns = np.array([m.t_ns for m in outs], dtype=np.int64)
    err = track_errors(truth_t_ns, d.truth_lat, d.truth_lon, d.truth_heading_deg, t_ns,
                       np.array([m.lat for m in outs]), np.array([m.lon for m in outs]),
                       truth_s_m=d.truth_s)
    curves = truth_curves(d.truth_s, d.truth_heading)
    two = curves_in_window(curves, err.s_true_m, CURVE_WINDOW_M) >= 2
    idx = np.clip(np.searchsorted(truth_t_ns, t_ns, side="right") - 1, 0, truth_t_ns.size - 1)
    foot_lat, foot_lon = centreline_feet(net, d.truth_lat[idx], d.truth_lon[idx],
                                         np.asarray(d.truth_way)[idx])
    floor = track_errors(truth_t_ns, d.truth_lat, d.truth_lon, d.truth_heading_deg, t_ns,
                         foot_lat, foot_lon, truth_s_m=d.truth_s)
    ways = [m.way_id for m in outs]
    decided = np.array([m.decided for m in outs], dtype=bool)
    path = path_errors(truth_t_ns, d.truth_lat, d.truth_lon, t_ns,
                       np.array([m.lat for m in outs]), np.array([m.lon for m in outs]))
    late = t_ns >= truth_t_ns[0] + 0.25 * (truth_t_ns[-1] - truth_t_ns[0])
    road = correct_road_rate(truth_t_ns, d.truth_way, t_ns[decided],
                             [w for w, k in zip(ways, decided, strict=True) if k],
                             near_change_s=1.0)
    right_way = np.array([w is not None and w == d.truth_way[i]
                          for w, i in zip(ways, idx, strict=True)])
    js = np.array(sorted({s for s, _r, _w in junctions(d, 0.0, 0.0)}), dtype=float)
    excl_flag = exclusion_distances(err.s_true_m, decided & right_way, js)
    excl = exclusion_distances(err.s_true_m, np.asarray(behind, bool) & right_way, js)
    clearance = np.diff(np.append(js, np.nanmax(d.truth_s)))
    image = np.array([m.method.endswith("_image") for m in outs], dtype=bool)
    wrong_m, wrong_at = longest_wrong_stretch(err.s_true_m, decided, right_way)
    return {"epochs": len(outs), "length_m": d.length_m, "curves": len(curves),
            "along_two": err.along_m[two], "along_all": err.along_m,
            "along_floor_two": floor.along_m[two],
            "along_z": (err.along_m / np.array([m.along_sigma_m for m in outs]))[right_way],
            "along_two_decided": err.along_m[two & decided],
            "path_late_decided": path.along_m[late & decided],
            "heading_late_decided": err.along_m[late & decided],
            "cross_rms_m": rms(err.cross_m), "decided": int(decided.sum()),
            "correct_road": road, "excl": excl, "excl_flag": excl_flag, "junction_s": js,
            "correct_road_all": correct_road_rate(truth_t_ns, d.truth_way, t_ns, ways,
                                                  near_change_s=1.0), "clearance": clearance,
            "two_share": float(two.mean()), "image_share": float(image.mean()),
            "image_rms_m": rms(err.along_m[image]), "wrong_m": wrong_m, "wrong_at": wrong_at}


def simulated_drive(case: DriveCase, cache: DriveCache) -> dict:
    """One drive: matcher alone on records read beforehand, then the whole pipeline
    (``match_records`` from the MCAP file, through the replay reader)."""
    net = cache.network(case.map_path)
    path = cache.recording(case)
    d = drive_from_recording(path, net, case.label)
    profile = profile_for(path, None)
    records = list(iter_recording(path))
    outs, epoch_s, behind, wall = run_matcher(records, net, profile)
    span = (records[-1].t_ns - records[0].t_ns) * 1e-9
    del records
    t0 = time.perf_counter()
    summary = match_records(iter_recording(path), net, profile)
    pipeline_wall = time.perf_counter() - t0
    row = {"case": case, "span_s": span, "wall_s": wall, "pipeline_wall_s": pipeline_wall,
           "pipeline_epochs": summary.epochs, "epoch_ms": 1e3 * np.asarray(epoch_s),
           "fixes_accepted": summary.fixes_accepted, "fixes_rejected": summary.fixes_rejected}
    if outs:
        row.update(drive_accuracy(d, outs, behind, net))
    return row


def _exclusion_text(excl: np.ndarray, clearance: np.ndarray) -> str:
    med, n = exclusion_median(excl, clearance, TARGET_EXCLUSION_M)
    fin = excl[np.isfinite(excl)]
    return (f"{med:.0f} m over {n} junctions with ≥ {TARGET_EXCLUSION_M:.0f} m room "
            f"({fin.size}/{excl.size} junctions resolved at all, median of those "
            f"{np.median(fin) if fin.size else math.nan:.0f} m)")


def print_drive(r: dict) -> None:
    c: DriveCase = r["case"]
    ms = r["epoch_ms"]
    speed = (f"matcher {r['span_s'] / r['wall_s']:.0f}x, pipeline "
             f"{r['span_s'] / r['pipeline_wall_s']:.0f}x real time; epoch p50 "
             f"{np.percentile(ms, 50):.2f} ms p99 {np.percentile(ms, 99):.2f} ms"
             if ms.size else "no epochs")
    if "along_all" not in r:
        print(f"  {c.label}: no matched epochs; {speed}")
        return
    two = r["along_two"]
    print(f"  {c.label}: {r['length_m'] / 1000:.1f} km, {r['curves']} true curves, "
          f"{r['epochs']} epochs ({100 * r['decided'] / r['epochs']:.0f} % decided, "
          f"{100 * r['image_share']:.0f} % labelled *_image, truth has ≥2 curves in "
          f"{100 * r['two_share']:.0f} %); GNSS gate accepted {r['fixes_accepted']} fixes, "
          f"rejected {r['fixes_rejected']}")
    print(f"      along-track RMS ≥2 curves {rms(two):.2f} m (n {two.size}, mean "
          f"{np.nanmean(two) if two.size else math.nan:+.2f}, median |e| "
          f"{np.nanmedian(np.abs(two)) if two.size else math.nan:.2f}, "
          f"{100 * np.mean(np.abs(two) > GROSS_M) if two.size else math.nan:.0f} % beyond "
          f"{GROSS_M:.0f} m, decided only {rms(r['along_two_decided']):.2f}); all epochs "
          f"{rms(r['along_all']):.2f} m; *_image epochs {r['image_rms_m']:.2f} m; cross RMS "
          f"{r['cross_rms_m']:.2f} m")
    print(f"      correct road {100 * r['correct_road']:.1f} % of decided "
          f"({100 * r['correct_road_all']:.1f} % of all epochs), longest decided wrong-road "
          f"stretch {r['wrong_m']:.0f} m at s = {r['wrong_at']:.0f} m")
    print(f"      exclusion median {_exclusion_text(r['excl'], r['clearance'])}; by the "
          f"decided flag {_exclusion_text(r['excl_flag'], r['clearance'])}")
    print(f"      {speed}")


def _share_within(z: np.ndarray, k: float) -> float:
    z = z[np.isfinite(z)]
    return float(np.mean(np.abs(z) <= k)) if z.size else math.nan


def pooled(rows: list[dict]) -> dict:
    ok = [r for r in rows if "along_all" in r]
    if not ok:
        return {}

    def cat(key: str) -> np.ndarray:
        return np.concatenate([r[key] for r in ok])

    two = cat("along_two")
    decided = sum(r["decided"] for r in ok)
    road = sum(r["correct_road"] * r["decided"] for r in ok if math.isfinite(r["correct_road"]))
    excl, clearance = cat("excl"), cat("clearance")
    med, n = exclusion_median(excl, clearance, TARGET_EXCLUSION_M)
    ms = np.concatenate([r["epoch_ms"] for r in rows])
    accepted = sum(r["fixes_accepted"] for r in rows)
    rejected = sum(r["fixes_rejected"] for r in rows)
    return {"drives": len(ok), "along_rms_two_curves_m": rms(two), "along_n": int(two.size),
            "fixes_rejected_share": rejected / max(accepted + rejected, 1),
            "along_mean_two_curves_m": float(np.nanmean(two)) if two.size else math.nan,
            "along_median_two_m": float(np.nanmedian(np.abs(two))) if two.size else math.nan,
            "along_gross_two": float(np.mean(np.abs(two) > GROSS_M)) if two.size else math.nan,
            "along_rms_two_decided_m": rms(cat("along_two_decided")),
            "along_path_rms_m": rms(cat("path_late_decided")),
            "along_heading_late_rms_m": rms(cat("heading_late_decided")),
            "along_rms_all_m": rms(cat("along_all")),
            "along_floor_rms_two_m": rms(cat("along_floor_two")),
            "along_within_1_sigma": _share_within(cat("along_z"), 1.0),
            "along_within_2_sigma": _share_within(cat("along_z"), 2.0),
            "correct_road": road / decided if decided else math.nan,
            "exclusion_median_m": med, "exclusion_junctions": n,
            "exclusion_text": _exclusion_text(excl, clearance),
            "exclusion_flag_text": _exclusion_text(cat("excl_flag"), clearance),
            "realtime_matcher": sum(r["span_s"] for r in rows) / sum(r["wall_s"] for r in rows),
            "realtime_pipeline": sum(r["span_s"] for r in rows)
            / sum(r["pipeline_wall_s"] for r in rows),
            "epoch_p50_ms": float(np.percentile(ms, 50)),
            "epoch_p99_ms": float(np.percentile(ms, 99))}


def print_targets(title: str, p: dict) -> None:
    print(f"  {title} ({p['drives']} drives):")
    print(f"    along-track RMS, ≥2 true curves in the last {CURVE_WINDOW_M:.0f} m: "
          f"{p['along_rms_two_curves_m']:.2f} m over {p['along_n']} epochs target ≤ "
          f"{TARGET_ALONG_RMS_M} m {verdict(p['along_rms_two_curves_m'] <= TARGET_ALONG_RMS_M)}"
          f" (mean {p['along_mean_two_curves_m']:+.2f} m, median |e| "
          f"{p['along_median_two_m']:.2f} m, {100 * p['along_gross_two']:.1f} % beyond "
          f"{GROSS_M:.0f} m; decided epochs only {p['along_rms_two_decided_m']:.2f} m; all "
          f"epochs {p['along_rms_all_m']:.2f} m)")
    print(f"      along-path RMS (foot on the driven path), decided epochs after the first quarter "
          f"of each drive: {p['along_path_rms_m']:.2f} m (heading projection on the same epochs "
          f"{p['along_heading_late_rms_m']:.2f} m)")
    print(f"      floor of this measure for any output on the map's centreline (the true road, "
          f"at the foot of the true position): {p['along_floor_rms_two_m']:.2f} m RMS")
    print(f"      along_sigma_m on the right road: the error within 1 σ on "
          f"{100 * p['along_within_1_sigma']:.0f} %, within 2 σ on "
          f"{100 * p['along_within_2_sigma']:.0f} % of the epochs (68 % and 95 % if calibrated)")
    print(f"    correct road of decided epochs: {100 * p['correct_road']:.2f} % target ≥ "
          f"{100 * TARGET_CORRECT_ROAD:.0f} % {verdict(p['correct_road'] >= TARGET_CORRECT_ROAD)}")
    print(f"    wrong branch excluded after (median, never resolved = ∞): "
          f"{p['exclusion_text']} target ≤ {TARGET_EXCLUSION_M:.0f} m "
          f"{verdict(p['exclusion_median_m'] <= TARGET_EXCLUSION_M)}; by the engine's decided "
          f"flag: {p['exclusion_flag_text']}")
    print(f"    speed (1 Hz GNSS): matcher {p['realtime_matcher']:.0f}x, pipeline "
          f"{p['realtime_pipeline']:.0f}x real time; epoch p50 {p['epoch_p50_ms']:.2f} ms p99 "
          f"{p['epoch_p99_ms']:.2f} ms target ≤ {TARGET_EPOCH_P99_MS} ms "
          f"{verdict(p['epoch_p99_ms'] <= TARGET_EPOCH_P99_MS)}")
    print(f"    (GNSS gate rejected {100 * p['fixes_rejected_share']:.0f} % of the fixes)")


def drive_cases(cache: DriveCache, n_maps: int, seeds: list[int], duration_s: float,
                town: bool, scenario: str = "city", names: list[str] | None = None
                ) -> list[DriveCase]:
    """The drives on ``n_maps`` real maps (a map that cannot be simulated is skipped with
    its reason, the next one taken; ``names``: these extracts instead of the default list)
    and, with ``town``, on the synthetic town; ``scenario`` names the simulator scenario of
    the drives."""
    cases: list[DriveCase] = []
    maps = 0
    for name in (names or (*REAL_MAPS, *SPARE_MAPS)):
        if maps == n_maps:
            break
        path = OSM / name
        if not path.is_file():
            print(f"  skipping {name}: not in {OSM}")
            continue
        mine = [DriveCase(name.split(".")[0], path, seed, duration_s, scenario=scenario)
                for seed in seeds]
        try:
            cache.recording(mine[0])
        except Exception as exc:  # a map the simulator cannot drive: say why, take the next
            print(f"  skipping {name}: {exc}")
            continue
        cases += mine
        maps += 1
    if town:
        cases += [DriveCase(TOWN, cache.town_path(), seed, duration_s) for seed in seeds]
    return cases


def bench_simulated(cache: DriveCache, n_maps: int, seeds: list[int], duration_s: float,
                    town: bool) -> dict:
    print(f"Simulated drives ({duration_s:.0f} s each; simulator 'city' scenario: cheap wheels "
          f"and gyro, DGPS 1 Hz), MCAP → matcher:")
    rows = []
    for case in drive_cases(cache, n_maps, seeds, duration_s, town):
        row = simulated_drive(case, cache)
        print_drive(row)
        rows.append(row)
    real = pooled([r for r in rows if r["case"].map_label != TOWN])
    if real:
        print_targets("pooled over the real OSM maps, against the targets", real)
    town_rows = [r for r in rows if r["case"].map_label == TOWN]
    town_pool = pooled(town_rows)
    if town_pool:
        print_targets("synthetic town (continuity with earlier runs)", town_pool)
    return {"pooled_real": real, "pooled_town": town_pool,
            "drives": [scalar_row(r) for r in rows]}


def scalar_row(r: dict) -> dict:
    """A drive's row without its arrays (for the JSON the benchmark runner writes)."""
    c: DriveCase = r["case"]
    out = {"map": c.map_label, "seed": c.seed, "duration_s": c.duration_s,
           "gnss_rate_hz": c.gnss_rate_hz, "realtime_matcher": r["span_s"] / r["wall_s"],
           "realtime_pipeline": r["span_s"] / r["pipeline_wall_s"],
           "fixes_accepted": r["fixes_accepted"], "fixes_rejected": r["fixes_rejected"]}
    if r["epoch_ms"].size:
        out |= {"epoch_p50_ms": float(np.percentile(r["epoch_ms"], 50)),
                "epoch_p99_ms": float(np.percentile(r["epoch_ms"], 99))}
    if "along_all" in r:
        med, n = exclusion_median(r["excl"], r["clearance"], TARGET_EXCLUSION_M)
        out |= {"epochs": r["epochs"], "length_m": r["length_m"],
                "along_rms_two_curves_m": rms(r["along_two"]),
                "along_rms_all_m": rms(r["along_all"]), "correct_road": r["correct_road"],
                "exclusion_median_m": med, "exclusion_junctions": n,
                "wrong_stretch_m": r["wrong_m"]}
    return out


# --------------------------------------------------------------------------- sensor scenarios

#: the vehicle-autonomous targets, per sensor scenario (along-path RMS m, correct road of
#: decided epochs, decided epochs; GNSS or a given start)
SCENARIO_TARGETS: dict[str, dict[str, float | bool]] = {
    "gyro-wheel": {"along_rms_m": 1.0, "correct_road": 0.995, "decided": 0.80, "gnss": False},
    "odometer": {"along_rms_m": 2.0, "correct_road": 0.99, "decided": 0.80, "gnss": False},
    "wheel-dgps": {"along_rms_m": 0.5, "correct_road": 0.995, "decided": 0.80, "gnss": True},
    "wheel-gps": {"along_rms_m": 3.0, "correct_road": 0.99, "decided": 0.80, "gnss": True},
}
#: a wrong branch excluded this soon after the junction (median), vehicle-autonomous targets
TARGET_SCENARIO_EXCLUSION_M = 50.0
#: the along-path measure skips the first quarter of each drive (the start is being found)
SETTLE_SHARE = 0.25
NO_START_SUPPORT = "no start support in the engine"
#: each scenario drive's length (the targets ask for 300–900 s)
SCENARIO_DURATION_S = 450.0


def engine_has_start() -> bool:
    """Whether ``EngineConfig`` takes a start position (``start=(lat, lon, radius_m)``)."""
    return any(f.name == "start" for f in dataclasses.fields(EngineConfig))


def scenario_accuracy(d, outs: list) -> dict:
    """One scenario drive's measures: the along-path error (foot on the true driven path) and
    the heading projection, both on decided epochs after the first quarter of the drive; the
    correct road of decided epochs; the decided share; exclusion after junctions by the
    ``decided`` flag; σ calibration on the right road."""
    truth_t_ns = np.round(d.truth_t_s * 1e9).astype(np.int64) + d.t0_ns
    n_truth = len(truth_t_ns)
    if not outs:
        return {"epochs": 0, "decided": 0, "length_m": d.length_m, "path": np.empty(0),
                "heading": np.empty(0), "path_cross": np.empty(0), "unscored": 0, "road_ok": 0,
                "road_n": 0, "excl": np.empty(0),
                "clearance": np.empty(0), "z_path": np.empty(0), "sigma": np.empty(0)}
    t_ns = np.array([m.t_ns for m in outs], dtype=np.int64)
    lat = np.array([m.lat for m in outs])
    lon = np.array([m.lon for m in outs])
    decided = np.array([m.decided for m in outs], dtype=bool)
    path = path_errors(truth_t_ns, d.truth_lat, d.truth_lon, t_ns, lat, lon)
    head = track_errors(truth_t_ns, d.truth_lat, d.truth_lon, d.truth_heading_deg, t_ns, lat,
                        lon, truth_s_m=d.truth_s)
    late = t_ns >= truth_t_ns[0] + SETTLE_SHARE * (truth_t_ns[-1] - truth_t_ns[0])
    ways = [m.way_id for m in outs]
    idx = np.clip(np.searchsorted(truth_t_ns, t_ns, side="right") - 1, 0, n_truth - 1)
    right_way = np.array([w is not None and w == d.truth_way[i]
                          for w, i in zip(ways, idx, strict=True)])
    road = correct_road_rate(truth_t_ns, d.truth_way, t_ns[decided],
                             [w for w, k in zip(ways, decided, strict=True) if k],
                             near_change_s=1.0)
    n_dec = int(decided.sum())
    js = np.array(sorted({s for s, _r, _w in junctions(d, 0.0, 0.0)}), dtype=float)
    excl = exclusion_distances(head.s_true_m, decided & right_way, js)
    clearance = np.diff(np.append(js, np.nanmax(d.truth_s)))
    sigma = np.array([m.along_sigma_m for m in outs], dtype=float)
    keep = late & decided & right_way
    scored = late & decided
    return {"epochs": len(outs), "decided": n_dec, "length_m": d.length_m,
            "path": path.along_m[scored], "heading": head.along_m[scored],
            "path_cross": path.cross_m[scored],
            "unscored": int(np.sum(scored & ~np.isfinite(path.along_m))),
            "road_ok": round(road * n_dec) if math.isfinite(road) else 0, "road_n": n_dec
            if math.isfinite(road) else 0, "excl": excl, "clearance": clearance,
            "z_path": path.along_m[keep], "sigma": sigma[keep]}


#: ``--start auto``: the map-start search of each map, built once (:func:`map_start_config`)
_MAP_SEARCHES: dict[int, object] = {}


def map_start_config(path: Path, net, d) -> tuple[EngineConfig | None, dict]:
    """``--start auto``: the start found on the whole map from the drive's dead reckoning
    (:func:`matcher.online.map_start.find_map_start`, as ``trasse match --start auto``), and
    how it went: error to the true start (m), metres read, search seconds (the map's raster
    and poses built once per map, timed apart as ``build_s``). None: ambiguous, no output."""
    from matcher.online.inputs import MeasurementDecoder
    from matcher.online.map_start import MapStartSearch, find_map_start

    build = 0.0
    if id(net) not in _MAP_SEARCHES:
        t0 = time.perf_counter()
        _MAP_SEARCHES[id(net)] = MapStartSearch(net)
        build = time.perf_counter() - t0
    decoder = MeasurementDecoder(profile_for(path, None), speeds=False)
    t0 = time.perf_counter()
    found, _why = find_map_start((decoder.decode_runs(b) for b in iter_recording(path).batches()),
                                 net, search=_MAP_SEARCHES[id(net)])
    info = {"build_s": build, "search_s": time.perf_counter() - t0, "found": found is not None,
            "metres": found.metres if found else math.nan, "error_m": math.nan}
    if found is None:
        return None, info
    info["error_m"] = math.hypot(found.x - float(d.truth_x[0]), found.y - float(d.truth_y[0]))
    return EngineConfig(start=(found.lat, found.lon, found.radius_m),  # type: ignore[call-arg]
                        start_heading_deg=found.heading_deg), info


#: the engine tuning every scenario drive runs with (``--tune KEY=VALUE`` replaces fields)
TUNING = EngineTuning()


def tuning_overrides(pairs: list[str]) -> EngineTuning:
    """``KEY=VALUE`` pairs as an :class:`EngineTuning` (values as Python literals, ``true`` and
    ``false`` too): what a table is measured with besides the defaults, said on the command
    line rather than in a patched copy of the engine. An unknown key or a bad value is a
    ``ValueError`` naming it."""
    import ast

    fields = {f.name for f in dataclasses.fields(EngineTuning)}
    values: dict[str, object] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or key not in fields:
            raise ValueError(f"--tune {pair!r}: not KEY=VALUE with KEY an EngineTuning field "
                             f"(matcher/online/tuning.py)")
        word = {"true": "True", "false": "False"}.get(text.strip().lower(), text)
        try:
            values[key] = ast.literal_eval(word)
        except (ValueError, SyntaxError):
            raise ValueError(f"--tune {pair!r}: {text!r} is not a number, a boolean or a "
                             "tuple") from None
    return dataclasses.replace(EngineTuning(), **values)


def scenario_drive(case: DriveCase, cache: DriveCache, start_mode: str = "given") -> dict:
    """Simulate (cached), decode and match one scenario drive; a drive without GNSS gets its
    start 10–20 m off the true one (``EngineConfig.start``), or with ``start_mode`` "auto"
    the start found on the map (:func:`map_start_config`; no output when it is ambiguous)."""
    net = cache.network(case.map_path)
    path = cache.recording(case)
    d = drive_from_recording(path, net, case.label)
    config: EngineConfig | None = EngineConfig(tuning=TUNING)
    start = None
    auto: dict = {}
    if not SCENARIO_TARGETS.get(case.scenario, {"gnss": True})["gnss"]:
        if start_mode == "auto":
            config, auto = map_start_config(path, net, d)
            if config is not None:
                config = dataclasses.replace(config, tuning=TUNING)
            start = config.start if config is not None else None
        else:
            start = offset_start(float(d.truth_lat[0]), float(d.truth_lon[0]), case.seed)
            config = EngineConfig(start=start, tuning=TUNING)  # type: ignore[call-arg]
    records = list(iter_recording(path))
    span = (records[-1].t_ns - records[0].t_ns) * 1e-9 if records else 0.0
    outs, wall = [], math.nan  # no start found: nothing matched, no speed to report
    if config is not None:
        outs, _epoch_s, _behind, wall = run_matcher(records, net, profile_for(path, None),
                                                    config)
    return {"case": case, "start": start, "wall_s": wall, "span_s": span, "auto": auto,
            **scenario_accuracy(d, outs)}


def print_scenario_drive(r: dict) -> None:
    """One scenario drive's line: along-path RMS and median |error|, correct road, decided,
    real-time factor of the matcher."""
    c: DriveCase = r["case"]
    a = r["path"][np.isfinite(r["path"])]
    road = r["road_ok"] / r["road_n"] if r["road_n"] else math.nan
    med = float(np.median(np.abs(a))) if a.size else math.nan
    print(f"    {c.scenario:<11} {c.map_label}-seed{c.seed:<3} along RMS {rms(r['path']):7.2f} m "
          f"(median |e| {med:5.2f}), road {100 * road:6.2f} %, decided "
          f"{100 * r['decided'] / max(r['epochs'], 1):3.0f} %, "
          f"{r['span_s'] / max(r['wall_s'], 1e-9):5.0f}x real time"
          + _auto_text(r.get("auto") or {}), flush=True)


def _auto_text(a: dict) -> str:
    """``--start auto``: how the start search went on this drive."""
    if not a:
        return ""
    where = (f"found {a['error_m']:.1f} m from the true start after {a['metres']:.0f} m"
             if a["found"] else "ambiguous (no start, no output)")
    return f"; start {where}, search {a['search_s']:.1f} s" + (
        f" (+{a['build_s']:.1f} s map raster)" if a["build_s"] else "")


def pooled_scenario(rows: list[dict]) -> dict:
    """Pooled over drives: along-path RMS (all decided late epochs together), correct road
    (decided epochs together), decided share (mean over drives; a drive without output counts
    0), exclusion median (unresolved junctions count as ∞)."""
    def cat(key: str) -> np.ndarray:
        parts = [r[key] for r in rows if np.size(r[key])]
        return np.concatenate(parts) if parts else np.empty(0)

    road_n = sum(r["road_n"] for r in rows)
    decided = [r["decided"] / r["epochs"] if r["epochs"] else 0.0 for r in rows]
    med, n_j = exclusion_median(cat("excl"), cat("clearance"), TARGET_SCENARIO_EXCLUSION_M)
    cal = sigma_calibration(cat("z_path"), cat("sigma"))
    km = sum(r["length_m"] for r in rows) / 1000.0
    return {"drives": len(rows), "silent": sum(1 for r in rows if not r["epochs"]),
            "along_path_rms_m": rms(cat("path")), "along_heading_rms_m": rms(cat("heading")),
            "cross_path_rms_m": rms(cat("path_cross")),
            "along_n": int(np.isfinite(cat("path")).sum()),
            "unscored": sum(r["unscored"] for r in rows),
            "correct_road": sum(r["road_ok"] for r in rows) / road_n if road_n else math.nan,
            "decided": float(np.mean(decided)) if decided else math.nan,
            "epochs_per_km": sum(r["epochs"] for r in rows) / km if km else math.nan,
            "exclusion_median_m": med, "exclusion_junctions": n_j,
            "within_1_sigma": cal["within_1_sigma"], "within_2_sigma": cal["within_2_sigma"]}


def bench_scenarios(cache: DriveCache, n_maps: int, seeds: list[int], duration_s: float,
                    scenarios: list[str] | None = None, maps: list[str] | None = None,
                    per_drive: bool = False, start_mode: str = "given") -> dict:
    """The sensor-scenario table: every base drive with each scenario's sensors (same route),
    scored with the along-path measure, PASS/FAIL against :data:`SCENARIO_TARGETS`.
    ``scenarios`` and ``maps`` (file names in ``OSM``) narrow it down for a quick look;
    ``per_drive`` prints each drive's line as well."""
    base = drive_cases(cache, n_maps, seeds, duration_s, town=False, scenario="wheel-dgps",
                       names=maps)
    if not base:
        print(f"Sensor scenarios: no OSM extract in {OSM} could be driven: not measured")
        return {}
    maps = sorted({c.map_label for c in base})
    has_start = engine_has_start()
    print(f"Sensor scenarios: {len(base)} drives of {duration_s:.0f} s on {len(maps)} OSM "
          f"extracts ({', '.join(maps)}), cheap sensors (1 % left/right wheel scale, gyro bias "
          f"0.5 °/s); no-GNSS drives start from a given position 10–20 m off the true one "
          f"(radius 50 m). Along-path error: decided epochs after the first quarter of each "
          f"drive (heading projection of the same epochs in brackets).")
    if start_mode == "auto":
        print("  --start auto: the no-GNSS drives' start is found on the whole map instead "
              "(matcher.online.map_start, radius 50 m, heading known)")
    out: dict[str, dict] = {}
    head = (f"  {'scenario':<11} {'drives':>6}  {'along-path RMS':<30} {'correct road':<24} "
            f"{'decided':<20} {'exclusion median':<26} σ calibration")
    print(head)
    for scenario, target in SCENARIO_TARGETS.items():
        if scenarios is not None and scenario not in scenarios:
            continue
        if not target["gnss"] and not has_start:
            print(f"  {scenario:<11} {len(base):>6}  {NO_START_SUPPORT}")
            out[scenario] = {"note": NO_START_SUPPORT}
            continue
        rows = []
        for c in base:
            rows.append(scenario_drive(DriveCase(c.map_label, c.map_path, c.seed, c.duration_s,
                                                 scenario=scenario), cache, start_mode))
            if per_drive:
                print_scenario_drive(rows[-1])
        p = pooled_scenario(rows)
        ok_along = p["along_path_rms_m"] <= target["along_rms_m"]
        ok_road = p["correct_road"] >= target["correct_road"]
        ok_dec = p["decided"] >= target["decided"]
        ok_excl = p["exclusion_median_m"] <= TARGET_SCENARIO_EXCLUSION_M
        print(f"  {scenario:<11} {p['drives']:>6}  "
              f"{p['along_path_rms_m']:6.2f} m ({p['along_heading_rms_m']:.2f}) ≤ "
              f"{target['along_rms_m']:.1f} {verdict(ok_along):<4}  "
              f"{100 * p['correct_road']:6.2f} % ≥ {100 * target['correct_road']:.1f} "
              f"{verdict(ok_road):<4}  "
              f"{100 * p['decided']:4.0f} % ≥ {100 * target['decided']:.0f} "
              f"{verdict(ok_dec):<4}  "
              f"{p['exclusion_median_m']:5.0f} m ({p['exclusion_junctions']} j.) ≤ "
              f"{TARGET_SCENARIO_EXCLUSION_M:.0f} {verdict(ok_excl):<4}  "
              f"1σ {100 * p['within_1_sigma']:.0f} %, 2σ {100 * p['within_2_sigma']:.0f} %")
        worst = sorted(rows, key=lambda r: -rms(r["path"]) if r["path"].size else -math.inf)
        print(f"  {'':<11} {'':>6}  {p['along_n']} epochs scored ({p['unscored']} without a "
              f"same-direction piece within ±100 m), cross RMS {p['cross_path_rms_m']:.2f} m, "
              f"{p['epochs_per_km']:.0f} epochs/km, {p['silent']} drive(s) without output; "
              f"worst along-path RMS: "
              + ", ".join(f"{r['case'].map_label}-seed{r['case'].seed} "
                          f"{rms(r['path']):.2f} m" for r in worst[:3]))
        autos = [r["auto"] for r in rows if r.get("auto")]
        if autos:
            found = [a for a in autos if a["found"]]
            near = sum(1 for a in found if a["error_m"] <= 50.0)
            print(f"  {'':<11} {'':>6}  --start auto: {len(found)} of {len(autos)} starts found, "
                  f"{near} within 50 m of the true one; metres read median "
                  f"{np.median([a['metres'] for a in found]) if found else math.nan:.0f}; "
                  f"search median {np.median([a['search_s'] for a in autos]):.1f} s, max "
                  f"{max(a['search_s'] for a in autos):.1f} s")
            p |= {"auto_found": len(found), "auto_within_50m": near, "auto_drives": len(autos)}
        out[scenario] = p | {"pass": {"along": ok_along, "road": ok_road, "decided": ok_dec,
                                      "exclusion": ok_excl}}
    return out


def bench_dual_carriageway(cache: DriveCache, maps: tuple[str, ...], duration_s: float = 240.0
                           ) -> list[dict]:
    """The dual carriageway: a drive along the longest oneway pair of each map (carriageways
    10–20 m apart), ``gyro-wheel`` from a given start and ``wheel-dgps``. Separated when at
    least 80 % of the epochs on the carriageway are decided and none of the decided ones is on
    the opposite carriageway (or any other way)."""
    print("Dual carriageway (oneway pairs 10–20 m apart in the extracts):")
    rows = []
    for name in maps:
        net = cache.network(OSM / name)
        found = dual_carriageway_case(net, OSM / name, "gyro-wheel", duration_s=duration_s)
        if found is None:
            print(f"  {name}: no dual carriageway found")
            continue
        first, edge, length, gap = found
        for scenario in ("gyro-wheel", "wheel-dgps"):
            case = dataclasses.replace(first, scenario=scenario)
            if scenario == "gyro-wheel" and not engine_has_start():
                print(f"  {name} edge {edge}: {scenario} {NO_START_SUPPORT}")
                continue
            r = carriageway_drive(case, cache, edge)
            ok = separated(r)
            print(f"  {name} way {int(net.edge_way_id[edge])} ({length:.0f} m, carriageways "
                  f"{gap:.1f} m apart), {scenario}: {r['on_carriageway']} epochs on it, "
                  f"{100 * r['decided_share']:.0f} % decided, {r['wrong']} decided on another "
                  f"way → separated {verdict(ok)}")
            rows.append({"map": name, "edge": edge, "gap_m": gap, "scenario": scenario,
                         **r, "separated": ok})
    if not rows:
        print("  no dual carriageway in the extracts: not checked")
    return rows


def carriageway_drive(case: DriveCase, cache: DriveCache, edge: int) -> dict:
    """Match the drive ``case`` (from a start given 10–20 m off when it has no GNSS) and score
    its epochs on ``edge``'s way (:func:`benchmarks.matcher_drives.carriageway_scores`)."""
    net = cache.network(case.map_path)
    path = cache.recording(case)
    d = drive_from_recording(path, net, case.label)
    config = EngineConfig()
    if case.scenario in ("gyro-wheel", "odometer"):
        config = EngineConfig(start=offset_start(  # type: ignore[call-arg]
            float(d.truth_lat[0]), float(d.truth_lon[0]), case.seed))
    outs, *_ = run_matcher(list(iter_recording(path)), net, profile_for(path, None), config)
    return carriageway_scores(net, d, outs, int(net.edge_way_id[edge]))


def bench_gnss_10hz(cache: DriveCache, map_name: str, duration_s: float) -> dict:
    """The speed case: 50 Hz wheel pulses and yaw rate with 10 Hz GNSS."""
    case = DriveCase(map_name.split(".")[0], OSM / map_name, 0, duration_s, gnss_rate_hz=10.0)
    r = simulated_drive(case, cache)
    print(f"Speed, 50 Hz wheel pulses + 10 Hz DGPS ({case.label}):")
    print_drive(r)
    walls = _in_fresh_process(_pipeline_walls, str(cache.recording(case)), str(case.map_path),
                              PIPELINE_RUNS)
    rt = r["span_s"] / min(walls)
    runs = ", ".join(f"{r['span_s'] / w:.0f}x" for w in walls)
    p99 = float(np.percentile(r["epoch_ms"], 99)) if r["epoch_ms"].size else math.nan
    print(f"    pipeline from file in a fresh process (as `trasse match` runs it, map loaded): "
          f"{rt:.0f}x real time, the fastest of {PIPELINE_RUNS} runs ({runs}; matcher alone "
          f"{r['span_s'] / r['wall_s']:.0f}x) target ≥ {TARGET_REALTIME:,.0f}x "
          f"{verdict(rt >= TARGET_REALTIME)}; epoch p99 {p99:.2f} ms target ≤ "
          f"{TARGET_EPOCH_P99_MS} ms {verdict(p99 <= TARGET_EPOCH_P99_MS)}")
    return scalar_row(r)


# --------------------------------------------------------------------------- memory


def _in_fresh_process(fn, *args):
    """``fn(*args)`` in a freshly spawned interpreter: nothing of this process's heap (the
    drives, their records and outputs) in its way."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(fn, *args).result()


def _pipeline_walls(path: str, map_path: str, runs: int) -> list[float]:
    """(In a fresh process.) Wall time of ``match_records`` on the file, ``runs`` times, after
    one untimed run (imports, the map's caches)."""
    net = load_map(map_path)
    profile = profile_for(path, None)
    match_records(iter_recording(path), net, profile)
    walls = []
    for _run in range(runs):
        t0 = time.perf_counter()
        match_records(iter_recording(path), net, profile)
        walls.append(time.perf_counter() - t0)
    return walls


def _write_long_drive(map_path: str, hours: float, out: str) -> float:
    """(In a child process: the simulator holds the whole drive in memory.) Simulate and
    write the long drive; its duration in seconds."""
    from vehicle.simulator.simulate import simulate, write_mcap

    sim = simulate(load_map(map_path), "city", seed=0, duration_s=3600.0 * hours,
                   map_path=map_path)
    write_mcap(sim, out)
    return float(sim.trajectory.t_s[-1])


def _match_file_memory(path: str, map_path: str) -> dict:
    """(In a fresh process.) The pipeline on the file: resident memory with the map loaded,
    and the process's peak. The peak is the address space's high-water mark (``VmHWM``), not
    ``getrusage``'s ``ru_maxrss``: Linux carries that across the spawn's exec, so it would
    report the parent's resident size at the fork when the parent ran other benchmarks first."""
    net = load_map(map_path)
    loaded = psutil.Process().memory_info().rss / 2 ** 20
    t0 = time.perf_counter()
    summary = match_records(iter_recording(path), net, profile_for(path, None))
    return {"map_loaded_mb": loaded, "wall_s": time.perf_counter() - t0,
            "peak_mb": _high_water_mb(), "span_s": summary.span_s, "epochs": summary.epochs}


def _high_water_mb() -> float:
    """This process's peak resident memory (``VmHWM`` of /proc/self/status), MB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("/proc/self/status has no VmHWM line")


def bench_memory(workdir: Path, map_name: str, hours: float) -> dict:
    """The memory target: a long drive matched from its file in a fresh process."""
    fresh = _in_fresh_process
    map_path = str(OSM / map_name)
    path = str(workdir / f"{map_name.split('.')[0]}-{hours:g}h.mcap")
    duration = fresh(_write_long_drive, map_path, hours, path)
    r = fresh(_match_file_memory, path, map_path)
    print(f"Memory, {duration / 3600:.1f} h drive on {map_name} ({r['epochs']} epochs, "
          f"pipeline {r['span_s'] / r['wall_s']:.0f}x real time): peak resident "
          f"{r['peak_mb']:.0f} MB (map loaded: {r['map_loaded_mb']:.0f} MB) target ≤ "
          f"{TARGET_RSS_MB:.0f} MB {verdict(r['peak_mb'] <= TARGET_RSS_MB)}")
    return r | {"hours": duration / 3600}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true",
                        help="one real map, one seed, a 60 s 10 Hz drive, 5 Kubicka tracks")
    parser.add_argument("--memory", type=float, default=0.0, metavar="HOURS",
                        help="also match a drive this long (target: 3) in a fresh process and "
                             "report its peak resident memory (3 h: about 3 minutes more)")
    parser.add_argument("--table", action="store_true",
                        help="only the sensor-scenario table, with a line per drive (the quick "
                             "inner loop of tuning; see --scenario, --map, --seeds)")
    parser.add_argument("--scenario", action="append", choices=list(SCENARIO_TARGETS),
                        help="with --table: this scenario only (repeat for several)")
    parser.add_argument("--map", action="append", metavar="FILE",
                        help=f"with --table: this extract of {OSM} only (repeat for several)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2],
                        help="with --table: simulator seeds (default 0 1 2)")
    parser.add_argument("--duration", type=float, default=SCENARIO_DURATION_S,
                        help=f"with --table: seconds per drive (default "
                             f"{SCENARIO_DURATION_S:.0f})")
    parser.add_argument("--cache", type=Path, metavar="DIR",
                        help="with --table: keep the simulated recordings in DIR and use them "
                             "again on the next run (same drives, no simulation)")
    parser.add_argument("--start", choices=("given", "auto"), default="given",
                        help="with --table, the no-GNSS drives' start: given 10–20 m off the "
                             "true one (default), or auto: found on the whole map from the "
                             "drive's dead reckoning (trasse match --start auto)")
    parser.add_argument("--tune", action="append", default=[], metavar="KEY=VALUE",
                        help="with --table: match with this EngineTuning field replaced "
                             "(repeat for several), e.g. --tune calib_enabled=false")
    args = parser.parse_args(argv if argv is not None else sys.argv[1:])
    global TUNING
    try:
        TUNING = tuning_overrides(args.tune)
    except ValueError as exc:
        parser.error(str(exc))
    if args.tune:
        print(f"(tuning: {', '.join(args.tune)})")
    print(f"(machine load: {', '.join(f'{x:.1f}' for x in psutil.getloadavg())})")
    t0 = time.perf_counter()
    if args.table:
        with tempfile.TemporaryDirectory(prefix="bench_matcher-") as tmp:
            maps = args.map or list(REAL_MAPS)
            if args.cache is not None:
                args.cache.mkdir(parents=True, exist_ok=True)
            cache = DriveCache(args.cache, keep=True) if args.cache is not None else \
                DriveCache(Path(tmp))
            scen = bench_scenarios(cache, len(maps), args.seeds, args.duration, args.scenario,
                                   maps, per_drive=True, start_mode=args.start)
        print(f"(machine load: {', '.join(f'{x:.1f}' for x in psutil.getloadavg())}; "
              f"{time.perf_counter() - t0:.0f} s)")
        return {"scenarios": scen}
    decode = bench_can_decoding()
    with tempfile.TemporaryDirectory(prefix="bench_matcher-") as tmp:
        cache = DriveCache(Path(tmp))
        if args.quick:
            scen = bench_scenarios(cache, 1, [0], 300.0)
            sim = bench_simulated(cache, 1, [0], 300.0, town=False)
            dual = bench_dual_carriageway(cache, REAL_MAPS[:1])
        else:
            scen = bench_scenarios(cache, 4, [0, 1, 2], SCENARIO_DURATION_S)
            sim = bench_simulated(cache, 4, [0, 1, 2], 300.0, town=True)
            dual = bench_dual_carriageway(cache, REAL_MAPS[:3])
        fast = bench_gnss_10hz(cache, REAL_MAPS[0], 60.0 if args.quick else 300.0)
        memory = bench_memory(Path(tmp), REAL_MAPS[0], args.memory) if args.memory > 0 else {}
    kub = bench_kubicka(5 if args.quick else None) if (DATA / "kubicka").is_dir() else {}
    rss = psutil.Process().memory_info().rss / 2 ** 20
    print(f"Resident memory of this process after all runs: {rss:.0f} MB"
          + ("" if memory else f" (the target ≤ {TARGET_RSS_MB:.0f} MB is for a 3-hour drive: "
             f"--memory 3)"))
    print(f"(machine load: {', '.join(f'{x:.1f}' for x in psutil.getloadavg())}; "
          f"{time.perf_counter() - t0:.0f} s)")
    return {"can_decoding": decode, "scenarios": scen, "dual_carriageway": dual,
            "simulated": sim, "gnss_10hz": fast, "kubicka": kub,
            "memory": memory, "rss_mb": rss}


if __name__ == "__main__":
    result = main()
    if not any(result.get(k) for k in ("scenarios", "simulated", "kubicka")):
        # a benchmark that measured nothing must not look like one that passed
        print(f"bench_matcher: nothing measured (no drivable OSM extract in {OSM}: see "
              "above)", file=sys.stderr)
        sys.exit(1)
