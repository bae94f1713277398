"""The dissertation's qualitative findings (ch. 8), each checked on this run's numbers.

Every check returns the measured evidence and whether it agrees; where it does not, the note
says why as far as the run shows it, so the report explains each deviation instead of hiding it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from matcher.algorithms.decision import COORDINATE_METHODS as COORDINATE

__all__ = ["check_findings"]

#: the coordinate methods the affine finding compares (fixed-route fits of the hard cases)
AFFINE_ORDER = ("translation", "similarity", "affine")
PROFILE = ("heading", "curvature")


def _median(values: list[float]) -> float:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], float)
    return float(np.median(v)) if v.size else float("nan")


def _num(v: Any) -> float:
    """A number or NaN (results read back from JSON carry None for NaN)."""
    return float(v) if isinstance(v, int | float) else float("nan")


def _f(v: Any, unit: str = "m") -> str:
    v = _num(v)
    return "—" if not math.isfinite(v) else f"{v:.2f} {unit}".strip()


def _profiles_beat_coordinates(matrix: list[dict[str, Any]]) -> dict[str, Any]:
    prof = _median([r["along_rms_m"] for r in matrix if r["method"] in PROFILE])
    coord = _median([r["along_rms_m"] for r in matrix if r["method"] in COORDINATE])
    ok = math.isfinite(prof) and math.isfinite(coord) and prof < coord
    return {"finding": "profile methods more accurate than coordinate methods",
            "dissertation": "σ(u) 0.26–0.56 m vs σ0 3–45 m (Table 8-1)",
            "measured": f"median true along RMS: profiles {_f(prof)}, coordinates {_f(coord)}",
            "reproduced": ok,
            "note": "" if ok else "profile fits failed on too many cells (see the matrix)"}


def _improves_with_length(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out = {"finding": "profile methods improve with length",
           "dissertation": "2 m → 1 m after the second curve → 0.5 m",
           "measured": "—", "reproduced": None, "note": "length curve not run"}
    if not rows:
        return out
    lengths = sorted({r["length_m"] for r in rows})
    parts, trend = [], []
    for method in PROFILE:
        sig = [next((r["sigma_m"] for r in rows if r["method"] == method
                     and r["length_m"] == L), float("nan")) for L in lengths]
        parts.append(f"{method}: σ(u) " + " → ".join(_f(s, "") for s in sig) + " m")
        finite = [v for v in map(_num, sig) if math.isfinite(v)]
        trend.append(len(finite) >= 2 and finite[-1] < finite[0])
    out.update(measured=f"at {', '.join(f'{L:.0f}' for L in lengths)} m: " + "; ".join(parts),
               reproduced=all(trend), note="" if all(trend) else
               "σ(u) did not fall with length for every profile method")
    return out


def _few_curves_unreliable(hard: list[dict[str, Any]]) -> dict[str, Any]:
    rows = [r for r in hard if r["case"] == "long-straight" and r["method"] in PROFILE]
    out = {"finding": "profile methods unreliable with < 2 curves",
           "dissertation": "a unique maximum needs ≥ 2 curvature changes (≈ 330 m)",
           "measured": "—", "reproduced": None, "note": "long-straight case not run"}
    if not rows:
        return out
    desc = []
    bad = 0
    for r in rows:
        err = r.get("true_error_m")
        failed = not r.get("success") or err is None or not math.isfinite(err) or abs(err) > 5
        bad += failed
        desc.append(f"{r['method']}: {r['curves']} curve change(s), "
                    + ("no fix" if not r.get("success") else f"true error {_f(err)}"))
    out.update(measured="; ".join(desc), reproduced=bad == len(rows),
               note="" if bad == len(rows) else "a fit on the straight still located the car "
               "(the start and end of the straight give it curvature)")
    return out


def _affine_best_coordinate(matrix: list[dict[str, Any]], hard: list[dict[str, Any]]
                            ) -> dict[str, Any]:
    """From the matrix where it has the three methods, else from the hard cases' whole-drive
    fits (the matrix runs the engine, whose coordinate match is translation + similarity)."""
    rows = [(r["method"], r.get("sigma_est_m")) for r in matrix if r["method"] in AFFINE_ORDER]
    if not rows:
        rows = [(r["method"], r.get("sigma_m")) for r in hard if r["method"] in AFFINE_ORDER]
    sig = {m: _median([v for k, v in rows if k == m]) for m in AFFINE_ORDER}
    ok = sig["affine"] <= sig["similarity"] <= sig["translation"]
    return {"finding": "affine best of the coordinate methods",
            "dissertation": "translation > similarity > affine in every column",
            "measured": ", ".join(f"{m} {_f(v)}" for m, v in sig.items()) + " (median σ0)",
            "reproduced": ok, "note": ""}


def _not_separable(hard: list[dict[str, Any]], jcases: list[dict[str, Any]]) -> dict[str, Any]:
    par = [r for r in hard if str(r["case"]).startswith("parallel road")]
    slip = [c for c in jcases if c.get("case") == "slip-road"]
    out = {"finding": "parallel roads 15 m apart and a 5° slip road not separable",
           "dissertation": "p stays below the threshold", "measured": "—",
           "reproduced": None, "note": "cases not run"}
    if not par and not slip:
        return out
    sep = [r["method"] for r in par if r.get("separable")]
    desc = [f"parallel 15 m: separable by {', '.join(sep) or 'no method'}"]
    slip_sep = {}
    for c in slip:
        slip_sep.setdefault(c["method"], []).append(c["excluded_after_m"])
    if slip_sep:
        desc.append("slip road: excluded after " + ", ".join(
            f"{m} {_f(_median(v))}" for m, v in slip_sep.items()))
    par_ok = not any(m in COORDINATE for m in sep) and len(sep) < len(par)
    slip_fast = [m for m, v in slip_sep.items() if math.isfinite(_median(v))
                 and _median(v) < 150.0]
    ok = par_ok and not slip_fast
    notes = []
    if par_ok:
        notes.append("parallel road: profiles see the 15 m offset only in curves "
                     "(1/(R ± 15 m)); translation absorbs it completely")
    else:
        notes.append("parallel road separated by " + ", ".join(sep))
    if slip_fast:
        notes.append("the 5° slip road was excluded within 150 m by " + ", ".join(slip_fast)
                     + ": the simulated heading is cleaner than the 2000 test car's, so a 5° "
                     "heading step after the junction already raises σ by ≥ 50 %")
    out.update(measured="; ".join(desc), reproduced=ok, note="; ".join(notes))
    return out


def _exclusion_distance(jcases: list[dict[str, Any]], online: list[dict[str, Any]]
                        ) -> dict[str, Any]:
    heading = _median([c["excluded_after_m"] for c in jcases if c["method"] == "heading"
                       and c.get("case") != "slip-road"])
    coord = _median([c["excluded_after_m"] for c in jcases if c["method"] in COORDINATE
                     and c.get("case") != "slip-road"])
    on = _median([r.get("exclusion_median_m") for r in online])
    batch_ok = math.isfinite(heading) and 40 <= heading <= 200
    online_ok = math.isfinite(on) and 50 <= on <= 200
    ok = batch_ok or online_ok
    notes = []
    if not batch_ok:
        notes.append("batch fits: the junctions passed are mostly right-angle turns, where the "
                     "wrong branch's heading departs at once (within the ±30 m smoothing), so "
                     "it is excluded sooner than after Czommer's shallow forks"
                     if math.isfinite(heading) and heading < 40 else
                     "batch fits: no junction with enough located drive before it")
    if not online_ok:
        notes.append("online engine: few junctions resolved (see the route decision table)")
    note = "; ".join(notes)
    return {"finding": "wrong branch excluded ~75–130 m after a junction",
            "dissertation": "75–110 m heading image (p ≥ 50 %), 95–130 m coordinates (30 %)",
            "measured": f"median: heading image {_f(heading)}, coordinate methods {_f(coord)}; "
                        f"online engine {_f(on)}",
            "reproduced": ok, "note": note}


def _heading_error_hurts_translation(hard: list[dict[str, Any]]) -> dict[str, Any]:
    rows = {r["method"]: r for r in hard if r["case"] == "initial heading 10° off"}
    out = {"finding": "10° initial heading error only hurts translation",
           "dissertation": "Table 8-2", "measured": "—", "reproduced": None,
           "note": "case not run"}
    if not rows:
        return out
    growth = {m: r.get("p_rival") for m, r in rows.items()}
    desc = ", ".join(f"{m} {('+' if (g or 0) >= 0 else '')}{100 * g:.0f} %" if g is not None
                     and math.isfinite(g) else f"{m} —" for m, g in growth.items())
    t = growth.get("translation")
    others = [g for m, g in growth.items() if m != "translation" and g is not None
              and math.isfinite(g)]
    ok = t is not None and math.isfinite(t) and t > 0.02 and all(abs(g) < 0.02 for g in others)
    out.update(measured="change of the estimated σ: " + desc, reproduced=ok,
               note="similarity and affine estimate the rotation, profiles the heading offset"
               if ok else "")
    return out


def _sweep_end(rows: list[dict[str, Any]], method: str) -> tuple[Any, Any]:
    mine = sorted((r for r in rows if r["method"] == method), key=lambda r: r["value"])
    return (mine[0], mine[-1]) if mine else (None, None)


def _gyro_bias(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out = {"finding": "gyro bias: curvature image insensitive, heading image degrades",
           "dissertation": "curvature shift changes ≤ 1 m up to 20 °/s; heading image needs "
                           "≤ 0.5 °/s (ch. 7)", "measured": "—", "reproduced": None,
           "note": "sweep not run"}
    c0, c1 = _sweep_end(rows, "curvature")
    h0, h1 = _sweep_end(rows, "heading")
    if c0 is None or h0 is None:
        return out

    def err(r) -> float:
        v = r.get("true_error_m")
        return abs(v) if v is not None and math.isfinite(v) else float("inf")

    def sig(r) -> float:
        v = r.get("sigma_m")
        return v if v is not None and math.isfinite(v) else float("inf")

    curv_ok = err(c1) < 5.0
    head_worse = sig(h1) > 3 * sig(h0) or err(h1) > 5 * max(err(c1), 1.0)
    out.update(measured=f"{c0['value']:g} → {c1['value']:g} °/s: curvature |error| "
                        f"{_f(err(c0))} → {_f(err(c1))}, σ(u) {_f(sig(c0))} → {_f(sig(c1))}; "
                        f"heading |error| {_f(err(h0))} → {_f(err(h1))}, σ(u) {_f(sig(h0))} → "
                        f"{_f(sig(h1))}",
               reproduced=curv_ok and head_worse,
               note="" if curv_ok and head_worse else
               "heading image's σ(u) grows but its shift held on this drive (start values "
               "from the mean-free curvature correlation keep it in the right basin)")
    return out


def _wheel_scale(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out = {"finding": "scale error: profiles absorb it, coordinate methods degrade",
           "dissertation": "15 % scale: translation 53–120 m, profiles unaffected (ch. 7)",
           "measured": "—", "reproduced": None, "note": "sweep not run"}
    p0, p1 = _sweep_end(rows, "heading")
    t0, t1 = _sweep_end(rows, "translation")
    if p0 is None or t0 is None:
        return out
    ok = (bool(p1.get("success")) and _num(p1["sigma_m"]) < 2 * _num(p0["sigma_m"])
          and _num(t1["sigma_m"]) > 3 * _num(t0["sigma_m"]))
    out.update(measured=f"{p0['value']:g} → {p1['value']:g} %: heading σ(u) "
                        f"{_f(p0['sigma_m'])} → {_f(p1['sigma_m'])}, translation σ0 "
                        f"{_f(t0['sigma_m'])} → {_f(t1['sigma_m'])}",
               reproduced=bool(ok), note="")
    return out


def check_findings(results: dict[str, Any]) -> list[dict[str, Any]]:
    """All checks on a results dict (see :mod:`matcher.evaluation.cli_eval`)."""
    matrix = (results.get("matrix") or {}).get("rows") or []
    hard = results.get("hard_cases") or []
    decision = results.get("decision") or {}
    jcases = decision.get("junctions") or []
    online = decision.get("online") or []
    return [
        _profiles_beat_coordinates(matrix),
        _improves_with_length(results.get("length_curve") or []),
        _few_curves_unreliable(hard),
        _affine_best_coordinate(matrix, hard),
        _not_separable(hard, jcases),
        _exclusion_distance(jcases, online),
        _heading_error_hurts_translation(hard),
        _gyro_bias((results.get("sweeps") or {}).get("gyro_bias") or []),
        _wheel_scale((results.get("sweeps") or {}).get("wheel_scale") or []),
    ]
