"""The online profile fit (``matcher.online.profilefit.fit_profile``, dissertation 6.1) against
the plain textbook Gauss-Newton it replaces (design matrix, normal equations, LAPACK inverse):
same iterations, same verdicts, estimates to 1e-9.

On uniform reference grids the fit runs compiled (``_kernels.c``), on any other grid
through numpy; both are checked here. Both sum the normal equations in a fixed order and solve
them by a small Cholesky, so their last bits differ from a BLAS/LAPACK solution (whose own
last bits depend on the arrays' memory alignment); the tolerance says how far that may go.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from matcher.online.profilefit import fit_profile, overlaps, uniform_local_cubic


def _textbook(x, f1, reference, *, shift, scale=1.0, amplitude=1.0, offset=0.0,
              fix_amplitude=False, fix_scale=False, scale_sigma=None, tolerance=1e-3,
              max_iterations=20, min_points=8):
    p = np.array([amplitude, offset, scale, shift], dtype=float)
    free = np.array([not fix_amplitude, True, not fix_scale, True])
    inv = None
    v = np.empty(0)
    n_used = 0
    converged = False
    it = 0
    for it in range(1, max_iterations + 1):
        f2, d2 = reference.value_and_derivative(p[2] * x - p[3])
        ok = np.isfinite(f2) & np.isfinite(d2) & np.isfinite(f1)
        n_used = int(ok.sum())
        if n_used < min_points:
            return None
        xa, f2a, d2a = x[ok], f2[ok], d2[ok]
        design = np.column_stack((f2a, np.ones_like(xa), p[0] * d2a * xa,
                                  -p[0] * d2a))[:, free]
        v = f1[ok] - (p[0] * f2a + p[1])
        normal, rhs = design.T @ design, design.T @ v
        if scale_sigma is not None and free[2]:
            k = int(free[:2].sum())
            if it <= 2:
                w2 = max(float(v @ v) / max(n_used - 4, 1), 1e-12) / scale_sigma ** 2
            normal[k, k] += w2
            rhs[k] += w2 * (1.0 - p[2])
        inv = np.linalg.inv(normal)
        step = np.zeros(4)
        step[free] = inv @ rhs
        p = p + step
        if abs(step[3]) < tolerance and abs(step[2]) < tolerance * 0.1:
            converged = True
            break
    cov = np.zeros((4, 4))
    cov[np.ix_(free, free)] = inv
    sigma0 = float(np.sqrt(v @ v / max(n_used - int(free.sum()), 1)))
    return p, sigma0 ** 2 * cov, sigma0, converged, it, n_used


def _route_heading(n: int = 2400, step: float = 0.5) -> np.ndarray:
    """Heading of a road with a few curves of different sharpness (rad, every 0.5 m)."""
    s = np.arange(n) * step
    kappa = sum(a * np.exp(-0.5 * ((s - c) / w) ** 2)
                for a, c, w in ((1 / 40, 300, 15), (-1 / 80, 520, 30), (1 / 25, 800, 10),
                                (-1 / 60, 1000, 20)))
    return np.concatenate(([0.0], np.cumsum(kappa[:-1] * step)))


CASES = {
    "engine": {},  # ascending window, every sample on the route profile
    "nan_samples": {"nan_every": 17},
    "leaves_the_route": {"x_lo": -330.0},  # the far end maps before the profile starts
    "unsorted": {"shuffle": True},
    "fixed_amplitude": {"fit": {"fix_amplitude": True}},
    "fixed_scale": {"fit": {"fix_scale": True}},
    "both_fixed": {"fit": {"fix_amplitude": True, "fix_scale": True}},
    "no_prior": {"fit": {"scale_sigma": None}},
    "nonuniform_grid": {"nonuniform": True},  # the numpy loop, not the compiled one
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_same_as_textbook_gauss_newton(case):
    opts = CASES[case]
    rng = np.random.default_rng(len(case))
    heading = _route_heading()
    route = uniform_local_cubic(0.0, 0.5, heading, 30.0)
    if opts.get("nonuniform"):  # the same cubics, the grid points moved by a micrometre
        route = replace(route, grid=route.grid + 1e-6 * (np.arange(route.grid.size) % 2))
        assert route._uniform_step == 0.0
    x = np.arange(opts.get("x_lo", -240.0), 0.0, 1.0)
    true_shift, true_scale = -1005.3, 1.012
    f1 = 0.97 * route.value(true_scale * x - true_shift) + 0.2 + rng.normal(0, 0.003, x.size)
    if "nan_every" in opts:
        f1[:: opts["nan_every"]] = np.nan
    if opts.get("shuffle"):
        order = rng.permutation(x.size)
        x, f1 = x[order], f1[order]
    kwargs = {"shift": -1000.0, "offset": 0.1, "scale_sigma": 0.006, "tolerance": 0.005,
              **opts.get("fit", {})}
    fit = fit_profile(x, f1, route, **kwargs)
    p, cov, sigma0, converged, iterations, n = _textbook(x, f1, route, **kwargs)
    assert (fit.converged, fit.iterations, fit.n) == (converged, iterations, n)
    assert converged
    np.testing.assert_allclose(fit.estimate, p, rtol=1e-9, atol=1e-9)
    assert fit.sigma0 == pytest.approx(sigma0, rel=1e-9)
    np.testing.assert_allclose(fit.covariance, cov, rtol=1e-6, atol=1e-15)
    if "fit" not in opts:  # the fit finds the true parameters (within the noise)
        assert abs(fit.shift - true_shift) < 0.5
        assert abs(fit.scale - true_scale) < 0.01


def test_no_overlap_and_no_signal_fail_clearly():
    route = uniform_local_cubic(0.0, 0.5, _route_heading(), 30.0)
    x = np.arange(-240.0, 0.0, 1.0)
    off = fit_profile(x, np.zeros_like(x), route, shift=-5000.0)
    assert not off.converged and "overlap" in off.message
    flat = uniform_local_cubic(0.0, 0.5, np.full(2400, 0.3), 30.0)
    none = fit_profile(x, np.full_like(x, 0.3), flat, shift=-600.0)
    assert not none.converged and "singular" in none.message


def test_overlaps_is_any_finite_value():
    route = uniform_local_cubic(100.0, 0.5, _route_heading(), 30.0)
    holes = replace(route, coeffs=route.coeffs.copy())
    holes.coeffs[:1500] = np.nan  # no usable polynomial before s = 850 m
    rng = np.random.default_rng(5)
    for reference in (route, holes):
        for lo in (-400.0, 0.0, 600.0, 840.0, 1300.0, 5000.0):
            y = lo + np.sort(rng.uniform(0.0, 60.0, 40))
            expected = bool(np.isfinite(reference.value(y)).any())
            assert overlaps(reference, y) is expected, (lo, expected)
    assert overlaps(holes, np.array([851.0])) and not overlaps(holes, np.array([849.0]))


def test_last_curve_end_is_where_the_measured_profile_last_bends():
    """A heading profile that turns 90° over x ∈ [−200, −150] m and is straight after: the
    fit's arclength model is anchored at the curve's end, −150 m, not at the window's end;
    a straight profile has no curve and keeps the end."""
    from matcher.online.profilefit import last_curve_end

    x = np.arange(-270.0, -29.0, 1.0)
    heading = np.interp(x, [-200.0, -150.0], [0.0, np.pi / 2])
    assert last_curve_end(x, heading, curvature=False) == pytest.approx(-151.0, abs=1.0)
    assert last_curve_end(x, np.gradient(heading, x), curvature=True) == pytest.approx(
        -151.0, abs=1.0)
    assert last_curve_end(x, np.zeros_like(x), curvature=False) == x[-1]
