"""Differential odometry from wheel pulse counters (Czommer 2000 §4.1–4.2) and dead reckoning
(§5.1, §8.2).

Sign convention everywhere in trasse: headings are mathematical (x east, y north, counter-
clockwise positive), so Δφ > 0 and κ > 0 in a *left* curve, matching the yaw-rate convention of
:mod:`vehicle.can_mapping`. The dissertation counts Δφ positive to the right (Δs_L > Δs_R); the
formulas below are its formulas with that one sign flipped.

* :func:`axle_step` / :func:`axle_steps` — one interval's (Δs, Δφ, κ) of the rear-axle centre
  from the two wheels' travel: the literature formulas for rear wheels (L646–656),
  Δs = (Δs_L+Δs_R)/2, Δφ = (Δs_R−Δs_L)/(2a), κ = (Δs_R−Δs_L)/(a(Δs_L+Δs_R)), and the exact ones
  for steered front wheels (L672–678) in a form that stays stable at Δs_L ≈ Δs_R. The rear
  formulas are the front ones' linearisation and differ by up to ~3° / 12 % in Δφ in city
  curves (L690).
* :func:`rear_axle_increments`, :func:`front_axle_increments` — the same with their σ.
* :class:`PulseUnwrapper` — wrapped CAN counters to signed running counts (direction bits).
* :class:`DifferentialOdometer` — decoded :class:`~vehicle.can_mapping.WheelPulses` to
  :class:`OdometryStep` (per-wheel scale, the profile's axle, standstill detection).
* :func:`dead_reckon` — coordinates with chord headings, x_j = x_0 + Σ s_i cos((φ_{i−1}+φ_i)/2);
  :func:`dead_reckoning` the GNSS gate's running form of the same loop.

The front-wheel formulas and the dead reckoning exist once, in C (``vehicle/_odometer.c``: why
by hand is at its top); this module wraps them. ``tests/oracles/`` states the same arithmetic
in plain Python, and the tests check the C against it and against worked examples.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vehicle._odometer import (  # built by pip install (pyproject.toml: ext-modules)
    curvature,
    curvatures,
    dead_reckoning,
    exact_step,
    exact_steps,
    track,
    window_sums,
)
from vehicle.can_mapping import FORWARD, REVERSE, WheelPulses
from vehicle.profile import VehicleProfile

__all__ = [
    "DifferentialOdometer",
    "Increments",
    "OdometryStep",
    "PulseUnwrapper",
    "axle_step",
    "axle_steps",
    "dead_reckon",
    "dead_reckoning",
    "front_axle_increments",
    "odometry_from_travel",
    "rear_axle_increments",
    "unwrap_counts",
    "wheel_gains",
]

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


def axle_step(ds_left: float, ds_right: float, half_track: float, wheelbase: float = 0.0
              ) -> tuple[float, float, float]:
    """(Δs, Δφ, κ) of the rear-axle centre over one interval from the two wheels' signed travel
    (Czommer 2000 §4.2): ``wheelbase`` 0 for rear wheels (L646–656), the exact steered-front
    formulas otherwise (L672–678: ``_odometer.c`` has them written out). Reversing runs the
    same arc backwards: κ keeps its sign, Δs and Δφ change theirs; a still interval is 0."""
    if wheelbase > 0.0:
        kappa = curvature(ds_left, ds_right, half_track, wheelbase)
        ds, dphi = exact_step(ds_left, ds_right, kappa, half_track, wheelbase)
        return ds, dphi, kappa
    total = ds_left + ds_right
    kappa = (ds_right - ds_left) / (half_track * total) if total else 0.0
    return 0.5 * total, (ds_right - ds_left) / (2.0 * half_track), kappa


def axle_steps(ds_left: ArrayLike, ds_right: ArrayLike, half_track: float,
               wheelbase: float = 0.0) -> tuple[Array, Array, Array]:
    """:func:`axle_step` for arrays of intervals, the same floats element by element."""
    left = np.ascontiguousarray(ds_left, dtype=float)
    right = np.ascontiguousarray(ds_right, dtype=float)
    if wheelbase > 0.0:
        kappa = _curvatures(left, right, half_track, wheelbase)
        ds, dphi = _exact_steps(left, right, kappa, half_track, wheelbase)
        return ds, dphi, kappa
    total = left + right
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(total != 0.0, (right - left) / (half_track * total), 0.0)
    return 0.5 * total, (right - left) / (2.0 * half_track), kappa


def rear_axle_increments(ds_left: ArrayLike, ds_right: ArrayLike, half_track: float,
                         sigma_wheel: float) -> Increments:
    """Rear-wheel differential odometer (Czommer 2000 §4.2, L646–656) with its σ.

    ``sigma_wheel`` (σ_i) is the σ of one wheel's path increment, equal for both wheels and
    uncorrelated; the dissertation takes the resolution (1/A).
    """
    left = np.asarray(ds_left, dtype=float)
    right = np.asarray(ds_right, dtype=float)
    a = half_track
    ds, dphi, kappa = axle_steps(left, right, a)
    total = left + right
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma_kappa = np.where(total != 0.0,
                               2.0 * np.sqrt(left**2 + right**2) / (a * total**2) * sigma_wheel,
                               np.inf)
    return Increments(ds, dphi, kappa,
                      np.full_like(ds, np.sqrt(2.0) / 2.0 * sigma_wheel),
                      np.full_like(ds, np.sqrt(2.0) / (2.0 * a) * sigma_wheel),
                      sigma_kappa)


def _curvatures(left: Array, right: Array, a: float, b: float) -> Array:
    """κ of the exact front-wheel formulas for arrays (``_odometer.c``'s ``curvatures``)."""
    out = np.empty(len(left))
    curvatures(np.ascontiguousarray(left, dtype=float),
               np.ascontiguousarray(right, dtype=float), a, b, out)
    return out


def _exact_steps(dl: Array, dr: Array, kappa: Array, a: float, b: float
                 ) -> tuple[Array, Array]:
    """The exact front-wheel (Δs, Δφ) for given κ, arrays (``_odometer.c``'s ``exact_steps``:
    CPython's ``math.hypot``, not ``np.hypot``, which differs in the last bit)."""
    out_s, out_phi = np.empty(len(dl)), np.empty(len(dl))
    exact_steps(np.ascontiguousarray(dl, dtype=float), np.ascontiguousarray(dr, dtype=float),
                np.ascontiguousarray(kappa, dtype=float), a, b, out_s, out_phi)
    return out_s, out_phi


def front_axle_increments(ds_left: ArrayLike, ds_right: ArrayLike, half_track: float,
                          wheelbase: float, sigma_wheel: float) -> Increments:
    """Steered front-wheel differential odometer (Czommer 2000 §4.2, L672–678) with its σ.

    Δs, Δφ and κ refer to the centre of the rear axle, whose radius is R_h. The σ's come from
    first-order propagation of σ_i through the exact formulas with a numerical Jacobian (the
    dissertation plots them instead of writing out the "recht lange Terme", Fig. 4-7/4-8).
    """
    left = np.asarray(ds_left, dtype=float)
    right = np.asarray(ds_right, dtype=float)
    ds, dphi, kappa = axle_steps(left, right, half_track, wheelbase)
    h = 1e-6
    grads = []
    for dl, dr in ((h, 0.0), (0.0, h)):
        plus = axle_steps(left + dl, right + dr, half_track, wheelbase)
        minus = axle_steps(left - dl, right - dr, half_track, wheelbase)
        grads.append([(p - m) / (2 * h) for p, m in zip(plus, minus, strict=True)])
    sig = [np.hypot(grads[0][k], grads[1][k]) * sigma_wheel for k in range(3)]
    moving = (left != 0.0) | (right != 0.0)
    sig[2] = np.where(moving & (np.abs(ds) > 1e-9), sig[2], np.inf)
    return Increments(ds, dphi, kappa, sig[0], sig[1], sig[2])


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
    """Distance and heading change of the rear-axle centre since the previous wheel frame: the
    odometer's output and the matcher's input (fields in the order the matcher's column path
    fills them, ``matcher.online.inputs``)."""

    t_ns: int  # host time of the frame that ends the interval
    ds_m: float  # signed: negative when reversing
    dphi_rad: float  # positive = left (counter-clockwise)
    dt_s: float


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

    def add(self, dl: float, dr: float, trailing_kappa: float) -> tuple[float, float]:
        """Append one interval; returns (Δs, Δφ) to report for it."""
        self.left.append(self.left[-1] + dl)
        self.right.append(self.right[-1] + dr)
        self.mid.append(self.mid[-1] + 0.5 * abs(dl + dr))
        step = exact_step(dl, dr, trailing_kappa, self.a, self.b)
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
            kappa = curvature(left[hi] - left[lo], right[hi] - right[lo], self.a, self.b)
            ds, dphi = exact_step(left[i] - left[i - 1], right[i] - right[i - 1], kappa,
                                  self.a, self.b)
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
        kappa = _curvatures(left[hi] - left[lo], right[hi] - right[lo], a, b)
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
    seed's car had 1 % left/right difference). :attr:`standstill` after a step: no pulse on
    either wheel for at least ``standstill_s`` (inductive sensors give no pulses below
    ~0.5–1.3 m/s, so a slow roll can look like a stop; Czommer 2000 §4.1); :attr:`direction`:
    +1 forward, -1 reverse, 0 standing, from the direction bits. The σ's of the increments
    are :meth:`increments`'.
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
        self.standstill = False  # of the last step (see the class)
        self.direction = 0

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
        return curvature(sl, sr, self.a, self.b)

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
        if self.front:
            kappa = self._window_kappa(ds_l, ds_r) if moving else 0.0
            ds, dphi = self._settler.add(ds_l, ds_r, kappa)
        else:
            ds, dphi, _kappa = axle_step(ds_l, ds_r, self.a)
        if moving:
            self._last_motion_t = t
        self._moved(moving, t, [pulses.directions.get(w)
                                for w in (self.left_wheel, self.right_wheel)])
        return OdometryStep(t, ds, dphi, (t - last_t) * 1e-9)

    def _moved(self, moving: bool, t: int, directions: list[int | None]) -> None:
        """:attr:`standstill` and :attr:`direction` after the step ending at host time t."""
        self.standstill = not moving and t - (self._last_motion_t or t) >= self.standstill_ns
        self.direction = REVERSE if REVERSE in directions else FORWARD if moving else 0

    def update_batch(self, t_ns: NDArray[np.int64], counts: dict[str, NDArray[np.int64]],
                     directions: dict[str, NDArray[np.int64]]
                     ) -> tuple[int, NDArray[np.int64], Array, Array, Array]:
        """:meth:`update` for many frames (the matcher's file path): ``(first, t_ns, dt_s, ds,
        dphi)`` of the steps ending at frames ``first..`` (``first`` 1 when the batch begins
        the drive), bit-identical to calling :meth:`update` frame by frame. The state moves on
        the same way (:attr:`standstill` and :attr:`direction` those after the last step), so
        per-frame and batch calls can be mixed.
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
            ds, dphi, _kappa = axle_steps(ds_l, ds_r, self.a)
        self._last_t = int(t[-1])
        if moving.any():
            self._last_motion_t = int(t[np.flatnonzero(moving)[-1]])
        last_dirs = [directions.get(w) for w in (self.left_wheel, self.right_wheel)]
        self._moved(bool(moving[-1]), self._last_t,
                    [None if d is None else int(d[-1]) for d in last_dirs])
        return first, t, dt, ds, dphi

    def _window_kappas(self, ds_l: Array, ds_r: Array) -> Array:
        """:meth:`_window_kappa` for many moving intervals: the window's running sums replayed
        in their order (rounding is path dependent) and κ of each window, by ``_odometer.c``."""
        kept = len(self._window)
        lefts = np.concatenate([[w[0] for w in self._window], ds_l])
        rights = np.concatenate([[w[1] for w in self._window], ds_r])
        sums_l, sums_r = np.empty(len(ds_l)), np.empty(len(ds_l))
        limit = 2.0 * self.window_m  # |rest|/2 < w  <=>  |rest| < 2w: both halvings exact
        head, sl, sr = window_sums(lefts, rights, kept, *self._window_sum, limit, sums_l,
                                   sums_r)
        self._window = deque(zip(lefts[head:].tolist(), rights[head:].tolist(), strict=True))
        self._window_sum = [sl, sr]
        return _curvatures(sums_l, sums_r, self.a, self.b)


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
    kappa = _curvatures(left[hi] - left[lo], right[hi] - right[lo], half_track, wheelbase)
    ds, dphi = _exact_steps(dl, dr, kappa, half_track, wheelbase)
    return ds, dphi, kappa


# --------------------------------------------------------------------------- dead reckoning


def dead_reckon(ds: ArrayLike, dphi: ArrayLike, x0: float = 0.0, y0: float = 0.0,
                phi0: float = 0.0, *, exact_chord: bool = True) -> tuple[Array, Array, Array]:
    """Positions and headings with chord headings (Czommer 2000 §5.1, §8.2).

    x_j = x_0 + Σ c_i cos((φ_{i−1}+φ_i)/2), y likewise with sin, φ_i = φ_0 + Σ Δφ. The chord
    of a circular arc points along the mean of its end headings; with ``exact_chord`` its length
    is the arc's chord 2 sin(Δφ/2)/Δφ · s_i (the dissertation uses s_i, which over-estimates by
    Δφ²/24: negligible at 50 Hz, kept optional for comparison). Returns arrays of len(ds)+1
    starting with the initial pose. The loop is ``_odometer.c``'s ``track``, the one the GNSS
    gate runs step by step (:func:`dead_reckoning`).
    """
    ds = np.ascontiguousarray(ds, dtype=float)
    dphi = np.ascontiguousarray(dphi, dtype=float)
    chord = ds * np.sinc(dphi / (2.0 * np.pi)) if exact_chord else ds
    x, y, phi = np.empty(len(ds) + 1), np.empty(len(ds) + 1), np.empty(len(ds) + 1)
    track(chord, dphi, float(x0), float(y0), float(phi0), x, y, phi)
    return x, y, phi
