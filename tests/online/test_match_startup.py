"""``trasse match`` starts fast: nothing on its path imports scipy (``scipy.signal`` alone cost
every run about a second), and the numpy kernels that stand in for scipy's are scipy's."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from online_synth import branch_scenario, write_drive
from scipy.signal import savgol_coeffs

from matcher.online.profilefit import _savgol_kernels

_PROBE = """\
import json, sys
import trasse.cli
code = trasse.cli.main(sys.argv[1:])
print(json.dumps({"code": code, "scipy": sorted(m for m in sys.modules if m == "scipy"
                                                or m.startswith("scipy."))}))
"""


def test_match_runs_without_scipy(tmp_path) -> None:
    main_path, _forward = branch_scenario(tmp_path / "map")
    rec, out_csv = tmp_path / "drive.mcap", tmp_path / "m.csv"
    # wheels and a biased gyro: the curvature image runs, through the local cubic kernels
    write_drive(rec, main_path, speed=10.0, gyro_bias_dps=0.5, wheel_scale=1.01,
                gnss_sigma=1.5, gnss_hz=1.0)
    done = subprocess.run([sys.executable, "-c", _PROBE, "match", str(rec), "--map",
                           str(tmp_path / "map"), "--csv", str(out_csv), "-q"],
                          capture_output=True, text=True, check=True)
    result = json.loads(done.stdout.splitlines()[-1])
    assert result == {"code": 0, "scipy": []}
    methods = {line.split(",")[6] for line in out_csv.read_text().splitlines()[1:]}
    assert "curvature_image" in methods


@pytest.mark.parametrize("step", [0.5, 1.0, 0.25, 0.1, 2.0])
def test_local_cubic_kernels_are_scipys_savgol_coeffs(step: float) -> None:
    for length in (5, 7, 31, 61, 121, 241, 401):
        kernels = _savgol_kernels(length, step)
        for k, fact in enumerate((1.0, 1.0, 2.0, 6.0)):
            expected = savgol_coeffs(length, 3, deriv=k, delta=step, use="conv") / fact
            assert np.array_equal(kernels[k], expected), (length, step, k)
