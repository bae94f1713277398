"""Scenario presets: the dissertation's five sensor configurations and its hard cases.

Sensor configurations (Czommer 2000 Table 8-1), each with realistic
cheap-sensor errors by default (1 % left/right wheel scale difference, gyro bias 0.5 °/s):

* ``odometer``   — differential odometer only (wheel pulses on CAN);
* ``gyro-wheel`` — wheel pulses and the yaw-rate gyro;
* ``dgps``       — DGPS positions only;
* ``wheel-dgps`` — wheel pulses and DGPS;
* ``wheel-gps``  — wheel pulses and 2000-era GPS (Selective Availability).

Hard cases (all sensors, on the bundled synthetic town, :mod:`vehicle.town`): ``hairpins``,
``tunnel`` (with the junction inside it), ``dual-carriageway``, ``slip-road``, ``long-straight``,
``u-turn``, ``parking`` (reverses 12 m at the end: direction bits); ``city`` drives a random
route with all sensors; ``perfect`` is ``city`` with
error-free sensors (for tests and calibrating the evaluation).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from vehicle.sensors.wheel import WheelSensorModel
from vehicle.simulator.driver import DriverParams


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    wheels: WheelSensorModel | None = field(default_factory=WheelSensorModel.cheap)
    gyro: str | None = "cheap"  # grade of vehicle.sensors.gyro, None: no yaw-rate frames
    gnss: str | None = "dgps"  # preset of vehicle.sensors.gnss, None: no NMEA
    route: str | None = None  # a feature of the synthetic town, None: a random route
    driver: DriverParams = field(default_factory=DriverParams)
    host_minus_utc_s: float = 0.0  # the logging host's clock against GNSS time (diss. 8.1: timeref)
    host_drift_ppm: float = 0.0

    @property
    def sensors(self) -> list[str]:
        return [name for name, on in (("wheels", self.wheels), ("gyro", self.gyro),
                                      ("gnss", self.gnss)) if on is not None]


_CHEAP = WheelSensorModel.cheap()
_BASE = Scenario("city", "random city drive, all sensors with cheap errors (DGPS)")

SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    replace(_BASE, name="odometer", description="differential odometer only",
            gyro=None, gnss=None),
    replace(_BASE, name="gyro-wheel", description="wheel pulses and yaw-rate gyro", gnss=None),
    replace(_BASE, name="dgps", description="DGPS only (RDS/RTCM corrections, drop-outs)",
            wheels=None, gyro=None),
    replace(_BASE, name="wheel-dgps", description="wheel pulses and DGPS", gyro=None),
    replace(_BASE, name="wheel-gps", description="wheel pulses and 2000-era GPS (SA on)",
            gyro=None, gnss="gps2000"),
    _BASE,
    replace(_BASE, name="perfect", description="random drive, error-free sensors",
            wheels=WheelSensorModel.perfect(), gyro="perfect", gnss="perfect"),
    replace(_BASE, name="hairpins", description="tunnel road south, three hairpins",
            route="hairpins"),
    replace(_BASE, name="tunnel", description="through the tunnel (GNSS outage)",
            route="tunnel"),
    replace(_BASE, name="tunnel-junction", description="turn off at the junction in the tunnel",
            route="tunnel_junction"),
    replace(_BASE, name="dual-carriageway",
            description="eastbound on the dual carriageway (carriageways 15 m apart)",
            route="dual_carriageway"),
    replace(_BASE, name="slip-road", description="leave the carriageway on the 5° slip road",
            route="slip_road"),
    replace(_BASE, name="long-straight", description="1.8 km without curvature",
            route="long_straight"),
    replace(_BASE, name="u-turn", description="U-turn in the turning circle at the dead end",
            route="u_turn"),
    replace(_BASE, name="parking", description="city blocks, then 12 m in reverse to park "
            "(direction bits)", route="blocks", driver=DriverParams(reverse_at_end_m=12.0)),
)}


def get_scenario(name: str) -> Scenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        from vehicle.errors import TrasseError

        raise TrasseError(f"unknown scenario {name!r}; choose one of "
                          f"{', '.join(SCENARIOS)}") from None
