"""Online calibration of the car's own sensors from the decided profile fits (§6.1) and at
standstill (§8.2.3).

Why: without GNSS nothing but the map tells the odometer's scale and the gyro's bias, and
the profile fit already measures both. Its model f1(x) = a·f2(m·x − u) + b (§6.1) compares
the measured profile, on measured arclength x, with the route's: where the road is known
(the fit decided, §8.4.3)

* the arclength scale m is the map's metres per measured metre, so the wheel distance's
  scale error left in the measured arclength (tyre size and pressure: percents; §8.2.3
  calibrates the same scale from accepted GNSS increments, here it is the only source);
* the curvature image's offset b is the measured heading's drift per metre. For the wheels'
  heading (a left/right wheel scale difference) it is a drift per metre
  (:class:`~matcher.online.turn_drift.TurnDrift`); for a gyro it is the bias per second
  over the speed, b = β/v, so the windows driven at varying speeds each give β = b·v. Once β
  is known the gyro's heading can be corrected and the heading image used before the first
  standstill; a standstill (ZUPT, §8.2.3) measures β directly and takes precedence.

Each estimate is a scalar Kalman filter with a random walk and an innovation gate (the
plausibility test: an m or β far outside what the sensors can have is a wrong fit, not a
calibration). Consecutive fits share most of their window (one epoch every ``dr_epoch_m`` of a
``window_m`` window), so each observation's variance is multiplied by the number of fits
that overlap it: the estimate gains the information of one window per window driven, not of
thirty. The fit's m carries its prior (1 ± ``scale_sigma``, :func:`fit_profile`): the prior is
taken out again (its information subtracted from the fit's) so the estimate does not pull
itself towards the scale it already applies.

The car rounds the junction corners the map's polygon turns sharply, so on the driven
arclength the map is metres longer through every turn (and the lane's mitre makes right turns
shorter, left ones longer): the engine's fit takes that up in m and b. The observations are
therefore taken from a second fit of the best route on the window with its corners squared to
the map's centreline polygon (:func:`~matcher.online.corners.square_corners`,
``calib_square_corners``), once every ``calib_fit_every_m`` of travel.

No library does these few scalar recursions; they are a dozen lines each.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matcher.online.alternatives import Alternative
    from matcher.online.fitting import Fitting, _ProfileResult
    from matcher.online.state import EngineState

__all__ = ["Calibration", "ScalarEstimate"]


class ScalarEstimate:
    """A random-walk Kalman filter of one quantity, observed directly (H = 1)."""

    __slots__ = ("_at", "samples", "value", "variance")

    def __init__(self, value: float, sigma: float) -> None:
        self.value = value
        self.variance = sigma * sigma
        self.samples = 0
        self._at: float | None = None  # abscissa (metres or seconds) of the last update

    @property
    def sigma(self) -> float:
        """σ of :attr:`value`."""
        return math.sqrt(self.variance)

    def observe(self, z: float, sigma: float, at: float, walk: float,
                gate_sigmas: float) -> bool:
        """One observation ``z`` (σ ``sigma``) at abscissa ``at``; the variance grows by
        ``walk`` per unit of abscissa since the last one. An innovation beyond
        ``gate_sigmas`` σ is refused (the prediction stands). True when taken."""
        var = self.variance
        if self._at is not None:
            var += walk * max(at - self._at, 0.0)
        self._at = at
        nu = z - self.value
        s = var + sigma * sigma
        if nu * nu > gate_sigmas * gate_sigmas * s:
            self.variance = var
            return False
        k = var / s
        self.value += k * nu
        self.variance = (1.0 - k) * var
        self.samples += 1
        return True


class Calibration:
    """The odometer scale and the gyro bias learnt from the decided fits; the wheels'
    heading drift per metre is the gate's (:class:`~matcher.online.turn_drift.TurnDrift`),
    fed from here without GNSS."""

    def __init__(self, state: EngineState) -> None:
        self._tuning = state._tuning
        self.scale = ScalarEstimate(1.0, self._tuning.calib_scale_prior)
        self.bias = ScalarEstimate(0.0, self._tuning.calib_bias_prior_rad_s)
        self._scale_at: float | None = None  # measured arclength of the last scale taken
        self._bias_at: float | None = None  # ... and of the last bias taken
        self._fit_at: float | None = None  # ... and of the last calibration fit made
        #: the fits' bias as it stands in the standstill sums (Σ Δφ, Σ Δt; see :meth:`_apply`)
        self._injected = (0.0, 0.0)

    @property
    def scale_known(self) -> bool:
        """True once the fits have fixed the odometer scale (it is then applied)."""
        return self.scale.samples > 0 and \
            self.scale.sigma <= self._tuning.calib_scale_known_sigma

    def learn(self, st: EngineState, prof: _ProfileResult | None, method: str,
              best: Alternative | None = None, fitting: Fitting | None = None) -> None:
        """Dead reckoning only, the road known: the best hypothesis's fit ``prof`` (made by
        ``method``) as one observation of each calibration. Only a fit made at this epoch,
        converged and plausible (a carried one belongs to the calibration of its own
        epoch).

        With ``calib_square_corners`` (and ``best``, ``fitting`` given) the observation is
        the fit of ``best`` on the window with its junction corners squared to the map's
        centreline polygon instead (:meth:`Fitting.calibration_fit`): on the driven
        arclength the car's rounded corners (shorter than the polygon) and its lane's
        mitres (right turns shorter, left longer) enter m with the odometer's scale, and b
        with the heading's drift. Made once every ``calib_fit_every_m`` of travel (the
        observations of one window are correlated anyway, :meth:`_overlap`)."""
        on = self._tuning.calib_enabled
        if on:
            self._take_back_if_stood(st)
        if prof is None or not prof.plausible or not prof.converged or \
                prof.at_s != st._s_meas:
            return
        calib = prof
        if self._tuning.calib_square_corners and best is not None and fitting is not None:
            if self._fit_at is not None and \
                    st._s_meas - self._fit_at < self._tuning.calib_fit_every_m:
                calib = None
            else:
                self._fit_at = st._s_meas
                calib = fitting.calibration_fit(best, method)
                if calib is None or not calib.plausible or not calib.converged:
                    calib = None
        if method == "curvature":
            self._learn_drift(st, prof)
            if on and calib is not None:
                self._learn_bias(st, calib)
        if on and calib is not None and method in self._tuning.calib_scale_methods:
            self._learn_scale(st, calib)

    # ------------------------------------------------------------------ the heading's drift

    def _learn_drift(self, st: EngineState, prof: _ProfileResult) -> None:
        """The wheels' heading (no gyro): the curvature image's offset b (§6.1,
        f1 = a·f2 + b) is the drift per metre left in the measured heading; plus the drift
        already taken out of it, one observation of the wheels' drift (a left/right wheel
        scale difference)."""
        # (the curvature image is the method whenever the heading has no gyro: unless forced)
        if st._yaw_t is not None or st.config.method == "heading" or \
                not math.isfinite(prof.offset_sigma) or prof.offset_sigma <= 0.0:
            return
        gate = st.gate
        gate.drift.observe(st.heading_drift_per_m + prof.offset, prof.offset_sigma,
                           gate.wheel_distance, gate.config.drift_walk,
                           gate.config.drift_gate_sigmas)

    # ------------------------------------------------------------------ the gyro's bias

    def _learn_bias(self, st: EngineState, prof: _ProfileResult) -> None:
        """A gyro's heading whose bias no standstill has measured: b·v̄ is the bias per
        second left in the window's heading (v̄ its distance over its time), plus the bias
        already taken out of it."""
        if st._yaw_t is None or self._stood(st) or \
                not math.isfinite(prof.offset_sigma) or prof.offset_sigma <= 0.0:
            return
        speed = self._window_speed(st)
        if speed < st._tuning.calib_bias_min_speed:
            return  # slow and stop-and-go windows: their heading has steps, not an offset
        applied = st.yaw_bias_rad_s or 0.0
        overlap = self._overlap(st, self._bias_at)
        if self.bias.observe(applied + prof.offset * speed,
                             prof.offset_sigma * speed * math.sqrt(overlap),
                             float(st._samples.t_s[-1]),
                             st._tuning.calib_bias_walk, st._tuning.calib_gate_sigmas):
            self._bias_at = st._s_meas
        self._apply_bias(st)

    def _stood(self, st: EngineState) -> bool:
        """Whether standstill alone (the fits' share taken out) has measured the bias."""
        return st._bias_den - self._injected[1] >= st._tuning.min_still_s

    def _take_back_if_stood(self, st: EngineState) -> None:
        """Standstill takes precedence: once it alone has measured the bias, the fits'
        estimate leaves the standstill sums (until then the two combine, the fits' as
        ``min_still_s`` seconds of standstill)."""
        num, den = self._injected
        if den and self._stood(st):
            st._bias_num -= num
            st._bias_den -= den
            self._injected = (0.0, 0.0)

    def _apply_bias(self, st: EngineState) -> None:
        """The fits' bias, once known to ``calib_bias_known_sigma``, enters the standstill
        sums as ``min_still_s`` seconds of standstill at its value: the engine's one bias
        (:attr:`EngineState.yaw_bias_rad_s`, removed from the heading by the dead reckoning,
        the profile, the turn test and the similarity alike) is then known, and a later
        standstill combines with it until it has measured the bias alone."""
        if self.bias.samples == 0 or self.bias.sigma > st._tuning.calib_bias_known_sigma or \
                self._stood(st):
            return
        den = st._tuning.min_still_s
        num = self.bias.value * den
        old_num, old_den = self._injected
        st._bias_num += num - old_num
        st._bias_den += den - old_den
        self._injected = (num, den)

    # ------------------------------------------------------------------ the odometer scale

    def _learn_scale(self, st: EngineState, prof: _ProfileResult) -> None:
        """The fit's arclength scale m, its prior taken out, times the scale applied to the
        wheel distance now: one observation of the odometer's scale. Applied to the wheel
        distance (the gate's ``wheel_scale``, which every step's distance is multiplied by)
        once known to ``calib_scale_known_sigma``, unless accepted GNSS increments have
        calibrated it (§8.2.3: they measure it directly)."""
        gate = st.gate
        if gate.scale_calibrated or not math.isfinite(prof.scale_sigma) or \
                prof.scale_sigma <= 0.0:
            return
        prior = st._tuning.uncalibrated_scale_sigma  # the fit's prior on m (no GNSS scale)
        info = 1.0 / prof.scale_sigma ** 2 - 1.0 / prior ** 2
        if info <= 0.0:
            return  # the window says nothing about m beyond its prior
        m = (prof.scale / prof.scale_sigma ** 2 - 1.0 / prior ** 2) / info
        sigma = math.sqrt(1.0 / info)
        if sigma > st._tuning.calib_scale_max_sigma or \
                abs(m - 1.0) > st._max_scale_error or \
                self._window_speed(st) < st._tuning.calib_scale_min_speed:
            return  # a loose or implausible m (§8.4.3), or a slow (turning) window
        # neighbouring fit residuals are correlated over the smoothing window, as for b
        # (and the window's m scatters by its corners, lane and map: the floor)
        inflation = math.sqrt(2 * st.config.half_window_m / st.config.profile_step_m)
        sigma = max(sigma * inflation, st._tuning.calib_scale_sigma_floor)
        overlap = self._overlap(st, self._scale_at)
        applied = gate.wheel_scale
        if self.scale.observe(applied * m, applied * sigma * math.sqrt(overlap),
                              gate.wheel_distance, st._tuning.calib_scale_walk,
                              st._tuning.calib_gate_sigmas):
            self._scale_at = st._s_meas
        if self.scale_known and abs(self.scale.value - 1.0) <= st._tuning.calib_scale_max_error:
            gate.wheel_scale = self.scale.value

    @staticmethod
    def _window_speed(st: EngineState) -> float:
        """The window's mean speed: its measured arclength over its time (0 if none)."""
        samples = st._samples
        if len(samples) < 2:
            return 0.0
        duration = float(samples.t_s[-1] - samples.t_s[0])
        return samples.span() / duration if duration > 0.0 else 0.0

    @staticmethod
    def _overlap(st: EngineState, last_at: float | None) -> float:
        """How many of the fits taken share this one's window: the window over the distance
        driven since the last one taken (one at most per window apart)."""
        window = st.config.window_m
        if last_at is None:
            return 1.0
        return max(window / max(st._s_meas - last_at, 1e-3), 1.0)
