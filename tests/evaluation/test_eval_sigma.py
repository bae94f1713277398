"""The matrix reports how honest the engine's ``along_sigma_m`` is, beside the true errors,
for every configuration: on the decided epochs (whatever their road) and on every epoch after
the first quarter (a drive without GNSS may decide little), pooled over the drives' epochs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from matcher.evaluation.batch import SCORE_AFTER, EngineResult
from matcher.evaluation.scenarios import DriveSpec, run_matrix, summarize_matrix


def _result(config: str, one: float, two: float, n: int, one_all: float, two_all: float,
            n_all: int) -> EngineResult:
    nan = float("nan")
    return EngineResult("d", config, "auto", True, n_all, 1.0, nan, 1.0, 1.0, one, two, 1.0,
                        1.0, 100.0, sigma_n=n, within_1_sigma_all=one_all,
                        within_2_sigma_all=two_all, sigma_n_all=n_all)


def test_coverage_is_pooled_over_the_drives_epochs() -> None:
    results = [_result("odometer", 0.5, 0.9, 100, 0.4, 0.8, 300),
               _result("odometer", 1.0, 1.0, 300, 0.8, 1.0, 100),
               _result("odometer", math.nan, math.nan, 0, 0.0, 0.5, 100)]  # nothing decided
    row = summarize_matrix(results, ["odometer"], ("auto",))[0]
    assert row["within_1_sigma"] == pytest.approx((0.5 * 100 + 1.0 * 300) / 400)
    assert row["within_2_sigma"] == pytest.approx((0.9 * 100 + 1.0 * 300) / 400)
    assert row["sigma_epochs"] == 400
    assert row["within_1_sigma_all"] == pytest.approx((0.4 * 300 + 0.8 * 100 + 0.0) / 500)
    assert row["within_2_sigma_all"] == pytest.approx((0.8 * 300 + 1.0 * 100 + 50) / 500)
    assert row["sigma_epochs_all"] == 500


@pytest.fixture(scope="module")
def matrix(town):
    path, _net = town
    configs = ["odometer", "gyro-wheel", "wheel-dgps"]
    results, _drives = run_matrix([DriveSpec(path, None, 2, 150.0)], configs, ("auto",))
    return results, summarize_matrix(results, configs, ("auto",))


def test_every_configuration_reports_its_coverage(matrix) -> None:
    _results, rows = matrix
    for row in rows:
        assert row["sigma_epochs_all"] > 50, row["config"]
        for key in ("within_1_sigma_all", "within_2_sigma_all"):
            assert row[key] is not None and 0.0 <= row[key] <= 1.0, (row["config"], key)
        assert row["within_1_sigma_all"] <= row["within_2_sigma_all"]


def test_coverage_counts_every_decided_epoch_whatever_its_road(matrix) -> None:
    results, _rows = matrix
    for r in results:
        t = (r.t_ns - r.t_ns[0]).astype(float)
        # the same first quarter as the scoring (of the truth's span, which the run covers)
        late = t >= SCORE_AFTER * t[-1] - 1e9
        ok = np.isfinite(r.along_m) & np.isfinite(r.sigma_m) & (r.sigma_m > 0)
        decided = r.decided & late & ok
        assert r.sigma_n_all >= r.sigma_n
        assert abs(r.sigma_n - int(decided.sum())) <= 3, r.config
        z = np.abs(r.along_m[decided]) / r.sigma_m[decided]
        if r.sigma_n:
            assert r.within_1_sigma == pytest.approx(float(np.mean(z <= 1.0)), abs=0.02)
