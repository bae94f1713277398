"""The 4-parameter profile fit, its recursive form, and the cross-correlation start values (§6.1).

The one implementation the engine (:mod:`matcher.online.engine`), time referencing
(:mod:`matcher.online.timeref`) and the evaluation's fixed-route fits
(:mod:`matcher.evaluation.batch`) all call. The fit is the dissertation's (6.1):

    arclength model   y_i = m·x_i − u
    value model       f1(x_i) = a·f2(y_i) + b + n_i

linearised v_i = f2(y0)·da + db + a0·f2'(y0)·x_i·dm − a0·f2'(y0)·du − [f1(x_i) − a0·f2(y0) − b0]
and iterated; f2 and f2' come from stored local polynomial coefficients (``LocalCubicFit``), never
from linear interpolation. The abscissa may be arclength (matching) or time (time referencing,
8.1: the same estimator applied to yaw rate vs time).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache

import numpy as np
from numpy.typing import NDArray

from matcher.localfit import LocalCubicFit
from matcher.online._kernels import (  # built by pip install (pyproject.toml)
    gauss_newton,
    profile_meets,
)

__all__ = ["ProfileFit", "UniformCubicPrefixes", "correlation_shifts", "count_curvature_changes",
           "derivative_reference", "fit_profile", "fit_summary", "last_curve_end", "meets",
           "nanmean", "overlaps", "refit_from_starts", "summary_of", "uniform_local_cubic",
           "update_profile_fit"]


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
        return LocalCubicFit(grid, nan, np.zeros(n, np.int64), half_window)
    coeffs = np.empty((n, 4))
    # "nearest" padding is cheap; the matcher only uses points a half window inside
    padded = np.concatenate((np.full(half, values[0]), values, np.full(half, values[-1])))
    for k, kernel in enumerate(_savgol_kernels(length, step)):
        coeffs[:, k] = np.convolve(padded, kernel, mode="valid")
    return LocalCubicFit(grid, coeffs, np.full(n, length, np.int64), half_window)


class UniformCubicPrefixes:
    """:func:`uniform_local_cubic` of the prefixes of one sample sequence, bit for bit, each
    made from one fit of the sequence's start and a few rows of its own.

    The start positions of a start without GNSS are many routes over the same chain of
    edges, each with its route profile up to a few metres ahead of it: prefixes of one
    sequence of side headings. Row i of the fit is the convolution of the padded samples
    i − half … i + half (the same dot product of the same numbers, whatever array they lie
    in), so a prefix's rows more than a half window before its last agreed sample are those
    of the fit of any longer prefix; only its last rows, where its own end padding enters,
    are convolved again (a half window's worth instead of the whole route's). The shared fit
    is made as far as the prefixes asked for reach, and made again further when a longer one
    is asked for (each row a convolution: the sequence's far end may never be needed).
    """

    __slots__ = ("coeffs", "grid", "half", "half_window", "length", "s0", "step", "usable",
                 "values")

    #: samples the shared fit is made beyond the prefix that asked for it
    MARGIN = 100

    def __init__(self, s0: float, step: float, values: NDArray[np.float64],
                 half_window: float) -> None:
        self.s0, self.step, self.values, self.half_window = s0, step, values, half_window
        self.half = round(half_window / step)
        self.length = 2 * self.half + 1
        bad = np.flatnonzero(~np.isfinite(values))
        #: the longest finite prefix: the shared fit is made inside it
        self.usable = int(bad[0]) if bad.size else values.size
        self.grid = s0 + step * np.arange(values.size)
        #: the fit of values[:len(coeffs)] (None until asked for)
        self.coeffs: NDArray[np.float64] | None = None

    def _shared(self, agree: int) -> NDArray[np.float64] | None:
        """The shared fit, made far enough for rows up to ``agree`` − half (None when the
        finite samples are fewer than a window)."""
        coeffs = self.coeffs
        if coeffs is None or coeffs.shape[0] < min(agree, self.usable):
            size = min(agree + self.MARGIN, self.usable)
            if not size >= self.length >= 5:
                return None
            coeffs = self.coeffs = uniform_local_cubic(self.s0, self.step, self.values[:size],
                                                       self.half_window).coeffs
        return coeffs

    def prefix(self, n: int, own: NDArray[np.float64] | None = None,
               agree: int | None = None) -> LocalCubicFit:
        """``uniform_local_cubic(s0, step, own, half_window)`` for ``own`` of length n whose
        first ``agree`` samples are this sequence's (default: ``own`` is ``values[:n]``)."""
        if own is None:
            own, agree = self.values[:n], n
        half, length = self.half, self.length
        agree = min(agree, self.usable)
        cut = agree - half  # rows before it are the shared fit's
        shared = None
        if n >= length and cut > 0 and n <= self.grid.size and \
                (agree == n or np.isfinite(own[agree:]).all()):
            shared = self._shared(agree)
        if shared is None:
            return uniform_local_cubic(self.s0, self.step, own, self.half_window)
        coeffs = np.empty((n, 4))
        coeffs[:cut] = shared[:cut]
        # the padded samples the rows from ``cut`` on see (as uniform_local_cubic pads)
        lead = max(half - cut, 0)
        parts = [own[max(cut - half, 0):], np.full(half, own[-1])]
        if lead:
            parts.insert(0, np.full(lead, own[0]))
        seg = np.concatenate(parts)
        for k, kernel in enumerate(_savgol_kernels(length, self.step)):
            coeffs[cut:, k] = np.convolve(seg, kernel, mode="valid")
        return LocalCubicFit(self.grid[:n], coeffs, np.full(n, length, np.int64),
                             self.half_window)


@cache
def _savgol_kernels(length: int, step: float) -> tuple[NDArray[np.float64], ...]:
    """Convolution kernels of the cubic's a0..a3 (value, slope, curvature/2, …/6): computed
    once per window (each is a least-squares problem).

    ``scipy.signal.savgol_coeffs(length, 3, deriv=k, delta=step, use="conv") / k!``, bit for
    bit (the same LAPACK least squares, gelsd, with its ``rcond``), written out because
    importing ``scipy.signal`` costs every ``trasse match`` process about a second.
    """
    half = length // 2
    x = np.arange(half, -half - 1, -1.0)  # reversed: kernels for np.convolve
    vander = x ** np.arange(4.0)[:, None]
    rcond = np.finfo(float).eps * length
    kernels = []
    for k, fact in enumerate((1.0, 1.0, 2.0, 6.0)):
        rhs = np.zeros(4)
        rhs[k] = fact / step**k
        kernels.append(np.linalg.lstsq(vander, rhs, rcond=rcond)[0] / fact)
    return tuple(kernels)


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
    if lookup.step > 0:  # a uniform grid: the engine's case, compiled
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


#: :func:`fit_summary`'s residuals, written and never read (so one array serves every
#: caller), made longer when a longer profile comes
_SCRATCH: list[NDArray[np.float64]] = [np.empty(0)]


def fit_summary(x: NDArray[np.float64], f1: NDArray[np.float64], reference: LocalCubicFit,
                shift: float, offset: float, amplitude: float, scale: float,
                scale_sigma: float, tolerance: float) -> tuple | None:
    """:func:`fit_profile` with all four parameters free and the default iterations, on a
    reference with a uniform grid, as (converged, n, a, b, m, u, σ0, σa, σb, σm, σu): its
    numbers to the bit (the same compiled loop from the same start; σ from N⁻¹ as
    :attr:`ProfileFit.sigma` takes it), without the result object, the covariance and the
    residuals kept, which the engine does not read (it fits every hypothesis at every epoch,
    hundreds at a start without GNSS). None for any other grid: then call fit_profile."""
    lookup = _ReferenceLookup.of(reference)
    if not lookup.step > 0:
        return None
    n = x.size
    residuals = _SCRATCH[0]
    if residuals.size < n:
        residuals = _SCRATCH[0] = np.empty(n)
    params = np.array((amplitude, offset, scale, shift), dtype=float)
    inverse = np.empty((4, 4))
    status, _it, converged, vv, used = gauss_newton(
        np.ascontiguousarray(x), np.ascontiguousarray(f1), lookup.g0, lookup.step,
        lookup.row_ok, lookup.grid, lookup.c0, lookup.c1, lookup.c2, lookup.c3, params,
        True, True, float(scale_sigma), 1.0, 20, tolerance, 8, inverse, residuals[:n])
    a, b, m, u = params.tolist()
    if status:  # as _failed: no covariance
        nan = math.nan
        return False, used, a, b, m, u, nan, nan, nan, nan, nan
    sigma0 = math.sqrt(vv / max(used - 4, 1))
    s2 = sigma0 ** 2
    q = inverse.tolist()
    sqrt = math.sqrt
    # (max(v, 0.0) is np.maximum(v, 0.0) for every v, NaN and −0 too)
    return (converged, used, a, b, m, u, sigma0, sqrt(max(s2 * q[0][0], 0.0)),
            sqrt(max(s2 * q[1][1], 0.0)), sqrt(max(s2 * q[2][2], 0.0)),
            sqrt(max(s2 * q[3][3], 0.0)))


def summary_of(fit: ProfileFit) -> tuple:
    """A :class:`ProfileFit` as :func:`fit_summary` gives it."""
    return (fit.converged, fit.n, *fit.estimate.tolist(), fit.sigma0, *fit.sigma.tolist())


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


class _ReferenceLookup:
    """What the compiled fit needs of a reference on a uniform grid, made once per reference
    rather than once per fit: the grid origin and step, the coefficient columns as contiguous
    arrays (f2, f2' of the nearest grid point's cubic, as ``LocalCubicFit`` evaluates them)
    and which rows are usable (finite coefficients)."""

    def __init__(self, reference: LocalCubicFit) -> None:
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
        """The lookup of ``reference``, kept with it (in its ``__dict__``, as its cached
        properties are): the engine refits against each alternative's cached route profile
        for several epochs, and at a start without GNSS hundreds of alternatives in turn."""
        own = reference.__dict__
        hit = own.get("_fit_lookup")
        if hit is None:
            hit = own["_fit_lookup"] = cls(reference)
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


def meets(reference: LocalCubicFit, x: NDArray[np.float64], shift: float) -> bool:
    """``overlaps(reference, shift + x)``, on a uniform grid a sample at a time in one
    compiled call (``_kernels.profile_meets``: the engine asks it of every hypothesis at
    every epoch, where the dozen numpy calls cost more than the test)."""
    lookup = _ReferenceLookup.of(reference)
    if lookup.step <= 0:
        return overlaps(reference, shift + np.asarray(x, dtype=float))
    return profile_meets(np.ascontiguousarray(x, dtype=float), float(shift), lookup.g0,
                         lookup.step, lookup.row_ok)


def correlation_shifts(
    measured: NDArray[np.float64],
    reference: NDArray[np.float64],
    step: float,
    max_shift: float | None = None,
    n_best: int = 3,
    min_overlap: float = 1.0 / 3.0,
) -> list[tuple[float, float]]:
    """Start values for the shift u from the cross-correlation (6.1.1, 6.1.4).

    Both arrays are sampled on grids of the same ``step`` and start at abscissa 0. Returns up to
    ``n_best`` (shift, correlation) pairs, strongest first, where ``shift`` is u such that
    measured(x) ≈ reference(x − u): every strong maximum, so ambiguous stretches are tried at
    each. The score of each lag is the Pearson correlation over the overlapping samples (means
    removed per lag, so a heading profile summed from another zero correlates as well as a
    curvature profile); NaN samples (standstill, too slow for a curvature) drop out of every
    sum. Lags whose overlap is below ``min_overlap`` of the measured samples are not scored
    (1.0: only lags where the whole measured profile lies on the reference).
    """
    from scipy.signal import correlate, find_peaks  # here: a second of start-up otherwise

    a_ok = np.isfinite(measured)
    b_ok = np.isfinite(reference)
    if a_ok.sum() < 2 or b_ok.sum() < 2:
        return []
    a = np.where(a_ok, measured - np.nanmean(measured), 0.0)
    b = np.where(b_ok, reference - np.nanmean(reference), 0.0)
    ma, mb = a_ok.astype(float), b_ok.astype(float)
    if not a.any() or not b.any():
        return []

    def xc(u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        return correlate(u, v, mode="full", method="auto")  # Σ_i u[k + i]·v[i] per lag k

    n = xc(mb, ma)  # samples valid on both sides per lag
    sab = xc(b, a)
    sa, saa = xc(mb, a), xc(mb, a * a)
    sb, sbb = xc(b, ma), xc(b * b, ma)
    lags = np.arange(-(a.size - 1), b.size)  # reference index of measured sample 0
    need = max(4.0, min_overlap * float(a_ok.sum()) - 0.5)
    with np.errstate(invalid="ignore", divide="ignore"):
        cov = sab - sa * sb / n
        var = (saa - sa * sa / n) * (sbb - sb * sb / n)
        rho = np.where((n >= need) & (var > 1e-30 * max(float(np.max(var)), 1e-300)),
                       cov / np.sqrt(var), -1.0)
    rho = np.nan_to_num(rho, nan=-1.0)
    if max_shift is not None:
        rho = np.where(np.abs(-lags * step) <= max_shift, rho, -1.0)
    peaks, _ = find_peaks(np.concatenate(([-1.0], rho, [-1.0])))
    peaks = peaks - 1
    if peaks.size == 0:
        return []
    best = peaks[np.argsort(rho[peaks])[::-1][:n_best]]
    return [(float(-lags[k] * step), float(rho[k])) for k in best if rho[k] > 0]


def derivative_reference(fit: LocalCubicFit) -> LocalCubicFit:
    """The derivative of every local cubic of ``fit`` as a local cubic of its own: the
    curvature image's reference from a heading profile, value and slope from the same stored
    coefficients (§6.1: evaluated from the polynomials, never interpolated)."""
    c = fit.coeffs
    coeffs = np.column_stack((c[:, 1], 2.0 * c[:, 2], 3.0 * c[:, 3], np.zeros(len(c))))
    return LocalCubicFit(fit.grid, coeffs, fit.count, fit.half_window)


def count_curvature_changes(curvature: NDArray[np.float64], step: float,
                            threshold: float = 1.0 / 500.0, min_length: float = 10.0) -> int:
    """Number of curvature events (curves or S-bends) in a profile (6.1.4: a unique
    correlation maximum needs at least two).

    An event is a run of at least ``min_length`` metres where |κ| exceeds ``threshold``
    (default 1/500 m, well below urban curves, above straight-road noise after the ±30 m
    smoothing) with one sign; hysteresis (leave at half the threshold) keeps noise from
    splitting a curve. A left curve followed directly by a right curve counts twice.
    """
    k = np.nan_to_num(np.asarray(curvature, dtype=float))
    weak = (np.sign(k) * (np.abs(k) >= 0.5 * threshold)).astype(np.int8)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], weak, [0]))) != 0)
    starts, stops = edges[:-1], edges[1:]
    signed = weak[starts] != 0
    strong_before = np.concatenate(([0], np.cumsum(np.abs(k) >= threshold)))
    reaches = strong_before[stops] - strong_before[starts] > 0
    long_enough = (stops - starts) * step >= min_length
    return int(np.count_nonzero(signed & reaches & long_enough))


def update_profile_fit(prior: ProfileFit, x: NDArray[np.float64], f1: NDArray[np.float64],
                       reference: LocalCubicFit, *, max_iterations: int = 20,
                       tolerance: float = 1e-3, min_points: int = 4) -> ProfileFit:
    """The recursive form (6.1.3): one new group of observations (x, f1) updates ``prior``.

    Group-wise adjustment is a Kalman filter with identity dynamics: the prior estimate x̄ with
    its cofactor matrix Q̄ = Σ̄/σ0² enters as a pseudo-observation, the new group is linearised
    as in :func:`fit_profile`, and the linearisation is iterated until the update is below
    ``tolerance``; then the covariance is updated. In information form (the same estimate as
    K = Q̄ A2ᵀ (Q22 + A2 Q̄ A2ᵀ)⁻¹): N = Q̄⁻¹ + A2ᵀ A2, n = A2ᵀ l2 − Q̄⁻¹ (x − x̄). σ0 is the
    prior's, updated with the new group's residuals. Unknowns the prior holds fixed (zero
    variance) stay fixed. A group that cannot be fitted returns the prior with ``converged``
    False and the reason in the message, so the caller keeps its state.
    """
    theta_bar = np.asarray(prior.estimate, dtype=float)
    cov = np.asarray(prior.covariance, dtype=float)
    s0 = prior.sigma0
    if not (np.isfinite(cov).all() and math.isfinite(s0) and s0 > 0):
        return _kept_prior(prior, "prior has no covariance")
    free = np.diag(cov) > 0
    q_bar = cov[np.ix_(free, free)] / s0 ** 2
    try:
        q_inv = np.linalg.inv(q_bar)
    except np.linalg.LinAlgError:
        return _kept_prior(prior, "singular prior covariance")
    x = np.asarray(x, dtype=float)
    f1 = np.asarray(f1, dtype=float)
    theta = theta_bar.copy()
    converged = False
    v = np.empty(0)
    iterations = 0
    normal = q_inv
    for iterations in range(1, max_iterations + 1):  # noqa: B007 (reported after the loop)
        a, b, m, u = theta
        f2, d2 = reference.value_and_derivative(m * x - u)
        ok = np.isfinite(f2) & np.isfinite(d2) & np.isfinite(f1)
        if int(ok.sum()) < min_points:
            return _kept_prior(prior, f"only {int(ok.sum())} samples of the group "
                                      "overlap the reference")
        design = np.column_stack((f2[ok], np.ones(int(ok.sum())), a * d2[ok] * x[ok],
                                  -a * d2[ok]))[:, free]
        v = f1[ok] - (a * f2[ok] + b)
        normal = q_inv + design.T @ design
        rhs = design.T @ v - q_inv @ (theta - theta_bar)[free]
        try:
            step = np.linalg.solve(normal, rhs)
        except np.linalg.LinAlgError:
            return _kept_prior(prior, "singular normal matrix")
        theta[free] += step
        if not np.isfinite(theta).all():
            return _kept_prior(prior, "diverged")
        full = np.zeros(4)
        full[free] = step
        if abs(full[3]) < tolerance and abs(full[2]) < tolerance * 0.1:
            converged = True
            break
    # σ0 over the prior's degrees of freedom and the new group's residuals
    dof_prior = max(prior.n - int(free.sum()), 1)
    d_theta = (theta - theta_bar)[free]
    vv = float(v @ v) + float(d_theta @ q_inv @ d_theta)
    sigma0 = math.sqrt((s0 ** 2 * dof_prior + vv) / (dof_prior + v.size))
    covariance = np.zeros((4, 4))
    covariance[np.ix_(free, free)] = sigma0 ** 2 * np.linalg.inv(normal)
    return ProfileFit(theta, covariance, sigma0, converged, iterations, prior.n + v.size,
                      "" if converged else "no convergence", v)


def _kept_prior(fit: ProfileFit, message: str) -> ProfileFit:
    """``fit`` kept as it was, not converged, with the reason (a group that failed)."""
    return ProfileFit(fit.estimate, fit.covariance, fit.sigma0, False, 0, fit.n, message,
                      fit.residuals)


def refit_from_starts(x: NDArray[np.float64], f1: NDArray[np.float64],
                      reference: LocalCubicFit, starts: NDArray[np.float64], curvature: bool,
                      scale_sigma: float | None, tolerance: float,
                      accept: Callable[[ProfileFit], bool]) -> ProfileFit | None:
    """The 4-parameter fit (6.1.2) from cold starts (a = m = 1) at each route arclength in
    ``starts`` (the vehicle's position on the route; x is relative to it): the accepted fit
    of least σ0, or None. The dissertation starts u from the cross-correlation maximum
    (6.1.2); where a hypothesis is already placed to within metres, a few starts around it
    are enough and cheaper than the correlation over the whole route. b starts at 0 in the
    curvature image, at the mean heading difference in the heading image."""
    best: ProfileFit | None = None
    for s0 in starts.tolist():
        if curvature:
            b0 = 0.0
        else:
            rv = reference.value(s0 + x)
            if not np.isfinite(rv).any():
                continue
            b0 = nanmean(f1 - rv)
        fit = fit_profile(x, f1, reference, shift=-s0, offset=b0, scale_sigma=scale_sigma,
                          tolerance=tolerance)
        if accept(fit) and (best is None or fit.sigma0 < best.sigma0):
            best = fit
    return best


def nanmean(values: NDArray[np.float64]) -> float:
    """``float(np.nanmean(values))`` of a 1-D float array, to the bit (the same zero-filled
    copy, the same pairwise sum, the same division; NaN for no finite value, without the
    warning), at a third of its cost: the fit's start offset b of every start position."""
    nan = np.isnan(values)
    count = values.size - int(np.count_nonzero(nan))
    if not count:
        return math.nan
    return float(np.add.reduce(np.where(nan, 0.0, values))) / count


def last_curve_end(x: NDArray[np.float64], f1: NDArray[np.float64], curvature: bool) -> float:
    """x of the last grid point of a measured profile (heading, or curvature with
    ``curvature``) that lies inside a curve (|κ| > 1/300 m, the curve criterion of 8.4.2), or
    the profile's end when none does: where the fit's arclength model last saw the road bend.
    """
    kappa = f1 if curvature else np.gradient(f1, x)
    inside = np.flatnonzero(np.abs(kappa) > 1.0 / 300.0)
    return float(x[inside[-1]]) if inside.size else float(x[-1])
