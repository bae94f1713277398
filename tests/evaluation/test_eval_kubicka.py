"""Kubicka benchmark loader, route accuracy on real tracks, and the peer matchers on one of them.

Data: Kubicka, Cela, Mounier, Moulin, "Dataset for testing and training of map-matching
algorithms", IEEE IV 2015 (Zenodo 57731), in ../shared/data/kubicka.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from matcher.evaluation.kubicka import list_tracks, load_track, track_accuracy
from matcher.evaluation.peers import run_fastmm, run_leuven
from vehicle.errors import TrasseError


@pytest.fixture(scope="module")
def kubicka(shared_data: Path) -> Path:
    return shared_data / "kubicka"


def test_lists_all_51_tracks_and_loads_stuttgart(kubicka: Path) -> None:
    names = list_tracks(kubicka)
    assert len(names) == 51 and "00000017" in names
    tr = load_track("00000017", kubicka)
    assert tr.points == 1346
    assert 48.7 < tr.frame.lat0 < 48.9 and 9.0 < tr.frame.lon0 < 9.3  # Stuttgart
    assert tr.arcs.shape == (76425, 2) and tr.route.size == 795
    # the true route is connected: each arc starts where the previous one ended
    ends, starts = tr.arcs[tr.route[:-1], 1], tr.arcs[tr.route[1:], 0]
    assert (ends == starts).mean() > 0.99
    assert 15_000 < tr.route_length_m < 25_000


def test_true_route_scores_one_and_a_shortened_route_scores_less(kubicka: Path) -> None:
    tr = load_track("00000005", kubicka)
    assert track_accuracy(tr, list(tr.route)).accuracy == 1.0
    half = list(tr.route[: tr.route.size // 2])
    r = track_accuracy(tr, half)
    assert r.added_m == 0.0
    assert r.accuracy == pytest.approx(1 - r.removed_m / tr.route_length_m)
    assert 0.2 < r.accuracy < 0.8


def test_bad_row_names_file_and_line(tmp_path: Path) -> None:
    d = tmp_path / "00000001"
    d.mkdir()
    (d / "00000001.track").write_text("9.1\t48.8\t1\n9.2\t48.8\t2\n")
    (d / "00000001.nodes").write_text("9.1\t48.8\n9.2\t48.8\n")
    (d / "00000001.arcs").write_text("0\t1\n1\tzero\n")
    (d / "00000001.route").write_text("0\n")
    assert list_tracks(tmp_path) == ["00000001"]
    with pytest.raises(TrasseError, match=r"00000001\.arcs:2"):
        load_track("00000001", tmp_path)


@pytest.mark.parametrize("runner,module", [(run_leuven, "leuvenmapmatching"),
                                           (run_fastmm, "fastmm")])
def test_peer_matches_a_highway_track_almost_perfectly(kubicka: Path, runner, module) -> None:
    pytest.importorskip(module, reason="benchmark extra not installed: pip install -e .[bench]")
    tr = load_track("00000005", kubicka)  # 30.9 km, 1045 fixes
    result = runner(tr)
    assert result.accuracy.accuracy > 0.99
    assert result.points == 1045 and result.points_per_s > 10


def test_trasse_runner_reports_its_map_preparation_apart(kubicka: Path) -> None:
    """The map load and index (once per map in a daemon or worker) are timed apart from the
    matching, and the summary's matching-only speed leaves them out."""
    from matcher.evaluation.kubicka import run_trasse, summarize_kubicka

    tr = load_track("00000005", kubicka)
    result = run_trasse(tr, kubicka)
    assert result.accuracy.accuracy > 0.99
    assert 0.0 < result.prepare_s < result.seconds
    assert result.match_s == pytest.approx(result.seconds - result.prepare_s)
    row = result.as_dict()
    s = summarize_kubicka([row])["trasse (GNSS only)"]
    assert s["match_points_per_s"] == pytest.approx(1045 / result.match_s)
    assert s["match_points_per_s"] > s["points_per_s"]
    assert s["prepare_s"] == pytest.approx(result.prepare_s)
