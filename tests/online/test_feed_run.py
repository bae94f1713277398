"""The file path's runs (``decode_runs`` → ``feed_run``) are the live path, to the last bit
(they exist for the per-CAN-sample cost of matching a file).

Simulated drives through the synthetic town are written to real MCAP files: a city drive
with the receiver at 10 Hz (every run between fixes five wheel steps and five yaw samples,
the case the column path is for) and the tunnel drive at 1 Hz (an outage: runs of seconds
with dead-reckoning epochs inside them). Each is matched twice: record by record through
``MeasurementDecoder.decode`` and ``OnlineMatcher.feed`` (the daemon's path), and batch by
batch through ``decode_runs`` and ``feed_run`` (``trasse match``). Outputs, diagnostics and
the engine's state must be equal, floats bit for bit; so must the whole pipeline's sink
output either way.
"""

from __future__ import annotations

import itertools
import statistics
import struct

import pytest
from test_engine_batch import _assert_same, _fields

from benchmarks.matcher_drives import with_gnss_rate
from matcher.online import odometry_steps
from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.inputs import MeasurementDecoder, OdometryRun, split_runs
from matcher.online.pipeline import match_records
from matcher.online.source import iter_recording
from matcher.roadmap import load_map
from vehicle.can_columns import ColumnBatch
from vehicle.records import CanFrame, Diagnostic, GnssFix
from vehicle.simulator.simulate import simulate, write_mcap
from vehicle.town import write_town

PULSES = 0x1A0


@pytest.fixture(scope="module")
def town(tmp_path_factory):
    return load_map(write_town(tmp_path_factory.mktemp("town") / "town.osm"))


@pytest.fixture(scope="module")
def drives(town, tmp_path_factory):
    folder = tmp_path_factory.mktemp("drives")
    city = with_gnss_rate(simulate(town, "city", seed=2, duration_s=120), town, 10.0)
    tunnel = simulate(town, "tunnel", seed=1)
    return {"city_10hz": (write_mcap(city, folder / "city10.mcap"), city.profile),
            "tunnel_1hz": (write_mcap(tunnel, folder / "tunnel.mcap"), tunnel.profile)}


def _live(net, path, profile) -> tuple[OnlineMatcher, list]:
    """The reference: record by record, as the daemon feeds the engine."""
    engine = OnlineMatcher(net, EngineConfig())
    decoder = MeasurementDecoder(profile, speeds=False)
    outs = [out for record in iter_recording(path) for m in decoder.decode(record)
            for out in engine.feed(m)]
    return engine, outs


def _runs(net, items) -> tuple[OnlineMatcher, list]:
    engine = OnlineMatcher(net, EngineConfig())
    outs = []
    for m in items:
        if type(m) is OdometryRun:
            outs.extend(engine.feed_run(m))
        elif type(m) is not Diagnostic:
            outs.extend(engine.feed(m))
    return engine, outs


def _bits(value: object) -> object:
    return struct.pack("<d", value) if isinstance(value, float) else value


def _steps(items) -> list[tuple]:
    """Runs, fixes and diagnostics as one comparable stream: every step with the yaw sample
    it sees (a run's ``None`` resolved to the latest before it), every fix and diagnostic as
    its fields, and the yaw state each run leaves."""
    out: list[tuple] = []
    yaw = None
    for m in items:
        if type(m) is not OdometryRun:
            out.append(_fields(m))
            continue
        c = m.steps
        for k in range(m.lo, m.hi):
            seen = yaw if c.yaw_t[k] is None else (c.yaw_rate[k], c.yaw_t[k])
            out.append(("step", *map(_bits, (c.t_ns[k], c.ds_m[k], c.dphi_rad[k], c.dt_s[k])),
                        *map(_bits, seen or ())))
        yaw = m.last_yaw or yaw
        out.append(("yaw", *map(_bits, yaw or ())))
    return out


@pytest.mark.parametrize("loop", ["compiled", "python"])
@pytest.mark.parametrize("name", ["city_10hz", "tunnel_1hz"])
def test_runs_are_the_live_path_bit_for_bit(town, drives, name, loop, monkeypatch):
    """Both per-step loops (``_kernels.odometry_loop`` where built, and its Python twin)."""
    if loop == "python":
        monkeypatch.setattr(odometry_steps, "run", odometry_steps.run_python)
    else:
        assert odometry_steps.run is not odometry_steps.run_python, \
            "matcher/online/_kernels.c is not built: pip install -e ."
    path, profile = drives[name]
    ref_engine, ref_outs = _live(town, path, profile)
    decoder = MeasurementDecoder(profile, speeds=False)
    items = [m for batch in iter_recording(path).batches() for m in decoder.decode_runs(batch)]
    runs = [m for m in items if type(m) is OdometryRun]
    fixes = [m for m in items if type(m) is GnssFix]
    assert len(ref_outs) > 50
    if name == "city_10hz":  # the case the column path is for: a few steps per run
        assert len(fixes) > 1000 and statistics.median(m.hi - m.lo for m in runs) <= 6
    else:  # the outage: dead-reckoning epochs inside the runs
        assert max(m.hi - m.lo for m in runs) > 500
        fix_times = {f.t_ns for f in fixes}
        assert sum(o.t_ns not in fix_times for o in ref_outs) >= 10
    engine, outs = _runs(town, items)
    _assert_same(ref_engine, ref_outs, engine, outs)


@pytest.mark.parametrize("name", ["city_10hz", "tunnel_1hz"])
def test_decode_runs_is_decode_batch_in_runs(drives, name):
    """The same steps, yaw samples, fixes and diagnostics as ``decode_batch`` (in runs by
    :func:`split_runs`), and the same decoder state after."""
    path, profile = drives[name]
    batches = list(iter_recording(path).batches())
    ref, new = MeasurementDecoder(profile, speeds=False), MeasurementDecoder(profile,
                                                                              speeds=False)
    for batch in batches:
        assert _steps(new.decode_runs(batch)) == _steps(split_runs(ref.decode_batch(batch)))
    assert ref._odometer.unwrapper.totals == new._odometer.unwrapper.totals
    assert ref._odometer._last_t == new._odometer._last_t


def test_pipeline_sinks_see_the_same(town, drives):
    """``match_records`` on the file (batches, runs) and on its records one by one."""
    path, profile = drives["city_10hz"]

    class Sink:
        def __init__(self) -> None:
            self.items: list[tuple] = []

        def write(self, match) -> None:
            self.items.append(_fields(match))

        def diagnostic(self, diag) -> None:
            self.items.append(_fields(diag))

        def close(self) -> None:
            pass

    a, b = Sink(), Sink()
    sa = match_records(iter_recording(path), town, profile, sinks=[a])
    sb = match_records(list(iter_recording(path)), town, profile, sinks=[b])
    assert a.items == b.items and len(a.items) > 1000
    assert (sa.epochs, sa.route, sa.fixes_accepted, sa.fixes_rejected, sa.wheel_scale) == \
        (sb.epochs, sb.route, sb.fixes_accepted, sb.fixes_rejected, sb.wheel_scale)


def test_host_times_going_backwards_in_a_batch(town, drives):
    """Two wheel frames swapped (a host clock stepped back): that run goes step by step
    through the live path, the others through the loop; the same result."""
    path, profile = drives["city_10hz"]
    records = list(iter_recording(path))[:20_000]
    wheel = [k for k, r in enumerate(records) if isinstance(r, CanFrame)
             and r.arbitration_id == PULSES]
    a, b = wheel[3000], wheel[3001]
    records[a], records[b] = records[b], records[a]
    engine_ref = OnlineMatcher(town, EngineConfig())
    decoder = MeasurementDecoder(profile, speeds=False)
    ref_outs = [o for r in records for m in decoder.decode(r) for o in engine_ref.feed(m)]
    decoder = MeasurementDecoder(profile, speeds=False)
    items = []
    for lo, hi in itertools.pairwise([0, 7_000, 14_000, len(records)]):
        items += decoder.decode_runs(ColumnBatch.from_records(records[lo:hi]))
    runs = [m for m in items if type(m) is OdometryRun]
    assert sum(not m.steps.ordered for m in runs) > 1  # the batch's runs …
    assert sum(not m.ordered for m in runs) == 1  # … all but one in order
    engine, outs = _runs(town, items)
    _assert_same(engine_ref, ref_outs, engine, outs)
