"""What the wheel ships: the product packages and their data, no developer code.

Builds the real wheel (``pip wheel``, no build isolation so it needs no network) and reads its
file list: the bench DBC and the profiles must be in it (the bundled bench profile points at
the DBC by a relative path, so both must travel), and nothing from ``tools/``, ``benchmarks/``,
``tests/`` or the developer-only modules."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DEV_ONLY = ("tools/", "benchmarks/", "tests/", "gpsd_compare", "bench_traffic")


@pytest.mark.slow
def test_wheel_ships_data_and_no_dev_code(tmp_path: Path) -> None:
    import setuptools

    if int(setuptools.__version__.split(".")[0]) < 77:  # SPDX license string needs 77
        pytest.skip(f"setuptools {setuptools.__version__} in the venv cannot build trasse "
                    "without network (needs >= 77, as [build-system] says)")
    # from a copy: an in-tree build would leave build/ and *.egg-info in the checkout
    src = tmp_path / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "*.egg-info", ".hypothesis", "__pycache__", "*.so", "out"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps",
                    "--no-build-isolation", "-q", "-w", str(tmp_path)],
                   check=True, capture_output=True, cwd=tmp_path)
    (wheel,) = tmp_path.glob("trasse-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for data in ("dbc/trasse_bench.dbc", "vehicle/profiles/bench.toml",
                 "vehicle/profiles/vw_mqb.toml"):
        assert data in names
    assert {n.split("/")[0] for n in names if not n.startswith("trasse-")} <= {
        "trasse", "vehicle", "logger", "replay", "matcher", "dbc", "fleet"}
    dev = [n for n in names if any(d in n for d in DEV_ONLY)]
    assert dev == []
