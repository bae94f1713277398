"""``trasse status [--json] [--socket PATH]``: ask the running daemon what it is doing."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from logger.daemon.config import find_status_socket
from logger.daemon.status_client import get_status


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.description = (
        "Print the running daemon's state: uptime, per-bus frame rates, drops and errors,\n"
        "GNSS fix quality (DGPS), the file being written, free disk, trigger, matcher state\n"
        "and its last position. Exit code 1 when no daemon answers, or when the socket is\n"
        "served by anyone but root or you (checked with SO_PEERCRED).")
    parser.epilog = (
        "examples:\n"
        "  trasse status\n"
        "  trasse status --json --socket /run/trasse/status.sock --timeout 2\n")
    parser.add_argument("--json", action="store_true",
                        help="print the full status object as JSON (for scripts)")
    parser.add_argument("--socket", type=Path, default=None, metavar="PATH",
                        help="the daemon's status socket ([status].socket; default: the "
                             "first that exists of $RUNTIME_DIRECTORY/status.sock, "
                             "$XDG_RUNTIME_DIR/trasse/status.sock, /run/trasse/status.sock, "
                             "and only then /tmp/trasse-UID/status.sock, if that directory "
                             "is yours and private)")
    parser.add_argument("--timeout", type=_positive_seconds, default=5.0, metavar="S",
                        help="seconds the whole exchange may take, connect to the last byte "
                             "(default 5)")


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 < value < 3600:  # also refuses nan and inf
        raise argparse.ArgumentTypeError(f"must be seconds > 0 (and < 3600), not {text!r}")
    return value


def run(args: argparse.Namespace) -> int:
    status = get_status(args.socket or find_status_socket(), timeout_s=args.timeout)
    if args.json:
        print(json.dumps(status, indent=2, default=str))
    else:
        print("\n".join(format_status(status)))
    return 0


# ------------------------------------------------------------------ human-readable form


def _bytes(n: float | None) -> str:
    if n is None:
        return "?"
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if abs(n) < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n} B"  # pragma: no cover - loop always returns


def _duration(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    s = int(seconds)
    if s < 120:
        return f"{seconds:.0f} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


STREAM_KEYS = {"can": ("buses", "can"), "nmea": ("ports", "nmea")}


def recorder_streams(recorder: dict[str, Any], kind: str) -> list[tuple[str, dict[str, Any]]]:
    """(name, status) of every CAN bus (``kind="can"``) or NMEA port (``"nmea"``) in the
    recorder's status, whether it keys them by name or lists them."""
    for key in STREAM_KEYS[kind]:
        value = recorder.get(key)
        if isinstance(value, dict):
            return [(str(k), v) for k, v in value.items() if isinstance(v, dict)]
        if isinstance(value, list):
            return [(str(v.get("name") or v.get("bus") or v.get("port") or i), v)
                    for i, v in enumerate(value) if isinstance(v, dict)]
    return []


def _num(value: Any, fmt: str = "{:.0f}") -> str:
    return fmt.format(value) if isinstance(value, (int, float)) else "?"


def format_status(status: dict[str, Any]) -> list[str]:
    d = status.get("daemon", {})
    rec = status.get("recorder", {}) or {}
    lines = [f"trasse daemon pid {d.get('pid')} {d.get('state')}, up "
             f"{_duration(d.get('uptime_s'))} (config {d.get('config')}, "
             f"{d.get('reloads', 0)} reloads)"]
    stuck = d.get("supervisor_tick_age_s")
    if isinstance(stuck, (int, float)) and stuck > 5:
        lines.append(f"WARNING  supervisor loop silent for {stuck:.0f} s (watchdog will fire)")
    files = rec.get("files")
    nfiles = len(files) if isinstance(files, (list, tuple)) else files
    lines.append(f"file     {rec.get('current_file') or '(none open)'}  "
                 f"[{_bytes(rec.get('bytes_written'))} written, "
                 f"{'?' if nfiles is None else nfiles} files]")
    disk = status.get("disk", {})
    lines.append(f"disk     {_bytes(disk.get('free_bytes'))} free in {disk.get('directory')} "
                 f"(keeps ≥ {_bytes(disk.get('threshold_bytes'))}; retention deleted "
                 f"{disk.get('deleted_files', 0)} files)")
    if disk.get("short_bytes"):
        lines.append(f"WARNING  disk {_bytes(disk['short_bytes'])} short and nothing left to "
                     f"delete but the current drive ({disk.get('protected_files')} files, "
                     "kept): recording stops when the disk is full")
    for name, bus in recorder_streams(rec, "can"):
        lines.append(f"CAN      {name:<12} {bus.get('state', '?'):<10} "
                     f"{_num(bus.get('frames_per_s'), '{:.1f}')} frames/s  "
                     f"{_num(bus.get('frames'))} frames  {_num(bus.get('drops'))} drops  "
                     f"{_num(bus.get('errors'))} errors")
    for name, port in recorder_streams(rec, "nmea"):
        connected = port.get("connected")
        state = "connected" if connected else "DISCONNECTED" if connected is not None else "?"
        lines.append(f"GNSS     {name:<12} {state:<10} fix {port.get('quality', '?')}  "
                     f"{_num(port.get('fixes'))} fixes  {_num(port.get('sentences'))} sentences  "
                     f"{_num(port.get('bad'))} bad")
    trig = status.get("trigger", {})
    if trig.get("mode", "always") != "always":
        lines.append(f"trigger  {trig['mode']}: {'ACTIVE' if trig.get('active') else 'idle'} "
                     f"(last value {trig.get('last_value')}, "
                     f"{trig.get('discarded_idle_files', 0)} idle files discarded)")
    fox = status.get("foxglove")
    if fox:
        lines.append(f"foxglove ws://{fox['listen']}: {fox.get('subscriptions', 0)} "
                     f"subscriptions, {fox.get('sent', 0)} messages sent")
    m = status.get("matcher", {})
    if not m.get("enabled"):
        lines.append("matcher  off")
    else:
        lines.append(f"matcher  {m.get('state')} ({m.get('method')}): {m.get('matched')} "
                     f"matched, {m.get('dropped')} dropped, {m.get('errors')} errors"
                     + (f"; last error: {m['last_error']}" if m.get("last_error") else ""))
        start = m.get("start")
        if start:
            edge = m.get("resumed_edge")
            lines.append(f"start    {start[0]:.7f}, {start[1]:.7f} within {start[2]:.0f} m ("
                         + ("the last matched position" if m.get("resumed") else
                            "[matcher].start")
                         + (f", on its stored edge {edge}" if edge is not None else "") + ")")
        if m.get("resume_fallback"):
            lines.append(f"WARNING  {m['resume_fallback']}: started from every road of the "
                         "capture circle")
        kept = status.get("matcher_state") or {}
        if kept.get("error"):
            lines.append(f"WARNING  last position not kept ({kept['error']}): the next start "
                         "without GNSS begins from an older one")
        p = m.get("last_position")
        if p:
            lines.append(f"position {p['lat']:.7f}, {p['lon']:.7f}  way {p.get('way_id')}  "
                         f"s {p.get('s_m', 0):.1f} m ± {p.get('along_sigma_m', 0):.2f} m  "
                         f"{'decided' if p.get('decided') else 'UNDECIDED'}  "
                         f"p {p.get('p', 0):.2f}  ({p.get('method')})")
    return lines
