"""A Monaco drive without GNSS and an engine started 15 m off its true start: what the
tests of the start's fast paths replay (``test_start_fast_paths``, ``test_fit_fast_paths``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.inputs import MeasurementDecoder
from matcher.online.source import iter_recording, profile_for
from vehicle.records import Diagnostic

MAP = "monaco.osm.gz"


def measurements(recording: Path) -> list:
    """The recording's decoded measurements, diagnostics left out."""
    decoder = MeasurementDecoder(profile_for(recording, None))
    out = []
    for batch in iter_recording(recording).batches():
        out.extend(m for m in decoder.decode_batch(batch) if type(m) is not Diagnostic)
    return out


def started_drive(path: Path, net, folder: Path, scenario: str = "gyro-wheel",
                  duration_s: float = 120.0) -> tuple[OnlineMatcher, list]:
    """(an engine started 15 m off the true start with a 50 m radius, the measurements of
    a simulated ``scenario`` drive, seed 1, on the map at ``path``)."""
    from vehicle.simulator.simulate import simulate, write_mcap

    sim = simulate(net, scenario, seed=1, duration_s=duration_s, map_path=path)
    rec = write_mcap(sim, folder / "drive.mcap")
    t0 = sim.truth[0]
    x, y = net.projection.to_xy(np.array([t0.lon]), np.array([t0.lat]))
    lon, lat = net.projection.to_lonlat(x + 12.0, y - 9.0)  # 15 m off the true start
    engine = OnlineMatcher(net, EngineConfig(start=(float(np.ravel(lat)[0]),
                                                    float(np.ravel(lon)[0]), 50.0)))
    return engine, measurements(rec)
