"""Differential odometry from wheel pulse counters (Czommer 2000 §4.1–4.2, §5.3).

Sign convention everywhere in trasse: headings are mathematical (x east, y north, counter-
clockwise positive), so Δφ > 0 and κ > 0 in a *left* curve, matching the yaw-rate convention of
:mod:`vehicle.can_mapping`. The dissertation counts Δφ positive to the right (Δs_L > Δs_R); the
formulas below are its formulas with that one sign flipped.

* :func:`rear_axle_increments` — the literature formulas (L646–656), exact for rear wheels:
  Δs = (Δs_L+Δs_R)/2, Δφ = (Δs_R−Δs_L)/(2a), κ = (Δs_R−Δs_L)/(a(Δs_L+Δs_R)) and their σ.
* :func:`front_axle_increments` — the exact formulas for steered front wheels (L672–678),
  rewritten so they stay stable at Δs_L ≈ Δs_R (see the function). The rear formulas are their
  linearisation and differ by up to ~3° / 12 % in Δφ in city curves (L690).
* :class:`PulseUnwrapper` — wrapped CAN counters to signed running counts (direction bits).
* :class:`DifferentialOdometer` — decoded :class:`~vehicle.can_mapping.WheelPulses` to
  :class:`OdometryStep` (per-wheel scale, the profile's axle, standstill detection).
* :func:`dead_reckon` — coordinates with chord headings, x_j = x_0 + Σ s_i cos((φ_{i−1}+φ_i)/2).
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vehicle.can_mapping import FORWARD, REVERSE, WheelPulses
from vehicle.profile import VehicleProfile

try:  # built by `pip install -e .` (pyproject.toml: ext-modules)
    from vehicle._odometer import exact_steps, window_sums
except ImportError:  # a source tree never built: the same loops in Python, +0.5 µs a frame
    exact_steps = window_sums = None

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Increments:
    """Motion of the axle centre over each interval (arrays of one length)."""

    ds: Array  # arclength of the rear-axle centre [m], negative when reversing
    dphi: Array  # heading change [rad], positive left
    kappa: Array  # curvature [1/m], positive left; 0 on a straight or at standstill
    sigma_ds: Array
    sigma_dphi: Array
    sigma_kappa: Array  # inf where the interval distance is 0


def rear_axle_increments(ds_left: ArrayLike, ds_right: ArrayLike, half_track: float,
                         sigma_wheel: float) -> Increments:
    """Rear-wheel differential odometer (Czommer 2000 §4.2, L646–656).

    ``sigma_wheel`` (σ_i) is the σ of one wheel's path increment, equal for both wheels and
    uncorrelated; the dissertation takes the resolution (1/A).
    """
    left = np.asarray(ds_left, dtype=float)
    right = np.asarray(ds_right, dtype=float)
    a = half_track
    total = left + right
    ds = 0.5 * total
    dphi = (right - left) / (2.0 * a)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(total != 0.0, (right - left) / (a * total), 0.0)
        sigma_kappa = np.where(total != 0.0,
                               2.0 * np.sqrt(left**2 + right**2) / (a * total**2) * sigma_wheel,
                               np.inf)
    return Increments(ds, dphi, kappa,
                      np.full_like(ds, np.sqrt(2.0) / 2.0 * sigma_wheel),
                      np.full_like(ds, np.sqrt(2.0) / (2.0 * a) * sigma_wheel),
                      sigma_kappa)


def _front_core(left: Array, right: Array, a: float, b: float) -> tuple[Array, Array, Array]:
    """Exact front-wheel formulas on signed wheel increments, stable for Δs_L ≈ Δs_R.

    The dissertation's R_h = aS/D ± √(a²S²/D² − (a²+b²)) (S = Δs_L²+Δs_R², D = Δs_L²−Δs_R²,
    + in right curves) is the larger root of D·R_h² − 2aS·R_h + D(a²+b²) = 0, i.e. the smaller
    root of the same equation in κ = 1/R_h. Rationalised, both signs of the ± become one
    expression that is regular at D = 0 (straight line, κ = 0):

        κ_right = D / (aS + W),   W = √(a²S² − D²(a²+b²)),
        Δs = √(R_h·D/(4a)) = √((aS + W)/(4a)),   Δφ = κ·Δs.

    Reversing (both increments negative) runs the same arc backwards: κ keeps its sign, Δs and
    Δφ change theirs. A negative radicand (noise in a tight curve) is clamped to 0.
    """
    direction = np.sign(left + right)
    s = left * left + right * right
    d = (left - right) * (left + right)  # not left² − right²: no cancellation near D = 0
    w = np.sqrt(np.maximum(a * a * s * s - d * d * (a * a + b * b), 0.0))
    denom = a * s + w
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(denom > 0.0, -d / denom, 0.0)  # minus: positive left
    ds = direction * np.sqrt(denom / (4.0 * a))
    return ds, kappa * ds, kappa


def _front_core_scalar(left: float, right: float, a: float, b: float
                       ) -> tuple[float, float, float]:
    """:func:`_front_core` for one interval in plain floats (the online odometer's hot path)."""
    total = left + right
    direction = (total > 0) - (total < 0)
    s = left * left + right * right
    d = (left - right) * total
    w = math.sqrt(max(a * a * s * s - d * d * (a * a + b * b), 0.0))
    denom = a * s + w
    kappa = -d / denom if denom > 0.0 else 0.0
    ds = direction * math.sqrt(denom / (4.0 * a))
    return ds, kappa * ds, kappa


def _provisional_sums(pending: Array, settle_frame: NDArray[np.int64],
                      settled_by: NDArray[np.int64], n_old: int, start: float) -> Array:
    """The provisional total of :class:`_FrontSettler` after each new frame, as ``add`` keeps
    it: per frame j, ``+= pending[n_old + j]``, then ``-= pending[q]`` for each interval q
    settling at j, reset to 0.0 when nothing is provisional any more. One ``np.cumsum`` (it
    adds in order, like the loop) over those events, restarted at each reset."""
    n = len(settled_by)
    q = len(settle_frame)
    events = np.empty(n + q)
    before = np.concatenate([[0], settled_by[:-1]]) if n else settled_by
    events[np.arange(n) + before] = pending[n_old:n_old + n]
    events[settle_frame + 1 + np.arange(q)] = -pending[:q]
    last_event = np.arange(n) + settled_by  # index of each frame's last event
    resets = np.flatnonzero(settled_by == n_old + np.arange(n) + 1)
    out = np.empty(n)
    lo_frame, value = 0, start
    for r in [*resets.tolist(), None]:
        hi_frame = n if r is None else r + 1
        if hi_frame > lo_frame:
            lo_event = 0 if lo_frame == 0 else last_event[lo_frame - 1] + 1
            segment = events[lo_event:last_event[hi_frame - 1] + 1]
            sums = np.cumsum(np.concatenate([[value], segment]))
            out[lo_frame:hi_frame] = sums[last_event[lo_frame:hi_frame] - lo_event + 1]
        if r is not None:
            out[r] = 0.0
        lo_frame, value = hi_frame, 0.0
    return out


def _front_kappa(left: Array, right: Array, a: float, b: float) -> Array:
    """κ of :func:`_front_core_scalar` for arrays, operation for operation (bit-identical)."""
    total = left + right
    s = left * left + right * right
    d = (left - right) * total
    w = np.sqrt(np.maximum(a * a * s * s - d * d * (a * a + b * b), 0.0))
    denom = a * s + w
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(denom > 0.0, -d / denom, 0.0)


def _window_sums_python(left: Array, right: Array, start: int, sum_left: float,
                        sum_right: float, limit: float, out_left: Array, out_right: Array
                        ) -> tuple[int, float, float]:
    """``window_sums`` of ``vehicle/_odometer.c`` (its comment has the contract) in Python:
    the trailing window's running sums after each new increment ``left/right[start:]``, in
    :meth:`DifferentialOdometer._window_kappa`'s order. Returns (first item kept, sums)."""
    lefts, rights = left.tolist(), right.tolist()
    sl, sr = sum_left, sum_right
    head = 0
    sums_l: list[float] = []
    sums_r: list[float] = []
    for j in range(start, len(lefts)):
        sl += lefts[j]
        sr += rights[j]
        while head < j:
            old_l = lefts[head]
            old_r = rights[head]
            if abs(sl - old_l + sr - old_r) < limit:
                break
            head += 1
            sl -= old_l
            sr -= old_r
        sums_l.append(sl)
        sums_r.append(sr)
    out_left[:] = sums_l
    out_right[:] = sums_r
    return head, sl, sr


def _exact_steps(dl: Array, dr: Array, kappa: Array, a: float, b: float
                 ) -> tuple[Array, Array]:
    """:meth:`_FrontSettler._exact` for arrays. ``math.hypot`` (not ``np.hypot``, which
    differs in the last bit) keeps it bit-identical with the per-frame odometer: computed as
    CPython does by ``_odometer.c``, else called per interval."""
    if exact_steps is not None:
        out_s, out_phi = np.empty(len(dl)), np.empty(len(dl))
        exact_steps(dl, dr, kappa, a, b, out_s, out_phi)
        return out_s, out_phi
    ak, bk = (a * kappa).tolist(), (b * kappa).tolist()
    f_l = np.fromiter(map(math.hypot, [1.0 - x for x in ak], bk), float, len(ak))
    f_r = np.fromiter(map(math.hypot, [1.0 + x for x in ak], bk), float, len(ak))
    gain = f_l + f_r
    return (dl + dr) / gain, (dr - dl) * gain / (4.0 * a)


def front_axle_increments(ds_left: ArrayLike, ds_right: ArrayLike, half_track: float,
                          wheelbase: float, sigma_wheel: float) -> Increments:
    """Steered front-wheel differential odometer (Czommer 2000 §4.2, L672–678).

    Δs, Δφ and κ refer to the centre of the rear axle, whose radius is R_h. The σ's come from
    first-order propagation of σ_i through the exact formulas with a numerical Jacobian (the
    dissertation plots them instead of writing out the "recht lange Terme", Fig. 4-7/4-8).
    """
    left = np.asarray(ds_left, dtype=float)
    right = np.asarray(ds_right, dtype=float)
    ds, dphi, kappa = _front_core(left, right, half_track, wheelbase)
    h = 1e-6
    grads = []
    for dl, dr in ((h, 0.0), (0.0, h)):
        plus = _front_core(left + dl, right + dr, half_track, wheelbase)
        minus = _front_core(left - dl, right - dr, half_track, wheelbase)
        grads.append([(p - m) / (2 * h) for p, m in zip(plus, minus, strict=True)])
    sig = [np.hypot(grads[0][k], grads[1][k]) * sigma_wheel for k in range(3)]
    moving = (left != 0.0) | (right != 0.0)
    sig[2] = np.where(moving & (np.abs(ds) > 1e-9), sig[2], np.inf)
    return Increments(ds, dphi, kappa, sig[0], sig[1], sig[2])


# --------------------------------------------------------------------------- counters


class PulseUnwrapper:
    """Wrapped per-wheel counters (``counter_bits``) to signed running counts.

    ABS counters count tooth edges regardless of the direction of rotation; the direction bits
    say whether an increment is forward or backward. An increment whose direction is
    standstill/unknown counts forward (the ECU reports movement only while it can tell the
    direction, so this is rare and small). Counters that jump by more than half the modulus
    between frames are ambiguous (many lost frames): :attr:`ambiguous` counts them.
    """

    def __init__(self, modulus: int) -> None:
        self.modulus = modulus
        self._last: dict[str, int] = {}
        self.totals: dict[str, int] = {}
        self.ambiguous = 0

    def update(self, counts: dict[str, int], directions: dict[str, int] | None = None
               ) -> dict[str, int]:
        """Signed increments since the previous frame (0 on the first frame of a wheel)."""
        directions = directions or {}
        steps: dict[str, int] = {}
        for wheel, raw in counts.items():
            last = self._last.get(wheel)
            self._last[wheel] = raw
            if last is None:
                self.totals[wheel] = 0
                steps[wheel] = 0
                continue
            step = (raw - last) % self.modulus
            if step > self.modulus // 2:
                self.ambiguous += 1
            if directions.get(wheel) == REVERSE:
                step = -step
            self.totals[wheel] += step
            steps[wheel] = step
        return steps


def unwrap_counts(raw: ArrayLike, modulus: int, direction: ArrayLike | None = None) -> NDArray:
    """Vectorised :class:`PulseUnwrapper` for one wheel: running signed count from 0."""
    raw = np.asarray(raw, dtype=np.int64)
    steps = np.diff(raw) % modulus
    if direction is not None:
        steps = np.where(np.asarray(direction)[1:] == REVERSE, -steps, steps)
    return np.concatenate([[0], np.cumsum(steps)])


# --------------------------------------------------------------------------- the odometer


@dataclass(frozen=True, slots=True)
class OdometryStep:
    """One interval between two pulse frames, for the rear-axle centre."""

    t_ns: int  # host time of the frame that ends the interval
    dt_s: float
    ds: float
    dphi: float
    kappa: float
    sigma_ds: float
    sigma_dphi: float
    sigma_kappa: float
    standstill: bool
    direction: int  # +1 forward, -1 reverse, 0 standstill


def wheel_gains(kappa: ArrayLike, half_track: float, wheelbase: float) -> tuple[Array, Array]:
    """f_L, f_R: wheel arc per rear-axle-centre arc on a circle of curvature κ (left +).

    Front wheels: f = √((1 ∓ aκ)² + (bκ)²) (the dissertation's R_L, R_R times κ); pass
    ``wheelbase=0`` for rear wheels (f = 1 ∓ aκ). With them the exact formulas are *linear* in
    the wheel increments for a given κ:

        Δs = (Δs_L + Δs_R)/(f_L + f_R),   Δφ = (Δs_R − Δs_L)·(f_L + f_R)/(4a),

    which is the rear formula times a gain that tends to 1 on straights.
    """
    k = np.asarray(kappa, dtype=float)
    bk = wheelbase * k
    return np.hypot(1.0 - half_track * k, bk), np.hypot(1.0 + half_track * k, bk)


class _FrontSettler:
    """Exact front-wheel odometry online, without the lag of a trailing curvature window.

    Each interval first gets a *provisional* Δs, Δφ (κ from the trailing window); once the car
    has driven half a window past it, the interval is *settled* with κ from a window centred on
    it (as :func:`odometry_from_travel` does offline). The odometer reports the change of the
    running totals (settled + provisional), so a step may carry a small correction of earlier
    intervals; the heading it adds up to is exact up to the last half window and never drifts.
    """

    def __init__(self, a: float, b: float, window_m: float) -> None:
        self.a, self.b, self.half = a, b, window_m / 2.0
        self.left, self.right, self.mid = [0.0], [0.0], [0.0]  # cumulative, per frame
        self.base = 0  # frame number of list index 0
        self.settled = 0  # frame number: intervals up to it are settled
        self.settled_s = self.settled_phi = 0.0
        self.provisional: deque[tuple[float, float]] = deque()
        self.prov_s = self.prov_phi = 0.0
        self.total_s = self.total_phi = 0.0

    def _exact(self, dl: float, dr: float, kappa: float) -> tuple[float, float]:
        f_l = math.hypot(1.0 - self.a * kappa, self.b * kappa)
        f_r = math.hypot(1.0 + self.a * kappa, self.b * kappa)
        gain = f_l + f_r
        return (dl + dr) / gain, (dr - dl) * gain / (4.0 * self.a)

    def add(self, dl: float, dr: float, trailing_kappa: float) -> tuple[float, float]:
        """Append one interval; returns (Δs, Δφ) to report for it."""
        self.left.append(self.left[-1] + dl)
        self.right.append(self.right[-1] + dr)
        self.mid.append(self.mid[-1] + 0.5 * abs(dl + dr))
        step = self._exact(dl, dr, trailing_kappa)
        self.provisional.append(step)
        self.prov_s += step[0]
        self.prov_phi += step[1]
        last = len(self.mid) - 1
        mid, left, right = self.mid, self.left, self.right
        while self.settled - self.base < last:
            i = self.settled - self.base + 1  # the interval from frame i-1 to frame i
            centre = 0.5 * (mid[i - 1] + mid[i])
            if mid[last] < centre + self.half:
                break
            lo = i - 1
            while lo > 0 and mid[lo] > centre - self.half:
                lo -= 1
            hi = i
            while hi < last and mid[hi] < centre + self.half:
                hi += 1
            kappa = _front_core_scalar(left[hi] - left[lo], right[hi] - right[lo], self.a,
                                       self.b)[2]
            ds, dphi = self._exact(left[i] - left[i - 1], right[i] - right[i - 1], kappa)
            self.settled_s += ds
            self.settled_phi += dphi
            p_s, p_phi = self.provisional.popleft()
            self.prov_s -= p_s
            self.prov_phi -= p_phi
            self.settled += 1
        if not self.provisional:
            self.prov_s = self.prov_phi = 0.0  # no rounding residue
        self._trim()
        new_s, new_phi = self.settled_s + self.prov_s, self.settled_phi + self.prov_phi
        out = (new_s - self.total_s, new_phi - self.total_phi)
        self.total_s, self.total_phi = new_s, new_phi
        return out

    def add_batch(self, dl: Array, dr: Array, trailing_kappa: Array) -> tuple[Array, Array]:
        """:meth:`add` for many intervals: the same (Δs, Δφ) to the last bit.

        Everything that does not depend on the order of floating-point additions is computed
        with numpy (cumulative travel, centred windows, κ and the exact increments); the running
        totals, whose rounding does, are replayed in that order in one tight loop.
        """
        a, b, half = self.a, self.b, self.half
        n = len(dl)
        first = len(self.mid)  # list index of the first new frame
        left = np.concatenate([self.left, np.cumsum(np.concatenate([[self.left[-1]], dl]))[1:]])
        right = np.concatenate([self.right,
                                np.cumsum(np.concatenate([[self.right[-1]], dr]))[1:]])
        mid = np.concatenate([self.mid, np.cumsum(
            np.concatenate([[self.mid[-1]], 0.5 * np.abs(dl + dr)]))[1:]])
        last = len(mid) - 1
        prov_s, prov_phi = _exact_steps(dl, dr, trailing_kappa, a, b)
        # the pending intervals (list indexes i, from frame i-1 to i) and where each settles
        i = np.arange(self.settled - self.base + 1, last + 1)
        centre = 0.5 * (mid[i - 1] + mid[i])
        reach = np.searchsorted(mid, centre + half, side="left")
        settle_at = np.maximum.accumulate(np.maximum(np.maximum(reach, i), first))
        done = settle_at <= last
        i_done = i[done]
        c_done = centre[done]
        lo = np.clip(np.searchsorted(mid, c_done - half, side="right") - 1, 0, i_done - 1)
        hi = np.minimum(np.maximum(reach[done], i_done), settle_at[done])
        kappa = _front_kappa(left[hi] - left[lo], right[hi] - right[lo], a, b)
        set_s, set_phi = _exact_steps(left[i_done] - left[i_done - 1],
                                      right[i_done] - right[i_done - 1], kappa, a, b)
        # the running sums of add(), in its order (their rounding is path dependent)
        n_old = len(self.provisional)
        pending_s = np.concatenate([[p[0] for p in self.provisional], prov_s])
        pending_phi = np.concatenate([[p[1] for p in self.provisional], prov_phi])
        settle_frame = settle_at[done] - first  # new frame (0..n-1) of each settling
        q = len(settle_frame)
        settled_by = np.cumsum(np.bincount(settle_frame, minlength=n))  # after each frame
        ss = np.cumsum(np.concatenate([[self.settled_s], set_s]))[settled_by]
        sp = np.cumsum(np.concatenate([[self.settled_phi], set_phi]))[settled_by]
        ps = _provisional_sums(pending_s, settle_frame, settled_by, n_old, self.prov_s)
        pp = _provisional_sums(pending_phi, settle_frame, settled_by, n_old, self.prov_phi)
        new_s, new_phi = ss + ps, sp + pp
        out_s = np.diff(new_s, prepend=self.total_s)
        out_phi = np.diff(new_phi, prepend=self.total_phi)
        if n:
            self.settled_s, self.settled_phi = float(ss[-1]), float(sp[-1])
            self.prov_s, self.prov_phi = float(ps[-1]), float(pp[-1])
            self.total_s, self.total_phi = float(new_s[-1]), float(new_phi[-1])
        self.provisional = deque(zip(pending_s[q:].tolist(), pending_phi[q:].tolist(),
                                     strict=True))
        self.settled += q
        self.left, self.right, self.mid = left.tolist(), right.tolist(), mid.tolist()
        self._trim()
        return out_s, out_phi

    def _trim(self) -> None:
        """Drop frames no window can reach any more (keeps memory bounded on long drives)."""
        keep_from = self.settled - self.base
        reach = self.mid[keep_from] - self.half
        # mid never decreases: the frames at or before ``reach`` are a prefix (bisect, not scan)
        cut = bisect.bisect_right(self.mid, reach, 1, max(keep_from, 1)) - 1
        if cut > 256:
            del self.left[:cut], self.right[:cut], self.mid[:cut]
            self.base += cut


class DifferentialOdometer:
    """Wheel pulse frames -> odometry steps, with the profile's axle, geometry and scales.

    Front (steered) wheels use the exact formulas in their linear form (:func:`wheel_gains`)
    with κ from the exact formula over ``curvature_window_m`` of travel, first trailing, then
    centred once the car is past (:class:`_FrontSettler`; a step may so correct earlier ones
    slightly). Why not per frame as the dissertation writes them: at 50 Hz a frame holds ~8
    pulses, so a one-pulse left/right difference already means R ≈ 11 m, and the formulas'
    nonlinearity turns that quantisation into a systematic heading gain (metres of drift per
    lap). Linear in the pulses, quantisation errors telescope instead; on arcs of constant
    curvature both forms are identical.

    ``wheel_scale`` multiplies each wheel's nominal metres per pulse (calibrated tyre size; the
    seed's car had 1 % left/right difference). Standstill: no pulse on either wheel for at least
    ``standstill_s`` (inductive sensors give no pulses below ~0.5–1.3 m/s, so a slow roll can
    look like a stop; Czommer 2000 §4.1).
    """

    def __init__(self, profile: VehicleProfile, *, wheel_scale: dict[str, float] | None = None,
                 sigma_wheel: float | None = None, standstill_s: float = 0.3,
                 curvature_window_m: float = 1.0) -> None:
        geo = profile.geometry
        self.front = geo.instrumented_axle == "front"
        side = "front" if self.front else "rear"
        self.left_wheel, self.right_wheel = f"{side}_left", f"{side}_right"
        self.a, self.b = geo.half_track_m, geo.wheelbase_m
        scale = wheel_scale or {}
        self.metres_per_pulse = {w: scale.get(w, 1.0) / geo.pulses_per_metre
                                 for w in (self.left_wheel, self.right_wheel)}
        self.sigma_wheel = sigma_wheel if sigma_wheel is not None else 1.0 / geo.pulses_per_metre
        modulus = profile.can.wheel_pulses.counter_modulus if (
            profile.can and profile.can.wheel_pulses) else 1 << 16
        self.unwrapper = PulseUnwrapper(modulus)
        self.standstill_ns = int(standstill_s * 1e9)
        self.window_m = curvature_window_m
        self._window: deque[tuple[float, float]] = deque()
        self._window_sum = [0.0, 0.0]
        self._settler = _FrontSettler(self.a, self.b, curvature_window_m)
        self._last_t: int | None = None
        self._last_motion_t: int | None = None

    def increments(self, ds_left: ArrayLike, ds_right: ArrayLike) -> Increments:
        """The dissertation's per-interval formulas for this profile's axle."""
        if self.front:
            return front_axle_increments(ds_left, ds_right, self.a, self.b, self.sigma_wheel)
        return rear_axle_increments(ds_left, ds_right, self.a, self.sigma_wheel)

    def _window_kappa(self, ds_l: float, ds_r: float) -> float:
        self._window.append((ds_l, ds_r))
        self._window_sum[0] += ds_l
        self._window_sum[1] += ds_r
        while len(self._window) > 1:
            old_l, old_r = self._window[0]
            rest = abs(self._window_sum[0] - old_l + self._window_sum[1] - old_r) / 2
            if rest < self.window_m:
                break
            self._window.popleft()
            self._window_sum[0] -= old_l
            self._window_sum[1] -= old_r
        sl, sr = self._window_sum
        return _front_core_scalar(sl, sr, self.a, self.b)[2]

    def update(self, pulses: WheelPulses) -> OdometryStep | None:
        """The step ending at this frame (``None`` for the first frame)."""
        steps = self.unwrapper.update(pulses.counts, pulses.directions)
        t = pulses.t_ns
        last_t, self._last_t = self._last_t, t
        if last_t is None:
            self._last_motion_t = t
            return None
        ds_l = steps.get(self.left_wheel, 0) * self.metres_per_pulse[self.left_wheel]
        ds_r = steps.get(self.right_wheel, 0) * self.metres_per_pulse[self.right_wheel]
        moving = ds_l != 0.0 or ds_r != 0.0
        sigma_ds, sigma_dphi, sigma_kappa = self._sigmas(ds_l, ds_r)
        if self.front:
            kappa = self._window_kappa(ds_l, ds_r) if moving else 0.0
            ds, dphi = self._settler.add(ds_l, ds_r, kappa)
        else:
            ds, dphi = 0.5 * (ds_l + ds_r), (ds_r - ds_l) / (2 * self.a)
            kappa = (ds_r - ds_l) / (self.a * (ds_l + ds_r)) if ds_l + ds_r else 0.0
        if moving:
            self._last_motion_t = t
        standstill = not moving and t - (self._last_motion_t or t) >= self.standstill_ns
        dirs = [pulses.directions.get(w) for w in (self.left_wheel, self.right_wheel)]
        direction = (REVERSE if REVERSE in dirs else FORWARD if moving else 0)
        return OdometryStep(t, (t - last_t) * 1e-9, ds, dphi, kappa, sigma_ds, sigma_dphi,
                            sigma_kappa, standstill, direction)

    def update_batch(self, t_ns: NDArray[np.int64], counts: dict[str, NDArray[np.int64]],
                     directions: dict[str, NDArray[np.int64]]
                     ) -> tuple[int, NDArray[np.int64], Array, Array, Array]:
        """:meth:`update` for many frames (the matcher's file path): ``(first, t_ns, dt_s, ds,
        dphi)`` of the steps ending at frames ``first..`` (``first`` 1 when the batch begins
        the drive), bit-identical to calling :meth:`update` frame by frame. The state moves on
        the same way, so per-frame and batch calls can be mixed; σ's, standstill and
        direction are not computed (the matcher takes Δs, Δφ and Δt).
        """
        n = len(t_ns)
        uw = self.unwrapper
        steps: dict[str, NDArray[np.int64]] = {}
        for wheel, raw in counts.items():
            if not n:
                break
            last = uw._last.get(wheel)
            if last is None:
                uw.totals[wheel] = 0
                last = int(raw[0])
            step = np.diff(raw, prepend=last) % uw.modulus
            uw.ambiguous += int(np.count_nonzero(step > uw.modulus // 2))
            direction = directions.get(wheel)
            if direction is not None:
                step = np.where(direction == REVERSE, -step, step)
            uw.totals[wheel] += int(step.sum())
            uw._last[wheel] = int(raw[-1])
            steps[wheel] = step
        first = 0
        if n and self._last_t is None:
            first = 1
            self._last_motion_t = int(t_ns[0])
            self._last_t = int(t_ns[0])
        t = t_ns[first:]
        if not len(t):
            empty = np.zeros(0)
            return first, t, empty, empty, empty
        dt = np.diff(t, prepend=self._last_t) * 1e-9
        zero = np.zeros(n, np.int64)
        ds_l = steps.get(self.left_wheel, zero)[first:] * self.metres_per_pulse[self.left_wheel]
        ds_r = steps.get(self.right_wheel, zero)[first:] * self.metres_per_pulse[self.right_wheel]
        moving = (ds_l != 0.0) | (ds_r != 0.0)
        if self.front:
            kappa = np.zeros(len(t))
            kappa[moving] = self._window_kappas(ds_l[moving], ds_r[moving])
            ds, dphi = self._settler.add_batch(ds_l, ds_r, kappa)
        else:
            ds, dphi = 0.5 * (ds_l + ds_r), (ds_r - ds_l) / (2 * self.a)
        self._last_t = int(t[-1])
        if moving.any():
            self._last_motion_t = int(t[np.flatnonzero(moving)[-1]])
        return first, t, dt, ds, dphi

    def _window_kappas(self, ds_l: Array, ds_r: Array) -> Array:
        """:meth:`_window_kappa` for many moving intervals: the window's running sums replayed
        in their order (rounding is path dependent) by ``_odometer.c`` (or
        :func:`_window_sums_python` where it is not built), κ of each window with numpy."""
        kept = len(self._window)
        lefts = np.concatenate([[w[0] for w in self._window], ds_l])
        rights = np.concatenate([[w[1] for w in self._window], ds_r])
        sums_l, sums_r = np.empty(len(ds_l)), np.empty(len(ds_l))
        replay = window_sums if window_sums is not None else _window_sums_python
        limit = 2.0 * self.window_m  # |rest|/2 < w  <=>  |rest| < 2w: both halvings exact
        head, sl, sr = replay(lefts, rights, kept, *self._window_sum, limit, sums_l, sums_r)
        self._window = deque(zip(lefts[head:].tolist(), rights[head:].tolist(), strict=True))
        self._window_sum = [sl, sr]
        return _front_kappa(sums_l, sums_r, self.a, self.b)

    def _sigmas(self, ds_l: float, ds_r: float) -> tuple[float, float, float]:
        """σ of Δs, Δφ, κ of one interval (the formulas of :meth:`increments`, in floats)."""
        sig = self.sigma_wheel
        a = self.a
        if not self.front:
            total = ds_l + ds_r
            s_k = 2.0 * math.hypot(ds_l, ds_r) / (a * total * total) * sig if total else math.inf
            return math.sqrt(2.0) / 2.0 * sig, math.sqrt(2.0) / (2.0 * a) * sig, s_k
        h = 1e-6
        grads = []
        for dl, dr in ((h, 0.0), (0.0, h)):
            plus = _front_core_scalar(ds_l + dl, ds_r + dr, a, self.b)
            minus = _front_core_scalar(ds_l - dl, ds_r - dr, a, self.b)
            grads.append([(p - m) / (2 * h) for p, m in zip(plus, minus, strict=True)])
        out = [math.hypot(grads[0][k], grads[1][k]) * sig for k in range(3)]
        if (ds_l == 0.0 and ds_r == 0.0) or abs(ds_l + ds_r) < 2e-9:
            out[2] = math.inf
        return out[0], out[1], out[2]


def odometry_from_travel(travel_left: ArrayLike, travel_right: ArrayLike, half_track: float,
                         wheelbase: float, *, front: bool = True, window_m: float = 2.0
                         ) -> tuple[Array, Array, Array]:
    """Offline odometry of a whole drive: (Δs, Δφ, κ) per interval from cumulative wheel travel.

    The exact formulas in their linear form (:func:`wheel_gains`) with κ from the exact formula
    over a window of ``window_m`` *centred* on each interval, so neither the quantisation of the
    counts (a per-interval κ is biased) nor a trailing window's lag (in curve entries and exits)
    distorts the heading. Vectorised; the online :class:`DifferentialOdometer` can only look back.
    """
    left = np.asarray(travel_left, dtype=float)
    right = np.asarray(travel_right, dtype=float)
    dl, dr = np.diff(left), np.diff(right)
    if not front:
        inc = rear_axle_increments(dl, dr, half_track, 0.0)
        return inc.ds, inc.dphi, inc.kappa
    mid = 0.5 * (np.abs(left) + np.abs(right))  # distance driven, monotonic
    centre = 0.5 * (mid[:-1] + mid[1:])
    lo = np.clip(np.searchsorted(mid, centre - window_m / 2, side="right") - 1, 0, len(mid) - 1)
    hi = np.clip(np.searchsorted(mid, centre + window_m / 2, side="left"), 0, len(mid) - 1)
    hi = np.maximum(hi, np.arange(1, len(mid)))
    lo = np.minimum(lo, np.arange(len(mid) - 1))
    kappa = _front_core(left[hi] - left[lo], right[hi] - right[lo], half_track, wheelbase)[2]
    f_l, f_r = wheel_gains(kappa, half_track, wheelbase)
    gain = f_l + f_r
    return (dl + dr) / gain, (dr - dl) * gain / (4.0 * half_track), kappa


# --------------------------------------------------------------------------- dead reckoning


def dead_reckon(ds: ArrayLike, dphi: ArrayLike, x0: float = 0.0, y0: float = 0.0,
                phi0: float = 0.0, *, exact_chord: bool = True) -> tuple[Array, Array, Array]:
    """Positions and headings with chord headings (Czommer 2000 §5.3).

    x_j = x_0 + Σ c_i cos((φ_{i−1}+φ_i)/2), y likewise with sin, φ_i = φ_0 + Σ Δφ. The chord
    of a circular arc points along the mean of its end headings; with ``exact_chord`` its length
    is the arc's chord 2 sin(Δφ/2)/Δφ · s_i (the dissertation uses s_i, which over-estimates by
    Δφ²/24: negligible at 50 Hz, kept optional for comparison). Returns arrays of len(ds)+1
    starting with the initial pose.
    """
    ds = np.asarray(ds, dtype=float)
    dphi = np.asarray(dphi, dtype=float)
    phi = phi0 + np.concatenate([[0.0], np.cumsum(dphi)])
    mid = 0.5 * (phi[:-1] + phi[1:])
    chord = ds * np.sinc(dphi / (2.0 * np.pi)) if exact_chord else ds
    x = x0 + np.concatenate([[0.0], np.cumsum(chord * np.cos(mid))])
    y = y0 + np.concatenate([[0.0], np.cumsum(chord * np.sin(mid))])
    return x, y, phi
