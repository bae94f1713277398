"""The one-line status of a running recording (stderr of ``trasse record``, daemon logs)."""

from __future__ import annotations

from typing import Any


def human_bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if abs(n) < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} GB"


def _port_text(name: str, port: dict[str, Any]) -> str:
    if not port.get("connected"):
        return f"{name} DISCONNECTED"
    quality = port.get("quality") or "no data"
    text = f"{name} fixes {port.get('fixes', 0)} {quality}"
    if port.get("dgps") and port.get("correction_age_s") is not None:
        text += f" age {port['correction_age_s']:.1f}s"
    if port.get("bad"):
        text += f" bad {port['bad']}"
    return text


def _bus_text(name: str, bus: dict[str, Any]) -> str:
    text = f"{name} {bus.get('frames_per_s', 0):.0f} fr/s"
    if bus.get("drops"):
        text += f" DROPS {bus['drops']}"
    if bus.get("errors"):
        text += f" err {bus['errors']}"
    if bus.get("undecodable"):
        text += f" UNDECODABLE {bus['undecodable']}"
    if bus.get("fd_skipped"):
        text += f" FD-SKIPPED {bus['fd_skipped']}"
    state = bus.get("state")
    if state and state != "active":
        text += f" {state.upper()}"
    return text


def format_status(status: dict[str, Any]) -> str:
    """``00:01:23 | chassis 2001 fr/s | ttyUSB0 fixes 83 DGPS age 1.2s | 12.3 MB …mcap``."""
    up = int(status.get("uptime_s", 0))
    parts = [f"{up // 3600:02d}:{up // 60 % 60:02d}:{up % 60:02d}"]
    parts += [_bus_text(name, bus) for name, bus in status.get("buses", {}).items()]
    parts += [_port_text(name, port) for name, port in status.get("ports", {}).items()]
    current = status.get("current_file")
    size = human_bytes(status.get("bytes_written", 0))
    parts.append(f"{size} {current.rsplit('/', 1)[-1]}" if current else size)
    if status.get("error"):
        parts.append(f"ERROR {status['error']}")
    return " | ".join(parts)


def parse_size(text: str) -> int:
    """``512M``, ``2G``, ``100k``, ``123456`` -> bytes (powers of 1024, as ``ls -h``)."""
    units = {"k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}
    raw = text.strip().lower().removesuffix("b").removesuffix("i")
    factor = units.get(raw[-1:], 1)
    number = raw[:-1] if raw[-1:] in units else raw
    try:
        value = float(number) * factor
    except ValueError:
        raise ValueError(f"not a size: {text!r} (e.g. 512M, 2G)") from None
    if value <= 0:
        raise ValueError(f"size must be > 0: {text!r}")
    return int(value)


def parse_duration(text: str) -> float:
    """``90``, ``90s``, ``10m``, ``1h`` -> seconds."""
    units = {"s": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0}
    raw = text.strip().lower()
    for suffix in ("min", "h", "m", "s"):
        if raw.endswith(suffix):
            number, factor = raw[: -len(suffix)], units[suffix]
            break
    else:
        number, factor = raw, 1.0
    try:
        value = float(number) * factor
    except ValueError:
        raise ValueError(f"not a duration: {text!r} (e.g. 90s, 10m, 1h)") from None
    if value <= 0:
        raise ValueError(f"duration must be > 0: {text!r}")
    return value
