"""The batch column of ``trasse eval`` is the online engine: the matrix's run of a drive
(:func:`matcher.evaluation.batch.run_engine`), the engine fed record by record as the daemon
feeds it, and ``trasse match``'s file path over the drive's MCAP give the same positions and
the same route, with and without GNSS."""

from __future__ import annotations

import math

import numpy as np
import pytest

from matcher.evaluation.batch import MemorySink, engine_config, run_engine, start_for
from matcher.evaluation.drives import drive_from_recording, drive_from_simulation
from matcher.online.engine import OnlineMatcher
from matcher.online.inputs import MeasurementDecoder
from matcher.online.pipeline import match_records
from matcher.online.source import iter_recording, profile_for
from vehicle.simulator.scenarios import get_scenario
from vehicle.simulator.simulate import simulate, write_mcap


@pytest.fixture(scope="module", params=["wheel-dgps", "gyro-wheel"])
def drive(request, town, tmp_path_factory):
    path, net = town
    sim = simulate(net, get_scenario(request.param), seed=3, duration_s=90.0, map_path=path)
    mcap = write_mcap(sim, tmp_path_factory.mktemp("drive") / f"{request.param}.mcap")
    return request.param, drive_from_simulation(sim, net, request.param), mcap, net


def test_batch_column_equals_the_engine_fed_record_by_record(drive) -> None:
    config, d, _mcap, net = drive
    batch = run_engine(d, config, "auto")
    assert batch.success and batch.epochs > 20
    engine = OnlineMatcher(net, engine_config(d, config, "auto"))
    decoder = MeasurementDecoder(d.profile)
    online = []
    for record in d.records:
        for m in decoder.decode(record):
            online.extend(engine.feed(m))
    assert [m.t_ns for m in online] == batch.t_ns.tolist()
    np.testing.assert_array_equal([m.lat for m in online], batch.lat)
    np.testing.assert_array_equal([m.lon for m in online], batch.lon)
    assert tuple(engine.route()) == batch.route
    # true errors beside the estimated σ, as the matrix reports them
    assert math.isfinite(batch.along_rms_m) and math.isfinite(batch.sigma_est_m)
    assert batch.correct_road_rate > (0.8 if config == "wheel-dgps" else 0.5)


def test_batch_column_equals_trasse_match_on_the_recording(drive) -> None:
    config, _d, mcap, net = drive
    from_file = drive_from_recording(mcap, net, config)
    batch = run_engine(from_file, config, "auto")
    sink = MemorySink()
    match_records(iter_recording(mcap), net, profile_for(mcap, None),
                  engine_config(from_file, config, "auto"), [sink])
    assert len(sink.positions) == batch.epochs
    np.testing.assert_allclose([m.lat for m in sink.positions], batch.lat, rtol=0, atol=1e-9)
    np.testing.assert_allclose([m.lon for m in sink.positions], batch.lon, rtol=0, atol=1e-9)


def test_no_gnss_drives_start_off_the_true_start(drive) -> None:
    config, d, _mcap, net = drive
    cfg = engine_config(d, config, "auto")
    if config == "wheel-dgps":
        assert cfg.start is None
        return
    lat, lon, radius = start_for(d)
    x, y = (float(np.asarray(v)) for v in net.projection.to_xy(lon, lat))
    assert math.hypot(x - d.truth_x[0], y - d.truth_y[0]) == pytest.approx(15.0, abs=1e-6)
    assert cfg.start == (lat, lon, radius) and radius == 50.0
