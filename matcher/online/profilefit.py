"""Thin adapter: the 4-parameter profile fit and cross-correlation start values (ALGORITHMS.md §6).

The matching library of issue 7 (``matcher.algorithms``) owns these methods; until its API is
settled the online matcher calls them through this module only, so swapping in the library is a
change here and nowhere else. The fit is the dissertation's (6.1):

    arclength model   y_i = m·x_i − u
    value model       f1(x_i) = a·f2(y_i) + b + n_i

linearised v_i = f2(y0)·da + db + a0·f2'(y0)·x_i·dm − a0·f2'(y0)·du − [f1(x_i) − a0·f2(y0) − b0]
and iterated; f2 and f2' come from stored local polynomial coefficients (``LocalCubicFit``), never
from linear interpolation. The abscissa may be arclength (matching) or time (time referencing,
§5: the same estimator applied to yaw rate vs time).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

import numpy as np
from numpy.typing import NDArray
from scipy.signal import correlate, find_peaks, savgol_coeffs

from matcher.localfit import LocalCubicFit

__all__ = ["ProfileFit", "correlation_shifts", "fit_profile", "uniform_local_cubic"]


def uniform_local_cubic(s0: float, step: float, values: NDArray[np.float64],
                        half_window: float) -> LocalCubicFit:
    """The local cubic fit of §3 for samples already on a uniform grid s0 + k·step.

    On a uniform grid the least-squares cubic over a symmetric window is a fixed convolution
    (Savitzky–Golay), so value and first three derivatives cost O(n) instead of one 4×4 solve
    per grid point — the online engine refits its window every epoch. Same result as
    :func:`matcher.localfit.fit_local_cubic` a half window away from the ends (nearer, the
    values are padded and only approximate).
    """
    n = values.size
    grid = s0 + step * np.arange(n)
    half = round(half_window / step)
    length = 2 * half + 1
    if n < length or length < 5 or not np.isfinite(values).all():
        nan = np.full((n, 4), np.nan)
        return LocalCubicFit(grid, nan, np.zeros(n, np.int64), np.full(n, np.nan), half_window)
    coeffs = np.empty((n, 4))
    # "nearest" padding is cheap; the matcher only uses points a half window inside
    padded = np.concatenate((np.full(half, values[0]), values, np.full(half, values[-1])))
    for k, kernel in enumerate(_savgol_kernels(length, step)):
        coeffs[:, k] = np.convolve(padded, kernel, mode="valid")
    return LocalCubicFit(grid, coeffs, np.full(n, length, np.int64), np.full(n, np.nan),
                         half_window)


@cache
def _savgol_kernels(length: int, step: float) -> tuple[NDArray[np.float64], ...]:
    """Convolution kernels of the cubic's a0..a3 (value, slope, curvature/2, …/6): computed
    once per window (``savgol_coeffs`` solves a least-squares problem each call)."""
    return tuple(savgol_coeffs(length, 3, deriv=k, delta=step, use="conv") / fact
                 for k, fact in enumerate((1.0, 1.0, 2.0, 6.0)))


@dataclass(frozen=True)
class ProfileFit:
    """Result of the 4-parameter fit; ``estimate`` = (a, b, m, u) as in §6."""

    estimate: NDArray[np.float64]
    covariance: NDArray[np.float64]
    sigma0: float
    converged: bool
    iterations: int
    n: int
    message: str = ""
    residuals: NDArray[np.float64] = field(default_factory=lambda: np.empty(0), repr=False)

    @property
    def amplitude(self) -> float:
        return float(self.estimate[0])

    @property
    def offset(self) -> float:
        return float(self.estimate[1])

    @property
    def scale(self) -> float:
        return float(self.estimate[2])

    @property
    def shift(self) -> float:
        return float(self.estimate[3])

    @property
    def sigma(self) -> NDArray[np.float64]:
        """Standard deviations of (a, b, m, u)."""
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))


def _failed(message: str, start: NDArray[np.float64], n: int) -> ProfileFit:
    return ProfileFit(start, np.full((4, 4), np.nan), float("nan"), False, 0, n, message)


def fit_profile(
    x: NDArray[np.float64],
    f1: NDArray[np.float64],
    reference: LocalCubicFit,
    *,
    shift: float = 0.0,
    scale: float = 1.0,
    amplitude: float = 1.0,
    offset: float = 0.0,
    fix_amplitude: bool = False,
    fix_scale: bool = False,
    scale_sigma: float | None = None,
    scale_prior: float = 1.0,
    max_iterations: int = 20,
    tolerance: float = 1e-3,
    min_points: int = 8,
) -> ProfileFit:
    """Fit f1(x) = a·f2(m·x − u) + b by Gauss-Newton (dissertation 6.1.2).

    ``reference`` supplies f2 and f2'. Samples whose mapped abscissa leaves the reference profile
    drop out of that iteration. ``fix_amplitude`` keeps a fixed — needed when the measured
    profile has almost no signal variation and a and b would not separate; ``fix_scale`` keeps
    m fixed, for stretches too short to separate scale from shift. ``scale_sigma`` adds a
    prior ``scale_prior`` ± ``scale_sigma`` on m (a pseudo-observation weighted by the
    residual σ0): the odometer's calibrated scale is known to a few tenths of a percent, and
    without the prior a window whose curves all lie at its far end extrapolates the shift to the
    vehicle with a poorly determined m (metres over a long straight).
    """
    x = np.asarray(x, dtype=float)
    f1 = np.asarray(f1, dtype=float)
    p = np.array([amplitude, offset, scale, shift], dtype=float)
    prior_m = scale_prior
    free = np.array([not fix_amplitude, True, not fix_scale, True])
    converged = False
    it = 0
    normal_inv = np.full((4, 4), np.nan)
    v = np.empty(0)
    n_used = 0
    for it in range(1, max_iterations + 1):
        y = p[2] * x - p[3]
        f2, d2 = reference.value_and_derivative(y)
        ok = np.isfinite(f2) & np.isfinite(d2) & np.isfinite(f1)
        n_used = int(ok.sum())
        if n_used < min_points:
            return _failed(f"only {n_used} samples overlap the reference", p, n_used)
        xa, f2a, d2a = x[ok], f2[ok], d2[ok]
        design = np.column_stack((f2a, np.ones_like(xa), p[0] * d2a * xa, -p[0] * d2a))[:, free]
        v = f1[ok] - (p[0] * f2a + p[1])
        normal = design.T @ design
        rhs = design.T @ v
        if scale_sigma is not None and free[2]:
            # prior row w·dm = w·(m_prior − m), w = σ0/σ_m keeps it on the residuals' scale;
            # σ0 is taken from the first two iterations and then frozen (re-weighting every
            # iteration would keep the iteration from converging)
            k = int(free[:2].sum())
            if it <= 2:
                w2 = max(float(v @ v) / max(n_used - 4, 1), 1e-12) / scale_sigma ** 2
            normal[k, k] += w2
            rhs[k] += w2 * (prior_m - p[2])
        try:
            inv = np.linalg.inv(normal)
        except np.linalg.LinAlgError:
            return _failed("singular normal matrix (profile without signal?)", p, n_used)
        dp = inv @ rhs
        step = np.zeros(4)
        step[free] = dp
        p = p + step
        normal_inv = np.zeros((4, 4))
        normal_inv[np.ix_(free, free)] = inv
        if not np.all(np.isfinite(p)):
            return _failed("diverged", p, n_used)
        if abs(step[3]) < tolerance and abs(step[2]) < tolerance * 0.1:
            converged = True
            break
    dof = max(n_used - int(free.sum()), 1)
    sigma0 = float(np.sqrt(v @ v / dof))
    return ProfileFit(p, sigma0 ** 2 * normal_inv, sigma0, converged, it, n_used,
                      "" if converged else "no convergence", v)


def correlation_shifts(
    measured: NDArray[np.float64],
    reference: NDArray[np.float64],
    step: float,
    max_shift: float | None = None,
    n_best: int = 3,
) -> list[tuple[float, float]]:
    """Start values for the shift u from the normalised cross-correlation (§6).

    Both arrays are sampled on grids of the same ``step`` and start at abscissa 0. Returns up to
    ``n_best`` (shift, correlation) pairs, strongest first, where ``shift`` is u such that
    measured(x) ≈ reference(x − u): every strong maximum, so ambiguous stretches are tried at each.
    """
    a = np.nan_to_num(measured - np.nanmean(measured))
    b = np.nan_to_num(reference - np.nanmean(reference))
    if a.size < 2 or b.size < 2 or not a.any() or not b.any():
        return []
    corr = correlate(b, a, mode="full", method="auto")
    lags = np.arange(-(a.size - 1), b.size)  # reference index of measured sample 0
    # normalise by the energy of the overlapping parts
    ea = np.concatenate(([0.0], np.cumsum(a * a)))
    eb = np.concatenate(([0.0], np.cumsum(b * b)))
    lo_b = np.clip(lags, 0, b.size)
    hi_b = np.clip(lags + a.size, 0, b.size)
    lo_a = lo_b - lags
    hi_a = hi_b - lags
    energy = np.sqrt((ea[hi_a] - ea[lo_a]) * (eb[hi_b] - eb[lo_b]))
    overlap = hi_b - lo_b
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.where((energy > 0) & (overlap >= max(4, a.size // 3)), corr / energy, -1.0)
    if max_shift is not None:
        rho = np.where(np.abs(-lags * step) <= max_shift, rho, -1.0)
    peaks, _ = find_peaks(np.concatenate(([-1.0], rho, [-1.0])))
    peaks = peaks - 1
    if peaks.size == 0:
        return []
    best = peaks[np.argsort(rho[peaks])[::-1][:n_best]]
    return [(float(-lags[k] * step), float(rho[k])) for k in best if rho[k] > 0]
