"""The front-wheel odometer's compiled loops (``vehicle/_odometer.c``) are its Python loops,
to the last bit.

``pip install -e .`` builds them; without them :mod:`vehicle.odometry` runs the same loops in
Python. Both must give the per-frame odometer's floats exactly (the batch path is checked
against it in ``test_odometry_batch.py``, for both). Here: the two paths on the wheel frames of
simulated drives written to and read back from real MCAP files as ``trasse match`` reads
them, and the C ``math.hypot`` against CPython's on curvatures from 1e-12 to 1e3 /m and the
special values.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import vehicle.odometry as odometry
from matcher.online.inputs import MeasurementDecoder, OdometryRun
from matcher.online.source import iter_recording, profile_for
from matcher.roadmap import load_map
from vehicle.simulator.simulate import simulate, write_mcap
from vehicle.town import write_town


def test_the_compiled_loops_are_built():
    """Without them every front-wheel batch quietly takes the Python loops, ~0.5 µs more per
    wheel pulse frame (the matcher's speed target: >= 1000x real time)."""
    assert odometry.window_sums is not None
    assert odometry.exact_steps is not None


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """A city drive and a parking manoeuvre (stops, reversing into the space) through the
    synthetic town, bench profile (front wheel pulses at 50 Hz), as MCAP files."""
    folder = tmp_path_factory.mktemp("drives")
    town = write_town(folder / "town.osm")
    net = load_map(town)
    return [write_mcap(simulate(net, scenario, seed=seed, duration_s=duration, map_path=town),
                       folder / f"{scenario}.mcap")
            for scenario, seed, duration in (("city", 3, 120.0), ("parking", 0, None))]


def _decoded(path) -> tuple[list[bytes], MeasurementDecoder]:
    """Every odometry step's (t, Δs, Δφ, Δt) as bytes, as ``trasse match`` decodes the file."""
    decoder = MeasurementDecoder(profile_for(path, None))
    steps: list[bytes] = []
    for batch in iter_recording(path).batches():
        for m in decoder.decode_runs(batch):
            if type(m) is OdometryRun:
                c = m.steps
                steps += [np.asarray(col[m.lo:m.hi]).tobytes()
                          for col in (c.t_ns, c.ds_m, c.dphi_rad, c.dt_s)]
    return steps, decoder


def _state(decoder: MeasurementDecoder) -> tuple:
    odo = decoder._odometer
    s = odo._settler
    return (list(odo._window), odo._window_sum, s.settled, s.base, s.left, s.right, s.mid,
            list(s.provisional), s.settled_s, s.settled_phi, s.prov_s, s.prov_phi, s.total_s,
            s.total_phi)


@pytest.mark.parametrize("drive", [0, 1], ids=["city", "parking"])
def test_compiled_equals_python_on_recorded_drives(recordings, drive, monkeypatch):
    path = recordings[drive]
    compiled, with_c = _decoded(path)
    odo = with_c._odometer
    assert odo.front and odo.unwrapper.totals  # the front-wheel case, pulses decoded
    ds = np.concatenate([np.frombuffer(b) for b in compiled[1::4]])
    assert len(ds) > 5000 and ds.max() > 0
    if drive == 1:
        assert ds.min() < 0 and np.count_nonzero(ds == 0) > 50  # reversing, standing
    monkeypatch.setattr(odometry, "window_sums", None)
    monkeypatch.setattr(odometry, "exact_steps", None)
    python, with_py = _decoded(path)
    assert python == compiled
    assert _state(with_py) == _state(with_c)


def test_hypot_is_cpythons():
    """``_odometer.c`` computes the exact increments with its own copy of CPython's hypot;
    numpy's (libm's) differs in the last bit now and then, which would show here."""
    compiled = pytest.importorskip("vehicle._odometer")  # not built: the test above fails
    rng = np.random.default_rng(8)
    n = 200_000
    kappa = np.concatenate([
        rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-12, 3, n),  # 1e-12 .. 1e3 /m
        rng.normal(0.0, 0.05, n),  # town curves
        [0.0, -0.0, 5e-324, 1e-300, 1e300, math.inf, -math.inf, math.nan]])
    dl = rng.normal(0.2, 0.1, len(kappa))
    dr = dl + rng.normal(0.0, 0.01, len(kappa))
    for a, b in ((0.78, 2.65), (1.0, 1e-310)):  # b·κ subnormal: CPython's rescaling branch
        s, phi = np.empty(len(kappa)), np.empty(len(kappa))
        compiled.exact_steps(dl, dr, kappa, a, b, s, phi)
        f_l = [math.hypot(1.0 - a * k, b * k) for k in kappa.tolist()]
        f_r = [math.hypot(1.0 + a * k, b * k) for k in kappa.tolist()]
        gain = np.add(f_l, f_r)
        assert s.tobytes() == ((dl + dr) / gain).tobytes()
        assert phi.tobytes() == ((dr - dl) * gain / (4.0 * a)).tobytes()
    a, b = 0.78, 2.65
    differs = np.hypot(1.0 - a * kappa, b * kappa) != [
        math.hypot(1.0 - a * k, b * k) for k in kappa.tolist()]
    assert np.count_nonzero(differs & np.isfinite(kappa)) > 100  # the test has teeth


def test_wrong_arrays_fail_clearly():
    compiled = pytest.importorskip("vehicle._odometer")
    out = np.empty(3)
    with pytest.raises(TypeError, match="kappa: a contiguous float64 array of 3"):
        compiled.exact_steps(np.zeros(3), np.zeros(3), np.zeros(2), 0.8, 2.6, out, out)
    with pytest.raises(TypeError, match="left"):
        compiled.window_sums(np.zeros(4, np.float32), np.zeros(4), 0, 0.0, 0.0, 2.0, out, out)
    with pytest.raises(ValueError, match=r"start 5 outside 0\.\.4"):
        compiled.window_sums(np.zeros(4), np.zeros(4), 5, 0.0, 0.0, 2.0, out, out)
