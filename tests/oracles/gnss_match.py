"""``matcher.online.alternatives.match_gnss_only`` in plain Python, as the engine had it before
``matcher/online/_kernels.c`` (section 5, ``gnss_match``) took it over: the oracle
``tests/online/test_gnss_match_oracle.py`` checks the C against, bit for bit."""

from __future__ import annotations

import math

from matcher.online.alternatives import Alternative, EdgeGeometryCache, project_on_links_py


def match_gnss_only(cache: EdgeGeometryCache, alts: list[Alternative], fix: tuple,
                    evidence: bool, hard2: float = math.inf, lost: float = math.inf) -> bool:
    """The fix against each alternative's route as one more residual of its window; with
    ``hard2``/``lost`` (the light epoch) nothing changes and False where either gate fails."""
    gx, gy, d, disp, disp_len, s_meas, window_m, weight, dweight, fit_gate = fix
    tentative = not (math.isinf(hard2) and math.isinf(lost))
    for alt in alts:
        margin = max(15.0, 0.6 * d + 8.0)
        centre = alt.s + d
        s_new, dist, heading = project_on_links_py(
            cache, alt.tail_edges(centre - margin - 1.0), gx, gy, max(centre - margin, alt.s),
            centre + margin)
        r2 = dist * dist
        if weight:
            dt = s_new - alt.s - d
            r2 += weight * dt * dt
        if disp is not None:
            ex = disp[0] - disp_len * math.cos(heading)
            ey = disp[1] - disp_len * math.sin(heading)
            r2 += dweight * (ex * ex + ey * ey)
        if tentative:
            if r2 > hard2:
                return False
            residuals = alt.residuals
            total, n, k = alt.sum_r2 + r2, len(residuals) + 1, 0
            while k < n - 1 and residuals[k][0] < s_meas - window_m:
                total -= residuals[k][1]
                k += 1
            if math.sqrt(max(total, 0.0) / (n - k)) > lost:
                return False
        if evidence:
            alt.evidence_m += d
        alt.fit_offset = None
        alt.s = s_new
        if dist <= fit_gate:
            alt.fitted_s = s_new
        add_residual(alt, s_meas, r2, window_m)
    return True


def add_residual(alt: Alternative, s_measured: float, r2: float, window_m: float) -> None:
    """Alternative.add_residual: (s_measured, r²) into the window, Σ r² and σ0 kept."""
    residuals = alt.residuals
    residuals.append((s_measured, r2))
    total = alt._sum_r2 + r2
    while residuals and residuals[0][0] < s_measured - window_m:
        total -= residuals.popleft()[1]
    alt._sum_r2 = total
    alt.sigma0 = math.sqrt(max(total, 0.0) / len(residuals)) if residuals else math.inf
