"""The route decision's numbers (Czommer 2000, 8.4.3), once, each with its source.

The decision itself is the online engine's (:mod:`matcher.online.engine`): the measured track
is matched to every alternative route; an alternative whose fit fails or whose parameters are
implausible is excluded; among the rest the relative accuracy p = (σ0(i) − σ0(min)) / σ0(min)
excludes those at or above the method's threshold ("undecided" while rivals survive). The
evaluation's fits of one drive to given routes (:mod:`matcher.evaluation.batch`) judge their
parameters with the same numbers through :func:`implausibilities`.

Exclusion thresholds (8.4.3): 30 % for the coordinate methods and 50 % for the heading image
are the dissertation's. It gives none for the curvature image (its p "rises more slowly than in
the heading image but faster than for the coordinate methods", and it favoured the wrong branch
by up to 15 % shortly after the junction), so the profile threshold of 50 % serves both images.

Parameter plausibility (8.4.3, 8.4.6): on the right route the arclength scale was 2.3 % off 1,
on a wrong one 23.5 %; the heading scale 4 % vs 200–500 %; an affine fit onto a wrong route
rotated 90° and scaled 37 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["DECISION", "DecisionConfig", "implausibilities"]

COORDINATE_METHODS = ("coordinates", "translation", "similarity", "affine")


@dataclass(frozen=True)
class DecisionConfig:
    """The decision's thresholds and plausibility bounds (sources in the module doc)."""

    #: p at which a coordinate-method alternative is excluded (8.4.3: 30 %)
    coordinate_exclusion_p: float = 0.30
    #: p at which a profile-image alternative is excluded (8.4.3: 50 %, heading image; the
    #: curvature image has no number of its own, see the module doc)
    profile_exclusion_p: float = 0.50
    #: |m − 1| of the arclength scale above this is implausible with an odometer calibrated on
    #: GNSS increments (§4; right route 2.3 %, wrong 23.5 %)
    max_arclength_scale_deviation: float = 0.05
    #: the same without GNSS: the odometer is not calibrated (tyre tolerance) and the map polygon
    #: is longer than the path the car rounds through junction corners (7 % over a 240 m window
    #: with two right-angle turns, measured on the simulator's drives)
    max_arclength_scale_deviation_dr: float = 0.10
    #: |a − 1| of the value scale of either image (heading: right 4 %, wrong 200–500 %; in the
    #: curvature image a absorbs the gyro scale, a few per cent)
    max_value_scale_deviation: float = 0.30
    #: |rotation| of a similarity or affine fit [rad] (wrong route: 90°)
    max_rotation: float = math.radians(45.0)
    #: |scale − 1| of a similarity fit and of each affine axis (wrong route: 37 %) on a
    #: dead-reckoned track whose arclength the odometer gives to a few per mille (§4)
    max_scale_deviation: float = 0.05

    def exclusion_p(self, method: str) -> float:
        """The threshold on p for ``method`` (coordinate methods or a profile image)."""
        return self.coordinate_exclusion_p if method in COORDINATE_METHODS \
            else self.profile_exclusion_p


#: the defaults every part of the matcher uses
DECISION = DecisionConfig()


def implausibilities(fit, method: str, calibrated: bool = True,
                     config: DecisionConfig = DECISION) -> list[str]:
    """Reasons why a fit's parameters are implausible for a real drive (empty: plausible).

    ``fit``: a profile fit (:class:`matcher.online.profilefit.ProfileFit`, method "heading" or
    "curvature") or a coordinate fit (:class:`matcher.algorithms.coordinates.CoordinateMatch`);
    ``calibrated``: whether the odometer scale is calibrated (selects the arclength bound).
    """
    reasons: list[str] = []
    if method in ("heading", "curvature"):
        bound = config.max_arclength_scale_deviation if calibrated else \
            config.max_arclength_scale_deviation_dr
        if abs(fit.scale - 1.0) > bound:
            reasons.append(f"arclength scale {fit.scale:.3f} deviates more than {bound:.0%} "
                           "from 1")
        if abs(fit.amplitude - 1.0) > config.max_value_scale_deviation:
            reasons.append(f"{method} scale {fit.amplitude:.3f} deviates more than "
                           f"{config.max_value_scale_deviation:.0%} from 1")
        return reasons
    if method == "translation":
        return reasons
    if fit.reflected:
        reasons.append("affine fit is reflected (determinant < 0)")
    if abs(fit.rotation) > config.max_rotation:
        reasons.append(f"rotation {math.degrees(fit.rotation):.1f}° exceeds "
                       f"{math.degrees(config.max_rotation):.0f}°")
    for axis, scale in (("x", fit.scale_x), ("y", fit.scale_y)):
        if abs(scale - 1.0) > config.max_scale_deviation:
            reasons.append(f"scale along {axis} {scale:.3f} deviates more than "
                           f"{config.max_scale_deviation:.0%} from 1")
            if method == "similarity":
                break  # one scale only: say it once
    return reasons
