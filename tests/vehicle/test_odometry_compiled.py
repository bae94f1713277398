"""The odometer's compiled arithmetic (``vehicle/_odometer.c``) is its plain-Python statement
(``tests/oracles/odometer.py``) to the last bit, and pinned by worked examples.

The oracle against the C: on the wheel frames of simulated drives written to and read back
from real MCAP files as ``trasse match`` reads them (the whole odometer once on C, once on the
oracle), on random intervals with the special values, and the C ``math.hypot`` against
CPython's on curvatures from 1e-12 to 1e3 /m. The worked examples: a front-wheel circle of
known radius, the straight and the rear-wheel limits, and a dead-reckoned circle that closes.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from oracles import odometer as oracle

import vehicle.odometry as odometry
from matcher.online.inputs import MeasurementDecoder, OdometryRun
from matcher.online.source import iter_recording, profile_for
from matcher.roadmap import load_map
from vehicle.simulator.simulate import simulate, write_mcap
from vehicle.town import write_town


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


def _oracle_window_sums(left, right, start, sum_left, sum_right, limit, out_left, out_right):
    head, sl, sr, sums_l, sums_r = oracle.window_sums(left.tolist(), right.tolist(), start,
                                                      sum_left, sum_right, limit)
    out_left[:], out_right[:] = sums_l, sums_r
    return head, sl, sr


def _oracle_exact_steps(dl, dr, kappa, a, b, out_s, out_phi):
    steps = [oracle.exact_step(*x, a, b) for x in zip(dl.tolist(), dr.tolist(),
                                                      kappa.tolist(), strict=True)]
    out_s[:], out_phi[:] = [x[0] for x in steps], [x[1] for x in steps]


def _oracle_curvatures(left, right, a, b, out):
    out[:] = [oracle.curvature(x, y, a, b) for x, y in zip(left.tolist(), right.tolist(),
                                                            strict=True)]


def _use_oracle(monkeypatch) -> None:
    """:mod:`vehicle.odometry` on the oracle's functions instead of the C ones."""
    for name, fn in (("window_sums", _oracle_window_sums), ("exact_steps", _oracle_exact_steps),
                     ("curvatures", _oracle_curvatures), ("curvature", oracle.curvature),
                     ("exact_step", oracle.exact_step)):
        monkeypatch.setattr(odometry, name, fn)


@pytest.mark.parametrize("drive", [0, 1], ids=["city", "parking"])
def test_compiled_equals_the_oracle_on_recorded_drives(recordings, drive, monkeypatch):
    path = recordings[drive]
    compiled, with_c = _decoded(path)
    odo = with_c._odometer
    assert odo.front and odo.unwrapper.totals  # the front-wheel case, pulses decoded
    ds = np.concatenate([np.frombuffer(b) for b in compiled[1::4]])
    assert len(ds) > 5000 and ds.max() > 0
    if drive == 1:
        assert ds.min() < 0 and np.count_nonzero(ds == 0) > 50  # reversing, standing
    _use_oracle(monkeypatch)
    python, with_py = _decoded(path)
    assert python == compiled
    assert _state(with_py) == _state(with_c)


def test_hypot_is_cpythons():
    """``_odometer.c`` computes the exact increments with its own copy of CPython's hypot;
    numpy's (libm's) differs in the last bit now and then, which would show here."""
    import vehicle._odometer as compiled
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
    import vehicle._odometer as compiled

    out = np.empty(3)
    with pytest.raises(TypeError, match="kappa: a contiguous float64 array of 3"):
        compiled.exact_steps(np.zeros(3), np.zeros(3), np.zeros(2), 0.8, 2.6, out, out)
    with pytest.raises(TypeError, match="left"):
        compiled.window_sums(np.zeros(4, np.float32), np.zeros(4), 0, 0.0, 0.0, 2.0, out, out)
    with pytest.raises(ValueError, match=r"start 5 outside 0\.\.4"):
        compiled.window_sums(np.zeros(4), np.zeros(4), 5, 0.0, 0.0, 2.0, out, out)
    with pytest.raises(TypeError, match="out_x: a contiguous float64 array of 4"):
        compiled.track(np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0, out, np.empty(4), np.empty(4))
    with pytest.raises(TypeError, match="curvature"):
        compiled.curvature(1.0, 2.0, 3.0)
    with pytest.raises(IndexError, match="rows lo:hi"):
        compiled.dead_reckoning([1.0], [0.0], 0, 2, (0.0,) * 8, 1.0, 0.0)


def _intervals(seed: int, n: int = 20_000) -> tuple[list[float], list[float]]:
    """Wheel increments as the odometer sees them: town driving, straights (l = r), one wheel
    still, reversing, pivots (l = -r), noise in tight curves, and the special values."""
    rng = np.random.default_rng(seed)
    left = rng.normal(0.2, 0.1, n)
    right = left * (1 + rng.normal(0.0, 0.05, n))
    right[::7] = left[::7]
    right[1::11] = 0.0
    left[2::13] *= -1
    right[2::13] = -np.abs(right[2::13])
    right[3::17] = -left[3::17]
    right[4::19] = left[4::19] * 10.0 ** rng.uniform(-1, 1, len(left[4::19]))
    special = [0.0, -0.0, 5e-324, 1e-300, 1e300, math.inf, -math.inf, math.nan]
    return ([*left.tolist(), *special, *special[::-1]],
            [*right.tolist(), *special[::-1], *special])


def _same(a: float, b: float) -> bool:
    return struct.pack("<d", a) == struct.pack("<d", b)


@pytest.mark.parametrize(("a", "b"), [(0.78, 2.65), (0.75, 0.0), (1e-3, 40.0)])
def test_front_formulas_are_the_oracle(a, b):
    left, right = _intervals(int(a * 100 + b))
    kappa = np.empty(len(left))
    odometry.curvatures(np.array(left), np.array(right), a, b, kappa)
    expected = [oracle.curvature(x, y, a, b) for x, y in zip(left, right, strict=True)]
    assert np.array(expected).tobytes() == kappa.tobytes()
    assert all(_same(odometry.curvature(x, y, a, b), k)
               for x, y, k in zip(left, right, expected, strict=True))
    out_s, out_phi = np.empty(len(left)), np.empty(len(left))
    odometry.exact_steps(np.array(left), np.array(right), kappa, a, b, out_s, out_phi)
    steps = [oracle.exact_step(x, y, k, a, b) for x, y, k in zip(left, right, expected,
                                                                 strict=True)]
    assert np.array([s for s, _p in steps]).tobytes() == out_s.tobytes()
    assert np.array([p for _s, p in steps]).tobytes() == out_phi.tobytes()
    assert all(_same(odometry.exact_step(x, y, k, a, b)[1], p)
               for x, y, k, (_s, p) in zip(left, right, expected, steps, strict=True))


def test_window_sums_are_the_oracle():
    left, right = _intervals(5)
    left, right = left[:5000], right[:5000]
    out_l, out_r = np.empty(len(left) - 40), np.empty(len(left) - 40)
    got = odometry.window_sums(np.array(left), np.array(right), 40, sum(left[:40]),
                               sum(right[:40]), 2.0, out_l, out_r)
    head, sl, sr, sums_l, sums_r = oracle.window_sums(left, right, 40, sum(left[:40]),
                                                      sum(right[:40]), 2.0)
    assert got == (head, sl, sr) and head > 4000
    assert np.array(sums_l).tobytes() == out_l.tobytes()
    assert np.array(sums_r).tobytes() == out_r.tobytes()


def test_dead_reckoning_is_the_oracle():
    rng = np.random.default_rng(6)
    ds = (rng.normal(0.2, 0.1, 3000) * (rng.random(3000) > 0.1)).tolist()
    dphi = rng.normal(0.0, 0.02, 3000).tolist()
    state = (1.5, -0.25, 100.0, -40.0, 2.0, 7.0, 0.5, 30.0)
    for lo, hi, scale, per_m in ((0, 3000, 1.0137, 0.0), (17, 1234, 0.99, 0.004),
                                 (5, 5, 1.0, 0.01), (0, 3000, 1.0, -0.006)):
        got = odometry.dead_reckoning(ds, dphi, lo, hi, state, scale, per_m)
        assert got == oracle.dead_reckoning(ds, dphi, lo, hi, state, scale, per_m)
    x, y, phi = odometry.dead_reckon(ds, dphi, 3.0, 4.0, 0.5, exact_chord=False)
    ex, ey, ephi = oracle.track(ds, dphi, 3.0, 4.0, 0.5)
    assert (x.tolist(), y.tolist(), phi.tolist()) == (ex, ey, ephi)


def test_front_wheel_circle_worked_example():
    """Front wheels on a circle of R_h = 20 m around the rear-axle centre (half track 0.78 m,
    wheelbase 2.65 m): R_L,R = √((R_h ∓ a)² + b²) = 19.402 m and 20.948 m; for 0.5 m of the
    rear-axle centre the wheels travel 0.5 · R_L/R_h and 0.5 · R_R/R_h. The formulas give back
    κ = 1/20, Δs = 0.5 m and Δφ = 0.025 rad; backwards the same arc with Δs, Δφ negated."""
    a, b, radius, ds = 0.78, 2.65, 20.0, 0.5
    left = ds * math.hypot(radius - a, b) / radius
    right = ds * math.hypot(radius + a, b) / radius
    assert (left, right) == (pytest.approx(0.48505, abs=1e-5), pytest.approx(0.52371, abs=1e-5))
    assert odometry.axle_step(left, right, a, b) == pytest.approx((0.5, 0.025, 0.05), rel=1e-12)
    assert odometry.axle_step(-left, -right, a, b) == pytest.approx((-0.5, -0.025, 0.05),
                                                                    rel=1e-12)
    # right curve: the wheels swapped, κ and Δφ negative
    assert odometry.axle_step(right, left, a, b) == pytest.approx((0.5, -0.025, -0.05),
                                                                  rel=1e-12)
    # straight: κ exactly 0 and Δs the mean; still: all 0
    assert odometry.axle_step(0.3, 0.3, a, b) == (0.3, 0.0, 0.0)
    assert odometry.axle_step(0.0, 0.0, a, b) == (0.0, 0.0, 0.0)
    # rear wheels (b = 0): the linear formulas, and the exact ones agree with them at b → 0
    rear = odometry.axle_step(0.49, 0.51, a)
    assert rear == pytest.approx((0.5, 0.02 / 1.56, 0.02 / 0.78), rel=1e-12)
    assert odometry.axle_step(0.49, 0.51, a, 1e-9) == pytest.approx(rear, rel=1e-9)


def test_dead_reckoned_circle_worked_example():
    """A 25 m circle in 500 chord steps ends where it began, heading 2π, on the circle."""
    radius, n = 25.0, 500
    dphi = np.full(n, 2 * math.pi / n)
    x, y, phi = odometry.dead_reckon(radius * dphi, dphi)
    np.testing.assert_allclose(np.hypot(x, y - radius), radius, atol=1e-9)
    assert (x[-1], y[-1], phi[-1]) == (pytest.approx(0.0, abs=1e-9),
                                       pytest.approx(0.0, abs=1e-9),
                                       pytest.approx(2 * math.pi, abs=1e-12))
    # the gate's form takes the arc for the chord (the dissertation's): each side Δφ²/24 too
    # long, so the polygon still closes but on a circle that much larger; it is dead_reckon
    # without the chord correction, to the bit
    distance, turn, gx, gy, gphi, driven, raw_turn, wheel = odometry.dead_reckoning(
        (radius * dphi).tolist(), dphi.tolist(), 0, n, (0.0,) * 8, 1.0, 0.0)
    x2, y2, phi2 = odometry.dead_reckon(radius * dphi, dphi, exact_chord=False)
    assert (gx, gy, gphi) == (x2[-1], y2[-1], phi2[-1]) and gphi == turn
    assert math.hypot(gx, gy) < 1e-9
    assert y2.max() == pytest.approx(2 * radius * (1 + (2 * math.pi / n) ** 2 / 24), rel=1e-9)
    assert distance == driven == wheel == pytest.approx(2 * math.pi * radius)
    assert raw_turn == turn
