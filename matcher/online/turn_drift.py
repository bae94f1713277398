"""The odometry heading's drift per metre, learnt from the accepted fixes' headings.

Why: the differential odometer's heading change is (Δs_L − Δs_R)/(2a) (§4, the rear-axle
formula); a left/right wheel scale difference ε (tyre pressure, wear: the seed's test car had
1 %) adds ε·Δs/(2a) to it on every metre, straight roads included: 0.4°/m on a 1.5 m track,
a quarter turn every 230 m. The profile fit's curvature image absorbs it as its offset b
(ch. 6), but the gate's dead reckoning bridges outages and checks every fix against it
(§8.2.3–8.2.4), and a drift of 5°/s at 12 m/s puts it 60 m off within a 15 s gap. §8.2.3
calibrates the wheel distance scale from the accepted increments; this is the same for the
heading: the cumulative odometry heading Φ(S) minus the fixes' own heading ψ (chord and
course, §8.2.3's fused sources without the odometry) is D0 + β·S + noise, with D0 the unknown
initial heading and β the drift per metre of wheel distance. A two-state Kalman filter
(random walk on both: a gyro's scale error moves D0 at every turn, tyre pressure moves β
slowly) estimates β; the gate takes it out of every odometry step.

Without GNSS there are no fixes' headings; the profile fit's curvature image is then the
observation (:meth:`TurnDrift.observe`): its offset b (§6.1, f1(x) = a·f2(m·x − u) + b, the
measured curvature against the route's) is the odometry heading's drift per metre directly.

No library does this two-parameter recursive line fit on the circle; it is a dozen lines.
"""

from __future__ import annotations

import math

__all__ = ["TurnDrift"]


class TurnDrift:
    """Recursive estimate of the odometry heading's drift ``per_m`` (rad per metre of wheel
    distance, positive: the odometry turns left of the truth)."""

    __slots__ = ("_d0", "_p00", "_p01", "_p11", "_s", "per_m", "samples")

    def __init__(self, prior_sigma: float = 0.01) -> None:
        self.per_m = 0.0
        self.samples = 0
        self._d0 = 0.0
        self._s = 0.0  # wheel distance of the last update
        # covariance of (D0, β): D0 unknown until the first heading
        self._p00, self._p01, self._p11 = 1e6, 0.0, prior_sigma * prior_sigma

    @property
    def sigma_per_m(self) -> float:
        """σ of :attr:`per_m`."""
        return math.sqrt(self._p11)

    def update(self, odo_phi: float, odo_s: float, heading: float, sigma: float,
               d0_walk: float, drift_walk: float, gate_sigmas: float) -> bool:
        """One heading ``heading`` (σ ``sigma``, rad) of the fixes where the uncorrected
        cumulative odometry heading was ``odo_phi`` after ``odo_s`` metres of wheel distance.
        ``d0_walk`` and ``drift_walk`` are the random walks of D0 (rad²/m) and β
        ((rad/m)²/m); an innovation beyond ``gate_sigmas`` σ (a bad chord) is not taken.
        True when it was taken."""
        p00, p01, p11 = self._predict(odo_s, d0_walk, drift_walk)
        # observation: odo_phi − heading = D0 + β·S (H = [1, S]), innovation on the circle
        h1 = odo_s
        predicted = self._d0 + self.per_m * h1
        if self.samples == 0:
            self._d0 = odo_phi - heading - self.per_m * h1
            self._p00, self._p01, self._p11 = sigma * sigma + p11 * h1 * h1, -p11 * h1, p11
            self.samples = 1
            return True
        nu = math.remainder(odo_phi - heading - predicted, math.tau)
        ph0 = p00 + p01 * h1  # P·Hᵀ
        ph1 = p01 + p11 * h1
        return self._correct(nu, ph0, ph1, ph0 + ph1 * h1 + sigma * sigma, (p00, p01, p11),
                             gate_sigmas)

    def observe(self, per_m: float, sigma: float, odo_s: float, drift_walk: float,
                gate_sigmas: float) -> bool:
        """One direct observation ``per_m`` (σ ``sigma``, rad/m) of the drift itself (the
        curvature image's offset b, §6.1) after ``odo_s`` metres of wheel distance; the
        random walk and the gate as in :meth:`update`. True when it was taken."""
        p00, p01, p11 = self._predict(odo_s, 0.0, drift_walk)
        # H = [0, 1]: P·Hᵀ = (p01, p11)
        return self._correct(per_m - self.per_m, p01, p11, p11 + sigma * sigma,
                             (p00, p01, p11), gate_sigmas)

    def _predict(self, odo_s: float, d0_walk: float, drift_walk: float
                 ) -> tuple[float, float, float]:
        """The covariance carried to wheel distance ``odo_s`` by the random walks."""
        ds = max(odo_s - self._s, 0.0)
        self._s = odo_s
        return self._p00 + d0_walk * ds, self._p01, self._p11 + drift_walk * ds

    def _correct(self, nu: float, ph0: float, ph1: float, s: float,
                 predicted: tuple[float, float, float], gate_sigmas: float) -> bool:
        """The Kalman correction by innovation ``nu`` (variance ``s``, P·Hᵀ = (ph0, ph1)) of
        the ``predicted`` covariance, unless the gate refuses it (then the prediction
        stands)."""
        p00, p01, p11 = predicted
        if nu * nu > gate_sigmas * gate_sigmas * s:
            self._p00, self._p01, self._p11 = p00, p01, p11
            return False
        k0, k1 = ph0 / s, ph1 / s
        self._d0 += k0 * nu
        self.per_m += k1 * nu
        self._p00 = p00 - k0 * ph0
        self._p01 = p01 - k0 * ph1
        self._p11 = p11 - k1 * ph1
        self.samples += 1
        return True
