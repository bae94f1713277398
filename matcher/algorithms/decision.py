"""Route decision between alternative routes (dissertation 8.4.3).

The measured track is fitted to every alternative route with one method; the alternatives are
then judged by

1. the fit itself: a failed or diverging fit excludes its route (evidence, not an error);
2. plausibility of the estimated parameters against configurable bounds (8.4.3, 8.4.6): the
   arclength scale (right route 2.3 % off 1, wrong 23.5 %), heading offset (12° vs 210°) and
   heading scale (4 % vs 200–500 %), similarity/affine rotation and scales (90°, 37 % = wrong),
   and no reflected affine fit;
3. the relative accuracy p = (σ(i) − σ(min)) / σ(min) among the plausible ones: an alternative is
   excluded when p reaches the method's threshold.

The accuracy figure σ is the Helmert point error for the coordinate methods and the σ of the
arclength shift for the profile methods (6.3: "Genauigkeiten ... aus dem geschätzten
Helmert'schen Punktfehler ... und ... aus der Standardabweichung der Bogenlängenverschiebung").

Thresholds: 30 % for the coordinate methods and 50 % for the heading image are the
dissertation's (8.4.3). It gives none for the curvature image; its p "rises more slowly than in
the heading image but faster than for the coordinate methods" and it favoured the wrong branch by
up to 15 % shortly after the junction, so the default 40 % lies between the two and well above
that 15 %. All are configurable.

When more than one alternative survives, the decision is explicitly *undecided* (parallel
carriageways, a shallow slip road): the caller keeps all survivors and decides later.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from matcher.algorithms.coordinates import CoordinateMatch
from matcher.algorithms.profile_fit import ProfileFitResult

__all__ = [
    "DEFAULT_EXCLUSION_THRESHOLDS",
    "AlternativeVerdict",
    "DecisionConfig",
    "RouteDecision",
    "decide_route",
    "implausibilities",
    "match_quality",
    "relative_accuracy",
]

Method = Literal["translation", "similarity", "affine", "heading", "curvature"]
FitResult = ProfileFitResult | CoordinateMatch
DecisionState = Literal["decided", "undecided", "no_match"]


#: Exclusion thresholds on p per method (8.4.3; curvature image: see module doc).
DEFAULT_EXCLUSION_THRESHOLDS: Mapping[str, float] = {
    "translation": 0.30, "similarity": 0.30, "affine": 0.30, "heading": 0.50, "curvature": 0.40}


@dataclass(frozen=True)
class DecisionConfig:
    """Exclusion thresholds on p and plausibility bounds; defaults from 8.4.3 (see module doc).

    ``exclusion_threshold`` overrides the defaults per method; methods it omits keep theirs.
    """

    exclusion_threshold: Mapping[str, float] = field(
        default_factory=lambda: dict(DEFAULT_EXCLUSION_THRESHOLDS))
    #: |m_b − 1| above this is implausible (right 2.3 %, wrong 23.5 %)
    max_arclength_scale_deviation: float = 0.10
    #: |a − 1| of the heading image (right 4 %, wrong 200–500 %)
    max_heading_scale_deviation: float = 0.30
    #: expected heading offset b [rad] when the measured heading is absolute; None = not checked
    #: (a heading summed from 0 makes b the unknown initial heading)
    expected_heading_offset: float | None = None
    max_heading_offset_deviation: float = np.deg2rad(45.0)
    #: |a − 1| of the curvature image (absorbs gyro scale)
    max_curvature_scale_deviation: float = 0.50
    #: |rotation| of similarity/affine fits [rad] (wrong route: 90°)
    max_rotation: float = np.deg2rad(45.0)
    #: |scale − 1| of similarity and of each affine axis (wrong route: 37 %)
    max_scale_deviation: float = 0.25


@dataclass(frozen=True)
class AlternativeVerdict:
    """How one alternative fared: accuracy σ, p, and why it was excluded (empty = retained)."""

    route_id: Hashable
    accuracy: float
    relative_accuracy: float
    excluded: bool
    reasons: tuple[str, ...]


@dataclass(frozen=True)
class RouteDecision:
    """``state`` is "decided" (exactly one alternative retained: ``route_id``), "undecided"
    (several retained: ``retained``, best first) or "no_match" (none plausible)."""

    method: Method
    state: DecisionState
    route_id: Hashable | None
    retained: tuple[Hashable, ...]
    verdicts: tuple[AlternativeVerdict, ...]
    message: str


def _method_of(result: FitResult) -> Method:
    return result.image if isinstance(result, ProfileFitResult) else result.method


def match_quality(result: FitResult) -> float:
    """Accuracy figure used in the decision: σ_pkt (coordinates) or σ(u_b) (profiles)."""
    if isinstance(result, ProfileFitResult):
        return result.sigma_shift
    return result.point_error


def implausibilities(result: FitResult, config: DecisionConfig | None = None) -> list[str]:
    """Reasons why a fit's parameters are implausible for a real drive (empty: plausible)."""
    cfg = config or DecisionConfig()
    reasons: list[str] = []
    if isinstance(result, ProfileFitResult):
        if abs(result.arclength_scale - 1.0) > cfg.max_arclength_scale_deviation:
            reasons.append(f"arclength scale {result.arclength_scale:.3f} deviates more than "
                           f"{cfg.max_arclength_scale_deviation:.0%} from 1")
        if result.image == "heading":
            if abs(result.value_scale - 1.0) > cfg.max_heading_scale_deviation:
                reasons.append(f"heading scale {result.value_scale:.3f} deviates more than "
                               f"{cfg.max_heading_scale_deviation:.0%} from 1")
            if cfg.expected_heading_offset is not None:
                diff = np.angle(np.exp(1j * (result.value_offset - cfg.expected_heading_offset)))
                if abs(diff) > cfg.max_heading_offset_deviation:
                    reasons.append(f"heading offset off by {np.rad2deg(diff):.1f}°")
        elif abs(result.value_scale - 1.0) > cfg.max_curvature_scale_deviation:
            reasons.append(f"curvature scale {result.value_scale:.3f} deviates more than "
                           f"{cfg.max_curvature_scale_deviation:.0%} from 1")
        return reasons
    if result.method == "translation":
        return reasons
    if result.reflected:
        reasons.append("affine fit is reflected (determinant < 0)")
    if abs(result.rotation) > cfg.max_rotation:
        reasons.append(f"rotation {np.rad2deg(result.rotation):.1f}° exceeds "
                       f"{np.rad2deg(cfg.max_rotation):.0f}°")
    for axis, scale in (("x", result.scale_x), ("y", result.scale_y)):
        if abs(scale - 1.0) > cfg.max_scale_deviation:
            reasons.append(f"scale along {axis} {scale:.3f} deviates more than "
                           f"{cfg.max_scale_deviation:.0%} from 1")
            if result.method == "similarity":
                break                      # one scale only: say it once
    return reasons


def relative_accuracy(accuracies: Sequence[float]) -> np.ndarray:
    """p = (σ(i) − σ(min)) / σ(min) over finite σ (NaN stays NaN); σ(min) = 0 gives p = 0 for
    the exact fits and ∞ for the others."""
    s = np.asarray(accuracies, dtype=float)
    finite = np.isfinite(s)
    out = np.full(s.shape, np.nan)
    if not finite.any():
        return out
    best = s[finite].min()
    if best > 0:
        out[finite] = (s[finite] - best) / best
    else:
        out[finite] = np.where(s[finite] > 0, np.inf, 0.0)
    return out


def decide_route(
    alternatives: Mapping[Hashable, FitResult] | Sequence[tuple[Hashable, FitResult]],
    config: DecisionConfig | None = None,
) -> RouteDecision:
    """Judge the fits of one measured track onto several routes (all with the same method).

    Raises ValueError when methods are mixed (their σ are not comparable) or nothing is given;
    failed fits are not errors but excluded alternatives.
    """
    cfg = config or DecisionConfig()
    items = list(alternatives.items() if isinstance(alternatives, Mapping) else alternatives)
    if not items:
        raise ValueError("no alternatives to decide between")
    methods = {_method_of(r) for _, r in items}
    if len(methods) != 1:
        raise ValueError(f"alternatives fitted with different methods {sorted(methods)}: "
                         "decide per method")
    method = methods.pop()
    threshold = float(cfg.exclusion_threshold.get(method, DEFAULT_EXCLUSION_THRESHOLDS[method]))

    reasons: list[list[str]] = []
    accuracy = np.full(len(items), np.nan)
    for i, (_, result) in enumerate(items):
        why: list[str] = []
        if not result.success:
            why.append(f"fit failed: {result.message}")
        else:
            if isinstance(result, ProfileFitResult) and not result.converged:
                why.append(f"fit did not converge: {result.message}")
            why.extend(implausibilities(result, cfg))
            q = match_quality(result)
            if np.isfinite(q):
                accuracy[i] = q
            else:
                why.append("accuracy undetermined")
        reasons.append(why)

    candidates = np.array([not r for r in reasons])
    p = np.full(len(items), np.nan)
    if candidates.any():
        p[candidates] = relative_accuracy(accuracy[candidates])
        for i in np.flatnonzero(candidates):
            if p[i] >= threshold:
                reasons[i].append(f"relative accuracy p = {p[i]:.0%} ≥ {threshold:.0%}")

    verdicts = tuple(AlternativeVerdict(rid, float(accuracy[i]), float(p[i]), bool(reasons[i]),
                                        tuple(reasons[i])) for i, (rid, _) in enumerate(items))
    kept = sorted((v for v in verdicts if not v.excluded), key=lambda v: v.accuracy)
    retained = tuple(v.route_id for v in kept)
    if len(kept) == 1:
        state: DecisionState = "decided"
        message = f"route {kept[0].route_id!r} retained, {len(items) - 1} excluded"
    elif kept:
        state = "undecided"
        message = (f"{len(kept)} alternatives within p < {threshold:.0%} of the best: "
                   "cannot be separated yet")
    else:
        state = "no_match"
        message = "no alternative fits plausibly"
    return RouteDecision(method, state, retained[0] if state == "decided" else None, retained,
                         verdicts, message)
