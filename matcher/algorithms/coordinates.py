"""Coordinate matching: translation, similarity (Helmert) and affine over all offsets (6.2).

Measured track and candidate route are resampled into equal line elements (Δl = 5 m by default):
m measured points, n route points. The m measured points are assigned to route points k … k+m−1
for every offset k = 0 … n−m; each offset gets a least-squares transformation of the measured
points onto the route points, and the offset with the smallest variance is the best match on that
route (6.2). Transformations, mapping measured (x, y) onto route (X, Y):

- translation (2 parameters, 6.2.1): X = x + c, Y = y + d; σ0² = Σ(vx²+vy²)/(2n−2);
- similarity / Helmert (4, 6.2.2): X = a·x − b·y + c, Y = b·x + a·y + d, closed form on centroid-
  reduced coordinates: a = Σ(x̄X̄+ȳȲ)/Σ(x̄²+ȳ²), b = Σ(x̄Ȳ−ȳX̄)/Σ(x̄²+ȳ²) (the printed "+" in b
  is a sign typo); σ0² = Σ(vx²+vy²)/(2n−4);
- affine (6, 6.2.3): X = a·x + b·y + c, Y = e·x + d·y + f; the normal matrix holds only measured
  coordinates, so it is built and inverted once per measured track and only the right-hand side
  changes per offset; σ0² = Σ(vx²+vy²)/(2n−6).

Helmert point error σ_pkt = √2·σ0 is the quality figure (6.2.2). All offsets are evaluated at
once from square sums (running sums and correlations: O(n·m) work in C, O(n) memory), and the
few best offsets are re-evaluated from explicit residuals, since the square-sum form cancels
for near-perfect fits. Coordinates
are reduced to their centroids first (numerics with projected coordinates of 10⁶ m).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "CoordinateMatch",
    "match_affine",
    "match_coordinates",
    "match_similarity",
    "match_translation",
    "resample_polyline",
]

CoordinateMethod = Literal["translation", "similarity", "affine"]
_PARAMS = {"translation": 2, "similarity": 4, "affine": 6}
_EXACT_FINALISTS = 4
_SHIFT_INDEX = {"translation": [0, 1], "similarity": [2, 3], "affine": [2, 5]}
_MIN_AFFINE_EIG_RATIO = 1e-10


@dataclass(frozen=True)
class CoordinateMatch:
    """Best transformation of a measured track onto one route, and σ0 for every offset.

    ``estimate`` holds the transformation parameters of the best offset: translation (c, d);
    similarity (a, b, c, d); affine (a, b, c, e, d, f) for X = a·x + b·y + c, Y = e·x + d·y + f.
    ``covariance`` is σ0²·N⁻¹ of those parameters. ``offset`` indexes the first route point
    assigned to the first measured point, i.e. the measured start lies ``offset·step`` metres
    along the resampled route. ``rotation`` [rad, counter-clockwise], ``scale_x``/``scale_y``
    (lengths of the images of the measured x and y unit vectors), ``determinant`` and
    ``reflected`` (determinant < 0: a mirrored fit, impossible for a real drive) describe the
    linear part. ``success`` false: no usable offset (``message`` says why).
    """

    method: CoordinateMethod
    estimate: NDArray[np.float64]
    covariance: NDArray[np.float64]
    sigma0: float
    offset: int
    step: float
    sigma0_by_offset: NDArray[np.float64]
    rotation: float
    scale_x: float
    scale_y: float
    determinant: float
    reflected: bool
    success: bool
    message: str

    @property
    def point_error(self) -> float:
        """Helmert point error σ_pkt = √(σx² + σy²) = √2·σ0 (6.2.2)."""
        return float(np.sqrt(2.0) * self.sigma0)

    @property
    def route_offset(self) -> float:
        """Arclength along the resampled route where the measured track starts [m]."""
        return self.offset * self.step

    def transform(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Apply the fitted transformation to measured points (k, 2) → route frame."""
        p = np.asarray(xy, dtype=float)
        lin, shift = _linear_part(self.method, self.estimate)
        return p @ lin.T + shift


def dead_reckoned_track(s: NDArray[np.float64], phi: NDArray[np.float64]
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(x, y) of a measured track from its arclength s and heading phi (rad, left +), from
    (0, 0): each step of the odometer along the chord heading, the mean of the headings at
    its ends (5.3). The coordinate methods fit it to a route; the corners and the start
    search lay it out the same way."""
    ds = np.diff(s)
    mid = 0.5 * (phi[1:] + phi[:-1])
    return (np.concatenate(([0.0], np.cumsum(ds * np.cos(mid)))),
            np.concatenate(([0.0], np.cumsum(ds * np.sin(mid)))))


def resample_polyline(xy: ArrayLike, step: float = 5.0) -> NDArray[np.float64]:
    """Points at arclength 0, step, 2·step, … along a polyline (k, 2), by linear interpolation
    between the vertices (6.2: equal line elements). Repeated vertices are harmless."""
    p = np.asarray(xy, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"polyline must be (k, 2), got shape {p.shape}")
    if not step > 0:
        raise ValueError(f"step must be positive, got {step!r}")
    if p.shape[0] < 2:
        return p.copy()
    s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))))
    keep = np.concatenate(([True], np.diff(s) > 0))
    s, p = s[keep], p[keep]
    targets = np.arange(0.0, s[-1] + 1e-9, step)
    return np.column_stack((np.interp(targets, s, p[:, 0]), np.interp(targets, s, p[:, 1])))


def match_translation(measured: ArrayLike, route: ArrayLike, step: float = 5.0) -> CoordinateMatch:
    """Mean shift vector per offset (6.2.1); both inputs already resampled at ``step``."""
    return match_coordinates(measured, route, "translation", step)


def match_similarity(measured: ArrayLike, route: ArrayLike, step: float = 5.0) -> CoordinateMatch:
    """Helmert transformation per offset, centroid-reduced closed form (6.2.2)."""
    return match_coordinates(measured, route, "similarity", step)


def match_affine(measured: ArrayLike, route: ArrayLike, step: float = 5.0) -> CoordinateMatch:
    """Affine transformation per offset, normal matrix built once (6.2.3)."""
    return match_coordinates(measured, route, "affine", step)


def match_coordinates(
    measured: ArrayLike, route: ArrayLike, method: CoordinateMethod, step: float = 5.0
) -> CoordinateMatch:
    """Slide the measured points (m, 2) along the route points (n, 2), fit ``method`` at every
    offset and return the best (smallest σ0) with σ0 of all offsets. Inputs are equal line
    elements of length ``step`` (see :func:`resample_polyline`)."""
    if method not in _PARAMS:
        raise ValueError(f"unknown coordinate method {method!r}; use one of {sorted(_PARAMS)}")
    meas = np.asarray(measured, dtype=float)
    rte = np.asarray(route, dtype=float)
    m, n_par = meas.shape[0], _PARAMS[method]
    if meas.ndim != 2 or meas.shape[1] != 2 or rte.ndim != 2 or rte.shape[1] != 2:
        raise ValueError("measured and route must be (k, 2) arrays of points")
    if 2 * m <= n_par:
        return _failed(method, step, f"{m} measured points are too few for {method} "
                       f"({n_par} parameters)")
    if rte.shape[0] < m:
        return _failed(method, step, f"route has {rte.shape[0]} points, fewer than the "
                       f"{m} measured points: the measured track is longer than the route")

    centre = meas.mean(axis=0)
    mc = meas - centre                  # measured, centroid-reduced (Σ = 0)
    r0 = rte.mean(axis=0)
    rr = rte - r0                       # route about its own centroid (frames may be 10⁶ m apart)
    windows = sliding_window_view(rr, m, axis=0)   # (K, 2, m), a view, no copy
    n_off = windows.shape[0]

    setup = _setup(method, mc)
    if isinstance(setup, str):
        return _failed(method, step, setup)
    dof = 2 * m - n_par
    # Σ(vx² + vy²) of every offset from square sums, then the few best offsets recomputed
    # exactly from explicit residuals: the square-sum form loses digits only for near-perfect
    # fits, where the exact pass decides
    vtv = _square_sums(method, mc, rr, setup)
    sigma0 = np.sqrt(np.maximum(vtv, 0.0) / dof)
    finalists = np.argsort(sigma0, kind="stable")[:_EXACT_FINALISTS]
    part = windows[finalists]
    residual = part - _apply(method, _solve_offsets(method, mc, part, setup), mc)
    sigma0[finalists] = np.sqrt(np.einsum("kij,kij->k", residual, residual) / dof)

    best = int(finalists[np.argmin(sigma0[finalists])])
    params = _solve_offsets(method, mc, windows[best:best + 1], setup)[0]
    params[_SHIFT_INDEX[method]] += r0 - centre     # route frame: about r0 → about centre
    estimate, covariance = _uncentre(method, params, centre, sigma0[best], setup, m)
    lin, _ = _linear_part(method, estimate)
    det = float(np.linalg.det(lin))
    message = f"best of {n_off} offsets"
    if method == "affine" and det < 0:
        message += "; affine fit is reflected (determinant < 0): not a real drive"
    return CoordinateMatch(
        method=method, estimate=estimate, covariance=covariance, sigma0=float(sigma0[best]),
        offset=best, step=float(step), sigma0_by_offset=sigma0,
        rotation=float(np.arctan2(lin[1, 0], lin[0, 0])),
        scale_x=float(np.hypot(lin[0, 0], lin[1, 0])),
        scale_y=float(np.hypot(lin[0, 1], lin[1, 1])),
        determinant=det, reflected=det < 0, success=True, message=message)


def _failed(method: CoordinateMethod, step: float, message: str) -> CoordinateMatch:
    n_par = _PARAMS[method]
    return CoordinateMatch(method, np.full(n_par, np.nan), np.full((n_par, n_par), np.nan),
                           float("nan"), -1, float(step), np.empty(0), float("nan"),
                           float("nan"), float("nan"), float("nan"), False, False, message)


def _setup(method: CoordinateMethod, mc: NDArray[np.float64]):
    """Per-measured-track constants: Σ(x̄²+ȳ²) for Helmert, N⁻¹ (2×2 block) for affine."""
    if method == "translation":
        return None
    if method == "similarity":
        s = float(np.sum(mc * mc))
        return s if s > 0 else "measured points coincide: rotation and scale undetermined"
    n2 = mc.T @ mc                       # [[Σx̄², Σx̄ȳ], [Σx̄ȳ, Σȳ²]], built once (6.2.3)
    eig = np.linalg.eigvalsh(n2)
    if eig[0] <= _MIN_AFFINE_EIG_RATIO * eig[-1]:
        return "measured track is a straight line: affine transformation undetermined"
    return np.linalg.inv(n2)


def _square_sums(method, mc, rr, setup) -> NDArray[np.float64]:
    """Σ(vx² + vy²) of every offset = Σ|R − R̄_k|² minus what the transformation explains.

    Window sums come from running sums and the cross sums Σ x̄_i·X_{k+i} from correlations, so
    all offsets cost O(n·m) multiply-adds in C and O(n) memory.
    """
    m = mc.shape[0]
    zero = np.zeros((1, 2))
    run = np.concatenate((zero, np.cumsum(rr, axis=0)))
    total = run[m:] - run[:-m]                                   # (K, 2): Σ R per window
    run_sq = np.concatenate(([0.0], np.cumsum(np.einsum("ij,ij->i", rr, rr))))
    spread = (run_sq[m:] - run_sq[:-m]) - np.einsum("kj,kj->k", total, total) / m
    mean = total / m
    residue = mc.sum(axis=0)    # ≈ 0; its rounding residue times R̄ is subtracted exactly
    sx = np.column_stack([np.correlate(rr[:, j], mc[:, 0], "valid") for j in (0, 1)])
    sy = np.column_stack([np.correlate(rr[:, j], mc[:, 1], "valid") for j in (0, 1)])
    sx -= mean * residue[0]                                      # Σ x̄X̄, Σ x̄Ȳ
    sy -= mean * residue[1]                                      # Σ ȳX̄, Σ ȳȲ
    if method == "translation":
        return spread - 2.0 * (sx[:, 0] + sy[:, 1]) + float(np.sum(mc * mc))
    if method == "similarity":
        a = (sx[:, 0] + sy[:, 1]) / setup
        b = (sx[:, 1] - sy[:, 0]) / setup
        return spread - (a * a + b * b) * setup
    hx = np.stack((sx[:, 0], sy[:, 0]), axis=1)
    hy = np.stack((sx[:, 1], sy[:, 1]), axis=1)
    return spread - np.einsum("ki,ij,kj->k", hx, setup, hx) - np.einsum("ki,ij,kj->k", hy,
                                                                          setup, hy)


def _solve_offsets(method, mc, part, setup) -> NDArray[np.float64]:
    """Parameters in the centred frame for a stack of route windows part (K, 2, m)."""
    mean = part.mean(axis=2)                          # (K, 2): route centroids
    if method == "translation":
        return mean                                   # c', d' (measured centroid is 0)
    # Σ x̄_i·(X_i − X̄) etc. In theory the route mean drops out because Σ x̄_i = 0, but the
    # rounding residue of Σ x̄_i times route coordinates 10⁶ m away from the measured frame
    # (a dead-reckoned track vs UTM) is not negligible, so it is subtracted explicitly.
    residue = mc.sum(axis=0)
    sx = part @ mc[:, 0] - mean * residue[0]          # (K, 2): Σ x̄X̄, Σ x̄Ȳ
    sy = part @ mc[:, 1] - mean * residue[1]          # (K, 2): Σ ȳX̄, Σ ȳȲ
    if method == "similarity":
        a = (sx[:, 0] + sy[:, 1]) / setup
        b = (sx[:, 1] - sy[:, 0]) / setup
        return np.column_stack((a, b, mean))
    inv = setup
    ab = np.stack((sx[:, 0], sy[:, 0]), axis=1) @ inv.T   # (a, b) per offset
    ed = np.stack((sx[:, 1], sy[:, 1]), axis=1) @ inv.T   # (e, d) per offset
    return np.column_stack((ab, mean[:, 0], ed, mean[:, 1]))


def _apply(method, params, mc) -> NDArray[np.float64]:
    """Transformed measured points (K, 2, m) in the centred frame."""
    x, y = mc[:, 0][None, :], mc[:, 1][None, :]
    if method == "translation":
        return np.broadcast_to(mc.T[None], (params.shape[0], 2, mc.shape[0])) + params[:, :, None]
    if method == "similarity":
        a, b, c, d = (params[:, i:i + 1] for i in range(4))
        return np.stack((a * x - b * y + c, b * x + a * y + d), axis=1)
    a, b, c, e, d, f = (params[:, i:i + 1] for i in range(6))
    return np.stack((a * x + b * y + c, e * x + d * y + f), axis=1)


def _linear_part(method, estimate) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    if method == "translation":
        return np.eye(2), estimate[:2]
    if method == "similarity":
        a, b, c, d = estimate
        return np.array([[a, -b], [b, a]]), np.array([c, d])
    a, b, c, e, d, f = estimate
    return np.array([[a, b], [e, d]]), np.array([c, f])


def _uncentre(method, params, centre, sigma0, setup, m):
    """Centred-frame parameters → parameters for original coordinates, with σ0²·N⁻¹.

    Centring the measured points at x₀ changes only the shifts: c = c' + x₀ + … − L·x₀ where L
    is the linear part; the covariance is propagated with that (linear) Jacobian.
    """
    s2 = sigma0**2
    if method == "translation":
        return params.copy(), s2 * np.eye(2) / m
    x0, y0 = centre
    if method == "similarity":
        a, b, c, d = params
        est = np.array([a, b, c + x0 - a * x0 + b * y0, d + y0 - b * x0 - a * y0])
        q = np.diag([1 / setup, 1 / setup, 1 / m, 1 / m])
        jac = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [-x0, y0, 1, 0], [-y0, -x0, 0, 1]])
        return est, s2 * (jac @ q @ jac.T)
    a, b, c, e, d, f = params
    est = np.array([a, b, c + x0 - a * x0 - b * y0, e, d, f + y0 - e * x0 - d * y0])
    q = np.zeros((6, 6))
    for rows in ((0, 1), (3, 4)):
        q[np.ix_(rows, rows)] = setup
    q[2, 2] = q[5, 5] = 1 / m
    jac = np.eye(6)
    jac[2, [0, 1]] = -x0, -y0
    jac[5, [3, 4]] = -x0, -y0
    return est, s2 * (jac @ q @ jac.T)
