"""Our NMEA decoding agrees with gpsd on its own regression captures (gpsd project, BSD-2).

``tools.gpsd_compare`` matches our fixes to gpsd's ``.chk`` TPV reports by UTC time of day
and classifies every difference; ``python -m tools.gpsd_compare`` prints the full report.
"""

from __future__ import annotations

import pytest

from tools.gpsd_compare import EXPLANATIONS, compare_directory, compare_file


@pytest.fixture(scope="module")
def results(shared_data):
    return compare_directory(shared_data / "gpsd")


def test_every_difference_from_gpsd_is_explained(results):
    assert len(results) > 100
    unexplained = {r.name: r.examples["unexplained"] for r in results
                   if r.differences["unexplained"]}
    assert unexplained == {}
    assert all(kind in EXPLANATIONS for r in results for kind in r.differences)


def test_agreement_over_all_nmea_captures(results):
    for field in ("position", "speed", "track", "mode"):
        agree = sum(r.agree[field] for r in results)
        compared = sum(r.compared[field] for r in results)
        assert compared > 1000 and agree / compared >= 0.95, field


@pytest.mark.parametrize("name", ["ublox-zed-f9p_hpg1.11.log", "skytraq-dgps.log",
                                  "mt3339.log", "ublox-8.log", "telit-he910.log"])
def test_clean_receivers_agree_exactly(shared_data, name):
    result = compare_file(shared_data / "gpsd" / name)
    assert result.common >= 25
    for field in ("position", "speed", "mode"):
        assert result.agree[field] == result.compared[field], (field, result.differences)
