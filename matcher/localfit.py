"""Local cubic polynomial fit on a constant arclength grid (diss. 3.4, 5.1).

Every profile the matcher compares (measured curvature or heading, map heading) is a function of
arclength sampled at a constant step Δs. Czommer turns scattered observations into such a function
by fitting, for each grid point g_j, a cubic polynomial to all observations within a symmetric
window (±30 m proved best) with arguments centred on the grid point,

    y_i = Σ_{l=0..3} a_l·(x_i − g_j)^l + v_i,        |x_i − g_j| ≤ half_window,

and keeping the coefficients: a0 is the smoothed value, a1 the derivative (curvature when y is a
heading), and the matcher later evaluates value and derivative of the map profile at arbitrary
arclengths from the *stored coefficients* of the nearest grid point (6.1: linear interpolation
between grid values is not good enough for the derivative).

Numerics: arguments are centred on g_j and scaled by the half window to [−1, 1], so the 4×4
normal matrix stays well conditioned (never raw power sums of uncentred arclengths). The window
moments come from short running sums around nearby reference points (see _window_moments), so a
fit costs O(samples + grid points); all grid points are solved at once as a stack of 4×4
systems, in chunks that bound memory; no Python loop per grid point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from matcher.online._kernels import local_cubic_eval  # built by pip install (pyproject.toml)

__all__ = ["LocalCubicFit", "fit_local_cubic", "grid_over"]

#: Bound on padded-matrix elements per chunk (≈ 8 MB per float64 work array).
_CHUNK_ELEMENTS = 1_000_000
#: Smallest acceptable reciprocal condition number of the scaled normal matrix.
_MIN_RCOND = 1e-10


def grid_over(x_min: float, x_max: float, step: float) -> NDArray[np.float64]:
    """Grid points k·step covering [x_min, x_max] (multiples of step, so grids from different
    profiles with the same Δs line up and cross-correlation can work on raw arrays, ch. 5)."""
    if not step > 0:
        raise ValueError(f"grid step must be positive, got {step!r}")
    first = np.ceil(x_min / step - 1e-9)
    last = np.floor(x_max / step + 1e-9)
    if last < first:
        return np.empty(0)
    return np.arange(first, last + 1) * step


@dataclass(frozen=True)
class LocalCubicFit:
    """Local cubic polynomials, one per grid point: y(s) ≈ Σ a_l (s − grid_j)^l near grid_j.

    ``coeffs[j]`` = (a0, a1, a2, a3) in physical units (a_l per metre^l); rows of invalid grid
    points (too few samples, too small a span, singular) are NaN. ``count[j]`` is the number of
    samples with positive weight in the window; ``sigma`` (computed on first access) the
    a-posteriori standard deviation of one observation in each local fit (NaN when count ≤ 4).
    """

    grid: NDArray[np.float64]
    coeffs: NDArray[np.float64]
    count: NDArray[np.int64]
    half_window: float
    _samples: tuple = field(default=(np.empty(0), np.empty(0), np.empty(0), np.empty(0, int)),
                            repr=False, compare=False)

    @cached_property
    def sigma(self) -> NDArray[np.float64]:
        return _window_sigma(self)

    @property
    def valid(self) -> NDArray[np.bool_]:
        """Grid points whose polynomial could be determined."""
        return np.isfinite(self.coeffs[:, 0])

    @property
    def values(self) -> NDArray[np.float64]:
        """Smoothed values at the grid points (a0)."""
        return self.coeffs[:, 0]

    @property
    def derivatives(self) -> NDArray[np.float64]:
        """First derivatives at the grid points (a1), e.g. curvature of a heading profile."""
        return self.coeffs[:, 1]

    @cached_property
    def _uniform_step(self) -> float:
        """Grid step when the grid is uniform (the normal case: one index, no search), else 0.

        The mean of the steps as ``np.diff(g).mean()`` forms it (the same subtraction, the
        same pairwise sum, one division), without their Python wrappers: the engine builds
        a few fits per epoch and this check was a third of their cost."""
        g = self.grid
        if g.size < 2:
            return 0.0
        d = g[1:] - g[:-1]
        step = float(np.add.reduce(d)) / d.size
        if not step > 0:
            return 0.0
        worst = float(np.maximum.reduce(np.abs(d - step)))  # NaN if any step is
        return step if worst <= 1e-9 * max(step, 1.0) else 0.0

    def _nearest(self, s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
        """Coefficient rows of the nearest grid point and centred arguments; NaN rows outside the
        grid's extent (beyond half a step from the end points: no extrapolation)."""
        s_arr = np.asarray(s, dtype=float)
        scalar = s_arr.ndim == 0
        s_arr = np.atleast_1d(s_arr)
        g = self.grid
        if g.size == 0:
            nan = np.full((s_arr.size, 4), np.nan)
            return nan, np.zeros_like(s_arr), scalar
        step = self._uniform_step
        if step > 0:
            pos = np.rint((s_arr - g[0]) / step)
            outside = ~((pos >= 0) & (pos <= g.size - 1))     # also catches NaN
            j = np.where(outside, 0, pos).astype(np.intp)
        else:
            j = np.searchsorted(g, s_arr)
            j = np.minimum(np.maximum(j, 1), max(g.size - 1, 1))
            if g.size > 1:
                left_closer = (s_arr - g[j - 1]) <= (g[j] - s_arr)
                j = np.where(left_closer, j - 1, j)
            else:
                j = np.zeros_like(j)
            half = 0.5 * (g[-1] - g[0]) / (g.size - 1) if g.size > 1 else 0.0
            outside = ~((s_arr >= g[0] - half - 1e-9) & (s_arr <= g[-1] + half + 1e-9))
        rows = self.coeffs[j]
        if outside.any():
            rows = rows.copy()
            rows[outside] = np.nan
        return rows, s_arr - g[j], scalar

    def _evaluate(self, s: ArrayLike, which: int) -> NDArray[np.float64] | float | None:
        """Value (0), first (1) or second (2) derivative at s on a uniform grid, compiled
        (``_kernels.local_cubic_eval``: the numpy expressions below in C, to the bit; the
        engine asks a few hundred arclengths per fit, where numpy's dozen calls cost ten
        times the arithmetic); None for a grid that is not uniform or empty."""
        step = self._uniform_step
        if step <= 0:
            return None
        s_arr = np.asarray(s, dtype=float)
        flat = np.ascontiguousarray(s_arr.reshape(-1))
        out = np.empty(flat.size)
        local_cubic_eval(np.ascontiguousarray(self.coeffs), np.ascontiguousarray(self.grid),
                         step, flat, out, which)
        return float(out[0]) if s_arr.ndim == 0 else out.reshape(s_arr.shape)

    def value(self, s: ArrayLike) -> NDArray[np.float64] | float:
        """y(s) from the nearest grid point's polynomial (vectorised; NaN outside the grid)."""
        fast = self._evaluate(s, 0)
        if fast is not None:
            return fast
        c, d, scalar = self._nearest(s)
        out = ((c[:, 3] * d + c[:, 2]) * d + c[:, 1]) * d + c[:, 0]
        return float(out[0]) if scalar else out

    def derivative(self, s: ArrayLike) -> NDArray[np.float64] | float:
        """dy/ds at s from the nearest grid point's polynomial."""
        fast = self._evaluate(s, 1)
        if fast is not None:
            return fast
        c, d, scalar = self._nearest(s)
        out = (3.0 * c[:, 3] * d + 2.0 * c[:, 2]) * d + c[:, 1]
        return float(out[0]) if scalar else out

    def value_and_derivative(self, s: NDArray[np.float64]
                             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """y(s) and dy/ds together: one grid lookup for both (the profile fit's inner loop)."""
        c, d, _scalar = self._nearest(s)
        c0, c1, c2, c3 = c[:, 0], c[:, 1], c[:, 2], c[:, 3]
        return ((c3 * d + c2) * d + c1) * d + c0, (3.0 * c3 * d + 2.0 * c2) * d + c1

    def second_derivative(self, s: ArrayLike) -> NDArray[np.float64] | float:
        """d²y/ds² at s from the nearest grid point's polynomial."""
        fast = self._evaluate(s, 2)
        if fast is not None:
            return fast
        c, d, scalar = self._nearest(s)
        out = 6.0 * c[:, 3] * d + 2.0 * c[:, 2]
        return float(out[0]) if scalar else out


def fit_local_cubic(
    x: ArrayLike,
    y: ArrayLike,
    grid: ArrayLike,
    half_window: float = 30.0,
    weights: ArrayLike | None = None,
    min_points: int = 4,
    min_span: float | None = None,
) -> LocalCubicFit:
    """Fit a cubic to the samples within ±half_window of every grid point (diss. 5.1).

    ``x`` (e.g. arclength of each observation) need not be sorted; samples with non-finite x, y or
    weight, or weight ≤ 0, are ignored. The returned grid is sorted. A grid point is invalid (NaN
    coefficients) when fewer than ``min_points`` (≥ 4) samples fall in its window, when the
    samples span less than ``min_span`` (default: half the half window, so a one-sided window at
    a track end still counts but four samples bunched together do not), or when the local normal
    matrix is singular.
    """
    if not half_window > 0:
        raise ValueError(f"half_window must be positive, got {half_window!r}")
    min_points = max(int(min_points), 4)
    span_needed = 0.5 * half_window if min_span is None else float(min_span)

    x_arr = np.asarray(x, dtype=float).ravel()
    y_arr = np.asarray(y, dtype=float).ravel()
    if x_arr.shape != y_arr.shape:
        raise ValueError(f"x and y differ in length: {x_arr.size} vs {y_arr.size}")
    w_arr = (np.ones_like(x_arr) if weights is None
             else np.asarray(weights, dtype=float).ravel())
    if w_arr.shape != x_arr.shape:
        raise ValueError(f"weights and x differ in length: {w_arr.size} vs {x_arr.size}")
    g = np.sort(np.asarray(grid, dtype=float).ravel())
    if not np.all(np.isfinite(g)):
        raise ValueError("grid points must be finite")

    keep = np.isfinite(x_arr) & np.isfinite(y_arr) & np.isfinite(w_arr) & (w_arr > 0)
    x_arr, y_arr, w_arr = x_arr[keep], y_arr[keep], w_arr[keep]
    order = np.argsort(x_arr, kind="stable")
    x_arr, y_arr, w_arr = x_arr[order], y_arr[order], w_arr[order]

    h = float(half_window)
    coeffs = np.full((g.size, 4), np.nan)
    lo = np.searchsorted(x_arr, g - h, side="left")
    hi = np.searchsorted(x_arr, g + h, side="right")
    count = (hi - lo).astype(np.int64)
    samples = (x_arr, y_arr, w_arr, lo)
    if x_arr.size == 0 or g.size == 0:
        return LocalCubicFit(g, coeffs, count, h, samples)

    last = np.maximum(hi - 1, 0)
    span = np.where(count > 0, x_arr[last] - x_arr[np.minimum(lo, x_arr.size - 1)], 0.0)
    ok = np.flatnonzero((count >= min_points) & (span >= span_needed))
    if ok.size == 0:
        return LocalCubicFit(g, coeffs, count, h, samples)
    moments, rhs = _window_moments(x_arr, y_arr, w_arr, g[ok], lo[ok], hi[ok], h)
    solution, well = _solve_normal(moments[:, _HANKEL], rhs)  # arguments scaled to [−1, 1]
    coeffs[ok[well]] = solution[well] * np.array([1.0, 1.0 / h, h**-2, h**-3])
    return LocalCubicFit(g, coeffs, count, h, samples)


def _solve_normal(normal: NDArray[np.float64], rhs: NDArray[np.float64]):
    """Solve a stack of symmetric 4×4 systems by Cholesky, written out over the stack.

    numpy's batched eigvalsh/solve cost more than the moments for long routes; the explicit
    factorisation of the unit-diagonal (equilibrated) matrix also yields the pivots, whose
    smallest square flags singular windows (e.g. all samples at a few arclengths: standstill).
    Returns (solution (n, 4), well-conditioned mask (n,)).
    """
    d = np.sqrt(np.einsum("nii->ni", normal))
    with np.errstate(divide="ignore", invalid="ignore"):
        a = normal / (d[:, :, None] * d[:, None, :])
        b = rhs / d
        low = np.zeros_like(a)
        pivot_sq = np.ones(a.shape[0])
        for j in range(4):
            diag = a[:, j, j] - np.sum(low[:, j, :j] ** 2, axis=1)
            pivot_sq = np.minimum(pivot_sq, diag)
            low[:, j, j] = np.sqrt(np.maximum(diag, 0.0))
            for i in range(j + 1, 4):
                low[:, i, j] = (a[:, i, j] - np.sum(low[:, i, :j] * low[:, j, :j], axis=1)) \
                    / low[:, j, j]
        z = np.empty_like(b)
        for i in range(4):
            z[:, i] = (b[:, i] - np.sum(low[:, i, :i] * z[:, :i], axis=1)) / low[:, i, i]
        u = np.empty_like(b)
        for i in range(3, -1, -1):
            u[:, i] = (z[:, i] - np.sum(low[:, i + 1:, i] * u[:, i + 1:], axis=1)) / low[:, i, i]
    well = np.isfinite(pivot_sq) & (pivot_sq > _MIN_RCOND) & np.all(np.isfinite(u), axis=1)
    return u / d, well


_HANKEL = np.add.outer(np.arange(4), np.arange(4))
_BINOMIAL = np.array([[math.comb(k, m) if m <= k else 0 for m in range(7)] for k in range(7)],
                     dtype=float)
_POWER_INDEX = np.clip(np.subtract.outer(np.arange(7), np.arange(7)), 0, 6)


def _window_moments(x, y, w, g, lo, hi, h) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """S_k = Σ w·t^k (k = 0..6) and T_k = Σ w·y·t^k (k = 0..3), t = (x − g_j)/h, per window.

    Running sums make every window O(1), but a global running sum of powers of uncentred x
    would cancel catastrophically. So grid points are grouped around reference points q spaced
    h apart; for each group the samples it needs (within [q − 1.5h, q + 1.5h]) get powers of
    (x − q)/h ∈ [−1.5, 1.5] and a running sum that starts at zero. A window's moments about q
    are the difference of two running sums of the same short segment (error ≈ ε × the segment's
    sum, like direct summation), then a binomial shift by δ = (g_j − q)/h ∈ [−½, ½] moves them
    to the grid point. Cost O(samples + grid points) instead of O(grid points × window).
    """
    group = np.rint(g / h)
    first = np.flatnonzero(np.concatenate(([True], np.diff(group) != 0)))
    ends = np.concatenate((first[1:], [g.size]))
    seg_lo, seg_hi = lo[first], hi[ends - 1]
    seg_len = seg_hi - seg_lo
    ref = group[first] * h
    member = np.repeat(np.arange(first.size), ends - first)   # group of each grid point

    out_s = np.empty((g.size, 7))
    out_t = np.empty((g.size, 4))
    per_chunk = max(1, _CHUNK_ELEMENTS // max(int(seg_len.max()) + 1, 1))
    for c0 in range(0, first.size, per_chunk):
        c1 = min(c0 + per_chunk, first.size)
        width = int(seg_len[c0:c1].max()) + 1
        offsets = np.arange(width - 1)
        valid = offsets[None, :] < seg_len[c0:c1, None]
        idx = np.minimum(seg_lo[c0:c1, None] + offsets[None, :], x.size - 1)
        t = (x[idx] - ref[c0:c1, None]) / h
        terms = np.empty((11, c1 - c0, width))
        terms[:, :, 0] = 0.0
        terms[0, :, 1:] = np.where(valid, w[idx], 0.0)
        for k in range(1, 7):
            np.multiply(terms[k - 1, :, 1:], t, out=terms[k, :, 1:])
        wy = terms[0, :, 1:] * np.where(valid, y[idx], 0.0)
        terms[7, :, 1:] = wy
        for k in range(1, 4):
            np.multiply(terms[6 + k, :, 1:], t, out=terms[7 + k, :, 1:])
        np.cumsum(terms, axis=2, out=terms)

        rows = np.arange(first[c0], ends[c1 - 1])
        seg = member[rows] - c0
        a = lo[rows] - seg_lo[member[rows]]
        b = hi[rows] - seg_lo[member[rows]]
        about_ref = terms[:, seg, b] - terms[:, seg, a]       # (11, n): moments about q
        delta = (g[rows] - ref[member[rows]]) / h
        neg_pow = (-delta)[:, None] ** np.arange(7)[None, :]  # (−δ)^p
        shift = _BINOMIAL[None] * neg_pow[:, _POWER_INDEX]    # (n, 7, 7), lower triangular
        out_s[rows] = np.einsum("nkm,mn->nk", shift, about_ref[:7])
        out_t[rows] = np.einsum("nkm,mn->nk", shift[:, :4, :4], about_ref[7:])
    return out_s, out_t


def _window_sigma(fit: LocalCubicFit) -> NDArray[np.float64]:
    """σ of one unit-weight observation per local fit, from the residuals themselves (forming
    Σwy² − cᵀT from moments would cancel catastrophically for near-exact fits)."""
    x, y, w, lo = fit._samples
    sigma = np.full(fit.grid.size, np.nan)
    ok = np.flatnonzero(fit.valid & (fit.count > 4))
    if ok.size == 0:
        return sigma
    per_chunk = max(1, _CHUNK_ELEMENTS // max(int(fit.count[ok].max()), 1))
    for c0 in range(0, ok.size, per_chunk):
        rows = ok[c0:c0 + per_chunk]
        n = fit.count[rows]
        offsets = np.arange(int(n.max()))
        inside = offsets[None, :] < n[:, None]
        idx = np.minimum(lo[rows, None] + offsets[None, :], x.size - 1)
        d = x[idx] - fit.grid[rows, None]
        c = fit.coeffs[rows]
        fitted = ((c[:, 3:4] * d + c[:, 2:3]) * d + c[:, 1:2]) * d + c[:, 0:1]
        vtpv = np.sum(np.where(inside, w[idx] * (y[idx] - fitted) ** 2, 0.0), axis=1)
        sigma[rows] = np.sqrt(vtpv / (n - 4))
    return sigma
