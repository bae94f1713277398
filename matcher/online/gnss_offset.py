"""The uncorrected fixes' slowly varying offset, estimated with the car's place along its road.

Why jointly: with SA on (ch. 4; US DoD SPS Signal Specification 1995: about 100 m at 95 %,
correlated over minutes) a fix is the car's position plus an offset of tens of metres. Across
the road the map fixes the car, so every fix measures the offset's cross-track component; along
the road the fix measures the offset *plus* the along-track error of the dead-reckoned position,
and the two separate only where the road turns (the coordinate methods of §6.2 with sliding
correspondences: a translation fitted over a window with a turn has both components) or where
the profile fit places the car at a curve (§6.1: the arclength shift u). A per-fix estimate of
the whole residual cannot tell them apart and lets the position follow the offset's along-track
drift between curves; this filter keeps the two apart, so the offset is removed rather than
followed.

The state, per route alternative: the offset (x, y) and its rate (SA is a smooth dither: a
second-order Gauss–Markov process, whose rate is correlated over about a minute and a half),
and the along-track error ``e`` of the alternative's arclength, whose variance is the engine's
``along_sigma``² (the odometer's and the corners' growth, the profile placements). A fix
observes ``offset + tangent·e + white noise``; a profile placement observes ``e``. After every
update the estimated ``e`` is moved into the alternative's arclength, so the state's ``e`` is
zero again and only its covariance with the offset is carried.

The state is never changed in place (each step makes a new one), so an alternative's branches
share it until their next fix; it is the 3-tuple (x, y, t_ns) the engine's other readers of
``Alternative.fit_offset`` expect, with the rate and covariance besides.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["OffsetState", "initial", "inverse_variance", "observe_along", "observe_fix", "predict"]

#: the state's components in order: offset x, y; its rate x, y; the along-track error of the
#: arclength (whose index is the one the code names)
_COMPONENTS = ("x", "y", "vx", "vy", "e")
_E = _COMPONENTS.index("e")


class OffsetState(tuple):
    """The offset estimate of one route (map plane, m) and the fix time it is valid at, as
    the 3-tuple (x, y, t_ns) every reader of ``Alternative.fit_offset`` takes; besides, its
    rate (m/s) and the 5×5 covariance of (x, y, rate x, rate y, along-track error)."""

    vx: float
    vy: float
    cov: np.ndarray
    #: whether the covariance couples the offset with the along-track error (see
    #: :func:`route_prior`); when not, the offset is the fixes' whole residual
    coupled: bool

    def __new__(cls, x: float, y: float, t_ns: int, vx: float, vy: float,
                cov: np.ndarray, coupled: bool = True) -> OffsetState:
        self = super().__new__(cls, (x, y, t_ns))
        self.vx, self.vy, self.cov, self.coupled = vx, vy, cov, coupled
        return self

    @property
    def x(self) -> float:
        return self[0]

    @property
    def y(self) -> float:
        return self[1]

    @property
    def t_ns(self) -> int:
        return self[2]

    def with_cov(self, cov: np.ndarray) -> OffsetState:
        """The same estimate with another covariance."""
        return OffsetState(self[0], self[1], self[2], self.vx, self.vy, cov, self.coupled)

    def decoupled(self) -> OffsetState:
        """The same estimate with the along-track error's covariances dropped."""
        cov = self.cov.copy()
        cov[:_E, _E] = cov[_E, :_E] = 0.0
        return OffsetState(self[0], self[1], self[2], self.vx, self.vy, cov, False)


def initial(rx: float, ry: float, t_ns: int, tangent: tuple[float, float], along_var: float,
            white_var: float, rate_sigma: float) -> OffsetState:
    """The state from a route's first uncorrected fix, whose residual against the route's
    predicted point is (rx, ry): across the road that residual is the offset (the car is on
    the road); along it, the offset and the arclength's error share it, the one known no
    better than the other (their covariance says so: a later placement of the car along the
    road places the offset too)."""
    tx, ty = tangent
    cov = np.zeros((5, 5))
    tt = np.array([[tx * tx, tx * ty], [tx * ty, ty * ty]])
    cov[:2, :2] = tt * along_var + np.eye(2) * white_var
    cov[2, 2] = cov[3, 3] = rate_sigma * rate_sigma
    cov[0, _E] = cov[_E, 0] = -tx * along_var
    cov[1, _E] = cov[_E, 1] = -ty * along_var
    cov[_E, _E] = along_var
    return OffsetState(rx, ry, t_ns, 0.0, 0.0, cov)


def predict(state: OffsetState, t_ns: int, along_var: float, rate_sigma: float,
            rate_time_s: float, step_var: float = 0.0) -> OffsetState:
    """The state carried to fix time ``t_ns``: the offset moves by its rate, the rate decays
    towards zero over ``rate_time_s`` with a stationary σ of ``rate_sigma`` (the second-order
    Gauss–Markov model of SA, per axis), ``step_var`` per axis added to the offset (a parallel
    offset at a constellation change, 8.2.3), and the along-track error's variance set to the
    engine's ``along_var`` (its growth since; where it shrank without this filter, its
    covariances shrink with it)."""
    dt = max((t_ns - state.t_ns) * 1e-9, 0.0)
    decay = math.exp(-dt / rate_time_s)
    gain = rate_time_s * (1.0 - decay)  # ∫ rate over dt
    f = np.eye(5)
    f[0, 2] = f[1, 3] = gain
    f[2, 2] = f[3, 3] = decay
    cov = f @ state.cov @ f.T
    q_v = rate_sigma * rate_sigma * (1.0 - decay * decay)
    # the white rate noise integrated into the offset (exact for dt ≪ rate_time_s)
    q = np.array([[q_v * dt * dt / 3.0, q_v * dt / 2.0], [q_v * dt / 2.0, q_v]])
    for i in (0, 1):
        cov[i, i] += q[0, 0] + step_var
        cov[i, i + 2] += q[0, 1]
        cov[i + 2, i] += q[1, 0]
        cov[i + 2, i + 2] += q[1, 1]
    old = cov[_E, _E]
    if along_var < old and old > 0.0:
        scale = math.sqrt(along_var / old)
        cov[_E, :] *= scale
        cov[:, _E] *= scale
    cov[_E, _E] = along_var
    vx, vy = state.vx * decay, state.vy * decay
    return OffsetState(state.x + gain * state.vx, state.y + gain * state.vy, t_ns, vx, vy,
                       _symmetric(cov), state.coupled)


def observe_fix(state: OffsetState, rx: float, ry: float, tangent: tuple[float, float],
                white_var: float) -> tuple[OffsetState, float, float, float]:
    """One fix: (rx, ry) is the fix less the route's point at the predicted arclength,
    observed as offset + tangent·e + white noise (offset alone when the state is not
    coupled). Returns the updated state (its ``e`` moved out), the arclength correction e,
    the along-track variance after it and the squared normalised innovation."""
    tx, ty = tangent
    h = np.zeros((2, 5))
    h[0, 0] = h[1, 1] = 1.0
    if state.coupled:
        h[0, _E], h[1, _E] = tx, ty
    y = np.array([rx - state.x, ry - state.y])
    ph = state.cov @ h.T
    s = h @ ph + np.eye(2) * white_var
    s_inv = np.linalg.inv(s)
    k = ph @ s_inv
    dx = k @ y
    cov = _symmetric(state.cov - k @ h @ state.cov)
    d2 = float(y @ s_inv @ y)
    return (OffsetState(state.x + float(dx[0]), state.y + float(dx[1]), state.t_ns,
                        state.vx + float(dx[2]), state.vy + float(dx[3]), cov, state.coupled),
            float(dx[_E]), float(cov[_E, _E]), d2)


def observe_along(state: OffsetState, z: float, var: float
                  ) -> tuple[OffsetState, float, float]:
    """A placement of the car along its road (a profile fit's or the similarity's
    arclength less the alternative's: ``z``, variance ``var``) observes e, and through their
    covariance the offset's along-track part. Returns the updated state, the arclength
    correction and the along-track variance after it."""
    p = state.cov
    s = p[_E, _E] + var
    if not s > 0.0:
        return state, 0.0, float(p[_E, _E])
    k = p[:, _E] / s
    dx = k * z
    cov = _symmetric(p - np.outer(k, p[_E, :]))
    return (OffsetState(state.x + float(dx[0]), state.y + float(dx[1]), state.t_ns,
                        state.vx + float(dx[2]), state.vy + float(dx[3]), cov, state.coupled),
            float(dx[_E]), float(cov[_E, _E]))


def _symmetric(cov: np.ndarray) -> np.ndarray:
    """The covariance made exactly symmetric, its diagonal kept positive (rounding)."""
    cov = 0.5 * (cov + cov.T)
    np.fill_diagonal(cov, np.maximum(np.diag(cov), 1e-6))
    return cov


def route_prior(st, alt, g, centre: float, growth: float) -> None:
    """The route's offset state (``alt.fix_state``: the slot the fixes-as-observations mode
    uses, free while the fixes lead) carried to the fix ``g`` (``st`` the engine state),
    with the along-track σ grown by the epoch's ``growth`` (capped at
    ``translation_prior_m`` first: a placement no better than SA's own along-track error).
    A route's first uncorrected fix (``alt.fit_offset`` not yet set by the engine's
    translation) starts its state (:func:`initial`).

    The fix's along-track residual is the offset's and the position's together only while
    the position is known to ``offset_coupled_m``: the observation's tangent is the road's at
    the estimated position, and with tens of metres of doubt the car may be round a corner
    the estimate is not (or the other way round), which would pass for a turn that separates
    the two. Beyond it the state is *decoupled*: the offset takes the fixes' whole residual
    and the engine's own translation places the car, until a profile fit or the similarity
    places it (:func:`place_along`), which takes the placement's shift out of the offset and
    couples them again."""
    along = math.hypot(min(alt.along_sigma, st._tuning.translation_prior_m), growth)
    alt.along_sigma = along
    state = alt.fix_state
    if alt.fit_offset is None or type(state) is not OffsetState:
        px, py, tx, ty = _car_point(st, alt, centre)
        state = initial(g.x - px, g.y - py, g.t_ns, (tx, ty), along * along,
                        st._tuning.offset_white_m ** 2, st._tuning.offset_rate_sigma_mps)
    else:
        state = predict(state, g.t_ns, along * along, st._tuning.offset_rate_sigma_mps,
                        st._tuning.offset_rate_time_s)
    if state.coupled and along > st._tuning.offset_coupled_m:
        state = state.decoupled()
    alt.fix_state = state


def route_update(st, alt, g, centre: float) -> float | None:
    """The fix as an observation of the route's offset and along-track error (:func:`observe_fix`
    at the car's point at ``centre``, the lane offset included): the route arclength at the
    fix's epoch after it, or None when decoupled (the engine's match stands). An innovation
    beyond ``offset_gate_sigmas`` is a parallel offset the gate let through (a
    constellation change, 8.2.3): the offset's σ widens by ``offset_step_m`` first."""
    state = alt.fix_state
    px, py, tx, ty = _car_point(st, alt, centre)
    white = st._tuning.offset_white_m ** 2
    new, e, var, d2 = observe_fix(state, g.x - px, g.y - py, (tx, ty), white)
    if d2 > st._tuning.offset_gate_sigmas ** 2:
        tun = st._tuning
        wider = predict(state, state.t_ns, float(state.cov[_E, _E]), tun.offset_rate_sigma_mps,
                        tun.offset_rate_time_s, step_var=st._tuning.offset_step_m ** 2)
        new, e, var, _d2 = observe_fix(wider, g.x - px, g.y - py, (tx, ty), white)
    if not new.coupled:
        alt.fix_state = new
        return None
    # the fixes' along-track evidence is capped at ``offset_fix_floor_m``: their errors
    # against the route (the lane kept, corners rounded, SA's unmodelled turns) are
    # correlated over many fixes, which the filter's white noise does not know, and a
    # profile fit (σ of a metre or two) must still be able to place the car
    floor = min(st._tuning.offset_fix_floor_m ** 2, float(state.cov[_E, _E]))
    if var < floor:
        cov = new.cov.copy()
        scale = math.sqrt(floor / var)
        cov[_E, :] *= scale
        cov[:, _E] *= scale
        new, var = new.with_cov(cov), floor
    alt.fix_state = new
    alt.along_sigma = math.sqrt(var)
    return min(max(centre + e, alt.link_at(-math.inf).start_s), alt.link.end_s - st._lag_m)


def inverse_variance(a: float, sigma_a: float, b: float, sigma_b: float
                     ) -> tuple[float, float]:
    """Two independent estimates of one arclength combined by their variances: the value
    and its σ."""
    w_a, w_b = 1.0 / sigma_a ** 2, 1.0 / sigma_b ** 2
    return (w_a * a + w_b * b) / (w_a + w_b), 1.0 / math.sqrt(w_a + w_b)


def place_along(st, alt, s: float, sigma: float, prior_sigma: float
                ) -> tuple[float, float] | None:
    """A placement of the alternative along its road (profile fit, similarity: arclength
    ``s``, σ ``sigma``) through its offset state: coupled, an observation of e
    (:func:`observe_along`) that places the offset's along-track part with the car;
    decoupled, the placement and the odometer's position (σ ``prior_sigma``) combined by
    their variances, the shift taken out of the offset's along-track part (which had taken
    the position's error) and the state coupled again when the σ after it is below
    ``offset_coupled_m``. Returns the combined arclength and σ; None when the alternative
    has no such state (its fixes are corrected, or it has none)."""
    state = alt.fix_state
    if type(state) is not OffsetState or alt.fit_offset is None:
        return None
    if state.coupled:
        new, e, var = observe_along(state, s - alt.s, sigma * sigma)
        alt.fix_state = new
        return alt.s + e, math.sqrt(var)
    s_new, sigma_new = inverse_variance(s, sigma, alt.s, prior_sigma)
    _px, _py, tx, ty = _car_point(st, alt, alt.s)
    shift = s_new - alt.s
    cov = state.cov.copy()
    coupled = sigma_new <= st._tuning.offset_coupled_m
    if coupled:
        var = sigma_new * sigma_new
        t = np.array([tx, ty])
        cov[:2, :2] += np.outer(t, t) * var
        cov[:2, _E] = cov[_E, :2] = -t * var
        cov[2:4, _E] = cov[_E, 2:4] = 0.0
        cov[_E, _E] = var
    alt.fix_state = OffsetState(state.x - shift * tx, state.y - shift * ty, state.t_ns,
                                 state.vx, state.vy, _symmetric(cov), coupled)
    return s_new, sigma_new


def widen(alts, step_m: float) -> None:
    """The offset states of the alternatives widened by a parallel offset of σ ``step_m`` per
    axis (the gate re-anchored on fixes that jumped and stayed: a constellation change)."""
    for a in alts:
        state = a.fix_state
        if type(state) is OffsetState:
            cov = state.cov.copy()
            cov[0, 0] += step_m * step_m
            cov[1, 1] += step_m * step_m
            a.fix_state = state.with_cov(cov)


def _car_point(st, alt, s: float) -> tuple[float, float, float, float]:
    """Where the car drives at route arclength s (the lane offset right of a two-way road's
    centreline, as the output places it) and the road's direction there."""
    edge, offset = alt.locate(s)
    x, y, h = st._geometry.position(edge, offset)
    tx, ty = math.cos(h), math.sin(h)
    lane = st.config.lane_offset_m if st.net.edge_reverse[edge] >= 0 else 0.0
    return x + lane * ty, y - lane * tx, tx, ty
