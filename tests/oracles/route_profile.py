"""The online engine's route profile as ``matcher/online/fitting.py`` made it for every route
before the chains' prefixes (``UniformCubicPrefixes``) took over: the oracle
``tests/online/test_fit_fast_paths.py`` checks them against, bit for bit."""

from __future__ import annotations

import numpy as np

from matcher.online.profilefit import uniform_local_cubic


def route_profile(fit, alt):
    """``Fitting._route_profile`` without its caches: the local cubic fit of the side headings
    of the alternative's route around the window, None when too short."""
    st = fit.state
    cfg = st.config
    s_lo = alt.s - cfg.window_m - 2 * cfg.half_window_m
    s_hi = alt.s + st._tuning.route_cache_m
    ss, heading, starts = fit._route_headings(alt.tail_edges(s_lo))
    if not (ss.size >= 2 and ss[-1] - ss[0] >= 2 * cfg.half_window_m):
        return None
    fine = np.arange(max(s_lo, ss[0]), min(s_hi, ss[-1]), st._tuning.fine_step_m)
    if fine.size < 2:
        return None
    steps = heading[np.clip(np.searchsorted(starts, fine, side="right") - 1, 0,
                            heading.size - 1)]
    out = uniform_local_cubic(fine[0], st._tuning.fine_step_m, steps, cfg.half_window_m)
    return out if np.isfinite(out.coeffs[:, 0]).all() else None


def route_curvature(fit, route):
    """``Fitting._route_curvature`` without its caches: the route profile's slope smoothed
    over ±4 fine steps."""
    step = fit.state._tuning.fine_step_m
    return uniform_local_cubic(route.grid[0], step, route.coeffs[:, 1], 4 * step)
