"""The decision's one set of numbers (8.4.3) and the plausibility checks that use them: the
engine reads the same values, and the fixed-route fits of the evaluation judge with them."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from matcher.algorithms import (
    DECISION,
    DecisionConfig,
    implausibilities,
    match_affine,
    match_similarity,
    resample_polyline,
)
from matcher.online import engine
from matcher.online.profilefit import ProfileFit


def test_one_set_of_numbers_with_the_engine() -> None:
    assert DecisionConfig() == DECISION
    assert (DECISION.coordinate_exclusion_p, DECISION.profile_exclusion_p) == (0.30, 0.50)
    assert DECISION.exclusion_p("similarity") == DECISION.exclusion_p("coordinates") == 0.30
    assert DECISION.exclusion_p("heading") == DECISION.exclusion_p("curvature") == 0.50
    cfg = engine.EngineConfig()
    assert cfg.coordinate_exclusion_p == DECISION.coordinate_exclusion_p
    assert cfg.profile_exclusion_p == DECISION.profile_exclusion_p
    tuning = cfg.tuning
    assert tuning.max_arclength_scale_error == DECISION.max_arclength_scale_deviation == 0.05
    assert DECISION.max_arclength_scale_deviation_dr == tuning.max_arclength_scale_error_dr
    assert tuning.max_value_scale_error == DECISION.max_value_scale_deviation == 0.30


def _fit(a: float, m: float) -> ProfileFit:
    return ProfileFit(np.array([a, 0.0, m, 10.0]), np.eye(4) * 1e-4, 0.01, True, 3, 500)


def test_profile_plausibility_worked_examples() -> None:
    # the dissertation's right route: arclength scale 2.3 % off, heading scale 4 % off
    assert implausibilities(_fit(1.04, 1.023), "heading") == []
    # its wrong route: 23.5 % and 200 %
    reasons = implausibilities(_fit(3.0, 1.235), "heading")
    assert reasons == ["arclength scale 1.235 deviates more than 5% from 1",
                       "heading scale 3.000 deviates more than 30% from 1"]
    # 7 % is implausible with a calibrated odometer, plausible without GNSS (10 %)
    assert implausibilities(_fit(1.0, 1.07), "curvature") != []
    assert implausibilities(_fit(1.0, 1.07), "curvature", calibrated=False) == []


def test_coordinate_plausibility_and_reflection() -> None:
    t = np.arange(0.0, 1500.0, 2.0)
    route = resample_polyline(np.column_stack((t, 200 * np.sin(t / 300))), 5.0)
    fit = match_affine(route[50:150], route)
    assert implausibilities(fit, "affine") == []
    wrong = dataclasses.replace(fit, rotation=math.radians(90.0), scale_y=0.63)
    reasons = implausibilities(wrong, "affine")
    assert any("rotation 90.0°" in r for r in reasons)
    assert any("scale along y 0.630" in r for r in reasons)
    flipped = dataclasses.replace(fit, reflected=True)
    assert "affine fit is reflected (determinant < 0)" in implausibilities(flipped, "affine")
    sim = dataclasses.replace(match_similarity(route[50:150], route), scale_x=1.2, scale_y=1.2)
    assert implausibilities(sim, "similarity") == [
        "scale along x 1.200 deviates more than 5% from 1"]  # said once for one scale
    assert implausibilities(sim, "translation") == []
