"""Vehicle profiles: geometry, the CAN mapping through a DBC, and the GNSS port (TOML).

A profile says everything the logger and matcher must know about one car or bench: where the
wheels are (half track width a and wheelbase b of the differential odometer, §4.2 of the
dissertation), how many pulses a metre of road gives, and which DBC message
and signal carry each wheel pulse counter, the yaw rate and its sign. Errors name the file and
the key (``bench.toml: [geometry].half_track_m: must be > 0``) so a user can fix them at once.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path

from vehicle.errors import ProfileError
from vehicle.toml_tables import Table

WHEELS = ("front_left", "front_right", "rear_left", "rear_right")
# The bundled profiles and DBC are package data (found through importlib.resources, so they are
# found wherever the package is installed); the profile loader reads plain files, and a wheel
# installs as plain files, so the Traversable is a real directory.
PROFILES_DIR = Path(str(resources.files("vehicle") / "profiles"))
DBC_DIR = Path(str(resources.files("dbc")))
BENCH_PROFILE = PROFILES_DIR / "bench.toml"

_YAW_UNITS = {"deg/s": math.pi / 180.0, "rad/s": 1.0}
_SPEED_UNITS = {"km/h": 1 / 3.6, "m/s": 1.0, "mph": 0.44704}


@dataclass(frozen=True)
class Geometry:
    half_track_m: float  # a: half the distance between the instrumented wheels
    wheelbase_m: float  # b: front to rear axle
    instrumented_axle: str  # "front" (steered: exact formulas) or "rear"
    tyre_circumference_m: float
    pulses_per_revolution: float

    @property
    def pulses_per_metre(self) -> float:
        return self.pulses_per_revolution / self.tyre_circumference_m


@dataclass(frozen=True)
class WheelPulseMapping:
    message: str
    signals: dict[str, str]  # wheel -> signal name
    counter_bits: int
    direction_signals: dict[str, str] = field(default_factory=dict)
    direction_forward: int = 1
    direction_reverse: int = 2

    @property
    def counter_modulus(self) -> int:
        return 1 << self.counter_bits


@dataclass(frozen=True)
class WheelSpeedMapping:
    message: str
    signals: dict[str, str]
    unit_factor: float  # to m/s


@dataclass(frozen=True)
class YawRateMapping:
    message: str
    signal: str
    unit_factor: float  # to rad/s
    sign: float  # +1 when the signal is positive for left (counter-clockwise) turns
    sign_signal: str | None = None  # VW style: magnitude plus a separate sign bit
    sign_signal_negative: int = 1


@dataclass(frozen=True)
class SpeedMapping:
    message: str
    signal: str
    unit_factor: float  # to m/s


@dataclass(frozen=True)
class CanMapping:
    dbc_path: Path
    bus: str | None
    wheel_pulses: WheelPulseMapping | None
    wheel_speeds: WheelSpeedMapping | None
    yaw_rate: YawRateMapping | None
    vehicle_speed: SpeedMapping | None


@dataclass(frozen=True)
class GnssPort:
    port: str | None
    baud: int


@dataclass(frozen=True)
class VehicleProfile:
    name: str
    path: Path | None
    text: str  # verbatim TOML, stored in every recording's metadata
    geometry: Geometry
    can: CanMapping | None
    gnss: GnssPort

    @cached_property
    def dbc(self):  # -> cantools.database.can.Database
        """The DBC of the CAN mapping, loaded once (cantools, ``strict=False`` as opendbc needs)."""
        import cantools

        if self.can is None:
            raise ProfileError(f"{self._where}: has no [can] section")
        return cantools.database.load_file(str(self.can.dbc_path), strict=False)

    @cached_property
    def dbc_tables(self):  # -> vehicle.dbc_tables.DbcTables
        """The DBC compiled for decoding (:mod:`vehicle.dbc_tables`: through cantools once,
        then from a cache keyed by the file's content, without cantools)."""
        from vehicle.dbc_tables import load_dbc_tables

        if self.can is None:
            raise ProfileError(f"{self._where}: has no [can] section")
        return load_dbc_tables(self.can.dbc_path)

    @property
    def _where(self) -> str:
        return str(self.path) if self.path else self.name

    def check_against_dbc(self) -> None:
        """Every message and signal the mapping names must exist in the DBC."""
        if self.can is None:
            return
        try:
            db = self.dbc_tables
        except ProfileError:
            raise
        except Exception as exc:  # cantools raises many types for broken files
            raise ProfileError(f"{self._where}: [can].dbc: cannot load {self.can.dbc_path}: "
                               f"{exc}") from exc
        checks: list[tuple[str, str, str]] = []
        c = self.can
        if c.wheel_pulses:
            for wheel, sig in {**c.wheel_pulses.signals,
                               **{f"direction.{k}": v
                                  for k, v in c.wheel_pulses.direction_signals.items()}}.items():
                checks.append((f"[can.wheel_pulses].{wheel}", c.wheel_pulses.message, sig))
        if c.wheel_speeds:
            for wheel, sig in c.wheel_speeds.signals.items():
                checks.append((f"[can.wheel_speeds].{wheel}", c.wheel_speeds.message, sig))
        if c.yaw_rate:
            checks.append(("[can.yaw_rate].signal", c.yaw_rate.message, c.yaw_rate.signal))
            if c.yaw_rate.sign_signal:
                checks.append(("[can.yaw_rate].sign_signal", c.yaw_rate.message,
                               c.yaw_rate.sign_signal))
        if c.vehicle_speed:
            checks.append(("[can.vehicle_speed].signal", c.vehicle_speed.message,
                           c.vehicle_speed.signal))
        for key, message, signal in checks:
            try:
                msg = db.get_message_by_name(message)
            except KeyError:
                raise ProfileError(f"{self._where}: {key}: message {message!r} is not in "
                                   f"{c.dbc_path.name}") from None
            if signal not in msg.signal_names:
                raise ProfileError(f"{self._where}: {key}: signal {signal!r} is not in message "
                                   f"{message!r} of {c.dbc_path.name}")


# --------------------------------------------------------------------------- parsing


def _wheel_signals(sec: Table, allowed: tuple[str, ...] = WHEELS) -> dict[str, str]:
    signals = {w: sec.string(w) for w in allowed if w in sec.data}
    if not signals:
        raise sec.err(allowed[0], "name at least one wheel's signal")
    return signals


def _parse(where: str, text: str, base: Path) -> VehicleProfile:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{where}: not valid TOML: {exc}") from None
    root = Table(where, "", data, ProfileError, suggest_typos=True)
    vehicle = root.sub("vehicle", required=True)
    name = vehicle.string("name")
    vehicle.finish()

    geo = root.sub("geometry", required=True)
    circumference = geo.positive("tyre_circumference_m")
    if "pulses_per_metre" in geo.data and "pulses_per_revolution" in geo.data:
        raise geo.err("pulses_per_metre", "give pulses_per_metre or pulses_per_revolution, "
                                           "not both")
    if "pulses_per_metre" in geo.data:
        ppr = geo.positive("pulses_per_metre") * circumference
    else:
        ppr = geo.positive("pulses_per_revolution")
    geometry = Geometry(
        half_track_m=geo.positive("half_track_m"),
        wheelbase_m=geo.positive("wheelbase_m"),
        instrumented_axle=geo.string("instrumented_axle", "rear", ("front", "rear")),
        tyre_circumference_m=circumference,
        pulses_per_revolution=ppr,
    )
    geo.finish()

    can = None
    can_sec = root.sub("can")
    if can_sec is not None:
        dbc_name = can_sec.string("dbc")
        dbc_path = (base / dbc_name).resolve()
        if not dbc_path.is_file():
            raise can_sec.err("dbc", f"file not found: {dbc_path}")
        wheel_pulses = wheel_speeds = yaw = speed = None
        if (s := can_sec.sub("wheel_pulses")) is not None:
            directions = {}
            if (d := s.sub("direction")) is not None:
                directions = _wheel_signals(d, WHEELS)
                forward = d.integer("forward", 1, 0, 255)
                reverse = d.integer("reverse", 2, 0, 255)
                d.finish()
            else:
                forward, reverse = 1, 2
            wheel_pulses = WheelPulseMapping(
                message=s.string("message"), signals=_wheel_signals(s),
                counter_bits=s.integer("counter_bits", lo=2, hi=32),
                direction_signals=directions, direction_forward=forward,
                direction_reverse=reverse,
            )
            s.finish()
        if (s := can_sec.sub("wheel_speeds")) is not None:
            wheel_speeds = WheelSpeedMapping(
                message=s.string("message"), signals=_wheel_signals(s),
                unit_factor=_SPEED_UNITS[s.string("unit", "km/h", tuple(_SPEED_UNITS))],
            )
            s.finish()
        if wheel_pulses is None and wheel_speeds is None:
            raise can_sec.err("wheel_pulses", "give [can.wheel_pulses] or [can.wheel_speeds]")
        if (s := can_sec.sub("yaw_rate")) is not None:
            positive = s.string("positive", "left", ("left", "right"))
            yaw = YawRateMapping(
                message=s.string("message"), signal=s.string("signal"),
                unit_factor=_YAW_UNITS[s.string("unit", "deg/s", tuple(_YAW_UNITS))],
                sign=1.0 if positive == "left" else -1.0,
                sign_signal=s.string("sign_signal", None),
                sign_signal_negative=s.integer("sign_signal_negative", 1, 0, 1),
            )
            s.finish()
        if (s := can_sec.sub("vehicle_speed")) is not None:
            speed = SpeedMapping(
                message=s.string("message"), signal=s.string("signal"),
                unit_factor=_SPEED_UNITS[s.string("unit", "km/h", tuple(_SPEED_UNITS))],
            )
            s.finish()
        can = CanMapping(dbc_path, can_sec.string("bus", None), wheel_pulses, wheel_speeds,
                         yaw, speed)
        can_sec.finish()

    g = root.sub("gnss")
    if g is not None:
        gnss = GnssPort(port=g.string("port", None), baud=g.integer("baud", 9600, 300, 4_000_000))
        g.finish()
    else:
        gnss = GnssPort(None, 9600)
    root.finish()
    return VehicleProfile(name=name, path=None, text=text, geometry=geometry, can=can, gnss=gnss)


def load_profile(path: str | Path | None = None, *, check_dbc: bool = True) -> VehicleProfile:
    """Load and validate a profile; ``None`` gives the bundled bench profile."""
    path = Path(path) if path is not None else BENCH_PROFILE
    if path.exists() and not path.is_file() and not path.is_dir():  # reading a FIFO blocks
        raise ProfileError(f"{path}: not a regular file (a pipe, device or socket); give a "
                           "profile TOML file")
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ProfileError(f"{path}: cannot read profile: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ProfileError(f"{path}: not UTF-8 text (byte {exc.start}); TOML must be "
                           "UTF-8") from None
    profile = _parse(str(path), text, path.resolve().parent)
    profile = VehicleProfile(profile.name, path, text, profile.geometry, profile.can,
                             profile.gnss)
    if check_dbc:
        profile.check_against_dbc()
    return profile


def parse_profile(text: str, *, where: str = "<profile>", base: Path | None = None,
                  check_dbc: bool = True) -> VehicleProfile:
    """Validate profile text (e.g. the copy stored in a recording's metadata)."""
    profile = _parse(where, text, base or PROFILES_DIR)
    if check_dbc:
        profile.check_against_dbc()
    return profile
