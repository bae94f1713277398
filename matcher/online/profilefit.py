"""Thin adapter: the 4-parameter profile fit and cross-correlation start values (diss. §6.1).

The matching library (``matcher.algorithms``) owns these methods; until its API is
settled the online matcher calls them through this module only, so swapping in the library is a
change here and nowhere else. The fit is the dissertation's (6.1):

    arclength model   y_i = m·x_i − u
    value model       f1(x_i) = a·f2(y_i) + b + n_i

linearised v_i = f2(y0)·da + db + a0·f2'(y0)·x_i·dm − a0·f2'(y0)·du − [f1(x_i) − a0·f2(y0) − b0]
and iterated; f2 and f2' come from stored local polynomial coefficients (``LocalCubicFit``), never
from linear interpolation. The abscissa may be arclength (matching) or time (time referencing,
8.1: the same estimator applied to yaw rate vs time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache

import numpy as np
from numpy.typing import NDArray
from scipy.signal import correlate, find_peaks, savgol_coeffs

from matcher.localfit import LocalCubicFit

try:  # built by `pip install -e .` (pyproject.toml: ext-modules)
    from matcher.online._kernels import gauss_newton
except ImportError:  # a source tree never built: the numpy loop, about six times slower
    gauss_newton = None

__all__ = ["ProfileFit", "correlation_shifts", "fit_profile", "overlaps", "uniform_local_cubic"]


def uniform_local_cubic(s0: float, step: float, values: NDArray[np.float64],
                        half_window: float) -> LocalCubicFit:
    """The local cubic fit of 5.1 for samples already on a uniform grid s0 + k·step.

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
    a, b, m, u = float(amplitude), float(offset), float(scale), float(shift)
    free = (not fix_amplitude, True, not fix_scale, True)
    lookup = _ReferenceLookup.of(reference)
    if lookup.step > 0 and gauss_newton is not None:  # a uniform grid: the engine's case
        return _fit_compiled(x, f1, lookup, (a, b, m, u), free, scale_sigma, scale_prior,
                             max_iterations, tolerance, min_points)
    which = [i for i in range(4) if free[i]]
    k = len(which)
    k_scale = int(free[0]) + 1  # row of m in the reduced system
    columns = [*which, 4]  # the free parameters' design columns, then v
    rows, cols, where = _PAIRS[k]
    f1_ok = np.isfinite(f1)
    converged = False
    it = 0
    factor: list[list[float]] | None = None
    v = np.empty(0)
    vv = w2 = 0.0
    n_used = 0
    for it in range(1, max_iterations + 1):
        y = m * x - u
        # design (f2, 1, a0·f2'·x, −a0·f2') and residual v side by side; the normal
        # equations are its column products summed down the rows, in a fixed order (BLAS
        # products of the same numbers vary in the last bits with the arrays' alignment)
        f2, d2 = reference.value_and_derivative(y)
        ok = np.isfinite(f2) & np.isfinite(d2) & f1_ok
        n_used = int(np.count_nonzero(ok))
        if n_used < min_points:
            return _failed(f"only {n_used} samples overlap the reference",
                           np.array([a, b, m, u]), n_used)
        xa, f2a, d2a, f1a = x[ok], f2[ok], d2[ok], f1[ok]
        aug = np.empty((5, n_used))
        aug[0] = f2a
        aug[1] = 1.0
        np.multiply(a * d2a, xa, out=aug[2])
        np.multiply(-a, d2a, out=aug[3])
        np.subtract(f1a, a * f2a + b, out=aug[4])
        if k < 4:
            aug = aug[columns]
        sums = (aug[rows] * aug[cols]).sum(axis=1).tolist()
        normal = [[sums[j] for j in row[:k]] for row in where[:k]]
        rhs = [sums[row[k]] for row in where[:k]]
        vv = sums[where[k][k]]
        v = aug[k]
        if scale_sigma is not None and free[2]:
            # prior row w·dm = w·(m_prior − m), w = σ0/σ_m keeps it on the residuals' scale;
            # σ0 is taken from the first two iterations and then frozen (re-weighting every
            # iteration would keep the iteration from converging)
            if it <= 2:
                w2 = max(vv / max(n_used - 4, 1), 1e-12) / scale_sigma ** 2
            normal[k_scale][k_scale] += w2
            rhs[k_scale] += w2 * (scale_prior - m)
        factor = _cholesky4(normal) if k == 4 else _cholesky(normal)
        if factor is None:
            return _failed("singular normal matrix (profile without signal?)",
                           np.array([a, b, m, u]), n_used)
        step = [0.0] * 4
        for i, d in zip(which, _solve(factor, rhs), strict=True):
            step[i] = d
        a, b, m, u = a + step[0], b + step[1], m + step[2], u + step[3]
        if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(m)
                and math.isfinite(u)):
            return _failed("diverged", np.array([a, b, m, u]), n_used)
        if abs(step[3]) < tolerance and abs(step[2]) < tolerance * 0.1:
            converged = True
            break
    normal_inv = np.full((4, 4), np.nan)
    if factor is not None:
        inverse = [_solve(factor, [1.0 if r == c else 0.0 for r in range(k)])
                   for c in range(k)]
        normal_inv = np.zeros((4, 4))
        normal_inv[np.ix_(which, which)] = np.array(inverse).T
    dof = max(n_used - k, 1)
    sigma0 = math.sqrt(vv / dof)
    return ProfileFit(np.array([a, b, m, u]), sigma0 ** 2 * normal_inv, sigma0, converged, it,
                      n_used, "" if converged else "no convergence", v)


def _fit_compiled(x: NDArray[np.float64], f1: NDArray[np.float64], lookup: _ReferenceLookup,
                  start: tuple[float, float, float, float], free: tuple[bool, ...],
                  scale_sigma: float | None, scale_prior: float, max_iterations: int,
                  tolerance: float, min_points: int) -> ProfileFit:
    """:func:`fit_profile` on a uniform reference grid through the compiled loop
    (``_kernels.c``: the same iteration, summed a sample at a time, so the last bits
    differ from the numpy loop's pairwise sums)."""
    params = np.array(start, dtype=float)
    inverse = np.empty((4, 4))
    residuals = np.empty(x.size)
    status, it, converged, vv, used = gauss_newton(  # status as in _kernels.c
        np.ascontiguousarray(x), np.ascontiguousarray(f1), lookup.g0, lookup.step,
        lookup.row_ok, lookup.grid, lookup.c0, lookup.c1, lookup.c2, lookup.c3, params,
        free[0], free[2],
        math.nan if scale_sigma is None else float(scale_sigma), float(scale_prior),
        max_iterations, tolerance, max(min_points, 1), inverse, residuals)
    if status == 1:
        return _failed(f"only {used} samples overlap the reference", params, used)
    if status == 2:
        return _failed("singular normal matrix (profile without signal?)", params, used)
    if status == 3:
        return _failed("diverged", params, used)
    sigma0 = math.sqrt(vv / max(used - sum(free), 1))
    return ProfileFit(params, sigma0 ** 2 * inverse, sigma0, converged, it, used,
                      "" if converged else "no convergence", residuals[:used])


#: recently used lookups by id of their reference (see _ReferenceLookup.of)
_LOOKUPS: dict[int, _ReferenceLookup] = {}


def _pairs(k: int) -> tuple[NDArray[np.intp], NDArray[np.intp], list[list[int]]]:
    """Column index pairs (i ≤ j) of k design columns plus the residual column k, and for
    every (i, j) of the full (k+1)×(k+1) product matrix the pair's position."""
    rows, cols = np.triu_indices(k + 1)
    position = {(int(i), int(j)): n for n, (i, j) in enumerate(zip(rows, cols, strict=True))}
    where = [[position[min(i, j), max(i, j)] for j in range(k + 1)] for i in range(k + 1)]
    return rows, cols, where


#: for 2, 3 and 4 free parameters
_PAIRS = {k: _pairs(k) for k in (2, 3, 4)}


def _cholesky(a: list[list[float]]) -> list[list[float]] | None:
    """Lower Cholesky factor of a small symmetric positive definite matrix (None if it is
    not: a profile without signal). By hand: for a 4×4 a LAPACK call costs far more than the
    arithmetic, and the result is the same on every machine."""
    n = len(a)
    low = [[0.0] * n for _ in range(n)]
    for i in range(n):
        li = low[i]
        for j in range(i + 1):
            lj = low[j]
            acc = a[i][j]
            for q in range(j):
                acc -= li[q] * lj[q]
            if i == j:
                if not acc > 0.0:  # also NaN
                    return None
                li[i] = math.sqrt(acc)
            else:
                li[j] = acc / lj[j]
    return low


def _cholesky4(a: list[list[float]]) -> list[list[float]] | None:
    """:func:`_cholesky` unrolled for 4×4 (the same operations in the same order)."""
    a0, a1, a2, a3 = a
    acc = a0[0]
    if not acc > 0.0:
        return None
    l00 = math.sqrt(acc)
    l10 = a1[0] / l00
    acc = a1[1] - l10 * l10
    if not acc > 0.0:
        return None
    l11 = math.sqrt(acc)
    l20 = a2[0] / l00
    l21 = (a2[1] - l20 * l10) / l11
    acc = a2[2] - l20 * l20 - l21 * l21
    if not acc > 0.0:
        return None
    l22 = math.sqrt(acc)
    l30 = a3[0] / l00
    l31 = (a3[1] - l30 * l10) / l11
    l32 = (a3[2] - l30 * l20 - l31 * l21) / l22
    acc = a3[3] - l30 * l30 - l31 * l31 - l32 * l32
    if not acc > 0.0:
        return None
    return [[l00, 0.0, 0.0, 0.0], [l10, l11, 0.0, 0.0], [l20, l21, l22, 0.0],
            [l30, l31, l32, math.sqrt(acc)]]


def _solve(low: list[list[float]], rhs: list[float]) -> list[float]:
    """x with L·Lᵀ·x = rhs (forward, then backward substitution)."""
    n = len(rhs)
    z = [0.0] * n
    for i in range(n):
        acc = rhs[i]
        li = low[i]
        for q in range(i):
            acc -= li[q] * z[q]
        z[i] = acc / li[i]
    out = [0.0] * n
    for i in range(n - 1, -1, -1):
        acc = z[i]
        for q in range(i + 1, n):
            acc -= low[q][i] * out[q]
        out[i] = acc / low[i][i]
    return out


_MAX_LOOKUPS = 16


class _ReferenceLookup:
    """What the compiled fit needs of a reference on a uniform grid, made once per reference
    rather than once per fit: the grid origin and step, the coefficient columns as contiguous
    arrays (f2, f2' of the nearest grid point's cubic, as ``LocalCubicFit`` evaluates them)
    and which rows are usable (finite coefficients)."""

    def __init__(self, reference: LocalCubicFit) -> None:
        self.reference = reference
        g = reference.grid
        # the uniform-grid fast path of LocalCubicFit._nearest; any other grid goes through it
        self.step = reference._uniform_step if g.size else 0.0
        if self.step > 0:
            self.g0 = float(g[0])
            self.grid = np.ascontiguousarray(g, dtype=float)
            self.last = g.size - 1
            coeffs = reference.coeffs
            self.c0, self.c1, self.c2, self.c3 = np.ascontiguousarray(coeffs.T)
            # a row with finite coefficients gives finite f2, f2' (|d| ≤ step/2)
            self.row_ok = np.isfinite(coeffs).all(axis=1)

    @classmethod
    def of(cls, reference: LocalCubicFit) -> _ReferenceLookup:
        """The lookup of ``reference``, kept for the few most recent references: the engine
        refits against an alternative's cached route profile for several epochs."""
        key = id(reference)
        hit = _LOOKUPS.pop(key, None)
        if hit is None or hit.reference is not reference:
            hit = cls(reference)
        _LOOKUPS[key] = hit  # most recent last; the held reference keeps its id unique
        if len(_LOOKUPS) > _MAX_LOOKUPS:
            del _LOOKUPS[next(iter(_LOOKUPS))]
        return hit


def overlaps(reference: LocalCubicFit, y: NDArray[np.float64]) -> bool:
    """True when ``reference`` has a finite value at some of ``y`` (``np.isfinite(
    reference.value(y)).any()`` without evaluating the polynomials)."""
    lookup = _ReferenceLookup.of(reference)
    if lookup.step <= 0:
        return bool(np.isfinite(reference.value(y)).any())
    pos = np.rint((np.asarray(y, dtype=float) - lookup.g0) / lookup.step)
    inside = (pos >= 0) & (pos <= lookup.last)
    return bool(lookup.row_ok[np.where(inside, pos, 0).astype(np.intp)][inside].any())


def correlation_shifts(
    measured: NDArray[np.float64],
    reference: NDArray[np.float64],
    step: float,
    max_shift: float | None = None,
    n_best: int = 3,
) -> list[tuple[float, float]]:
    """Start values for the shift u from the normalised cross-correlation (6.1.1).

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
