"""``matcher/online/_kernels.c``'s ``odometry_loop``, ``local_cubic_eval`` and
``gauss_newton`` in plain Python: the oracles their tests check them against
(``tests/online/test_feed_run.py``, ``test_oracles.py``, ``test_fit_fast_paths.py``)."""

from __future__ import annotations

import math


def odometry_loop(t_ns: list[int], ds_m: list[float], dphi_rad: list[float],
                  dt_s: list[float], rates: list[float | None], times: list[int | None],
                  lo: int, hi: int, own_rate: float | None, own_t: int | None, scale: float,
                  offset: float, half: float, dr_epoch: float, s_epoch: float, epochs: bool,
                  state: tuple[float, float, float, float, float, float, float],
                  settle_s: float, min_still_s: float, max_still_rate: float):
    """The per-step arithmetic of ``OnlineMatcher._odometry`` over steps lo..hi, on local
    variables, up to and including the first step that makes a dead-reckoning epoch:
    (end, epoch, state, dphi_drs, s_after, samples) as ``_kernels.c`` documents. ``state`` =
    (s_meas, phi_gyro, phi_wheel, still_s, bias_num, bias_den, next_sample)."""
    s_meas, phi_gyro, phi_wheel, still, num, den, nxt = state
    bias = num / den if den >= min_still_s else None
    dphi_drs: list[float] = []  # per step: for the gate queue …
    s_after: list[float] = []  # … and the arclength history
    samples: list[tuple[float, float, float, float]] = []
    append_dr, append_s = dphi_drs.append, s_after.append
    end, epoch = hi, False
    for k in range(lo, hi):
        t = t_ns[k]
        d = ds_m[k]
        dt = dt_s[k]
        yaw_t = times[k]
        if yaw_t is None:
            rate, yaw_t = own_rate, own_t
        else:
            rate = rates[k]
        fresh = yaw_t is not None and t - yaw_t < 200_000_000
        dphi_gyro = rate * dt if fresh else dphi_rad[k]
        if d == 0.0:
            # ZUPT (§4), see OnlineMatcher._odometry
            if fresh and still >= settle_s and (
                    den <= 0.0 or abs(dphi_gyro - num / den * dt) <= max_still_rate * dt):
                num += dphi_gyro
                den += dt
                bias = num / den if den >= min_still_s else None
            still += dt
        else:
            still = 0.0
        phi_gyro += dphi_gyro
        phi_wheel += dphi_rad[k]
        dphi_dr = dphi_gyro - bias * dt if bias is not None and fresh else dphi_gyro
        append_dr(dphi_dr)
        ds = d * scale
        if offset and (ds > 0.01 or ds < -0.01):  # abs(ds) > 0.01 without the call
            # min(max(f, 0.5), 1.5) without the two calls (the same for every f, NaN too)
            f = 1.0 + offset * (dphi_dr / ds)
            ds /= 0.5 if f < 0.5 else 1.5 if f > 1.5 else f
        s_meas += abs(ds)
        append_s(s_meas)
        if s_meas >= nxt:
            samples.append((s_meas, t * 1e-9, phi_gyro, phi_wheel))
            nxt = s_meas + half
        if epochs and s_meas - s_epoch >= dr_epoch:
            end, epoch = k + 1, True
            break
    return end, epoch, (s_meas, phi_gyro, phi_wheel, still, num, den, nxt), dphi_drs, \
        s_after, samples


def local_cubic_eval(coeffs, grid, step: float, s, which: int):
    """``_kernels.local_cubic_eval`` as the numpy expressions it replaces in
    ``matcher.localfit.LocalCubicFit`` (nearest grid point by index on a uniform grid, NaN
    outside it, the polynomial or a derivative of its row in Horner form)."""
    import numpy as np

    s_arr = np.atleast_1d(np.asarray(s, dtype=float))
    g = np.asarray(grid, dtype=float)
    c = np.asarray(coeffs, dtype=float).reshape(g.size, 4)
    pos = np.rint((s_arr - g[0]) / step)
    outside = ~((pos >= 0) & (pos <= g.size - 1))  # also catches NaN
    j = np.where(outside, 0, pos).astype(np.intp)
    rows = c[j].copy()
    rows[outside] = np.nan
    d = s_arr - g[j]
    if which == 0:
        return ((rows[:, 3] * d + rows[:, 2]) * d + rows[:, 1]) * d + rows[:, 0]
    if which == 1:
        return (3.0 * rows[:, 3] * d + 2.0 * rows[:, 2]) * d + rows[:, 1]
    return 6.0 * rows[:, 3] * d + 2.0 * rows[:, 2]


def gauss_newton(x, f1, g0: float, step: float, row_ok, grid, c0, c1, c2, c3, params,
                 free_amplitude: bool, free_scale: bool, scale_sigma: float,
                 scale_prior: float, max_iterations: int, tolerance: float, min_points: int,
                 inverse, residuals):
    """``_kernels.gauss_newton`` (section 1) in plain Python, a sample at a time in the C
    loop's order: the grid row by round half to even (``round``, as ``nearbyint``), the
    normal equations summed per sample, the Cholesky factor and the substitutions as the C
    writes them. Updates ``params``, ``inverse`` and ``residuals`` in place and returns
    (status, iterations, converged, vv, used)."""
    n = len(x)
    last = len(row_ok) - 1
    free = (bool(free_amplitude), True, bool(free_scale), True)
    which = [i for i in range(4) if free[i]]
    k = len(which)
    k_scale = 2 if free_amplitude else 1
    a, b, m, u = (float(p) for p in params)
    vv = w2 = 0.0
    used = 0
    converged, status = False, 0
    normal = [[0.0] * 4 for _ in range(4)]
    it = 0
    for it in range(1, max_iterations + 1):
        normal = [[0.0] * 4 for _ in range(4)]
        rhs = [0.0] * 4
        vv, used = 0.0, 0
        for i in range(n):
            y = m * x[i] - u
            v_pos = (y - g0) / step
            if not math.isfinite(v_pos):
                continue
            pos = float(round(v_pos))
            if not (pos >= 0 and pos <= last):
                continue
            j = int(pos)
            if not row_ok[j] or not math.isfinite(f1[i]):
                continue
            d = y - grid[j]
            f2 = ((c3[j] * d + c2[j]) * d + c1[j]) * d + c0[j]
            d2 = (3.0 * c3[j] * d + 2.0 * c2[j]) * d + c1[j]
            col = (f2, 1.0, a * d2 * x[i], -a * d2)
            v = f1[i] - (a * f2 + b)
            residuals[used] = v
            used += 1
            vv += v * v
            for p in range(k):
                cp = col[which[p]]
                rhs[p] += cp * v
                for q in range(p + 1):
                    normal[p][q] += cp * col[which[q]]
        if used < min_points:
            status = 1
            break
        if free_scale and not math.isnan(scale_sigma):
            if it <= 2:
                s0 = vv / (used - 4 if used - 4 > 1 else 1)
                w2 = (s0 if s0 > 1e-12 else 1e-12) / (scale_sigma * scale_sigma)
            normal[k_scale][k_scale] += w2
            rhs[k_scale] += w2 * (scale_prior - m)
        if not _cholesky(normal, k):
            status = 2
            break
        _solve(normal, rhs, k)
        delta = [0.0] * 4
        for p in range(k):
            delta[which[p]] = rhs[p]
        a, b, m, u = a + delta[0], b + delta[1], m + delta[2], u + delta[3]
        params[:] = (a, b, m, u)
        if not all(math.isfinite(t) for t in (a, b, m, u)):
            status = 3
            break
        if abs(delta[3]) < tolerance and abs(delta[2]) < tolerance * 0.1:
            converged = True
            break
    if status == 0:
        inverse[:] = 0.0
        flat = inverse.reshape(-1)
        for c in range(k):
            unit = [0.0] * 4
            unit[c] = 1.0
            _solve(normal, unit, k)
            for r in range(k):
                flat[4 * which[r] + which[c]] = unit[r]
    return status, it, converged, vv, used


def _cholesky(a: list[list[float]], k: int) -> bool:
    for i in range(k):
        for j in range(i + 1):
            acc = a[i][j]
            for q in range(j):
                acc -= a[i][q] * a[j][q]
            if i == j:
                if not acc > 0.0:
                    return False
                a[i][i] = math.sqrt(acc)
            else:
                a[i][j] = acc / a[j][j]
    return True


def _solve(low: list[list[float]], rhs: list[float], k: int) -> None:
    for i in range(k):
        acc = rhs[i]
        for q in range(i):
            acc -= low[i][q] * rhs[q]
        rhs[i] = acc / low[i][i]
    for i in range(k - 1, -1, -1):
        acc = rhs[i]
        for q in range(i + 1, k):
            acc -= low[q][i] * rhs[q]
        rhs[i] = acc / low[i][i]
