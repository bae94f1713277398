"""``vehicle/_odometer.c`` in plain Python (its top comment has the formulas and contracts):
the oracle ``tests/vehicle/test_odometer_oracle.py`` checks the C against, bit for bit."""

from __future__ import annotations

import math


def curvature(left: float, right: float, a: float, b: float) -> float:
    """κ of the exact steered-front-wheel formulas (Czommer 2000 §4.2), rationalised."""
    total = left + right
    s = left * left + right * right
    d = (left - right) * total
    w = math.sqrt(max(a * a * s * s - d * d * (a * a + b * b), 0.0))
    denom = a * s + w
    return -d / denom if denom > 0.0 else 0.0


def exact_step(dl: float, dr: float, kappa: float, a: float, b: float
               ) -> tuple[float, float]:
    """(Δs, Δφ) of the rear-axle centre for a given κ (wheel gains f_L, f_R)."""
    gain = math.hypot(1.0 - a * kappa, b * kappa) + math.hypot(1.0 + a * kappa, b * kappa)
    return (dl + dr) / gain, (dr - dl) * gain / (4.0 * a)


def window_sums(left: list[float], right: list[float], start: int, sum_left: float,
                sum_right: float, limit: float) -> tuple[int, float, float, list, list]:
    """The trailing window's running sums after each new item: (head, sums, per-item sums)."""
    sl, sr = sum_left, sum_right
    head = 0
    out_l: list[float] = []
    out_r: list[float] = []
    for j in range(start, len(left)):
        sl += left[j]
        sr += right[j]
        while head < j:
            old_l, old_r = left[head], right[head]
            if abs(sl - old_l + sr - old_r) < limit:
                break
            head += 1
            sl -= old_l
            sr -= old_r
        out_l.append(sl)
        out_r.append(sr)
    return head, sl, sr, out_l, out_r


def _chord_step(x: float, y: float, phi: float, s: float, dphi: float
                ) -> tuple[float, float, float]:
    """One interval of dead reckoning: the chord along the mean of its end headings."""
    mid = phi + 0.5 * dphi
    return x + s * math.cos(mid), y + s * math.sin(mid), phi + dphi


def dead_reckoning(ds: list[float], dphi: list[float], lo: int, hi: int,
                   state: tuple[float, ...], scale: float, turn_per_m: float
                   ) -> tuple[float, ...]:
    """The GNSS gate's sums and dead-reckoning steps with chord headings (§5.1, §8.2), each
    heading change less the drift ``turn_per_m`` per metre of wheel distance; the uncorrected
    turn and the wheel distance summed beside them."""
    distance, turn, x, y, phi, driven, raw_turn, wheel = state
    for k in range(lo, hi):
        d, a = ds[k], dphi[k]
        raw_turn += a
        wheel += abs(d)
        if turn_per_m != 0.0:
            a -= turn_per_m * abs(d)
        distance += d
        turn += a
        scaled = d * scale
        x, y, phi = _chord_step(x, y, phi, scaled, a)
        driven += abs(scaled)
    return distance, turn, x, y, phi, driven, raw_turn, wheel


def track(chord: list[float], dphi: list[float], x: float, y: float, phi: float
          ) -> tuple[list[float], list[float], list[float]]:
    """The poses of a whole drive from (x, y, phi) on, chord headings."""
    xs, ys, phis = [x], [y], [phi]
    for s, a in zip(chord, dphi, strict=True):
        x, y, phi = _chord_step(x, y, phi, s, a)
        xs.append(x)
        ys.append(y)
        phis.append(phi)
    return xs, ys, phis
