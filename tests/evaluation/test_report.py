"""Report writer, findings checks, and `trasse eval --quick` end to end on the bundled town."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from matcher.evaluation.findings import check_findings
from matcher.evaluation.report import FIGURES, markdown_table, write_report
from trasse.cli import main


def _matrix_row(config: str, method: str, sigma: float, along: float) -> dict:
    return {"config": config, "method": method, "sigma_est_m": sigma, "shift_error_m": along,
            "along_rms_m": along, "cross_rms_m": 1.0, "dissertation_m": 1.0, "drives": 1,
            "success": "1/1"}


def test_markdown_table_shows_missing_values_as_dash() -> None:
    table = markdown_table(["a", "b"], [[1.234, None], [float("nan"), "x|y"]])
    assert table.splitlines()[2] == "| 1.23 | — |"
    assert table.splitlines()[3] == "| — | x\\|y |"


def test_findings_judge_constructed_numbers() -> None:
    rows = [_matrix_row("gyro-wheel", m, s, a) for m, s, a in (
        ("translation", 8.0, 9.0), ("similarity", 5.0, 4.0), ("affine", 3.0, 3.0),
        ("heading", 0.4, 0.5), ("curvature", 0.45, 0.6))]
    found = {f["finding"]: f for f in check_findings({"matrix": {"rows": rows}})}
    assert found["profile methods more accurate than coordinate methods"]["reproduced"] is True
    assert found["affine best of the coordinate methods"]["reproduced"] is True
    rows[2]["sigma_est_m"] = 20.0  # affine worse than translation: must be flagged
    found = {f["finding"]: f for f in check_findings({"matrix": {"rows": rows}})}
    assert found["affine best of the coordinate methods"]["reproduced"] is False
    assert found["10° initial heading error only hurts translation"]["reproduced"] is None


def test_report_writes_every_section_and_figure(tmp_path: Path) -> None:
    results = {"meta": {"created_utc": "now", "quick": True, "seconds": 1.0, "maps": ["town"]},
               "matrix": {"rows": [_matrix_row("odometer", "heading", 0.3, 0.4)]},
               "sweeps": {"gyro_bias": [{"value": 0.0, "method": "heading", "sigma_m": 0.3,
                                         "true_error_m": 0.2, "success": True},
                                        {"value": 1.0, "method": "heading", "sigma_m": 0.5,
                                         "true_error_m": 3.0, "success": True}]}}
    series = {"p_vs_distance": {"j": {"distance_m": np.arange(10, 60, 10.0),
                                      "p": np.array([0.0, 0.2, 0.6, np.inf, np.nan])}}}
    files = write_report(results, series, tmp_path)
    assert [f.name for f in files] == ["report.md", *FIGURES]
    assert all(f.stat().st_size > 1000 for f in files[1:])
    text = files[0].read_text()
    assert "| odometer | heading | 0.30 | 0.40 |" in text
    assert "### gyro bias [°/s]" in text and "_Not run._" in text  # hard cases absent


@pytest.mark.slow
def test_trasse_eval_quick_on_the_bundled_town(tmp_path: Path, capsys) -> None:
    out = tmp_path / "eval"
    rc = main(["eval", "--quick", "-o", str(out), "--json-out", str(tmp_path / "r.json"),
               "--data", str(tmp_path / "no-shared-data"), "--json"])
    assert rc == 0
    printed = capsys.readouterr()  # --json: stdout is the one JSON object, nothing else
    assert json.loads(printed.out) == json.loads((tmp_path / "r.json").read_text())
    for name in ("report.md", *FIGURES):
        assert (out / name).is_file(), name
    report = (out / "report.md").read_text()
    for heading in ("## Findings of the dissertation, checked", "## Table 8-1 with true errors",
                    "## Route decision", "## Hard cases", "## Sensor error sweeps"):
        assert heading in report
    results = json.loads((tmp_path / "r.json").read_text())
    rows = results["matrix"]["rows"]
    assert {r["config"] for r in rows} == {"odometer", "gyro-wheel", "dgps", "wheel-dgps",
                                           "wheel-gps"}
    assert {r["method"] for r in rows} == {"auto", "coordinates", "heading", "curvature"}
    gw = {r["method"]: r for r in rows if r["config"] == "gyro-wheel"}
    # the engine ran every cell; without GNSS the profile images place the car (decided,
    # with σ and true errors), the coordinate match alone never decides a road
    assert all(gw[m]["success"] == "1/1" for m in gw)
    for m in ("auto", "heading", "curvature"):
        assert math.isfinite(gw[m]["sigma_est_m"]) and math.isfinite(gw[m]["along_rms_m"])
        assert gw[m]["decided_rate"] > 0.2
    assert gw["coordinates"]["decided_rate"] == 0.0
    wd = {r["method"]: r for r in rows if r["config"] == "wheel-dgps"}
    assert wd["auto"]["along_rms_m"] < 3.0 and wd["auto"]["correct_road_rate"] > 0.9
    assert len(results["findings"]) == 9
    assert "real-data sections skipped" in " ".join(results["meta"]["notes"])
    assert "report:" in printed.err  # the human lines moved to stderr


def test_symlog_axes_read_in_plain_metres() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from matcher.evaluation.report import _symlog_metres

    fig, ax = plt.subplots()
    ax.plot([0, 1, 2, 3], [-300.0, -2.0, 3.0, 250.0])
    _symlog_metres(ax)
    fig.canvas.draw()
    labels = [t.get_text() for t in ax.get_yticklabels()]
    plt.close(fig)
    assert "0" in labels and "100" in labels and "-100" in labels and "10" in labels
    assert not any("10^" in t or "{" in t or "⁰" in t for t in labels), labels


def test_map_figure_of_a_real_online_drive(tmp_path: Path) -> None:
    from matcher.evaluation.scenarios import DriveSpec, online_run
    from vehicle.town import write_town

    town = tmp_path / "town.osm"
    write_town(town)
    row, ser = online_run(DriveSpec(town, None, 2, 90.0), "city")
    m = ser["map"]
    assert len(m["roads"]) > 10 and m["matched_xy"].shape == (row["epochs"], 2)
    assert m["right_way"].shape == m["decided"].shape == (row["epochs"],)
    # the matched positions lie on the drawn roads' area, next to the truth
    gap = np.hypot(*(m["matched_xy"][:, None, :] - m["truth_xy"][None, ::10, :]).T).min(axis=0)
    assert np.median(gap) < 15.0
    files = write_report({"meta": {}}, {"map": m}, tmp_path / "report")
    drawn = next(f for f in files if f.name == "map_drive.png")
    assert drawn.stat().st_size > 20_000  # roads, truth and matches drawn, not the empty panel
    empty = write_report({"meta": {}}, {}, tmp_path / "empty")
    assert next(f for f in empty if f.name == "map_drive.png").stat().st_size < 20_000
