"""The branch test's heading misfit in numpy, as ``matcher/online/decision.py`` had it before
``matcher/online/_kernels.c`` (section 13, ``branch_misfit``) took it over: the oracle
``tests/online/test_branch_oracle.py`` checks the C against, bit for bit."""

from __future__ import annotations

import numpy as np


def side_index(starts: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Index of the route side each arclength s lies on (the first and last beyond the ends)."""
    return np.clip(np.searchsorted(starts, s, side="right") - 1, 0, starts.size - 1)


def branch_misfit(heading: np.ndarray, starts: np.ndarray, s: float, phi_pre: np.ndarray,
                  back_pre: np.ndarray, phi_post: np.ndarray, back_post: np.ndarray,
                  w: np.ndarray, slacks: np.ndarray, atan2=np.arctan2) -> float:
    """Σ Δs·(measured − route heading)² over a stretch's samples after the branch point (the
    route heading the least off over the slacks), the heading offset taken out as measured
    over the samples before it; the route at arclength s, the samples ``back_*`` behind it."""
    def route_h(q: np.ndarray) -> np.ndarray:
        return heading[side_index(starts, q)]

    d = phi_pre - route_h(s - back_pre)
    add = np.add.reduce
    b = float(atan2(add(np.sin(d)) / d.size, add(np.cos(d)) / d.size))
    q = s - back_post
    h = route_h((q[None, :] + slacks[:, None]).ravel()).reshape(slacks.size, q.size)
    e = np.abs(np.remainder((phi_post - b)[None, :] - h + np.pi, 2 * np.pi) - np.pi)
    e = e.min(axis=0)
    return float(add(w * e * e))
