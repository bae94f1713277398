"""Local cubic fit (diss. §3.4, §5.1): exact cubics, circle heading/curvature, step smoothing."""

from __future__ import annotations

import numpy as np
import pytest

from matcher.localfit import fit_local_cubic, grid_over


def test_grid_over_uses_multiples_of_step() -> None:
    g = grid_over(3.2, 10.1, 2.0)
    np.testing.assert_allclose(g, [4.0, 6.0, 8.0, 10.0])
    assert grid_over(5.0, 4.0, 1.0).size == 0
    with pytest.raises(ValueError):
        grid_over(0.0, 1.0, 0.0)


def test_exact_recovery_of_a_cubic_far_from_origin() -> None:
    # large absolute arclengths: centred arguments keep this exact
    rng = np.random.default_rng(1)
    x = np.sort(rng.uniform(100_000.0, 100_400.0, 3000))
    x0 = 100_200.0

    def f(s):
        d = s - x0
        return 2.0 - 0.5 * d + 1e-3 * d**2 + 2e-6 * d**3

    fit = fit_local_cubic(x, f(x), grid_over(100_040.0, 100_360.0, 1.0))
    assert fit.valid.all()
    s = rng.uniform(100_040.0, 100_360.0, 500)
    np.testing.assert_allclose(fit.value(s), f(s), rtol=0, atol=1e-7)
    d = s - x0
    np.testing.assert_allclose(fit.derivative(s), -0.5 + 2e-3 * d + 6e-6 * d**2, atol=1e-9)
    np.testing.assert_allclose(fit.second_derivative(s), 2e-3 + 12e-6 * d, atol=1e-9)
    assert np.nanmax(fit.sigma) < 1e-6


def test_circle_heading_is_linear_and_curvature_constant() -> None:
    radius = 80.0
    s = np.arange(0.0, 400.0, 0.37)
    heading = 0.3 + s / radius
    noise = np.random.default_rng(2).normal(0, 1e-3, s.size)
    fit = fit_local_cubic(s, heading + noise, grid_over(0, 400, 1.0))
    inner = (fit.grid > 30) & (fit.grid < 370)
    np.testing.assert_allclose(fit.values[inner], 0.3 + fit.grid[inner] / radius, atol=1e-3)
    np.testing.assert_allclose(fit.derivatives[inner], 1 / radius, atol=2e-4)


def test_step_function_is_smoothed_over_the_window() -> None:
    # a map heading step (polygon vertex) becomes a smooth transition of width ~2·half_window
    s = np.arange(0.0, 300.0, 1.0)
    step = np.where(s < 150.0, 0.0, 1.0)
    fit = fit_local_cubic(s, step, grid_over(0, 299, 1.0), half_window=30.0)
    v = fit.values
    assert np.all(np.abs(v[(fit.grid < 115) | (fit.grid > 185)] - step[(s < 115) | (s > 185)])
                  < 1e-9)                               # untouched outside the window
    assert abs(fit.value(149.5) - 0.5) < 0.05            # centre of the transition
    curvature = fit.derivatives
    peak = fit.grid[np.nanargmax(curvature)]
    assert abs(peak - 149.5) <= 1.0                     # curvature maximum at the vertex
    # area under the curvature equals the heading change (1 rad)
    assert abs(np.nansum(curvature) * 1.0 - 1.0) < 0.02


def test_sparse_or_empty_windows_are_invalid_not_garbage() -> None:
    x = np.array([0.0, 1.0, 2.0, 3.0, 100.0, 101.0, 102.0])
    y = x**2
    fit = fit_local_cubic(x, y, np.array([1.5, 101.0, 200.0]), half_window=30.0, min_span=1.0)
    assert fit.valid.tolist() == [True, False, False]
    assert fit.count.tolist() == [4, 3, 0]
    assert np.isnan(fit.value(101.0))
    # default span requirement: four samples bunched within 3 m of a 30 m window are refused
    fit_default = fit_local_cubic(x, y, np.array([1.5]))
    assert not fit_default.valid[0]


def test_weights_and_nan_samples() -> None:
    x = np.arange(0.0, 100.0, 1.0)
    y = 0.01 * x
    y_bad = y.copy()
    y_bad[50] = 1e6                    # gross outlier given zero weight
    y_bad[20] = np.nan                 # missing sample ignored
    w = np.ones_like(x)
    w[50] = 0.0
    fit = fit_local_cubic(x, y_bad, grid_over(0, 99, 1.0), weights=w)
    np.testing.assert_allclose(fit.values, 0.01 * fit.grid, atol=1e-9)


def test_evaluation_outside_grid_is_nan_and_scalar_in_scalar_out() -> None:
    x = np.arange(0.0, 100.0, 0.5)
    fit = fit_local_cubic(x, np.sin(x / 20), grid_over(0, 99.5, 1.0))
    assert isinstance(fit.value(50.2), float)
    assert np.isnan(fit.value(-0.6)) and np.isfinite(fit.value(-0.4))
    assert np.isnan(fit.derivative(np.array([200.0])))[0]


def test_large_input_is_chunked_and_matches_small_input() -> None:
    x = np.arange(0.0, 20_000.0, 0.25)      # 80k samples, 20k grid points, ~240 per window
    y = np.sin(x / 50.0)
    fit = fit_local_cubic(x, y, grid_over(0, 20_000, 1.0))
    sub = fit_local_cubic(x[:4000], y[:4000], grid_over(0, 999, 1.0))
    np.testing.assert_allclose(fit.coeffs[100:900], sub.coeffs[100:900], atol=1e-10)
    inner = (fit.grid > 30) & (fit.grid < 19_970)
    np.testing.assert_allclose(fit.derivatives[inner], np.cos(fit.grid[inner] / 50) / 50,
                               atol=1e-4)


def test_non_uniform_grid_uses_nearest_grid_point() -> None:
    x = np.arange(0.0, 200.0, 0.5)
    grid = np.array([40.0, 41.0, 45.0, 60.0, 100.0])
    fit = fit_local_cubic(x, x**2, grid)
    s = np.array([40.2, 43.1, 52.0, 53.0, 81.0, 100.4, 130.0, 30.0])
    np.testing.assert_allclose(fit.value(s[:6]), s[:6] ** 2, atol=1e-8)
    assert np.isnan(fit.value(s[6:])).all()       # beyond half the mean spacing from the ends


def test_matches_per_grid_point_polyfit_on_irregular_noisy_data() -> None:
    rng = np.random.default_rng(9)
    x = np.sort(rng.uniform(12_000.0, 12_700.0, 2500))        # irregular, far from 0
    y = np.sin(x / 40.0) + rng.normal(0, 0.05, x.size)
    w = rng.uniform(0.2, 3.0, x.size)
    grid = grid_over(12_000.0, 12_700.0, 7.0)
    fit = fit_local_cubic(x, y, grid, weights=w)
    for j in range(0, grid.size, 9):
        sel = np.abs(x - grid[j]) <= 30.0
        d = x[sel] - grid[j]
        ref = np.polyfit(d, y[sel], 3, w=np.sqrt(w[sel]))[::-1]
        np.testing.assert_allclose(fit.coeffs[j], ref, rtol=1e-8, atol=1e-11)
        resid = y[sel] - np.polyval(ref[::-1], d)
        assert fit.sigma[j] == pytest.approx(np.sqrt(np.sum(w[sel] * resid**2) / (sel.sum() - 4)),
                                             rel=1e-8)


def test_standstill_samples_at_few_arclengths_are_singular_not_garbage() -> None:
    # a car standing still logs many samples at the same arclength: 3 distinct places only
    x = np.repeat([0.0, 10.0, 20.0], 40)
    fit = fit_local_cubic(x, np.repeat([1.0, 2.0, 0.5], 40), np.array([10.0]))
    assert fit.count[0] == 120 and not fit.valid[0]
    x4 = np.repeat([0.0, 7.0, 14.0, 20.0], 30)                # four distinct places suffice
    ok = fit_local_cubic(x4, x4**3, np.array([10.0]))
    np.testing.assert_allclose(ok.value(10.0), 1000.0, rtol=1e-9)


def test_uniform_fast_path_is_the_same_local_cubic() -> None:
    """The engine's Savitzky–Golay path (:func:`matcher.online.profilefit.uniform_local_cubic`)
    is the same least-squares cubic as :func:`fit_local_cubic` a half window from the ends."""
    from matcher.online.profilefit import uniform_local_cubic

    s = np.arange(0.0, 400.0, 0.5)
    y = np.sin(s / 37.0) + 0.01 * np.cos(s / 3.0)
    fast = uniform_local_cubic(0.0, 0.5, y, 30.0)
    # ±30 m = 60 samples either side; 30.25 keeps the window's edge off a sample
    slow = fit_local_cubic(s, y, s, half_window=30.25)
    inner = (s >= 30.0) & (s <= s[-1] - 30.0)
    np.testing.assert_allclose(fast.coeffs[inner], slow.coeffs[inner], rtol=0, atol=1e-9)
    assert fast.half_window == 30.0


@pytest.mark.parametrize("which", [0, 1, 2])
def test_compiled_evaluation_equals_the_numpy_expressions_to_the_bit(which) -> None:
    """``LocalCubicFit.value/derivative/second_derivative`` on a uniform grid run in C
    (``_kernels.local_cubic_eval``); the oracle is the numpy path they replaced: the same
    nearest row, NaN outside the grid and for NaN, the same Horner operations."""
    from oracles.kernels import local_cubic_eval as numpy_twin

    from matcher.online.profilefit import uniform_local_cubic

    rng = np.random.default_rng(7)
    values = np.cumsum(rng.normal(size=900)) * 0.01
    fit = uniform_local_cubic(-451.5, 0.5, values, 30.0)
    assert fit._uniform_step > 0
    g = fit.grid
    s = np.concatenate([rng.uniform(g[0] - 3.0, g[-1] + 3.0, 5000),
                        g, g + 0.25, g - 0.25, [np.nan, np.inf, -np.inf, g[0] - 0.25,
                                                g[-1] + 0.25, g[-1] + 0.2500001]])
    got = {0: fit.value, 1: fit.derivative, 2: fit.second_derivative}[which](s)
    want = numpy_twin(fit.coeffs, g, fit._uniform_step, s, which)
    assert got.tobytes() == want.tobytes()
    assert np.isnan(got[-6:-3]).all() and np.isfinite(got[:5000][
        (s[:5000] > g[0]) & (s[:5000] < g[-1])]).all()
    scalar = {0: fit.value, 1: fit.derivative, 2: fit.second_derivative}[which](float(s[3]))
    assert isinstance(scalar, float) and scalar == want[3]


def test_uniform_step_is_the_mean_of_the_steps_as_numpy_forms_it() -> None:
    """The uniform-grid check (written without numpy's wrappers) gives ``np.diff(g).mean()``
    to the bit where every step is within 1e-9 of it, and 0 for other grids."""
    from matcher.localfit import LocalCubicFit

    rng = np.random.default_rng(3)
    grids = [s0 + step * np.arange(n) for s0, step, n in
             ((-451.5, 0.5, 900), (123456.7, 1.0, 301), (0.1, 0.1, 7), (-3.0, 2.0, 2))]
    grids += [np.sort(rng.uniform(0, 100, 50)), np.array([0.0, 1.0, np.nan, 3.0]),
              np.arange(10.0)[::-1].copy(), np.array([5.0])]
    for g in grids:
        d = np.diff(g)
        want = float(d.mean()) if g.size > 1 else 0.0
        if not (want > 0 and np.all(np.abs(d - want) <= 1e-9 * max(want, 1.0))):
            want = 0.0
        fit = LocalCubicFit(g, np.zeros((g.size, 4)), np.zeros(g.size, np.int64), 30.0)
        assert fit._uniform_step == want
