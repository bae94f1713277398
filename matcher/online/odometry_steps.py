"""The file path's per-step wheel odometry for the online engine (for the per-step cost).

``OnlineMatcher._odometry`` is the live path, one measurement at a time; for a file the engine
hands whole runs of steps between fixes to :func:`run`, the same float operations in the same
order on local variables (bit for bit: ``tests/online/test_feed_run.py``). :func:`run` is the
compiled loop (``_kernels.odometry_loop``) where ``pip install -e .`` built it, else
:func:`run_python`.
"""

from __future__ import annotations

__all__ = ["run", "run_python"]


def run_python(t_ns: list[int], ds_m: list[float], dphi_rad: list[float], dt_s: list[float],
               rates: list[float | None], times: list[int | None], lo: int, hi: int,
               own_rate: float | None, own_t: int | None, scale: float, offset: float,
               half: float, dr_epoch: float, s_epoch: float, epochs: bool,
               state: tuple[float, float, float, float, float, float, float],
               settle_s: float, min_still_s: float):
    """The per-step arithmetic of ``OnlineMatcher._odometry`` over steps lo..hi, on local
    variables, up to and including the first step that makes a dead-reckoning epoch:
    (end, epoch, state, dphi_drs, s_after, samples) as ``_kernels.odometry_loop`` (its
    compiled twin) documents. ``state`` = (s_meas, phi_gyro, phi_wheel, still_s, bias_num,
    bias_den, next_sample)."""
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
            if fresh and still >= settle_s:  # ZUPT (8.2.3), see OnlineMatcher._odometry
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


try:  # built by `pip install -e .` (pyproject.toml: ext-modules)
    from matcher.online._kernels import odometry_loop as run
except ImportError:  # a source tree never built: the same loop in Python
    run = run_python
