"""``DifferentialOdometer.update_batch`` is ``update`` frame by frame, to the last bit.

Random but reproducible wheel pulse streams (curves, standstill, reversing, 10-bit counter
wraps, a jump beyond half the counter range) are fed once frame by frame and once in batches of
random sizes; Δs, Δφ, Δt and the odometer's state afterwards must be identical. Curvature
windows from 1 cm (every interval settles at once, the provisional sum resets each frame) to
5 m cover the settler's bookkeeping.
"""

from __future__ import annotations

import itertools
import struct
from dataclasses import replace

import numpy as np
import pytest

from vehicle.can_mapping import FORWARD, REVERSE, STANDSTILL, WheelPulses
from vehicle.odometry import DifferentialOdometer
from vehicle.profile import load_profile

WHEELS = ("front_left", "front_right", "rear_left", "rear_right")


def _stream(seed: int, n: int = 3000) -> tuple[np.ndarray, dict, dict]:
    rng = np.random.default_rng(seed)
    speed = np.abs(np.cumsum(rng.normal(0, 0.3, n))) % 15  # pulses per frame
    speed[400:520] = 0  # a stop
    sign = np.where((np.arange(n) > 1500) & (np.arange(n) < 1700), -1, 1)  # reversing
    counts, dirs = {}, {}
    for k, wheel in enumerate(WHEELS):
        side = 1 + (0.08 if k % 2 else -0.08) * np.sin(np.arange(n) / 150)
        inc = np.rint(speed * side + rng.integers(0, 2, n)).astype(np.int64)
        inc[400:520] = 0
        inc[2500] = 700  # lost frames: more than half the counter range at once
        counts[wheel] = np.cumsum(inc) % 1024
        dirs[wheel] = np.where(inc == 0, STANDSTILL, np.where(sign < 0, REVERSE, FORWARD))
    t = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 20_000_000 + \
        rng.integers(0, 400_000, n)
    return t, counts, dirs


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _state(odo: DifferentialOdometer, from_frame: int) -> tuple:
    """Everything later steps depend on (frames before ``from_frame`` may be trimmed)."""
    s = odo._settler
    k = from_frame - s.base
    return (odo.unwrapper.totals, odo.unwrapper.ambiguous, odo._last_t, odo._last_motion_t,
            list(odo._window), odo._window_sum, s.settled, s.left[k:], s.right[k:],
            s.mid[k:], list(s.provisional), _bits(s.total_s), _bits(s.total_phi),
            _bits(s.prov_s), _bits(s.settled_s))


@pytest.mark.parametrize("axle", ["front", "rear"])
@pytest.mark.parametrize("window_m", [0.01, 1.0, 5.0])
@pytest.mark.parametrize("seed", [0, 1])
def test_batches_equal_frames(axle, window_m, seed):
    profile = load_profile()
    if axle == "rear":
        profile = replace(profile, geometry=replace(profile.geometry, instrumented_axle="rear"))
    t, counts, dirs = _stream(seed)
    one = DifferentialOdometer(profile, curvature_window_m=window_m)
    expected, states = [], []
    for k in range(len(t)):
        step = one.update(WheelPulses(int(t[k]), None, {w: int(c[k]) for w, c in counts.items()},
                                      {w: int(d[k]) for w, d in dirs.items()}))
        if step is not None:
            expected.append((step.t_ns, _bits(step.dt_s), _bits(step.ds_m),
                             _bits(step.dphi_rad)))
            states.append((one.standstill, one.direction))
    many = DifferentialOdometer(profile, curvature_window_m=window_m)
    got = []
    rng = np.random.default_rng(seed + 10)
    cuts = np.unique(np.concatenate([[0, 1, 2], rng.integers(0, len(t), 25), [len(t)]]))
    for lo, hi in itertools.pairwise(cuts):
        _first, ts, dt, ds, dphi = many.update_batch(
            t[lo:hi], {w: c[lo:hi] for w, c in counts.items()},
            {w: d[lo:hi] for w, d in dirs.items()})
        got += [(int(a), _bits(b), _bits(c), _bits(d)) for a, b, c, d in
                zip(ts.tolist(), dt.tolist(), ds.tolist(), dphi.tolist(), strict=True)]
        if got:  # standstill and direction as after the same step frame by frame
            assert (many.standstill, many.direction) == states[len(got) - 1]
    assert len(got) == len(expected) == len(t) - 1
    assert got == expected
    reach = max(one._settler.base, many._settler.base)
    assert _state(many, reach) == _state(one, reach)
    assert one.unwrapper.ambiguous >= 1
