"""Check the NMEA decoder against gpsd: our fixes vs gpsd's own output for its regression captures.

gpsd's test suite ships receiver captures (``*.log``) with gpsd's decoded output (``*.chk``,
one JSON report per line). gpsd reports a TPV after *every* sentence, so one receiver epoch
gives several TPVs with the same time; the last one of a time is gpsd's complete view of that
epoch. We compare it with our one fix per epoch (:class:`~vehicle.nmea_decode.FixAssembler`):
latitude/longitude, speed, track and mode. gpsd rewrites dates in regression mode, so epochs
are matched by UTC time of day, never by date.

Every difference is classified (:data:`EXPLANATIONS`), so the report explains all of them.
Run ``python -m tools.gpsd_compare [DIR]`` (default ``../shared/data/gpsd``).
"""

from __future__ import annotations

import bisect
import contextlib
import itertools
import json
import math
import re
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pynmea2

from vehicle.nmea_decode import KNOT_MPS, FixAssembler
from vehicle.nmea_framing import frame_bytes
from vehicle.records import Diagnostic, FixQuality, GnssFix, NmeaSentence

DEFAULT_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "gpsd"
DAY_MS = 86_400_000
POSITION_TOL_DEG = 1e-6  # gpsd prints 9 decimals; 1e-6 deg is 0.1 m
SPEED_TOL_MPS = 0.005
TRACK_TOL_DEG = 0.01
# gpsd's capture format: '#' comment lines (header, notes) that gpsd itself skips
_COMMENT = re.compile(rb"(?m)^#[ -~\t]*\r?\n")

EXPLANATIONS = {
    "binary_only": "capture holds no NMEA, only a vendor binary protocol gpsd decodes "
                   "(the logger keeps such bytes raw in /diagnostics; it decodes NMEA)",
    "no_fix_in_capture": "neither gpsd nor we get a position from this capture (no fix, "
                         "AIS only, RTCM corrections only, depth sounder …)",
    "mixed_binary_fixes": "gpsd's fix for this epoch came from binary messages mixed into "
                          "the NMEA stream (no NMEA sentence of that time has a position)",
    "inconsistent_sentences": "the receiver's sentences of one time stamp carry different "
                              "positions (a multiplexer stamps RMC a second ahead, GLL and "
                              "GGA differ); gpsd ends with another sentence's, we keep GGA's",
    "speed_source": "the epoch's sentences disagree on speed (RMC vs VTG); gpsd keeps the "
                    "last one, we prefer RMC",
    "speed_from_other_epoch": "gpsd's report for this time carries the speed of another "
                              "epoch's sentence (its reports are per sentence and keep the "
                              "last speed seen when an epoch has none of its own)",
    "gpsd_cycle_merge": "gpsd has no report of its own for this epoch but reports the epochs "
                        "before and after: it waited for its learned cycle end (e.g. a GLL "
                        "this epoch lacks) and folded the epoch into the next report",
    "speed_derived_by_gpsd": "gpsd's speed is the distance between successive positions "
                             "over their time (checked), not a speed any sentence reports "
                             "(GGA-only epochs, or it distrusts VTG); we keep the receiver's "
                             "speed or leave it empty",
    "speed_without_sentence": "no sentence of the epoch carries a speed; gpsd reports one "
                              "anyway (from positions of stale or inconsistent reports, not "
                              "reproducible from this epoch's neighbours); we report none",
    "speed_dropped_by_gpsd": "we report the sentence's speed, gpsd's final report for the "
                             "time has none",
    "track_source": "the epoch's sentences disagree on track, gpsd keeps the last one",
    "track_derived_by_gpsd": "no sentence of the epoch carries a track; gpsd derives one "
                             "from successive positions (0 at standstill), we leave it empty",
    "track_dropped_by_gpsd": "we report the sentence's course, gpsd's final report for the "
                             "time has no track (gpsd drops it at low speed or mode-N RMC)",
    "gsa_says_2d": "the epoch's own GSA says 2D; gpsd reports the epoch before that GSA "
                   "arrives and takes 3D from the GGA altitude, we keep the receiver's GSA",
    "mode_inference": "no GSA in the epoch: gpsd infers 2D/3D from other sentences or "
                      "earlier epochs, we from the presence of an altitude",
    "final_epoch": "the capture's last epoch: gpsd reports an epoch when the next one "
                   "starts, which never happens at the end of the file; we flush it",
    "estimated_fix": "the receiver's dead-reckoning fix (GGA quality 6, estimated): we record "
                     "it with that quality, gpsd reports none for the time",
    "simulation_mode": "the receiver runs its built-in simulator (GGA quality 8, RMC 'V' with "
                       "mode S): we record the fixes with quality SIMULATION, gpsd reports them "
                       "without time or as no fix",
    "gpsd_startup": "one of the capture's first epochs: gpsd reports its first fix only once "
                    "it has seen a complete cycle (or merges the first epochs), we decode the "
                    "first epoch with a valid GGA/RMC",
    "repeated_times": "the capture holds the same UTC times more than once (sessions "
                      "concatenated), so matching by time of day is ambiguous there",
    "gpsd_no_fix": "gpsd reports no fix (mode 1) at this time although the epoch's GGA/RMC "
                   "are valid: its mode still comes from the previous epoch's GSA 'no fix'",
    "gpsd_untimed": "gpsd reports this epoch without a time stamp (no date known yet), so "
                    "it cannot be matched by time",
    "unexplained": "a difference none of the above explains",
}


@dataclass
class _Evidence:
    """What the NMEA sentences of one UTC time say, read independently of FixAssembler."""

    positions: list[tuple[float, float]] = field(default_factory=list)
    speeds: list[float] = field(default_factory=list)
    tracks: list[float] = field(default_factory=list)
    gsa_modes: list[int] = field(default_factory=list)


def _evidence(sentences: list[NmeaSentence]) -> dict[int, _Evidence]:
    """Per time of day (ms): positions, speeds, tracks and GSA modes of its sentences.

    VTG and GSA carry no time; they count for the last time seen before them.
    """
    out: dict[int, _Evidence] = {}
    current: _Evidence | None = None
    for sentence in sentences:
        try:
            msg = pynmea2.parse(sentence.text)
        except (pynmea2.ParseError, ValueError, TypeError, IndexError):
            continue
        kind = getattr(msg, "sentence_type", "")
        stamp = getattr(msg, "timestamp", None) if kind in ("GGA", "RMC", "GLL", "GNS") else None
        if stamp is not None and hasattr(stamp, "hour"):
            tod = ((stamp.hour * 60 + stamp.minute) * 60 + stamp.second) * 1000 + \
                stamp.microsecond // 1000
            current = out.setdefault(tod, _Evidence())
        if current is None:
            continue
        with contextlib.suppress(ValueError, TypeError, AttributeError):
            if kind in ("GGA", "RMC", "GLL", "GNS") and msg.lat and msg.lon:
                current.positions.append((float(msg.latitude), float(msg.longitude)))
            if kind == "RMC" and msg.spd_over_grnd is not None:
                current.speeds.append(float(msg.spd_over_grnd) * KNOT_MPS)
            if kind == "RMC" and msg.true_course is not None:
                current.tracks.append(float(msg.true_course))
            if kind == "VTG" and msg.spd_over_grnd_kts is not None:
                current.speeds.append(float(msg.spd_over_grnd_kts) * KNOT_MPS)
            if kind == "VTG" and msg.true_track is not None:
                current.tracks.append(float(msg.true_track))
            if kind == "GSA" and msg.mode_fix_type:
                current.gsa_modes.append(int(msg.mode_fix_type))
    return out


@dataclass
class FileComparison:
    name: str
    sentences: int = 0
    ours: int = 0
    gpsd_epochs: int = 0  # distinct times of gpsd TPVs with a 2D/3D fix
    common: int = 0
    agree: Counter[str] = field(default_factory=Counter)  # field -> epochs agreeing
    compared: Counter[str] = field(default_factory=Counter)  # field -> epochs compared
    differences: Counter[str] = field(default_factory=Counter)  # explanation -> count
    examples: dict[str, str] = field(default_factory=dict)

    def note(self, kind: str, example: str) -> None:
        self.differences[kind] += 1
        self.examples.setdefault(kind, example)

    def note_speed(self, stamp: str, g_speed: float | None, o_speed: float | None,
                   ev: _Evidence, others: list[_Evidence], derived: float | None) -> None:
        """Count a speed agreement, or classify the difference (most direct reason first)."""
        if g_speed is not None and o_speed is not None and \
                abs(g_speed - o_speed) <= SPEED_TOL_MPS:
            self.agree["speed"] += 1
        elif g_speed is None:
            self.note("speed_dropped_by_gpsd", f"{stamp}: ours {o_speed:.3f}")
        elif _close(g_speed, ev.speeds, SPEED_TOL_MPS):
            self.note("speed_source", f"{stamp}: gpsd {g_speed}, ours {o_speed}, sentences "
                      f"{[round(v, 3) for v in ev.speeds]}")
        elif derived is not None and abs(g_speed - derived) <= max(0.02, 0.02 * derived):
            self.note("speed_derived_by_gpsd", f"{stamp}: gpsd {g_speed}, ours {o_speed}, "
                      f"distance/time {derived:.3f}, sentences "
                      f"{[round(v, 3) for v in ev.speeds]}")
        elif any(_close(g_speed, n.speeds, SPEED_TOL_MPS) for n in others):
            self.note("speed_from_other_epoch", f"{stamp}: gpsd {g_speed}, ours {o_speed}")
        elif o_speed is None and not ev.speeds:
            self.note("speed_without_sentence", f"{stamp}: gpsd speed {g_speed}, no sentence "
                      f"speed")
        else:
            self.note("unexplained", f"{stamp}: speed gpsd {g_speed} ours {o_speed}, "
                      f"sentences {ev.speeds}")


def read_tpv(path: Path) -> list[dict[str, Any]]:
    out = []
    for line in path.read_text(errors="replace").splitlines():
        try:
            obj = json.loads(line)
        except ValueError:
            continue
        if isinstance(obj, dict) and obj.get("class") == "TPV":
            out.append(obj)
    return out


def _tod_ms(iso: str) -> int:
    hh, mm, ss = int(iso[11:13]), int(iso[14:16]), float(iso[17:].rstrip("Z"))
    return round((hh * 3600 + mm * 60 + ss) * 1000) % DAY_MS


def _same_position(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return abs(a[0] - b[0]) <= POSITION_TOL_DEG and abs(a[1] - b[1]) <= POSITION_TOL_DEG


def decode_capture(data: bytes, name: str) -> tuple[list[NmeaSentence], list[GnssFix],
                                                    Counter[str]]:
    """Our side: gpsd's comment lines removed, then exactly what the logger does."""
    records = frame_bytes(_COMMENT.sub(b"", data), name)
    sentences = [r for r in records if isinstance(r, NmeaSentence)]
    binary: Counter[str] = Counter()
    for d in records:
        if isinstance(d, Diagnostic) and d.kind == "binary_data":
            binary.update(d.detail.get("frames", {}))
            binary["unknown"] += d.detail.get("unrecognised_bytes", 0)
    assembler = FixAssembler(name)
    fixes = [f for s in sentences for f in assembler.feed(s)] + assembler.flush()
    return sentences, fixes, binary


def compare_file(log: Path) -> FileComparison:
    result = FileComparison(log.name)
    sentences, fixes, binary = decode_capture(log.read_bytes(), log.name)
    result.sentences, result.ours = len(sentences), len(fixes)
    tpv = [t for t in read_tpv(log.with_name(log.name + ".chk"))
           if t.get("mode", 0) >= 2 and "lat" in t and "lon" in t]
    no_fix_times = {_tod_ms(t["time"]) for t in read_tpv(log.with_name(log.name + ".chk"))
                    if t.get("mode", 0) < 2 and "time" in t}
    by_time: dict[int, list[dict[str, Any]]] = {}
    untimed: list[tuple[float, float]] = []
    for t in tpv:
        if "time" in t:
            by_time.setdefault(_tod_ms(t["time"]), []).append(t)
        else:
            untimed.append((t["lat"], t["lon"]))
    result.gpsd_epochs = len(by_time)
    ours: dict[int, GnssFix] = {}
    repeated: set[int] = set()
    for f in fixes:
        if f.utc_ns is not None:
            tod = f.utc_ns // 1_000_000 % DAY_MS
            if tod in ours:
                repeated.add(tod)
            ours[tod] = f
    if not tpv and not fixes:
        result.note("no_fix_in_capture", f"{len(sentences)} sentences, no fix either side")
        return result
    if not sentences and tpv:
        protocols = ", ".join(f"{k} {v}" for k, v in binary.most_common()) or "none framed"
        result.note("binary_only", f"{len(tpv)} gpsd fixes from binary ({protocols})")
        return result
    evidence = _evidence(sentences)
    previous = {b.utc_ns: a for a, b in itertools.pairwise(fixes)
                if a.utc_ns is not None and b.utc_ns is not None}
    times = sorted(evidence)
    matched: set[int] = set()
    for tod, reports in sorted(by_time.items()):
        key = _nearest(ours, tod)  # gpsd rounds odd fractions (…21.297 -> …21.300)
        fix = ours.get(key) if key is not None else None
        if key is not None and (key in repeated or len({r["time"][:10] for r in reports}) > 1):
            result.note("repeated_times", f"{reports[-1]['time'][11:]} occurs more than once")
            matched.add(key)
            continue
        if fix is None:
            has_position = tod in evidence and evidence[tod].positions
            result.note("unexplained" if has_position else "mixed_binary_fixes",
                        f"gpsd TPV at {reports[-1]['time'][11:]} ({len(binary)} binary kinds)")
            continue
        matched.add(key)  # type: ignore[arg-type]
        result.common += 1
        i = bisect.bisect_left(times, key)
        _compare_epoch(result, fix, reports, evidence.get(key, _Evidence()),  # type: ignore
                       [evidence[t] for t in times[max(0, i - 2):i] + times[i + 1:i + 3]]
                       + [evidence[t] for t in times[:max(0, i - 2)]],
                       _derived_speed(previous.get(fix.utc_ns), fix))
    last_gpsd = max(by_time, default=-1)
    ordered = sorted(ours)
    first_ours = ordered[:3]
    for tod, fix in ours.items():
        if tod in matched:
            continue
        position = (fix.lat, fix.lon)
        if fix.quality == FixQuality.ESTIMATED:
            result.note("estimated_fix", f"fix at {tod / 1000:.3f} s of day")
        elif fix.quality == FixQuality.SIMULATION:
            result.note("simulation_mode", f"fix at {tod / 1000:.3f} s of day")
        elif tod in first_ours and by_time:
            result.note("gpsd_startup", f"fix at {tod / 1000:.3f} s of day, gpsd's first "
                        f"report at {min(by_time) / 1000:.3f}")
        elif tod > last_gpsd and tod == max(ours):
            result.note("final_epoch", f"fix at {tod / 1000:.3f} s of day")
        elif 0 < ordered.index(tod) < len(ordered) - 1 and \
                {ordered[ordered.index(tod) - 1], ordered[ordered.index(tod) + 1]} <= matched:
            result.note("gpsd_cycle_merge", f"fix at {tod / 1000:.3f} s of day")
        elif tod in no_fix_times:
            result.note("gpsd_no_fix", f"fix at {tod / 1000:.3f} s of day")
        elif any(_same_position(p, position) for p in untimed):
            result.note("gpsd_untimed", f"fix at {tod / 1000:.3f} s of day")
        else:
            result.note("unexplained", f"our fix at {tod / 1000:.3f} s of day has no gpsd "
                        f"report")
    return result


def _nearest(ours: dict[int, GnssFix], tod: int, tolerance_ms: int = 10) -> int | None:
    if tod in ours:
        return tod
    near = [t for t in range(tod - tolerance_ms, tod + tolerance_ms + 1) if t in ours]
    return min(near, key=lambda t: abs(t - tod)) if near else None


def _derived_speed(before: GnssFix | None, fix: GnssFix) -> float | None:
    """Distance / time between two successive fixes (equirectangular: metres apart)."""
    if before is None or before.utc_ns is None or fix.utc_ns is None or \
            fix.utc_ns <= before.utc_ns:
        return None
    lat0 = math.radians((before.lat + fix.lat) / 2)
    dx = math.radians(fix.lon - before.lon) * math.cos(lat0) * 6_371_008.8
    dy = math.radians(fix.lat - before.lat) * 6_371_008.8
    return math.hypot(dx, dy) / ((fix.utc_ns - before.utc_ns) / 1e9)


def _close(a: float, values: list[float], tol: float) -> bool:
    return any(abs(a - v) <= tol for v in values)


def _compare_epoch(result: FileComparison, fix: GnssFix, reports: list[dict[str, Any]],
                   ev: _Evidence, neighbours: list[_Evidence], derived: float | None) -> None:
    final = reports[-1]
    stamp = final["time"][11:]
    gpsd_pos = (final["lat"], final["lon"])
    result.compared["position"] += 1
    if _same_position((fix.lat, fix.lon), gpsd_pos):
        result.agree["position"] += 1
    elif any(_same_position(gpsd_pos, p) for p in ev.positions):
        said = sorted({(round(a, 7), round(b, 7)) for a, b in ev.positions})
        result.note("inconsistent_sentences", f"{stamp}: gpsd {gpsd_pos[0]:.7f},"
                    f"{gpsd_pos[1]:.7f}, ours {fix.lat:.7f},{fix.lon:.7f}; the sentences of "
                    f"that time say {said}")
    else:
        result.note("unexplained", f"{stamp}: position gpsd {gpsd_pos} ours "
                    f"{(fix.lat, fix.lon)}")

    g_speed, o_speed = final.get("speed"), fix.speed_mps
    if g_speed is not None or o_speed is not None:
        result.compared["speed"] += 1
        result.note_speed(stamp, g_speed, o_speed, ev, neighbours, derived)

    g_track, o_track = final.get("track"), fix.course_deg
    if g_track is not None or o_track is not None:
        result.compared["track"] += 1
        if g_track is not None and o_track is not None and abs(g_track - o_track) <= \
                TRACK_TOL_DEG:
            result.agree["track"] += 1
        elif o_track is None:
            result.note("track_derived_by_gpsd" if not ev.tracks else "unexplained",
                        f"{stamp}: gpsd track {g_track}, sentences {ev.tracks}")
        elif g_track is None:
            result.note("track_dropped_by_gpsd", f"{stamp}: ours {o_track}")
        elif _close(g_track, ev.tracks, TRACK_TOL_DEG):
            result.note("track_source", f"{stamp}: gpsd {g_track}, ours {o_track}, sentences "
                        f"{ev.tracks}")
        else:
            result.note("unexplained", f"{stamp}: track gpsd {g_track} ours {o_track}")

    result.compared["mode"] += 1
    if final["mode"] == fix.mode:
        result.agree["mode"] += 1
    elif ev.gsa_modes and fix.mode == ev.gsa_modes[0]:
        result.note("gsa_says_2d" if fix.mode == 2 else "unexplained",
                    f"{stamp}: gpsd mode {final['mode']}, the epoch's GSA {ev.gsa_modes}")
    elif not ev.gsa_modes:
        result.note("mode_inference", f"{stamp}: gpsd mode {final['mode']}, ours {fix.mode} "
                    f"(altitude {fix.altitude_m})")
    else:
        result.note("unexplained", f"{stamp}: mode gpsd {final['mode']} ours {fix.mode}, GSA "
                    f"{ev.gsa_modes}")


def compare_directory(directory: Path = DEFAULT_DIR) -> list[FileComparison]:
    return [compare_file(log) for log in sorted(directory.glob("*.log"))
            if log.with_name(log.name + ".chk").is_file()]


def format_report(results: list[FileComparison]) -> str:
    lines = [f"{'capture':36} {'sent':>5} {'ours':>5} {'gpsd':>5} {'both':>5}  "
             f"{'pos':>6} {'speed':>6} {'track':>6} {'mode':>6}  differences"]
    totals_agree: Counter[str] = Counter()
    totals_compared: Counter[str] = Counter()
    totals_diff: Counter[str] = Counter()
    for r in results:
        totals_agree.update(r.agree)
        totals_compared.update(r.compared)
        totals_diff.update(r.differences)
        cells = [f"{r.agree[k] / r.compared[k]:6.1%}" if r.compared[k] else f"{'-':>6}"
                 for k in ("position", "speed", "track", "mode")]
        diffs = ", ".join(f"{k} {v}" for k, v in r.differences.most_common())
        lines.append(f"{r.name[:36]:36} {r.sentences:5d} {r.ours:5d} {r.gpsd_epochs:5d} "
                     f"{r.common:5d}  {' '.join(cells)}  {diffs}")
    lines.append("")
    lines.append("agreement over all epochs both decoded: " + ", ".join(
        f"{k} {totals_agree[k]}/{totals_compared[k]} ({totals_agree[k] / totals_compared[k]:.1%})"
        for k in ("position", "speed", "track", "mode") if totals_compared[k]))
    lines.append("")
    lines.append("differences, classified (count: explanation; first example):")
    for kind, count in totals_diff.most_common():
        example = next((r.examples[kind] for r in results if kind in r.examples), "")
        files = sum(1 for r in results if kind in r.differences)
        lines.append(f"  {kind} ×{count} in {files} files: {EXPLANATIONS[kind]}")
        lines.append(f"      e.g. {example}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    directory = Path(args[0]) if args else DEFAULT_DIR
    if not directory.is_dir():
        print(f"gpsd captures not found: {directory}", file=sys.stderr)
        return 2
    print(format_report(compare_directory(directory)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
