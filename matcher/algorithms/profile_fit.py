"""Heading-image and curvature-image matching by least squares, batch and recursive (6.1.2, 6.1.3).

Model (dissertation 6.1.2): measured arclength x_i, map arclength y_i = m_b·x_i − u_b, and

    f1(x_i) + v_i = a·f2(m_b·x_i − u_b) + b

with f1 the measured profile (heading or curvature), f2 the map profile, and four unknowns: value
scale a, value offset b, arclength scale m_b and arclength shift u_b. The map profile enters only
through two callables, value f2(y) and derivative f2'(y), evaluated from the stored local
polynomial coefficients (interpolation is not good enough, 6.1.2): pass ``fit.value`` and
``fit.derivative`` of a :class:`matcher.localfit.LocalCubicFit`, or a route profile's
``heading_at`` / ``curvature_at`` (heading image) or ``curvature_at`` /
``curvature_derivative_at`` (curvature image). Map values outside the route are NaN; such samples
drop out of the adjustment.

Numerics: internally the arclength model is centred on a reference measured arclength x_r,
y = m_b·(x − x_r) + t, so shift and scale are nearly uncorrelated; results are reported in the
dissertation's parameters (u_b = m_b·x_r − t) with the covariance propagated exactly.

The recursive form (6.1.3) is the group-wise adjustment = Kalman filter with identity dynamics:
each new group of samples updates (estimate, cofactor matrix, vᵀPv) without revisiting old
samples; on linear problems it equals the batch adjustment exactly. Non-linearity is handled as
in the dissertation by re-linearising at the newest estimate until the update stops changing.

Failures (too little overlap, flat map profile, divergence, no convergence) come back as results
with ``success``/``converged`` false and a message; the route decision treats them as evidence.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "PARAMETER_NAMES",
    "ProfileFitResult",
    "ProfileFitState",
    "fit_profile",
    "groupwise_update",
    "update_profile_fit",
]

ProfileImage = Literal["heading", "curvature"]
MapFunction = Callable[[NDArray[np.float64]], NDArray[np.float64]]

#: Order of the estimate vector and covariance rows/columns.
PARAMETER_NAMES = ("value_scale", "value_offset", "arclength_scale", "arclength_shift")

_MIN_EIG = 1e-12          # of the column-normalised normal matrix: below = undetermined
_MAX_SCALE_DEVIATION = 0.5  # |m_b − 1| beyond this the iteration has run away
_BACKTRACK = 6
#: a Gauss–Newton step that cannot descend but stays within this many σ counts as converged:
#: the map profile is evaluated per nearest grid polynomial, so the objective has small jumps
_STALL_SIGMAS = 2.0


@dataclass(frozen=True)
class ProfileFitState:
    """What the recursive form carries between groups (6.1.3): internal estimate θ = (a, b, m_b,
    t) with y = m_b·(x − x_ref) + t, its cofactor matrix Q = N⁻¹, the weighted residual square
    sum vᵀPv, the number of samples absorbed so far and which parameters are estimated."""

    theta: NDArray[np.float64]
    cofactor: NDArray[np.float64]
    x_ref: float
    vtpv: float
    n_samples: int
    free: tuple[bool, bool, bool, bool] = (True, True, True, True)


@dataclass(frozen=True)
class ProfileFitResult:
    """Outcome of a profile fit (batch or recursive).

    ``estimate`` = (a, b, m_b, u_b) in :data:`PARAMETER_NAMES` order, ``covariance`` = σ0²·N⁻¹
    (4×4), ``sigma0`` the a-posteriori σ of one unit-weight observation. ``success`` false means
    the estimate is unusable (``message`` says why); ``converged`` false alone means the
    iteration limit was hit. ``state`` feeds :func:`update_profile_fit` with the next group.
    """

    image: ProfileImage
    estimate: NDArray[np.float64]
    covariance: NDArray[np.float64]
    sigma0: float
    converged: bool
    success: bool
    message: str
    iterations: int
    n_used: int
    state: ProfileFitState | None

    @property
    def value_scale(self) -> float:
        return float(self.estimate[0])

    @property
    def value_offset(self) -> float:
        return float(self.estimate[1])

    @property
    def arclength_scale(self) -> float:
        return float(self.estimate[2])

    @property
    def arclength_shift(self) -> float:
        return float(self.estimate[3])

    @property
    def standard_errors(self) -> NDArray[np.float64]:
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    @property
    def sigma_shift(self) -> float:
        """σ of the arclength shift u_b: the quality figure of the profile methods (6.3, 8.4)."""
        return float(self.standard_errors[3])

    def map_arclength(self, x: ArrayLike) -> NDArray[np.float64] | float:
        """Map arclength y = m_b·x − u_b of a measured arclength x (where the vehicle is)."""
        y = self.arclength_scale * np.asarray(x, dtype=float) - self.arclength_shift
        return float(y) if np.ndim(y) == 0 else y

    def map_arclength_sigma(self, x: float) -> float:
        """σ of the map arclength at measured arclength x (propagated from the covariance)."""
        g = np.array([0.0, 0.0, x, -1.0])
        return float(np.sqrt(max(g @ self.covariance @ g, 0.0)))


# --------------------------------------------------------------------------------------------
# linearisation shared by batch and recursive form


@dataclass
class _Linearisation:
    design: NDArray[np.float64]    # A, rows of used samples, columns for θ = (a, b, m, t)
    misclosure: NDArray[np.float64]  # l = f1 − (a·f2(y) + b)
    weight: NDArray[np.float64]
    n_used: int
    used: NDArray[np.bool_]          # which of all samples overlap the map profile
    full_misclosure: NDArray[np.float64]  # l for all samples, NaN where unused


def _linearise(theta, x, f1, w, x_ref, map_value, map_derivative) -> _Linearisation:
    a, b, m, t = theta
    dx = x - x_ref
    y = m * dx + t
    f2 = np.asarray(map_value(y), dtype=float)
    d2 = np.asarray(map_derivative(y), dtype=float)
    use = np.isfinite(f2) & np.isfinite(d2)
    slope = a * d2[use]
    design = np.column_stack((f2[use], np.ones(slope.size), slope * dx[use], slope))
    full = f1 - (a * f2 + b)
    return _Linearisation(design, full[use], w[use], int(use.sum()), use,
                          np.where(use, full, np.nan))


def _normal(lin: _Linearisation) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    wa = lin.design * lin.weight[:, None]
    return lin.design.T @ wa, wa.T @ lin.misclosure


def _solve(normal: NDArray[np.float64], rhs: NDArray[np.float64], free: NDArray[np.bool_]):
    """Solve N·dθ = rhs for the free parameters with column normalisation (fixed ones: step 0,
    cofactor rows 0); None when the free block is (numerically) singular."""
    sub = normal[np.ix_(free, free)]
    d = np.sqrt(np.diag(sub))
    if not np.all(d > 0):
        return None
    scaled = sub / np.outer(d, d)
    eig = np.linalg.eigvalsh(scaled)
    if eig[0] < _MIN_EIG * eig[-1]:
        return None
    inv = np.zeros_like(normal)
    inv[np.ix_(free, free)] = np.linalg.inv(scaled) / np.outer(d, d)
    return inv @ rhs, inv


def _to_public(theta, cofactor, x_ref, sigma0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """θ = (a, b, m, t) → (a, b, m_b, u_b) with u_b = m·x_ref − t; covariance by J·Q·Jᵀ·σ0²."""
    a, b, m, t = theta
    jac = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, x_ref, -1.0]])
    return np.array([a, b, m, m * x_ref - t]), sigma0**2 * (jac @ cofactor @ jac.T)


def _prepare(x, f1, weights):
    xa = np.asarray(x, dtype=float).ravel()
    fa = np.asarray(f1, dtype=float).ravel()
    wa = np.ones_like(xa) if weights is None else np.asarray(weights, dtype=float).ravel()
    if not (xa.shape == fa.shape == wa.shape):
        raise ValueError(f"x, values and weights differ in length: {xa.size}, {fa.size}, "
                         f"{wa.size}")
    keep = np.isfinite(xa) & np.isfinite(fa) & np.isfinite(wa) & (wa > 0)
    return xa[keep], fa[keep], wa[keep]


def _failure(image, theta, x_ref, message, iterations, n_used, state=None) -> ProfileFitResult:
    estimate, _ = _to_public(theta, np.zeros((4, 4)), x_ref, 0.0)
    return ProfileFitResult(image, estimate, np.full((4, 4), np.nan), float("nan"), False, False,
                            message, iterations, n_used, state)


def _wrms(lin: _Linearisation) -> float:
    return float(np.sum(lin.weight * lin.misclosure**2) / max(lin.n_used, 1))


def _step_small(step, theta, cofactor, rms, tolerance) -> bool:
    """Converged when every update is below ``tolerance`` × its standard error (or negligible
    relative to the parameter, for exact data where σ0 = 0)."""
    se = np.sqrt(np.clip(np.diag(cofactor), 0.0, None)) * np.sqrt(rms)
    bound = np.maximum(tolerance * se, 1e-10 * (1.0 + np.abs(theta)))
    return bool(np.all(np.abs(step) <= bound))


# --------------------------------------------------------------------------------------------
# batch adjustment (6.1.2)


def fit_profile(
    x: ArrayLike,
    values: ArrayLike,
    map_value: MapFunction,
    map_derivative: MapFunction,
    initial_shift: float,
    image: ProfileImage = "curvature",
    initial_value_scale: float = 1.0,
    initial_arclength_scale: float = 1.0,
    initial_value_offset: float | None = None,
    weights: ArrayLike | None = None,
    fix_value_scale: bool = False,
    fix_arclength_scale: bool = False,
    max_iterations: int = 20,
    tolerance: float = 1e-3,
    min_points: int = 10,
) -> ProfileFitResult:
    """Fit the measured profile (x, values) to a map profile: Gauss–Newton on the 4 unknowns.

    ``initial_shift`` is u_b's start value (from :func:`matcher.algorithms.correlate_profiles`);
    the scales start at 1 and the offset b, which enters linearly, at the mean misclosure unless
    given. Steps that increase the weighted square sum are halved (a few times) so a poor
    start cannot throw the iteration off the route. ``fix_value_scale`` keeps a at its start
    value (a profile with almost no variation cannot separate a from b);
    ``fix_arclength_scale`` keeps m_b (a stretch too short to separate scale from shift). Fixed
    parameters get zero variance and do not count as unknowns in σ0.
    """
    free = np.array([not fix_value_scale, True, not fix_arclength_scale, True])
    xa, fa, wa = _prepare(x, values, weights)
    x_ref = float(np.mean(xa)) if xa.size else 0.0
    m0 = float(initial_arclength_scale)
    theta = np.array([float(initial_value_scale), 0.0, m0, m0 * x_ref - float(initial_shift)])
    if xa.size < min_points:
        return _failure(image, theta, x_ref, f"only {xa.size} usable samples "
                        f"(need {min_points})", 0, xa.size)
    lin = _linearise(theta, xa, fa, wa, x_ref, map_value, map_derivative)
    if lin.n_used < min_points:
        return _failure(image, theta, x_ref, f"only {lin.n_used} samples overlap the map "
                        f"profile at the start shift (need {min_points})", 0, lin.n_used)
    if initial_value_offset is None:
        theta[1] = float(np.average(lin.misclosure, weights=lin.weight))
    else:
        theta[1] = float(initial_value_offset)
    lin = _linearise(theta, xa, fa, wa, x_ref, map_value, map_derivative)
    return _iterate(image, theta, lin, xa, fa, wa, x_ref, map_value, map_derivative,
                    max_iterations, tolerance, min_points, prior=None, free=free)


def _iterate(image, theta, lin, xa, fa, wa, x_ref, map_value, map_derivative, max_iterations,
             tolerance, min_points, prior: ProfileFitState | None,
             free: NDArray[np.bool_]) -> ProfileFitResult:
    """Gauss–Newton (batch) or iterated group update (prior given) until the step is small."""
    prior_normal = None if prior is None else _pseudo_normal(prior)
    converged = rough = False
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        solved = (_solve(*_normal(lin), free) if prior is None
                  else _kalman_step(prior, theta, lin))
        if solved is None:
            return _failure(image, theta, x_ref, "normal matrix singular: the map profile is "
                            "flat over the window, shift and scale are undetermined",
                            iterations, lin.n_used, prior)
        step, cofactor = solved
        accepted = False
        for _ in range(_BACKTRACK):
            trial = theta + step
            trial_lin = _linearise(trial, xa, fa, wa, x_ref, map_value, map_derivative)
            # compare on the samples that overlap the map before and after the step: samples
            # entering or leaving a gap of the map profile must not count as (no) descent
            common = lin.used & trial_lin.used
            if trial_lin.n_used >= min_points and common.any() and \
                    _objective(trial_lin, trial, prior, prior_normal, wa, common) <= \
                    _objective(lin, theta, prior, prior_normal, wa, common) * (1 + 1e-9):
                accepted = True
                break
            step = 0.5 * step
        if not accepted:
            # no decrease along the Gauss–Newton direction: at the minimum of a (piecewise
            # polynomial, slightly rough) objective when the step is statistically
            # insignificant; otherwise the linearisation has lost the minimum: diverging
            full_step = step * 2**_BACKTRACK
            if _step_small(full_step, theta, cofactor, _wrms(lin), _STALL_SIGMAS):
                converged = True
                rough = True
                break
            return _failure(image, theta, x_ref, "no descent along the Gauss-Newton step "
                            "(diverging fit)", iterations, lin.n_used, prior)
        theta, lin = trial, trial_lin
        if abs(theta[2] - 1.0) > _MAX_SCALE_DEVIATION or not np.all(np.isfinite(theta)):
            return _failure(image, theta, x_ref, f"diverged: arclength scale {theta[2]:.3f}",
                            iterations, lin.n_used, prior)
        if _step_small(step, theta, cofactor, _wrms(lin), tolerance):
            converged = True
            break
    return _finish(image, theta, lin, x_ref, prior, prior_normal, converged, iterations,
                   max_iterations, rough, free)


def _pseudo_normal(prior: ProfileFitState) -> NDArray[np.float64]:
    """N̄ = Q̄⁻¹ on the free parameters (fixed ones have zero cofactor and zero information)."""
    free = np.array(prior.free)
    normal = np.zeros((4, 4))
    normal[np.ix_(free, free)] = np.linalg.inv(prior.cofactor[np.ix_(free, free)])
    return normal


def _kalman_step(prior: ProfileFitState, theta, lin: _Linearisation):
    """Iterated group update (6.1.3) linearised at θ: the new group's pseudo-observations
    l₂ − f(θ) + A₂·θ enter the linear group-wise adjustment with prior (θ̄, Q̄)."""
    if lin.n_used == 0:
        return None
    pseudo = lin.misclosure + lin.design @ theta
    new_theta, new_q = groupwise_update(prior.theta, prior.cofactor, lin.design, pseudo,
                                        1.0 / lin.weight)
    if not np.all(np.isfinite(new_theta)):
        return None
    return new_theta - theta, new_q


def _objective(lin, theta, prior, prior_normal, weight, common) -> float:
    """Weighted square sum over the ``common`` samples (+ prior term in the recursive form)."""
    value = float(np.sum(weight[common] * lin.full_misclosure[common] ** 2))
    if prior is not None:
        d = theta - prior.theta
        value += float(d @ prior_normal @ d)
    return value


def _finish(image, theta, lin, x_ref, prior, prior_normal, converged, iterations,
            max_iterations, rough, free) -> ProfileFitResult:
    normal, _ = _normal(lin)
    vtpv = float(np.sum(lin.weight * lin.misclosure**2))
    n_total = lin.n_used
    if prior is not None:
        normal = normal + prior_normal
        d = theta - prior.theta
        vtpv += prior.vtpv + float(d @ prior_normal @ d)
        n_total += prior.n_samples
    solved = _solve(normal, np.zeros(4), free)
    if solved is None:
        return _failure(image, theta, x_ref, "normal matrix singular at the solution",
                        iterations, lin.n_used, prior)
    cofactor = solved[1]
    dof = n_total - int(free.sum())
    sigma0 = float(np.sqrt(vtpv / dof)) if dof > 0 else float("nan")
    estimate, covariance = _to_public(theta, cofactor, x_ref, sigma0)
    state = ProfileFitState(theta.copy(), cofactor, x_ref, vtpv, n_total,
                            tuple(bool(f) for f in free))
    message = (f"converged after {iterations} iteration(s)" if converged
               else f"not converged after {max_iterations} iterations")
    if rough:
        message += " (last step within 2σ did not descend: rough map profile)"
    return ProfileFitResult(image, estimate, covariance, sigma0, converged, True, message,
                            iterations, n_total, state)


# --------------------------------------------------------------------------------------------
# recursive (group-wise) form (6.1.3)


def update_profile_fit(
    previous: ProfileFitResult,
    x: ArrayLike,
    values: ArrayLike,
    map_value: MapFunction,
    map_derivative: MapFunction,
    weights: ArrayLike | None = None,
    max_iterations: int = 20,
    tolerance: float = 1e-3,
    min_points: int = 1,
) -> ProfileFitResult:
    """Absorb a new group of samples into a previous fit without revisiting the old samples.

    Group-wise adjustment / Kalman update with identity dynamics (6.1.3): the previous estimate
    and cofactor matrix act as prior information; the new group is linearised at the newest
    estimate and the update re-iterated until it stops changing; then the cofactor matrix and
    vᵀPv are updated once. Each iteration is one :func:`groupwise_update` (Kalman gain form,
    a solve of group size: meant for small groups; fit a long first stretch with
    :func:`fit_profile`). ``previous`` must carry a ``state`` (a successful fit). A group that
    cannot be absorbed returns a failed result that still carries the previous state.
    """
    state = previous.state
    if state is None:
        raise ValueError("previous fit carries no state (it failed); start a new batch fit")
    xa, fa, wa = _prepare(x, values, weights)
    theta = state.theta.copy()
    lin = _linearise(theta, xa, fa, wa, state.x_ref, map_value, map_derivative)
    if lin.n_used < min_points:
        return _failure(previous.image, theta, state.x_ref,
                        f"only {lin.n_used} new samples overlap the map profile", 0,
                        lin.n_used, state)
    return _iterate(previous.image, theta, lin, xa, fa, wa, state.x_ref, map_value,
                    map_derivative, max_iterations, tolerance, min_points, prior=state,
                    free=np.array(state.free))


def groupwise_update(
    estimate: ArrayLike,
    cofactor: ArrayLike,
    design: ArrayLike,
    observations: ArrayLike,
    observation_cofactor: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One linear group-wise adjustment step (6.1.3), returning (new estimate, new cofactor).

    With prior x̄, Q̄xx and a new group l₂ = A₂·x + v₂ of cofactor Q₂₂:
    K = Q̄xx·A₂ᵀ·(Q₂₂ + A₂·Q̄xx·A₂ᵀ)⁻¹, x = x̄ + K·(l₂ − A₂·x̄), Q = Q̄xx − K·A₂·Q̄xx.
    (The printed formula writes A₁ᵀ in K; A₂ᵀ is meant.) This is the Kalman measurement update
    with identity dynamics and equals the one-shot adjustment of all groups exactly.

    ``observation_cofactor`` is Q₂₂ as a full matrix, or a 1-D array of its diagonal
    (uncorrelated observations; default: identity). For uncorrelated groups larger than the
    number of unknowns the same gain is formed as K = (Q̄xx⁻¹ + A₂ᵀP₂A₂)⁻¹·A₂ᵀP₂ (matrix
    inversion lemma), so the cost stays that of a u×u solve instead of a group-sized one.
    Unknowns with zero prior variance stay fixed.
    """
    xb = np.asarray(estimate, dtype=float)
    q = np.asarray(cofactor, dtype=float)
    a2 = np.atleast_2d(np.asarray(design, dtype=float))
    l2 = np.atleast_1d(np.asarray(observations, dtype=float))
    q22 = np.ones(l2.size) if observation_cofactor is None else np.asarray(
        observation_cofactor, dtype=float)
    if q22.ndim == 1 and l2.size > xb.size:
        # parameters with zero prior variance (held fixed) receive no update, as in the
        # Kalman form; the information form is taken over the others only
        free = np.diag(q) > 0
        atp = a2[:, free].T / q22
        block = np.linalg.inv(np.linalg.inv(q[np.ix_(free, free)]) + atp @ a2[:, free])
        new_q = np.zeros_like(q)
        new_q[np.ix_(free, free)] = block
        gain = np.zeros((xb.size, l2.size))
        gain[free] = block @ atp
    else:
        q22 = np.diag(q22) if q22.ndim == 1 else q22
        qa = q @ a2.T
        gain = np.linalg.solve((q22 + a2 @ qa).T, qa.T).T
        new_q = q - gain @ a2 @ q
    new = xb + gain @ (l2 - a2 @ xb)
    return new, 0.5 * (new_q + new_q.T)
