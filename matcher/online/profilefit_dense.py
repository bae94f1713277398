"""The profile fit's Gauss-Newton loop on a uniform reference grid, compiled (numba).

:func:`matcher.online.profilefit.fit_profile` is the dissertation's 4-parameter fit
(ALGORITHMS.md §6, 6.1.2). Its references (map profiles, time referencing's yaw rates) lie
on uniform grids, and there the whole iteration runs here as one compiled loop, a sample at a
time: in numpy each iteration was some fifteen array operations on a few hundred points,
and their call overhead, not the arithmetic, was a sixth of the 10 Hz pipeline's time
(issue 8's speed target). The sums run in sample order, so results differ from the numpy
loop's pairwise sums in the last bits only.

No library offers this: scipy's least-squares solvers call back into Python for every
iteration's residuals and Jacobian, which is the overhead this removes.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

OK, TOO_FEW, SINGULAR, DIVERGED = 0, 1, 2, 3


@njit(cache=True)
def _cholesky_inplace(a: NDArray[np.float64], k: int) -> bool:
    """Lower Cholesky factor of a[:k, :k] in place; False when not positive definite."""
    for i in range(k):
        for j in range(i + 1):
            acc = a[i, j]
            for q in range(j):
                acc -= a[i, q] * a[j, q]
            if i == j:
                if not acc > 0.0:  # also NaN
                    return False
                a[i, i] = math.sqrt(acc)
            else:
                a[i, j] = acc / a[j, j]
    return True


@njit(cache=True)
def _solve_inplace(low: NDArray[np.float64], rhs: NDArray[np.float64], k: int) -> None:
    """rhs[:k] ← x with L·Lᵀ·x = rhs (forward, then backward substitution)."""
    for i in range(k):
        acc = rhs[i]
        for q in range(i):
            acc -= low[i, q] * rhs[q]
        rhs[i] = acc / low[i, i]
    for i in range(k - 1, -1, -1):
        acc = rhs[i]
        for q in range(i + 1, k):
            acc -= low[q, i] * rhs[q]
        rhs[i] = acc / low[i, i]


@njit(cache=True)
def gauss_newton(x: NDArray[np.float64], f1: NDArray[np.float64], g0: float, step: float,
                 row_ok: NDArray[np.bool_], grid: NDArray[np.float64], c0: NDArray[np.float64],
                 c1: NDArray[np.float64], c2: NDArray[np.float64], c3: NDArray[np.float64],
                 params: NDArray[np.float64], free_amplitude: bool, free_scale: bool,
                 scale_sigma: float, scale_prior: float, max_iterations: int, tolerance: float,
                 min_points: int, inverse: NDArray[np.float64], residuals: NDArray[np.float64]
                 ) -> tuple[int, int, bool, float, int]:
    """Iterate f1(x) = a·f2(m·x − u) + b on ``params`` = [a, b, m, u] (updated in place).

    f2, f2' are the nearest grid point's cubic c0 + c1·d + c2·d² + c3·d³ (d = y − grid[j]),
    as ``LocalCubicFit`` evaluates it; a sample whose y falls outside the grid or on an
    unusable row (``row_ok`` False), or whose f1 is not finite, drops out of that iteration.
    ``scale_sigma`` NaN: no prior on m; else ``fit_profile``'s prior row (weight from the
    first two iterations' σ0). Fills ``inverse`` (4×4: N⁻¹ in the free parameters' rows and
    columns, zero elsewhere) and ``residuals[:n_used]`` (v of the last iteration). Returns
    (status, iterations, converged, vᵀv of the last iteration, samples used).
    """
    n = x.size
    last = grid.size - 1
    free = np.array([free_amplitude, True, free_scale, True])
    which = np.flatnonzero(free)
    k = which.size
    k_scale = 1 + (1 if free_amplitude else 0)  # row of m among the free parameters
    a, b, m, u = params[0], params[1], params[2], params[3]
    normal = np.zeros((4, 4))
    rhs = np.zeros(4)
    col = np.zeros(5)
    delta = np.zeros(4)
    vv = 0.0
    w2 = 0.0
    used = 0
    converged = False
    it = 0
    for it in range(1, max_iterations + 1):
        normal[:] = 0.0
        rhs[:] = 0.0
        vv = 0.0
        used = 0
        for i in range(n):
            y = m * x[i] - u
            pos = np.rint((y - g0) / step)
            if not (pos >= 0 and pos <= last):  # also NaN
                continue
            j = int(pos)
            if not row_ok[j] or not math.isfinite(f1[i]):
                continue
            d = y - grid[j]
            f2 = ((c3[j] * d + c2[j]) * d + c1[j]) * d + c0[j]
            d2 = (3.0 * c3[j] * d + 2.0 * c2[j]) * d + c1[j]
            col[0] = f2
            col[1] = 1.0
            col[2] = a * d2 * x[i]
            col[3] = -a * d2
            v = f1[i] - (a * f2 + b)
            residuals[used] = v
            used += 1
            vv += v * v
            for p in range(k):
                cp = col[which[p]]
                rhs[p] += cp * v
                for q in range(p + 1):
                    normal[p, q] += cp * col[which[q]]
        if used < min_points:
            return TOO_FEW, it, False, vv, used
        if free_scale and not math.isnan(scale_sigma):
            # the prior row w·dm = w·(m_prior − m), σ0 frozen after two iterations
            if it <= 2:
                w2 = max(vv / max(used - 4, 1), 1e-12) / scale_sigma ** 2
            normal[k_scale, k_scale] += w2
            rhs[k_scale] += w2 * (scale_prior - m)
        if not _cholesky_inplace(normal, k):
            return SINGULAR, it, False, vv, used
        _solve_inplace(normal, rhs, k)
        delta[:] = 0.0
        for p in range(k):
            delta[which[p]] = rhs[p]
        a, b, m, u = a + delta[0], b + delta[1], m + delta[2], u + delta[3]
        params[0], params[1], params[2], params[3] = a, b, m, u
        if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(m)
                and math.isfinite(u)):
            return DIVERGED, it, False, vv, used
        if abs(delta[3]) < tolerance and abs(delta[2]) < tolerance * 0.1:
            converged = True
            break
    # N⁻¹ from the last factor, column by column
    inverse[:] = 0.0
    unit = np.zeros(4)
    for c in range(k):
        unit[:] = 0.0
        unit[c] = 1.0
        _solve_inplace(normal, unit, k)
        for r in range(k):
            inverse[which[r], which[c]] = unit[r]
    return OK, it, converged, vv, used


def compile_now() -> None:
    """Load (or compile) :func:`gauss_newton` now, with the argument types the fit passes: a
    live engine calls this at start, so its first fit does not stall an epoch by the JIT's
    0.2 s from the on-disk cache (seconds where there is no cache yet). Idempotent."""
    x = np.arange(8.0)
    grid = np.arange(-1.0, 10.0)
    coeffs = np.zeros(grid.size)
    gauss_newton(x, np.sin(x), float(grid[0]), 1.0, np.ones(grid.size, np.bool_), grid,
                 np.sin(grid), np.cos(grid), coeffs, coeffs, np.array([1.0, 0.0, 1.0, 0.0]),
                 True, True, math.nan, 1.0, 1, 1e-3, 1, np.empty((4, 4)), np.empty(x.size))
