"""ABS wheel pulse sensor model (Czommer 2000 §4.1, L612: s = INT(A·m·l + c)/A).

l is the error-free wheel travel, A the resolution (pulses per metre), m the scale factor (tyre
radius, pressure: per wheel, e.g. 1 % left/right difference; slip: a random, time-varying part),
and c the speed-dependent zero point plus noise. Inductive (variable reluctance) sensors give no
pulses below a dead-band speed (0.45–1.34 m/s, diss. §4.1); Hall sensors measure down to
standstill (``dead_band_mps = 0``).

The ECU counts tooth edges regardless of the direction of rotation and reports the direction
separately; within the dead band it cannot tell the direction and reports standstill.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from vehicle.profile import WHEELS

if TYPE_CHECKING:  # loaded by pulse_counts: the model alone (the scenario table) needs none
    import numpy as np
    from numpy.typing import NDArray


@dataclass(frozen=True)
class WheelSensorModel:
    scale: dict[str, float] = field(default_factory=dict)  # m per wheel (missing = 1)
    slip_sigma: float = 0.0  # σ of the random relative scale error (slip)
    slip_time_s: float = 5.0  # its correlation time
    dead_band_mps: float = 0.0  # inductive sensors: no pulses below this wheel speed
    sample_delay_s: float = 0.0  # ECU latency: the speed-dependent part of c (c = −A·v·τ)
    noise_pulses: float = 0.0  # σ of the noise in c, in pulses

    @classmethod
    def perfect(cls) -> WheelSensorModel:
        return cls()

    @classmethod
    def cheap(cls) -> WheelSensorModel:
        """Typical series ABS sensors: 1 % left/right tyre difference, inductive dead band."""
        return cls(scale={"front_left": 1.005, "front_right": 0.995, "rear_left": 1.004,
                          "rear_right": 0.996},
                   slip_sigma=0.001, dead_band_mps=0.8, sample_delay_s=0.002,
                   noise_pulses=0.05)


def pulse_counts(travel_m: dict[str, NDArray[np.float64]], dt_s: float,
                 pulses_per_metre: float, model: WheelSensorModel, rng: np.random.Generator,
                 backward: NDArray[np.bool_] | None = None
                 ) -> tuple[dict[str, NDArray[np.int64]], dict[str, NDArray[np.int64]]]:
    """Running pulse counts and directions of each wheel at every sample.

    ``travel_m``: cumulative error-free travel l (distance, whatever the direction) of each
    wheel at samples ``dt_s`` apart; ``backward``: samples reached in reverse gear. Returns
    (counts, directions) with counts monotonic (edges only add up) and directions +1 forward,
    −1 reverse, 0 standstill.
    """
    import numpy as np
    from scipy.signal import lfilter

    from vehicle.can_mapping import FORWARD, REVERSE, STANDSTILL

    counts: dict[str, NDArray[np.int64]] = {}
    directions: dict[str, NDArray[np.int64]] = {}
    c0 = rng.uniform(0.0, 1.0, len(WHEELS))  # where on a tooth each wheel starts
    for i, wheel in enumerate(WHEELS):
        travel = travel_m[wheel]
        dl = np.diff(travel, prepend=travel[0])
        speed = dl / dt_s
        seen = speed >= model.dead_band_mps if model.dead_band_mps > 0 else dl > 0
        m = model.scale.get(wheel, 1.0)
        if model.slip_sigma > 0:
            phi = math.exp(-dt_s / model.slip_time_s)
            e = rng.normal(0.0, model.slip_sigma * math.sqrt(1 - phi * phi), len(dl))
            e[0] = rng.normal(0.0, model.slip_sigma)
            m = m * (1.0 + lfilter([1.0], [1.0, -phi], e))
        measured = np.cumsum(np.where(seen, dl, 0.0) * m)
        c = c0[i] - pulses_per_metre * speed * model.sample_delay_s
        if model.noise_pulses > 0:
            c = c + rng.normal(0.0, model.noise_pulses, len(dl))
        raw = np.floor(pulses_per_metre * measured + c).astype(np.int64)
        # the counter runs since the ECU woke up: start anywhere
        counts[wheel] = np.maximum.accumulate(raw - raw[0]) + int(rng.integers(0, 1 << 16))
        moving = seen & (speed > 0)
        directions[wheel] = np.where(moving, FORWARD, STANDSTILL)
        if backward is not None:
            directions[wheel] = np.where(moving & backward, REVERSE, directions[wheel])
    return counts, directions
