"""The engine's pure library: coordinate methods (Czommer 2000, 6.2) and the decision's numbers.

One home for each method of the matching core:

- coordinate methods (translation, Helmert similarity, affine with sliding correspondences over
  all offsets, 6.2): :mod:`matcher.algorithms.coordinates`;
- the route decision's thresholds and plausibility bounds, each with its source (8.4.3):
  :mod:`matcher.algorithms.decision`;
- the profile on the arclength grid (local cubic, §3): :mod:`matcher.localfit`;
- the 4-parameter profile fit, its recursive form and the cross-correlation start values
  (6.1): :mod:`matcher.online.profilefit`;
- candidate routes and their growth at junctions (6.3): :mod:`matcher.online.start`,
  :mod:`matcher.online.alternatives`;
- the decision itself (p, exclusion, plausibility): :mod:`matcher.online.engine`.

Every function takes numpy arrays and returns a frozen result with ``success`` and a message,
in the manner of scipy.optimize: a fit that fails says so in its result and is never raised.
"""

from matcher.algorithms.coordinates import (
    CoordinateMatch,
    match_affine,
    match_coordinates,
    match_similarity,
    match_translation,
    resample_polyline,
)
from matcher.algorithms.decision import DECISION, DecisionConfig, implausibilities

__all__ = [
    "DECISION",
    "CoordinateMatch",
    "DecisionConfig",
    "implausibilities",
    "match_affine",
    "match_coordinates",
    "match_similarity",
    "match_translation",
    "resample_polyline",
]
