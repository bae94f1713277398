"""Uncorrected GNSS with a slowly varying offset (SA era): the offset is estimated per route
and removed (§6.2 translation), so the matcher keeps its road and its place along it instead
of following the fixes.

The synthetic S-bend drive of ``online_synth`` with cheap wheels and gyro; every fix 30 m off
the true path (beyond the 27 m hard gate of a GPS fix at HDOP 0.9), quality GPS.
"""

from __future__ import annotations

import numpy as np
from online_synth import branch_scenario, write_drive
from test_engine import _errors

from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.inputs import MeasurementDecoder
from matcher.online.source import iter_recording, profile_for
from matcher.roadmap import load_map
from vehicle.records import FixQuality


def _offset_drive(tmp_path, offset, quality=FixQuality.GPS):
    main, forward = branch_scenario(tmp_path / "map")
    rec = tmp_path / "drive.mcap"
    truth = write_drive(rec, main, speed=10.0, gyro_bias_dps=0.5, wheel_scale=1.01,
                        gnss_sigma=1.5, gnss_hz=1.0, seed=1, gnss_offset=offset,
                        quality=quality)
    net = load_map(tmp_path / "map")
    engine = OnlineMatcher(net, EngineConfig(lane_offset_m=0.0))
    decoder = MeasurementDecoder(profile_for(rec, None))
    outs = [out for record in iter_recording(rec) for m in decoder.decode(record)
            for out in engine.feed(m)]
    return net, engine, outs, truth, forward


def test_a_30_m_gps_offset_is_absorbed_not_followed(tmp_path):
    net, engine, outs, truth, forward = _offset_drive(tmp_path, (0.0, 30.0))
    err = _errors(net, outs, truth)
    # no re-initialisation on the biased fixes: the right route's residual is its offset's
    assert not [d for d in engine.diagnostics if d.kind == "relocalise"]
    main_edges = set(forward[0]) | set(forward[1])
    later = err[:, 0] > 150.0
    on_main = np.mean([m.edge_id in main_edges for m, k in zip(outs, later, strict=True) if k])
    assert on_main >= 0.95
    # along the road the odometer and the profiles place the car, not the offset fixes
    rms = float(np.sqrt(np.mean(err[later, 1] ** 2)))
    assert rms <= 3.0, f"along-track RMS {rms:.2f} m"
    # the estimate is the offset (30 m north of the truth), to the wandering error's metres
    ox, oy, _t = engine.alternatives[0].fit_offset
    assert abs(ox) <= 5.0 and abs(oy - 30.0) <= 5.0


def test_corrected_fixes_keep_no_offset(tmp_path):
    """DGPS fixes are matched as they are: no route carries an offset estimate."""
    _net, engine, outs, _truth, _forward = _offset_drive(tmp_path, (0.0, 0.0),
                                                         FixQuality.DGPS)
    assert outs
    assert all(a.fit_offset is None for a in engine.alternatives)
