"""The daemon's configuration file (TOML): parsed, validated, and refused when wrong.

A daemon that starts with a half-understood configuration records the wrong thing for weeks,
so every key is checked at start (and again on SIGHUP, where a bad file keeps the old
configuration running): unknown keys and sections are errors (typos), every error names the
file and the key (``daemon.toml: [retention].min_free_bytes: must be an integer ≥ 0``).
Relative paths are relative to the configuration file. ``example.toml`` documents every key.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vehicle.errors import TrasseError, UsageError

TRIGGER_MODES = ("always", "moving", "signal")
SPEED_SOURCES = ("auto", "can", "gnss")
MATCH_METHODS = ("auto", "heading", "curvature", "coordinates")  # matcher.online.engine.METHODS
LOG_LEVELS = ("debug", "info", "warning", "error")


class ConfigError(UsageError):
    """The daemon configuration is invalid; the message names the file and the key."""


def default_runtime_dir() -> Path:
    """Where the status socket lives when the configuration does not say.

    systemd's ``RuntimeDirectory=`` sets ``$RUNTIME_DIRECTORY``; a login session has
    ``$XDG_RUNTIME_DIR``; otherwise a per-user directory under /tmp.
    """
    if os.environ.get("RUNTIME_DIRECTORY"):
        return Path(os.environ["RUNTIME_DIRECTORY"].split(":")[0])
    if os.environ.get("XDG_RUNTIME_DIR"):
        return Path(os.environ["XDG_RUNTIME_DIR"]) / "trasse"
    return Path(f"/tmp/trasse-{os.getuid()}")


def default_status_socket() -> Path:
    return default_runtime_dir() / "status.sock"


def find_status_socket() -> Path:
    """The socket ``trasse status`` asks when not told: the first that exists of this
    process's default, the systemd unit's ``/run/trasse/status.sock`` and the per-user ones."""
    candidates = [default_status_socket(), Path("/run/trasse/status.sock")]
    if os.environ.get("XDG_RUNTIME_DIR"):
        candidates.append(Path(os.environ["XDG_RUNTIME_DIR"]) / "trasse" / "status.sock")
    candidates.append(Path(f"/tmp/trasse-{os.getuid()}") / "status.sock")
    return next((p for p in candidates if p.exists()), candidates[0])


@dataclass(frozen=True)
class RecordingConfig:
    output: Path  # a directory: the recorder rotates files inside it
    profile: Path | None  # None: the bundled bench profile
    rotate_bytes: int | None
    rotate_seconds: float | None
    flush_interval_s: float


@dataclass(frozen=True)
class SourcesConfig:
    can: tuple[str, ...]  # INTERFACE:CHANNEL[,key=value…]
    nmea: tuple[str, ...]  # PORT[:BAUD]


@dataclass(frozen=True)
class RetentionConfig:
    min_free_bytes: int
    min_free_percent: float
    max_total_bytes: int | None
    check_interval_s: float


@dataclass(frozen=True)
class TriggerConfig:
    mode: str = "always"
    min_speed_mps: float = 0.5
    speed_source: str = "auto"
    hold_s: float = 10.0
    pre_s: float = 2.0
    message: str | None = None
    signal: str | None = None
    min: float | None = None
    max: float | None = None


@dataclass(frozen=True)
class StatusConfig:
    socket: Path
    listen: tuple[str, int] | None  # optional TCP listener (host, port); off by default


@dataclass(frozen=True)
class MatcherConfig:
    enabled: bool = False
    map: Path | None = None
    method: str = "auto"
    queue_size: int = 2000
    engine: str | None = None  # "module:callable" building the engine; None: the default


@dataclass(frozen=True)
class OutputsConfig:
    nmea_pty: Path | None = None  # symlink to the pseudo-terminal carrying matched NMEA
    nmea_talker: str = "GP"
    json_socket: Path | None = None  # Unix socket streaming matched positions as JSON lines
    json_file: Path | None = None  # file the same JSON lines are appended to


@dataclass(frozen=True)
class DaemonConfig:
    path: Path
    recording: RecordingConfig
    sources: SourcesConfig
    retention: RetentionConfig
    trigger: TriggerConfig
    status: StatusConfig
    matcher: MatcherConfig
    outputs: OutputsConfig
    log_level: str = "info"
    watchdog: bool = True
    text: str = field(default="", repr=False, compare=False)


class _Table:
    """A TOML table that knows its name, records which keys were read, and rejects the rest."""

    def __init__(self, where: str, name: str, data: Any, base: Path) -> None:
        self.where, self.name, self.base = where, name, base
        if not isinstance(data, dict):
            raise ConfigError(f"{where}: [{name}]: must be a table")
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def err(self, key: str, msg: str) -> ConfigError:
        return ConfigError(f"{self.where}: [{self.name}].{key}: {msg}")

    def _get(self, key: str, default: Any) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is ...:
                raise self.err(key, "is required")
            return default
        return self.data[key]

    def boolean(self, key: str, default: Any = ...) -> bool:
        value = self._get(key, default)
        if not isinstance(value, bool):
            raise self.err(key, f"must be true or false, not {value!r}")
        return value

    def number(self, key: str, default: Any = ..., *, lo: float | None = None,
               hi: float | None = None, strict_lo: bool = False) -> float | None:
        value = self._get(key, default)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.err(key, f"must be a number, not {value!r}")
        if lo is not None and (value <= lo if strict_lo else value < lo):
            raise self.err(key, f"must be {'>' if strict_lo else '≥'} {lo}, not {value!r}")
        if hi is not None and value > hi:
            raise self.err(key, f"must be ≤ {hi}, not {value!r}")
        return float(value)

    def integer(self, key: str, default: Any = ..., *, lo: int = 0) -> int | None:
        value = self._get(key, default)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int) or value < lo:
            raise self.err(key, f"must be an integer ≥ {lo}, not {value!r}")
        return value

    def string(self, key: str, default: Any = ..., choices: tuple[str, ...] | None = None,
               *, allow_empty: bool = False) -> str | None:
        value = self._get(key, default)
        if value is None:
            return None
        if not isinstance(value, str) or (not value and not allow_empty):
            raise self.err(key, f"must be a non-empty string, not {value!r}")
        if choices and value not in choices:
            raise self.err(key, f"must be one of {', '.join(choices)}, not {value!r}")
        return value

    def path(self, key: str, default: Any = None) -> Path | None:
        """A path; relative ones are taken from the configuration file's directory."""
        value = self.string(key, default, allow_empty=True)
        if not value:
            return None
        return (self.base / Path(value).expanduser()).resolve()

    def strings(self, key: str) -> tuple[str, ...]:
        value = self._get(key, [])
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list):
            raise self.err(key, f"must be a list of strings, not {value!r}")
        for i, item in enumerate(value):
            if not isinstance(item, str) or not item:
                raise self.err(f"{key}[{i}]", f"must be a non-empty string, not {item!r}")
        return tuple(value)

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise self.err(unknown[0], "unknown key (a typo?)")


def _spec_errors(key: str, specs: tuple[str, ...], table: _Table) -> None:
    """Check specs with the recorder's own parsers, so both accept exactly the same syntax."""
    from logger.can_source import parse_can_spec
    from logger.serial_source import parse_nmea_spec
    from vehicle import layout

    parse = parse_can_spec if key == "can" else parse_nmea_spec
    topics: dict[str, int] = {}
    for i, spec in enumerate(specs):
        try:
            parsed = parse(spec)
        except TrasseError as exc:
            raise table.err(f"{key}[{i}]", str(exc)) from None
        topic = (layout.can_raw_topic(parsed.name) if key == "can"
                 else layout.nmea_raw_topic(parsed.port))
        if topic in topics:
            raise table.err(f"{key}[{i}]", f"would share the topic {topic} with "
                            f"{key}[{topics[topic]}]; give each a distinct name "
                            "(CAN: ,name=...)")
        topics[topic] = i


def _parse_listen(table: _Table) -> tuple[str, int] | None:
    value = table.string("listen", "", allow_empty=True)
    if not value:
        return None
    host, sep, port = value.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise table.err("listen", f"must be HOST:PORT (e.g. 127.0.0.1:8765), not {value!r}")
    return host.strip("[]"), int(port)


def parse_config(text: str, path: Path) -> DaemonConfig:
    """Validate configuration text; ``path`` names it in errors and anchors relative paths."""
    where = str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None
    base = path.resolve().parent
    known = ("recording", "sources", "retention", "trigger", "status", "matcher", "outputs",
             "log", "service")
    for name in data:
        if name not in known:
            raise ConfigError(f"{where}: [{name}]: unknown section (one of {', '.join(known)})")

    def table(name: str) -> _Table:
        return _Table(where, name, data.get(name, {}), base)

    t = table("recording")
    output = t.path("output", ...)
    if output is None:
        raise t.err("output", "is required (a directory for the rotated files)")
    if output.suffix == ".mcap":
        raise t.err("output", f"must be a directory (the daemon rotates files), not {output}")
    profile = t.path("profile")
    if profile is not None and not profile.is_file():
        raise t.err("profile", f"file not found: {profile}")
    rotate_bytes = t.integer("rotate_bytes", 256 * 1024 * 1024, lo=0) or None
    rotate_seconds = t.number("rotate_seconds", 3600.0, lo=0) or None
    recording = RecordingConfig(
        output=output, profile=profile, rotate_bytes=rotate_bytes, rotate_seconds=rotate_seconds,
        flush_interval_s=t.number("flush_interval_s", 0.5, lo=0, strict_lo=True, hi=60),
    )
    if rotate_bytes is not None and rotate_bytes < 1024:
        raise t.err("rotate_bytes", f"must be ≥ 1024 (or 0 for no size limit), not {rotate_bytes}")
    t.finish()

    t = table("sources")
    can_specs, nmea_specs = t.strings("can"), t.strings("nmea")
    _spec_errors("can", can_specs, t)
    _spec_errors("nmea", nmea_specs, t)
    if not can_specs and not nmea_specs:
        raise t.err("can", "name at least one CAN bus or NMEA port to record")
    t.finish()
    sources = SourcesConfig(can_specs, nmea_specs)

    t = table("retention")
    retention = RetentionConfig(
        min_free_bytes=t.integer("min_free_bytes", 512 * 1024 * 1024),
        min_free_percent=t.number("min_free_percent", 0.0, lo=0, hi=99),
        max_total_bytes=t.integer("max_total_bytes", 0) or None,
        check_interval_s=t.number("check_interval_s", 10.0, lo=0, strict_lo=True),
    )
    t.finish()

    t = table("trigger")
    mode = t.string("mode", "always", TRIGGER_MODES)
    trigger = TriggerConfig(
        mode=mode,
        min_speed_mps=t.number("min_speed_mps", 0.5, lo=0),
        speed_source=t.string("speed_source", "auto", SPEED_SOURCES),
        hold_s=t.number("hold_s", 10.0, lo=0),
        pre_s=t.number("pre_s", 2.0, lo=0),
        message=t.string("message", None),
        signal=t.string("signal", None),
        min=t.number("min", None),
        max=t.number("max", None),
    )
    if mode == "signal":
        if trigger.message is None or trigger.signal is None:
            raise t.err("message" if trigger.message is None else "signal",
                        'is required when mode = "signal"')
        if trigger.min is None and trigger.max is None:
            raise t.err("min", 'give min, max or both when mode = "signal"')
        if trigger.min is not None and trigger.max is not None and trigger.min > trigger.max:
            raise t.err("min", f"must be ≤ max ({trigger.max}), not {trigger.min}")
    elif any(v is not None for v in (trigger.message, trigger.signal, trigger.min, trigger.max)):
        key = next(k for k in ("message", "signal", "min", "max") if k in t.data)
        raise t.err(key, f'only applies when mode = "signal" (mode is {mode!r})')
    t.finish()

    t = table("status")
    status = StatusConfig(socket=t.path("socket") or default_status_socket(),
                          listen=_parse_listen(t))
    t.finish()

    t = table("matcher")
    enabled = t.boolean("enabled", False)
    map_path = t.path("map")
    if enabled and map_path is None:
        raise t.err("map", "is required when enabled = true (an OSM file or Kubicka folder)")
    if enabled and not map_path.exists():
        raise t.err("map", f"not found: {map_path}")
    engine = t.string("engine", None)
    if engine is not None and ":" not in engine:
        raise t.err("engine", f"must be module:callable, not {engine!r}")
    matcher = MatcherConfig(
        enabled=enabled, map=map_path, method=t.string("method", "auto", MATCH_METHODS),
        queue_size=t.integer("queue_size", 2000, lo=1), engine=engine,
    )
    t.finish()

    t = table("outputs")
    talker = t.string("nmea_talker", "GP")
    if len(talker) != 2 or not talker.isalpha() or not talker.isupper():
        raise t.err("nmea_talker", f"must be two capital letters (GP, GN, …), not {talker!r}")
    outputs = OutputsConfig(nmea_pty=t.path("nmea_pty"), nmea_talker=talker,
                            json_socket=t.path("json_socket"), json_file=t.path("json_file"))
    t.finish()
    if not matcher.enabled and (outputs.nmea_pty or outputs.json_socket or outputs.json_file):
        key = next(k for k in ("nmea_pty", "json_socket", "json_file") if t.data.get(k))
        raise ConfigError(f"{where}: [outputs].{key}: carries matched positions, so it needs "
                          "[matcher].enabled = true")

    t = table("log")
    log_level = t.string("level", "info", LOG_LEVELS)
    t.finish()
    t = table("service")
    watchdog = t.boolean("watchdog", True)
    t.finish()

    return DaemonConfig(path=path, recording=recording, sources=sources, retention=retention,
                        trigger=trigger, status=status, matcher=matcher, outputs=outputs,
                        log_level=log_level, watchdog=watchdog, text=text)


def load_config(path: str | os.PathLike[str]) -> DaemonConfig:
    """Read and validate the configuration file at ``path``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read configuration: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}); TOML must be "
                          "UTF-8") from None
    return parse_config(text, path)
