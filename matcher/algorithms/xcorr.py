"""Initial arclength shift by normalised cross-correlation of curvature profiles (6.1.1, 6.1.4).

The least-squares profile fit needs a start value for the arclength shift u_b; the scales start at
1. Czommer takes it from the maximum of the cross-correlation of the *curvature* profiles, also
for the heading image (heading means differ between window lengths, 6.1.1). Both profiles must be
sampled at the same step Δs (dissertation ch. 5), so the correlation runs on raw arrays.

The measured window b (m samples) slides along the map profile a (n ≥ m samples). At every
offset k the score is the correlation coefficient of b with the map window a[k:k+m], i.e. the
normalisation uses the energy of that window (a long map profile must not dilute it); with
``mean_free`` both are reduced by their means first (product-moment correlation). Curvature
oscillates about zero so mean removal matters little there; for headings it matters (6.1.1).

Short stretches are ambiguous: a unique maximum needs at least two curvature changes in the
measured window (6.1.4), so every strong maximum is returned, best first, for the caller to try
each as a start value, and the result says whether the best one can be trusted alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import correlate, find_peaks

__all__ = ["CorrelationPeak", "CorrelationResult", "correlate_profiles", "count_curvature_changes"]


@dataclass(frozen=True)
class CorrelationPeak:
    """One local maximum: map offset (samples), score in [−1, 1] and the implied shift u_b."""

    offset: int
    score: float
    arclength_shift: float


@dataclass(frozen=True)
class CorrelationResult:
    """All offsets' scores and the strong maxima (best first).

    ``arclength_shift`` follows the profile model y = m_b·x − u_b with m_b = 1 (6.1.2): the map
    arclength of a measured arclength x is x − u_b. ``ambiguous`` is true when fewer than the
    required curvature changes are in the measured window or a second peak scores within the
    margin of the best; ``success`` is false when no correlation could be formed.
    """

    scores: NDArray[np.float64]
    peaks: list[CorrelationPeak]
    curvature_changes: int
    ambiguous: bool
    success: bool
    message: str
    best: CorrelationPeak | None = field(default=None)


def count_curvature_changes(
    curvature: ArrayLike, step: float, threshold: float = 1.0 / 500.0,
    min_length: float = 10.0,
) -> int:
    """Number of curvature events (curves or S-bends) in a profile, as used by 6.1.4's rule.

    An event is a run of at least ``min_length`` metres where |κ| exceeds ``threshold`` (default
    1/500 m, well below urban curves, above straight-road noise after the ±30 m smoothing) with
    one sign; hysteresis (leave at half the threshold) keeps noise from splitting a curve.
    A left curve followed directly by a right curve counts twice.
    """
    k = np.nan_to_num(np.asarray(curvature, dtype=float))
    # runs of one sign above the exit level (threshold/2) that reach the entry level somewhere
    weak = (np.sign(k) * (np.abs(k) >= 0.5 * threshold)).astype(np.int8)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], weak, [0]))) != 0)
    starts, stops = edges[:-1], edges[1:]
    signed = weak[starts] != 0
    strong_before = np.concatenate(([0], np.cumsum(np.abs(k) >= threshold)))
    reaches = strong_before[stops] - strong_before[starts] > 0
    long_enough = (stops - starts) * step >= min_length
    return int(np.count_nonzero(signed & reaches & long_enough))


def correlate_profiles(
    measured: ArrayLike,
    reference: ArrayLike,
    step: float,
    measured_start: float = 0.0,
    reference_start: float = 0.0,
    mean_free: bool = False,
    min_score: float = 0.5,
    relative_height: float = 0.7,
    min_separation: float = 20.0,
    ambiguity_margin: float = 0.1,
    min_curvature_changes: int = 2,
    curvature_threshold: float = 1.0 / 500.0,
    measured_curvature: ArrayLike | None = None,
) -> CorrelationResult:
    """Slide the measured profile along the reference and return every strong maximum.

    ``measured``/``reference`` are profile values at ``step`` spacing starting at arclengths
    ``measured_start``/``reference_start``; NaN samples of the measured profile are left out of
    the correlation and of the window energies, NaN in the reference counts as 0. A maximum is
    strong when its score is ≥ ``min_score`` and ≥ ``relative_height`` × the best; maxima closer
    than ``min_separation`` metres are merged. Curvature changes are counted on
    ``measured_curvature`` (default: ``measured``, i.e. the usual curvature-profile call).
    """
    b = np.asarray(measured, dtype=float)
    a = np.asarray(reference, dtype=float)
    curv = b if measured_curvature is None else np.asarray(measured_curvature, dtype=float)
    changes = count_curvature_changes(curv, step, threshold=curvature_threshold)
    m, n = b.size, a.size
    empty = np.empty(0)
    if m < 2 or n < m:
        return CorrelationResult(empty, [], changes, True, False,
                                 f"need 2 ≤ measured ({m}) ≤ reference ({n}) samples")

    valid_b = np.isfinite(b)
    n_valid = int(valid_b.sum())
    if n_valid < 2:
        return CorrelationResult(empty, [], changes, True, False,
                                 "measured profile has fewer than 2 valid samples")
    b0 = np.where(valid_b, b, 0.0)
    if mean_free:
        b0 = np.where(valid_b, b0 - b0[valid_b].mean(), 0.0)
    a0 = np.nan_to_num(a)
    mask = valid_b.astype(float)
    # windowed sums of the reference over the measured window's *valid* samples at every
    # offset (gaps in the measured profile, e.g. standstill, must not count), then the cross
    # correlation; scipy picks direct or FFT evaluation by size
    window_sum = correlate(a0, mask, mode="valid")
    window_sq = correlate(a0 * a0, mask, mode="valid")
    cross = correlate(a0, b0, mode="valid")
    if mean_free:
        # Σ (a_i − ā_k)·b_i = Σ a_i b_i since Σ b_i = 0; energy of the mean-free window:
        window_sq = window_sq - window_sum**2 / n_valid
    energy_b = float(np.dot(b0, b0))
    with np.errstate(divide="ignore", invalid="ignore"):
        scores = cross / np.sqrt(np.maximum(window_sq, 0.0) * energy_b)
    scores = np.where(np.isfinite(scores), scores, 0.0)
    if energy_b == 0.0 or not np.any(scores):
        return CorrelationResult(scores, [], changes, True, False,
                                 "measured or reference profile carries no signal (flat)")

    best_score = float(scores.max())
    height = max(min_score, relative_height * best_score)
    distance = max(1, round(min_separation / step))
    # pad with −inf so a maximum at either end of the offsets counts as a peak too
    padded = np.concatenate(([-np.inf], scores, [-np.inf]))
    idx, _ = find_peaks(padded, height=height, distance=distance)
    idx = idx - 1
    idx = idx[np.argsort(-scores[idx], kind="stable")]
    peaks = [CorrelationPeak(int(k), float(scores[k]),
                             measured_start - reference_start - k * step) for k in idx]
    if not peaks:
        return CorrelationResult(scores, [], changes, True, False,
                                 f"no maximum reaches the minimum score {min_score}"
                                 f" (best {best_score:.2f})")
    close_rival = len(peaks) > 1 and peaks[1].score >= peaks[0].score - ambiguity_margin
    too_few = changes < min_curvature_changes
    ambiguous = close_rival or too_few
    reasons = []
    if too_few:
        reasons.append(f"only {changes} curvature change(s) in the measured window "
                       f"(a unique maximum needs {min_curvature_changes})")
    if close_rival:
        reasons.append(f"second maximum {peaks[1].score:.2f} within {ambiguity_margin} "
                       f"of the best {peaks[0].score:.2f}")
    message = "; ".join(reasons) if reasons else "unique maximum"
    return CorrelationResult(scores, peaks, changes, ambiguous, True, message, peaks[0])
