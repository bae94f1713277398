"""``matcher/online/_kernels.c``'s ``odometry_loop`` in plain Python: the oracle its tests
check it against (``tests/online/test_feed_run.py``, ``test_oracles.py``)."""

from __future__ import annotations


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
