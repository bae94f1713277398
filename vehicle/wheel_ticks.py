"""Wheel ticks that arrive as vehicle signals (imported GENIVI logs), not as CAN pulse counters,
turned into the wheel-pulse record the odometer consumes
(:class:`vehicle.can_mapping.WheelPulses`). Their signal names on
``/vehicle/<source>/signals`` are in :data:`vehicle.layout.VEHICLE_SIGNAL_UNITS`.

Two kinds exist in the wild:

* ``wheel_ticks_<wheel>``: ticks counted in the message's interval, signed (negative reversing)
  — GENIVI's ``TWheelData`` with ``WHEEL_UNIT_TICKS`` (log format v4 ``$GVSNSWHE``);
* ``wheel_counter_<wheel>``: a running counter as the ABS ECU sends it, wrapping at a
  vehicle-specific value, direction unknown — GENIVI's old ``TWheelticks`` (v1 ``$GVWHTK``).

:class:`WheelTickPulses` turns either into ``WheelPulses``: interval ticks are summed per wheel
into a counter modulo :data:`MODULUS` with the tick's sign as the direction, running counters
are passed on modulo :data:`MODULUS` (so :class:`vehicle.odometry.PulseUnwrapper` with that
modulus recovers every step below half of it).
"""

from __future__ import annotations

from collections.abc import Mapping

from vehicle.can_mapping import FORWARD, REVERSE, STANDSTILL, WheelPulses
from vehicle.profile import WHEELS

TICKS = "wheel_ticks_"
COUNTER = "wheel_counter_"
#: the counters' modulus in the WheelPulses this module makes (the odometer's default)
MODULUS = 1 << 16

def has_wheel_ticks(signals: Mapping[str, float | None]) -> bool:
    return any(k.startswith((TICKS, COUNTER)) and v is not None for k, v in signals.items())


class WheelTickPulses:
    """``update(t_ns, signals)`` → the :class:`WheelPulses` of one tick message (None if it has
    no valid tick of a wheel)."""

    def __init__(self) -> None:
        self.totals: dict[str, int] = {}

    def update(self, t_ns: int, signals: Mapping[str, float | None],
               source_ts_ns: int | None = None) -> WheelPulses | None:
        counts: dict[str, int] = {}
        directions: dict[str, int] = {}
        for wheel in WHEELS:
            ticks = signals.get(TICKS + wheel)
            if ticks is not None:
                n = round(ticks)
                total = self.totals.get(wheel, 0) + abs(n)
                self.totals[wheel] = total
                counts[wheel] = total % MODULUS
                directions[wheel] = FORWARD if n > 0 else REVERSE if n < 0 else STANDSTILL
                continue
            counter = signals.get(COUNTER + wheel)
            if counter is not None:
                counts[wheel] = round(counter) % MODULUS
        if not counts:
            return None
        return WheelPulses(t_ns, source_ts_ns, counts, directions, MODULUS)
