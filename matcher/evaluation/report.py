"""The evaluation report: Markdown tables plus matplotlib figures, written from a results dict.

``results`` is the JSON-able summary (`trasse eval --json` writes the same dict); ``series`` holds
the arrays behind the figures (not written to JSON). Every section renders from whatever the run
produced and says plainly when a part was not run, so a partial run still gives an honest report.

Figures (PNG, next to ``report.md``):

- ``profiles_heading.png`` / ``profiles_curvature.png``: measured vs map heading and curvature
  profile after the fit (dissertation figs. 6-7, 8-11, 8-12);
- ``error_vs_distance.png``: true along-track error and estimated σ over the drive;
- ``p_vs_distance.png``: relative accuracy p of the wrong branch vs distance after a junction,
  with the 30 % / 50 % exclusion thresholds (§8.4.3);
- ``sweep_gyro_bias.png`` / ``sweep_wheel_scale.png``: true along-track error vs sensor error
  (like chapter 7, figs. 7-8 to 7-15);
- ``kubicka_accuracy.png``: route accuracy per Kubicka track, trasse and peers;
- ``map_drive.png``: one drive on its OSM roads: raw fixes, truth, matched positions, with the
  wrong-road epochs marked.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vehicle.safe_output import atomic_open, atomic_path

__all__ = ["FIGURES", "markdown_table", "write_report"]

FIGURES = ("profiles_heading.png", "profiles_curvature.png", "error_vs_distance.png",
           "p_vs_distance.png", "sweep_gyro_bias.png", "sweep_wheel_scale.png",
           "kubicka_accuracy.png", "map_drive.png")


def _fmt(v: Any, digits: int = 2) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        if not math.isfinite(float(v)):
            return "—"
        return f"{float(v):.{digits}f}"
    return str(v).replace("|", "\\|")


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]], digits: int = 2) -> str:
    """A GitHub-flavoured Markdown table (None/NaN shown as —)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(c, digits) for c in row) + " |" for row in rows]
    return "\n".join(lines)


# ------------------------------------------------------------------------------ figures

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    try:
        with atomic_path(path, what="figure") as tmp:  # an earlier figure stays if this fails
            fig.savefig(tmp, dpi=110)
    finally:
        _plt().close(fig)


def _empty(path: Path, title: str, why: str) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.set_title(title)
    ax.text(0.5, 0.5, why, ha="center", va="center", wrap=True)
    ax.set_axis_off()
    _save(fig, path)


def _symlog_metres(ax, linthresh: float = 5.0) -> None:
    """A symmetric-log axis labelled in plain metres (…, −100, −10, 0, 10, 100, …): matplotlib's
    default labels the linear part's edge as "10⁰" beside "0", which reads as nonsense."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

    ax.set_yscale("symlog", linthresh=linthresh)
    lo, hi = ax.get_ylim()
    top = max(abs(lo), abs(hi), linthresh * 2)
    decades = [10.0 ** k for k in range(1, math.ceil(math.log10(top)) + 1)]
    ticks = sorted({0.0, *decades, *(-v for v in decades)})
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))


def _plot_profiles(series: dict[str, Any], out: Path) -> None:
    prof = series.get("profiles") or {}
    for kind, unit, scale in (("heading", "heading [°]", 180 / math.pi),
                              ("curvature", "curvature [1/km]", 1000.0)):
        path = out / f"profiles_{kind}.png"
        data = prof.get(kind)
        if not data:
            _empty(path, f"measured vs map {kind}", "no profile fit in this run")
            continue
        plt = _plt()
        fig, ax = plt.subplots(figsize=(9, 3.8))
        ax.plot(data["s_map"], np.asarray(data["map"]) * scale, label="map (route profile)",
                lw=1.6, color="0.3")
        ax.plot(data["s_map_of_measured"], np.asarray(data["measured_fitted"]) * scale,
                label="measured, after the fit (a·f + b, s → m·s − u)", lw=1.0, color="C1")
        ax.set_xlabel("map arclength [m]")
        ax.set_ylabel(unit)
        sigma, err = data.get("sigma_shift_m", math.nan), data.get("shift_error_m", math.nan)
        ax.set_title(f"{data.get('title', kind)} — σ(u) = {sigma:.2f} m, "
                     f"true shift error {err:+.2f} m", fontsize=9)
        ax.legend(loc="best", fontsize=8)
        ax.grid(alpha=0.3)
        _save(fig, path)


def _plot_error_vs_distance(series: dict[str, Any], out: Path) -> None:
    """Batch fits (along-track only) on top; the online engine's along and cross errors with its
    own 2σ below (symmetric-log axes: a lost engine is off by hundreds of metres)."""
    path = out / "error_vs_distance.png"
    runs = series.get("error_vs_distance") or {}
    if not runs:
        _empty(path, "error vs distance", "no matched drive in this run")
        return
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for k, (label, d) in enumerate(runs.items()):
        s = np.asarray(d["s_m"])
        if d.get("sigma_m") is None:  # a batch fit of the whole drive
            axes[0].plot(s, np.asarray(d["along_m"]), lw=0.9, color=f"C{k}", label=label)
            continue
        axes[1].plot(s, np.asarray(d["along_m"]), lw=0.8, color=f"C{k}", label=f"{label}: true")
        sig = 2 * np.asarray(d["sigma_m"])
        axes[1].fill_between(s, -sig, sig, color=f"C{k}", alpha=0.2, label=f"{label}: ±2σ est.")
        axes[2].plot(s, np.asarray(d["cross_m"]), lw=0.8, color=f"C{k}", label=label)
    axes[0].set_ylabel("along [m]\n(batch fit)")
    axes[1].set_ylabel("along [m]\n(online)")
    axes[2].set_ylabel("cross [m]\n(online)")
    for ax in axes[1:]:
        _symlog_metres(ax)
    axes[2].set_xlabel("true distance driven [m]")
    for ax in axes:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best")
    axes[0].set_title("true error of the matched position vs distance")
    _save(fig, path)


def _plot_p_vs_distance(series: dict[str, Any], out: Path) -> None:
    path = out / "p_vs_distance.png"
    curves = series.get("p_vs_distance") or {}
    if not curves:
        _empty(path, "p vs distance after a junction", "no junction case in this run")
        return
    plt = _plt()
    fig, ax = plt.subplots(figsize=(12, 4.5))
    unfittable_label = "wrong branch not fittable (no value)"
    for k, (label, d) in enumerate(curves.items()):
        dist = np.asarray(d["distance_m"], float)
        p = np.asarray(d["p"], float) * 100
        none = np.isposinf(p)
        color, ls = f"C{k % 10}", "-" if k < 10 else "--"
        ax.plot(dist, np.where(none, np.nan, p), lw=1.0, color=color, ls=ls, label=label)
        if none.any():  # not a value: marked on the top edge, outside the data
            ax.plot(dist[none], np.full(int(none.sum()), 1.0), "x", ms=4, color=color,
                    transform=ax.get_xaxis_transform(), clip_on=False, label=unfittable_label)
            unfittable_label = "_nolegend_"
    ax.axhline(30, color="k", lw=0.8, ls="--", label="30 % (coordinate methods)")
    ax.axhline(50, color="k", lw=0.8, ls=":", label="50 % (heading image)")
    ax.set_ylim(bottom=-5)
    ax.set_xlabel("distance after the junction [m]")
    ax.set_ylabel("p of the wrong branch [%]")
    ax.set_title("relative accuracy p = (σ_wrong − σ_right)/σ_right after a junction (§8.4.3)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    _save(fig, path)


def _plot_sweep(results: dict[str, Any], key: str, xlabel: str, out: Path) -> None:
    path = out / f"sweep_{key}.png"
    rows = (results.get("sweeps") or {}).get(key) or []
    if not rows:
        _empty(path, f"sweep: {key}", "sweep not run")
        return
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    drawn: dict[tuple, str] = {}
    for k, m in enumerate(methods):
        mine = [r for r in rows if r["method"] == m]
        x = [r["value"] for r in mine]
        y = [abs(r["true_error_m"]) if r["true_error_m"] is not None else np.nan for r in mine]
        key = tuple(np.round(np.maximum(y, 1e-3), 6))
        label = m if key not in drawn else f"{m} (same values as {drawn[key]})"
        drawn.setdefault(key, m)
        # distinct markers, dashes and a hollow face so lines with the same values stay visible
        ax.semilogy(x, np.maximum(y, 1e-3), marker="osD^v"[k % 5], ms=9 - 2 * (k % 4),
                    mfc="none", ls=("-", "--", ":", "-.")[k % 4], lw=2.2 - 0.4 * (k % 4),
                    color=f"C{k}", label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("|true along-track error| [m]")
    ax.set_title(f"sensitivity to {xlabel} (cf. chapter 7)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    _save(fig, path)


def _plot_kubicka(results: dict[str, Any], out: Path) -> None:
    path = out / "kubicka_accuracy.png"
    rows = (results.get("kubicka") or {}).get("tracks") or []
    if not rows:
        _empty(path, "Kubicka route accuracy", "../shared/data/kubicka not available")
        return
    plt = _plt()
    names = sorted({str(r["track"]) for r in rows})
    matchers = list(dict.fromkeys(str(r["matcher"]) for r in rows))
    fig, ax = plt.subplots(figsize=(max(8, 0.22 * len(names) * len(matchers)), 4))
    width = 0.8 / len(matchers)
    for k, m in enumerate(matchers):
        acc = {str(r["track"]): float(r["accuracy"]) for r in rows if r["matcher"] == m}
        ax.bar(np.arange(len(names)) + k * width, [max(acc.get(n, np.nan), -0.05) for n in names],
               width, label=m, color=f"C{k}")
    ax.set_xticks(np.arange(len(names)) + 0.4 - width / 2)
    ax.set_xticklabels([n.lstrip("0") or "0" for n in names], rotation=90, fontsize=7)
    ax.axhline(0.987, color="k", lw=0.8, ls="--", label="98.7 % (published bar)")
    ax.set_ylim(-0.05, 1.02)
    ax.set_ylabel("route accuracy 1 − (d₊+d₋)/d₀")
    ax.set_xlabel("Kubicka track")
    ax.legend(fontsize=8, loc="lower left")
    _save(fig, path)


def _plot_map(series: dict[str, Any], out: Path) -> None:
    """The drive on its roads: the OSM network drawn from the map itself (no tile server), the
    raw fixes, the truth, and the matched positions with the wrong-road epochs marked."""
    path = out / "map_drive.png"
    m = series.get("map")
    if not m:
        _empty(path, "map of a drive", "no online drive in this run")
        return
    from matplotlib.collections import LineCollection

    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 9))
    ax.add_collection(LineCollection(m["roads"], colors="0.75", linewidths=1.2, zorder=1,
                                     label="roads (OpenStreetMap)"))
    fix = np.asarray(m["fix_xy"])
    if fix.size:
        ax.plot(fix[:, 0], fix[:, 1], ".", ms=2.5, color="C1", alpha=0.6, zorder=2,
                label="raw GNSS fixes")
    truth = np.asarray(m["truth_xy"])
    ax.plot(truth[:, 0], truth[:, 1], "-", lw=1.0, color="k", zorder=3, label="truth")
    xy = np.asarray(m["matched_xy"])
    right = np.asarray(m["right_way"], bool)
    decided = np.asarray(m["decided"], bool)
    for mask, style, label in ((right & decided, dict(color="C0", ms=3), "matched, right road"),
                               (right & ~decided, dict(color="C9", ms=3),
                                "matched, right road, undecided"),
                               (~right, dict(color="C3", ms=6, marker="x"),
                                "matched, WRONG road")):
        if mask.any():
            ax.plot(xy[mask, 0], xy[mask, 1], ls="none", marker=style.pop("marker", "o"),
                    zorder=4, label=f"{label} ({int(mask.sum())})", **style)
    pad = 50.0
    ax.set_xlim(np.nanmin(truth[:, 0]) - pad, np.nanmax(truth[:, 0]) + pad)
    ax.set_ylim(np.nanmin(truth[:, 1]) - pad, np.nanmax(truth[:, 1]) + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title(f"{m.get('title', 'drive')}: matched vs true vs raw on the roads", fontsize=10)
    ax.legend(fontsize=8, loc="best", framealpha=0.9)
    ax.grid(alpha=0.2)
    _save(fig, path)


# ------------------------------------------------------------------------------ sections

def _section_findings(results: dict[str, Any]) -> list[str]:
    rows = results.get("findings") or []
    if not rows:
        return []
    table = markdown_table(
        ["finding (diss. ch. 8)", "dissertation", "measured here", "reproduced", "note"],
        [[f["finding"], f["dissertation"], f["measured"], f["reproduced"], f.get("note", "")]
         for f in rows])
    return ["## Findings of the dissertation, checked", "", table, ""]


def _section_matrix(results: dict[str, Any]) -> list[str]:
    m = results.get("matrix") or {}
    rows = m.get("rows") or []
    out = ["## Table 8-1 with true errors: sensor configuration × method", ""]
    if not rows:
        return [*out, "_Not run._", ""]
    out += [m.get("description", ""), ""]
    gate = {k: v for k, v in (m.get("gate_pass") or {}).items() if v}
    if gate:
        out += ["GNSS fixes through the gate of `trasse match` (mean over drives): "
                + "; ".join(f"{k}: {100 * v['increment']:.0f} % pass its 0.5 m increment "
                            f"test, {100 * v['accepted']:.0f} % are accepted with the bound at "
                            f"0.5 m, {100 * v['accepted_match']:.0f} % with its default bound"
                            for k, v in gate.items())
                + ". Dissertation, urban (8.2.3, 8.2.4): DGPS ≈ 62 %, GPS ≈ 40 % pass the "
                "increment test; the simulated receivers are calibrated to these rates and to "
                "100 m 95 % for SA on, 1–3 m for DGPS. Accepted fixes must also agree with the "
                "dead reckoning; the default bound widens to 3σ of the receiver's own "
                "increment noise.", ""]
    out.append(markdown_table(
        ["config", "method", "est. σ [m]", "true along-path RMS [m]", "true error at end [m]",
         "true ≤ 1σ / 2σ (decided)", "true ≤ 1σ / 2σ (all epochs)", "true cross RMS [m]",
         "correct road", "decided", "Table 8-1 [m]", "drives", "matched"],
        [[r["config"], r["method"], r.get("sigma_est_m"), r.get("along_rms_m"),
          r.get("shift_error_m"),
          _coverage(r.get("within_1_sigma"), r.get("within_2_sigma"), r.get("sigma_epochs")),
          _coverage(r.get("within_1_sigma_all"), r.get("within_2_sigma_all"),
                    r.get("sigma_epochs_all")),
          r.get("cross_rms_m"),
          r.get("correct_road_rate"), r.get("decided_rate"),
          None if r.get("dissertation_m") is None else
          f"{r['dissertation_m']:.2f} ({r.get('dissertation_row') or r['method']})",
          r.get("drives"), r.get("success")] for r in rows]))
    out += ["", "*est. σ*: the engine's own along-track σ (median over the scored epochs); "
            "*true*: against the simulator's ground truth on decided epochs after the first "
            "quarter of the drive; *true ≤ 1σ / 2σ*: share of epochs whose true along-path "
            "error lies within the estimated σ and within twice it (60–75 % and 93–97 % if "
            "the σ is honest; 68 % / 95 % for a Gaussian), pooled over the drives' epochs (n "
            "in brackets): on the decided epochs (whatever their road), and on every epoch "
            "after the first quarter, decided or not. Table 8-1 gives σ0 (coordinate rows) or "
            "σ(u) (profile rows) of one whole-drive fit: its row is named beside the number."]
    return [*out, ""]


def _coverage(one: Any, two: Any, n: Any) -> str | None:
    """"62 % / 88 % (n 412)": the σ's honesty in one cell; None (—) without epochs."""
    if one is None or two is None or not n:
        return None
    return f"{100 * float(one):.0f} % / {100 * float(two):.0f} % (n {int(n)})"


def _section_decision(results: dict[str, Any]) -> list[str]:
    d = results.get("decision") or {}
    out = ["## Route decision", ""]
    if not d:
        return [*out, "_Not run._", ""]
    out += [d.get("description", ""), ""]
    if d.get("online"):
        out.append(markdown_table(
            ["drive", "config", "epochs", "correct road", "decided", "along-path RMS [m]",
             "along RMS (heading) [m]", "cross RMS [m]", "median est. σ [m]", "true ≤ 1σ",
             "true ≤ 2σ", "true ≤ 1σ (all)", "true ≤ 2σ (all)",
             "exclusion after junction: median [m]", "junctions resolved"],
            [[r["drive"], r["config"], r["epochs"], r["correct_road_rate"], r["decided_rate"],
              r.get("along_path_rms_m"), r["along_rms_m"], r["cross_rms_m"],
              r["sigma_median_m"], r.get("sigma_within_1"), r.get("sigma_within_2"),
              r.get("sigma_within_1_all"), r.get("sigma_within_2_all"),
              r["exclusion_median_m"], r["junctions_resolved"]] for r in d["online"]]))
        out += ["", "*along-path*: the output projected onto the true driven path (same "
                "direction, ±100 m of arclength), decided epochs after the first quarter of the "
                "drive; *heading*: along the true heading at the same instant, all epochs. "
                "*true ≤ 1σ / 2σ*: share of the decided epochs after the first quarter whose "
                "along-path error lies within along_sigma_m and twice it (68 % / 95 % if "
                "honest); *(all)*: the same over every epoch after the first quarter.", ""]
    if d.get("junctions"):
        out.append(markdown_table(
            ["junction case", "method", "threshold p", "excluded after [m]", "dissertation [m]"],
            [[r["case"], r["method"], r["threshold"], r["excluded_after_m"], r["dissertation"]]
             for r in d["junctions"]]))
        out.append("")
    return out


def _section_hard_cases(results: dict[str, Any]) -> list[str]:
    rows = results.get("hard_cases") or []
    out = ["## Hard cases", ""]
    if not rows:
        return [*out, "_Not run._", ""]
    out.append(markdown_table(
        ["case", "method", "length [m]", "curvature changes", "est. σ [m]", "true error [m]",
         "p of the rival", "separable", "dissertation"],
        [[r["case"], r["method"], r.get("length_m"), r.get("curves"), r.get("sigma_m"),
          r.get("true_error_m"), r.get("p_rival"), r.get("separable"), r.get("dissertation")]
         for r in rows]))
    return [*out, ""]


def _section_sweeps(results: dict[str, Any]) -> list[str]:
    sw = results.get("sweeps") or {}
    out = ["## Sensor error sweeps (chapter 7)", ""]
    if not sw:
        return [*out, "_Not run._", ""]
    out += [sw.get("description", ""), ""]
    for key, unit in (("gyro_bias", "gyro bias [°/s]"), ("wheel_scale", "wheel scale error [%]")):
        rows = sw.get(key) or []
        if not rows:
            continue
        out.append(f"### {unit}  (figure `sweep_{key}.png`)")
        out.append("")
        out.append(markdown_table(
            [unit, "method", "est. σ [m]", "true along error [m]", "ok"],
            [[r["value"], r["method"], r.get("sigma_m"), r.get("true_error_m"), r.get("success")]
             for r in rows]))
        out.append("")
    return out


def _section_kubicka(results: dict[str, Any]) -> list[str]:
    k = results.get("kubicka") or {}
    out = ["## Real data: Kubicka benchmark (GNSS only) — trasse and peers, same tracks, "
           "same machine", ""]
    if not k.get("summary"):
        return [*out, "_Not run (../shared/data/kubicka absent)._", ""]
    out += [
        "Route accuracy is Newson & Krumm's length-weighted measure, **1 − (d₊ + d₋)/d₀** "
        "(d₀ true route length, d₊ length of erroneously added arcs, d₋ of erroneously removed "
        "arcs; arcs compared as multisets, duplicate arcs with the same end nodes merged). "
        "*Pooled* = Σ over tracks, weighted by true route length; the published bar of 98.7 % "
        "(Wöltche 2023) is for all 100 tracks, of which 51 are here. *Correct fraction* = "
        "matched-and-true length / d₀ (recall) is shown too because some papers call that "
        "accuracy. Time per matcher includes building its map structures per track.", ""]
    caps = k.get("capabilities") or {}
    summary = k["summary"]
    out.append(markdown_table(
        ["matcher", "tracks", "pooled accuracy", "pooled correct fraction", "mean", "median",
         "worst", "tracks ≥ 95 %", "points/s", "dead reckoning", "online output", "confidence"],
        [[name, s["tracks"], s["pooled_accuracy"], s["pooled_correct_fraction"],
          s["mean_accuracy"], s["median_accuracy"], s["worst_accuracy"], s["tracks_above_95"],
          None if s["points_per_s"] is None else round(s["points_per_s"]),
          caps.get(name, {}).get("dead_reckoning", "—"),
          caps.get(name, {}).get("online_output", "—"), caps.get(name, {}).get("confidence", "—")]
         for name, s in summary.items()], digits=4))
    out += ["", "Per-track accuracy: `kubicka_accuracy.png`; all rows in the JSON."]
    if k.get("notes"):
        out += ["", *[f"- {n}" for n in k["notes"]]]
    return [*out, ""]


def _section_timeref(results: dict[str, Any]) -> list[str]:
    rows = results.get("timeref") or []
    out = ["## Real data: time referencing with a known added delay (diss. 8.1)", ""]
    if not rows:
        return [*out, "_Not run._", ""]
    out.append(markdown_table(
        ["drive", "reference → other", "added delay [s]", "estimated offset [s]",
         "σ [s]", "error vs added [ms]", "converged"],
        [[r["drive"], r["pair"], r["added_s"], r["offset_s"], r["sigma_s"], r["error_ms"],
          r["converged"]] for r in rows], digits=4))
    out += ["", "Error = (offset with the delay − offset without) − added delay. "
            "Dissertation: offset ≈ 1/5 of the sampling interval (0.2 s at 1 Hz, 0.02 s at 10 Hz)."]
    return [*out, ""]


def _section_benchmarks(results: dict[str, Any]) -> list[str]:
    b = results.get("benchmarks")
    if b is None:
        return ["## Performance benchmarks", "",
                "_Not run; `trasse eval --bench` runs `python -m benchmarks` and copies the "
                "results here._", ""]
    out = ["## Performance benchmarks (`python -m benchmarks`)", "",
           f"Exit status {b.get('returncode')}; {b.get('seconds', float('nan')):.0f} s; results "
           "copied to `bench/`. Machine load shared with other jobs: numbers are noisy.", ""]
    for name, data in (b.get("results") or {}).items():
        flat = _flatten(data)
        out.append(f"### {name}")
        out.append("")
        out.append(markdown_table(["measure", "value"], list(flat.items())[:40], digits=3))
        out.append("")
    return out


def _flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """Nested benchmark results as dotted keys (lists shown by their length)."""
    if isinstance(data, dict):
        out: dict[str, Any] = {}
        for k, v in data.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    key = prefix.rstrip(".") or "value"
    if isinstance(data, list):
        return {key: f"{len(data)} items"}
    return {key: data}


def write_report(results: dict[str, Any], series: dict[str, Any], out_dir: str | Path
                 ) -> list[Path]:
    """Write ``report.md`` and every figure of :data:`FIGURES` into ``out_dir``; return paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _plot_profiles(series, out)
    _plot_error_vs_distance(series, out)
    _plot_p_vs_distance(series, out)
    _plot_sweep(results, "gyro_bias", "gyro bias [°/s]", out)
    _plot_sweep(results, "wheel_scale", "wheel scale error [%]", out)
    _plot_kubicka(results, out)
    _plot_map(series, out)
    meta = results.get("meta") or {}
    lines = ["# trasse evaluation report", "",
             f"Created {meta.get('created_utc', '?')} by `{meta.get('command', 'trasse eval')}` "
             f"({'quick' if meta.get('quick') else 'full'} run, {meta.get('seconds', 0):.0f} s) "
             f"on {meta.get('machine', '?')}. Map(s): {', '.join(meta.get('maps', [])) or '—'}.",
             "", "Every error called *true* is measured against the simulator's ground truth "
             "(`/truth/pose`) or the benchmark's hand-corrected route; *est. σ* is what the "
             "matcher itself reports (σ0 of the coordinate fit, σ of the arclength shift u of "
             "the profile fits), the only figure the dissertation could give.", ""]
    if meta.get("notes"):
        lines += [*(f"- {n}" for n in meta["notes"]), ""]
    for section in (_section_findings, _section_matrix, _section_decision, _section_hard_cases,
                    _section_sweeps, _section_kubicka, _section_timeref, _section_benchmarks):
        lines += section(results)
    lines += ["## Figures", ""]
    lines += [f"![{f}]({f})" for f in FIGURES]
    lines.append("")
    report = out / "report.md"
    with atomic_open(report, "w", encoding="utf-8", what="report") as f:
        f.write("\n".join(lines))
    return [report, *(out / f for f in FIGURES)]
