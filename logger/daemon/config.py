"""The daemon's configuration file (TOML): parsed, validated, and refused when wrong.

A daemon that starts with a half-understood configuration records the wrong thing for weeks,
so every key is checked at start (and again on SIGHUP, where a bad file keeps the old
configuration running): unknown keys and sections are errors (typos), every error names the
file and the key (``daemon.toml: [retention].min_free_bytes: must be an integer ≥ 0``).
Relative paths are relative to the configuration file's directory and are never resolved
through symlinks: the daemon acts on the path as written (and refuses to follow a link where it
creates a file), so a link someone plants later cannot redirect it. Run as root, the daemon
also refuses a configuration or vehicle profile that group or others could write
(:func:`check_trusted_file`): whoever can edit the file decides what a root process writes
where. ``example.toml`` documents every key.
"""

from __future__ import annotations

import os
import stat
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from matcher.online.modes import FIX_MODES, METHODS
from vehicle.errors import TrasseError, UsageError
from vehicle.toml_tables import Table

if TYPE_CHECKING:
    from vehicle.profile import VehicleProfile

TRIGGER_MODES = ("always", "moving", "signal")
SPEED_SOURCES = ("auto", "can", "gnss")
#: the project's own matcher engines, by name (``logger.daemon.matching.ENGINES`` builds them):
#: a fixed table, so a configuration can never make the daemon import and run other code
MATCH_ENGINES = ("online",)
#: umask of the daemon's files unless ``[recording].umask`` says otherwise: recordings and
#: match outputs tell where the car was, so they are owner-only (files 0600, directories 0700)
DEFAULT_UMASK = 0o077
LOG_LEVELS = ("debug", "info", "warning", "error")
#: listen addresses that mean every interface of the machine
ANY_ADDRESS = ("0.0.0.0", "::")


class ConfigError(UsageError):
    """The daemon configuration is invalid; the message names the file and the key."""


SYSTEM_RUNTIME_DIR = Path("/run/trasse")  # the unit's RuntimeDirectory=trasse


def default_runtime_dir() -> Path:
    """Where the status socket lives when the configuration does not say.

    systemd's ``RuntimeDirectory=`` sets ``$RUNTIME_DIRECTORY``; a login session has
    ``$XDG_RUNTIME_DIR``; root has /run/trasse; anyone else a per-user directory under /tmp
    (which the daemon only uses when it is its own and private, see ``private_dir``).
    """
    if os.environ.get("RUNTIME_DIRECTORY"):
        return Path(os.environ["RUNTIME_DIRECTORY"].split(":")[0])
    if os.environ.get("XDG_RUNTIME_DIR"):
        return Path(os.environ["XDG_RUNTIME_DIR"]) / "trasse"
    if os.geteuid() == 0:
        return SYSTEM_RUNTIME_DIR
    return Path(f"/tmp/trasse-{os.getuid()}")


def default_state_file(recordings: Path) -> Path:
    """Where the matcher's last position is kept when the configuration does not say:
    systemd's ``StateDirectory=`` sets ``$STATE_DIRECTORY`` (/var/lib/trasse); otherwise the
    recording directory, which the daemon already requires to be its own."""
    if os.environ.get("STATE_DIRECTORY"):
        return Path(os.environ["STATE_DIRECTORY"].split(":")[0]) / "matcher-state.json"
    return recordings / "matcher-state.json"


def default_status_socket() -> Path:
    return default_runtime_dir() / "status.sock"


def status_socket_candidates() -> list[Path]:
    """Where ``trasse status`` looks, in order: directories only their owner can create come
    first, and a /tmp path (which any local user could create first) only after
    /run/trasse."""
    candidates = []
    if os.environ.get("RUNTIME_DIRECTORY"):
        candidates.append(Path(os.environ["RUNTIME_DIRECTORY"].split(":")[0]) / "status.sock")
    if os.environ.get("XDG_RUNTIME_DIR"):
        candidates.append(Path(os.environ["XDG_RUNTIME_DIR"]) / "trasse" / "status.sock")
    candidates.append(SYSTEM_RUNTIME_DIR / "status.sock")
    candidates.append(Path(f"/tmp/trasse-{os.getuid()}") / "status.sock")
    return candidates


def _own_private_dir(directory: Path) -> bool:
    try:
        st = os.lstat(directory)
    except OSError:
        return False
    return stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid() and not st.st_mode & 0o077


def find_status_socket() -> Path:
    """The socket ``trasse status`` asks when not told: the first that exists of
    :func:`status_socket_candidates`; the /tmp one only in a private directory of our own."""
    for path in status_socket_candidates():
        if path.parent.parent == Path("/tmp") and not _own_private_dir(path.parent):
            continue  # someone else's /tmp/trasse-UID: not ours, whatever it holds
        if path.exists():
            return path
    return SYSTEM_RUNTIME_DIR / "status.sock"


def check_trusted_file(path: Path, what: str, st: os.stat_result | None = None, *,
                       euid: int | None = None) -> None:
    """Refuse, when running as root, a file that someone other than root could change.

    Whoever can write the daemon's configuration or vehicle profile decides what a root
    process writes where, so (as OpenSSH's StrictModes and sudo do for theirs) the file must
    belong to root and be writable by nobody else, and so must every directory above it
    (a sticky directory such as /tmp counts as safe: nobody else can rename our file in it).
    ``st`` is the ``fstat`` of the file already opened (no swap between check and read);
    ``euid`` is injectable for tests.
    """
    euid = os.geteuid() if euid is None else euid
    if euid != 0:
        return  # an unprivileged daemon can only hurt its own user
    st = st if st is not None else os.stat(path)
    if st.st_uid != 0:
        raise ConfigError(f"{path}: {what} belongs to uid {st.st_uid}; running as root, the "
                          "daemon only reads one owned by root (chown root)")
    if st.st_mode & 0o022:
        raise ConfigError(f"{path}: {what} has mode {stat.S_IMODE(st.st_mode):04o}, writable by "
                          "group or others; running as root the daemon refuses it "
                          f"(chmod go-w {path})")
    for directory in Path(os.path.realpath(path)).parents:
        try:
            dst = os.stat(directory)
        except OSError:
            continue
        if dst.st_uid != 0 or (dst.st_mode & 0o022 and not dst.st_mode & stat.S_ISVTX):
            raise ConfigError(f"{path}: {what} is in {directory}, which someone other than "
                              "root can change (owner uid "
                              f"{dst.st_uid}, mode {stat.S_IMODE(dst.st_mode):04o}); running "
                              "as root the daemon refuses it")


def _read_trusted(path: Path, what: str, error: type[Exception]) -> bytes:
    """A file's bytes, opened once and checked (:func:`check_trusted_file`) on the open file,
    so it cannot be swapped between the check and the read."""
    try:
        # non-blocking: a FIFO (or device) put there must not hang the daemon on SIGHUP
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
        with open(fd, "rb") as f:
            st = os.fstat(f.fileno())
            if not stat.S_ISREG(st.st_mode):
                raise error(f"{path}: {what} is not a regular file")
            check_trusted_file(path, what, st)
            return f.read()
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror or exc}") from None
    except ConfigError as exc:
        if isinstance(exc, error):
            raise
        raise error(str(exc)) from None


def read_trusted_text(path: Path, what: str, error: type[Exception] = ConfigError) -> str:
    """A configuration file's text (see :func:`_read_trusted`), decoded as UTF-8; every
    failure is one ``error`` naming the file."""
    data = _read_trusted(path, what, error)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: {what} is not UTF-8 text (byte {exc.start}: "
                    f"{data[exc.start:exc.start + 1]!r})") from None


def load_trusted_profile(path: Path | None) -> VehicleProfile:
    """The vehicle profile (and its DBC) checked as the configuration is, then loaded.

    ``None``: the bundled bench profile (part of the installation, not checked).
    """
    from vehicle.errors import ProfileError
    from vehicle.profile import load_profile

    if path is None:
        return load_profile(None)
    read_trusted_text(path, "vehicle profile", ProfileError)
    profile = load_profile(path)
    if profile.can is not None and os.geteuid() == 0:
        _read_trusted(Path(profile.can.dbc_path), "DBC of the vehicle profile", ProfileError)
    return profile


@dataclass(frozen=True)
class RecordingConfig:
    output: Path  # a directory: the recorder rotates files inside it
    profile: Path | None  # None: the bundled bench profile
    rotate_bytes: int | None
    rotate_seconds: float | None
    flush_interval_s: float
    umask: int = DEFAULT_UMASK  # of every file and directory the daemon creates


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
    window_m: float = 300.0  # EngineConfig.window_m, ``trasse match --window``
    lane_offset_m: float = 1.75  # EngineConfig.lane_offset_m, ``trasse match --lane-offset``
    fix_mode: str = "gnss"  # EngineConfig.fix_mode, ``trasse match --fix-mode``
    queue_size: int = 2000
    engine: str = "online"  # one of MATCH_ENGINES
    # EngineConfig.start, ``trasse match --start``: (lat, lon, capture radius m) or None
    start: tuple[float, float, float] | None = None
    # the last matched position, kept across restarts (:mod:`.resume`); with no ``start``
    # the next run begins there when ``resume`` is on
    state_file: Path | None = None
    resume: bool = True


@dataclass(frozen=True)
class OutputsConfig:
    nmea_pty: Path | None = None  # symlink to the pseudo-terminal carrying matched NMEA
    nmea_talker: str = "GP"
    json_socket: Path | None = None  # Unix socket streaming matched positions as JSON lines
    json_file: Path | None = None  # file the same JSON lines are appended to
    # Foxglove WebSocket server (host, port) serving the live stream; None: off
    foxglove: tuple[str, int] | None = None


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


def _umask(table: Table, key: str, default: int) -> int:
    """An octal umask, as a TOML octal integer (``0o027``) or a string (``"0027"``)."""
    value = table.get(key, default)
    if isinstance(value, str) and value and all(c in "01234567" for c in value):
        value = int(value, 8)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 0o777:
        raise table.err(key, f'must be an octal umask such as "0077" or "0027", not {value!r}')
    if value & 0o022 != 0o022:
        raise table.err(key, f"{value:04o} would let group or others write the recordings; "
                        "it must mask 022 (e.g. \"0077\", or \"0027\" for a reading group)")
    return value


def _spec_errors(key: str, specs: tuple[str, ...], table: Table) -> None:
    """Check specs with the recorder's own parsers, so both accept exactly the same syntax."""
    from logger.serial_source import parse_nmea_spec
    from vehicle import layout
    from vehicle.can_spec import parse_can_spec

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


def _parse_listen(table: Table) -> tuple[str, int] | None:
    value = table.string("listen", "", allow_empty=True)
    if not value:
        return None
    host, sep, port = value.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise table.err("listen", f"must be HOST:PORT (e.g. 127.0.0.1:8765), not {value!r}")
    return host.strip("[]"), int(port)


def _parse_foxglove(table: Table) -> tuple[str, int] | None:
    """``foxglove = "[HOST:]PORT"``: where the live view listens (``replay.foxglove_live``
    parses it as ``trasse replay --to foxglove:...`` does). The protocol has no
    authentication, so every interface (0.0.0.0, ::) only with ``foxglove_allow_any_address``."""
    from replay.foxglove_live import parse_address

    value = table.string("foxglove", "", allow_empty=True)
    allow_any = table.boolean("foxglove_allow_any_address", False)
    if not value:
        return None
    try:
        address = parse_address(value)
    except UsageError as exc:
        raise table.err("foxglove", str(exc).removeprefix("foxglove:")) from None
    if address.host in ANY_ADDRESS and not allow_any:
        raise table.err("foxglove", f"{value!r} listens on every interface and the protocol "
                        "has no authentication: bind 127.0.0.1 (or a trusted interface), or "
                        "set foxglove_allow_any_address = true")
    return address.host, address.port


def _parse_start(table: Table) -> tuple[float, float, float] | None:
    """``start = "LAT,LON[,RADIUS_M]"``, checked by the same code as ``trasse match --start``."""
    from matcher.online.start import parse_start

    value = table.string("start", "", allow_empty=True)
    if not value:
        return None
    try:
        start = parse_start(value)
    except UsageError as exc:
        raise table.err("start", str(exc).removeprefix("--start ")) from None
    if isinstance(start, str):  # "auto": found by reading the drive ahead, a file's pass
        raise table.err("start", f"{value!r}: the daemon matches as the car drives and cannot "
                        "read the drive's first metres ahead; give LAT,LON[,RADIUS_M] (or "
                        "none: the last matched position), or run trasse match --start auto "
                        "on the recording")
    return start


def parse_config(text: str, path: Path) -> DaemonConfig:
    """Validate configuration text; ``path`` names it in errors and anchors relative paths."""
    where = str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: not valid TOML: {exc}") from None
    base = Path(os.path.abspath(path)).parent  # the directory as named, links not followed
    known = ("recording", "sources", "retention", "trigger", "status", "matcher", "outputs",
             "log", "service")
    for name in data:
        if name not in known:
            raise ConfigError(f"{where}: [{name}]: unknown section (one of {', '.join(known)})")

    def table(name: str) -> Table:
        return Table(where, name, data.get(name, {}), ConfigError, base=base)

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
        umask=_umask(t, "umask", DEFAULT_UMASK),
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
    matcher = MatcherConfig(
        enabled=enabled, map=map_path, method=t.string("method", "auto", METHODS),
        # the profile fit needs 3 × its ±30 m local-fit window of samples (diss. 5.1)
        window_m=t.number("window_m", 300.0, lo=100.0, hi=5000.0),
        lane_offset_m=t.number("lane_offset_m", 1.75, lo=-10.0, hi=10.0),
        fix_mode=t.string("fix_mode", "gnss", FIX_MODES),
        queue_size=t.integer("queue_size", 2000, lo=1),
        engine=t.string("engine", "online", MATCH_ENGINES),
        start=_parse_start(t),
        state_file=t.path("state_file") or default_state_file(output),
        resume=t.boolean("resume", True),
    )
    if matcher.state_file.suffix != ".json":
        raise t.err("state_file", f"must name a .json file, not {matcher.state_file}")
    t.finish()

    t = table("outputs")
    talker = t.string("nmea_talker", "GP")
    if len(talker) != 2 or not talker.isalpha() or not talker.isupper():
        raise t.err("nmea_talker", f"must be two capital letters (GP, GN, …), not {talker!r}")
    outputs = OutputsConfig(nmea_pty=t.path("nmea_pty"), nmea_talker=talker,
                            json_socket=t.path("json_socket"), json_file=t.path("json_file"),
                            foxglove=_parse_foxglove(t))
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
    """Read (UTF-8, and as root only a file nobody else can write) and validate ``path``."""
    path = Path(path)
    return parse_config(read_trusted_text(path, "configuration"), path)
