"""A position known only to tens of metres along its road is not decided.

Set B's wheel-gps drives (SA on): of the 104 decided epochs on a wrong road, 88 reported an
along-track σ above 15 m (Monaco 2: 20 s on a street 60 m beside the true one, σ 42 m, with
one route left), while the offset of the fixes was not yet estimated against the route
(``EngineTuning.decided_max_sigma_m``, 20 m; without GNSS ``dr_decided_sigma_m`` is tighter).

The S-bend road of ``online_synth``, exact wheels and gyro, 1 Hz uncorrected fixes wandering
by 5 m and 42 m off (30 m east, 30 m north): until the offset is estimated the outputs report
σ of tens of metres.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from online_synth import MAIN_SEGMENTS, path_from_curvature, write_drive, write_network

from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.inputs import MeasurementDecoder
from matcher.online.source import iter_recording, profile_for
from matcher.online.tuning import EngineTuning
from matcher.roadmap import load_map
from vehicle.records import FixQuality


def _outputs(tmp_path, bound: float) -> tuple[np.ndarray, np.ndarray]:
    road = path_from_curvature(MAIN_SEGMENTS)
    write_network(tmp_path / "map", [np.column_stack((road.x, road.y))], node_step=10.0)
    rec = tmp_path / "drive.mcap"
    if not rec.exists():
        write_drive(rec, road, speed=10.0, gnss_sigma=5.0, gnss_hz=1.0, seed=3,
                    gnss_offset=(30.0, 30.0), quality=FixQuality.GPS)
    tuning = dataclasses.replace(EngineTuning(), decided_max_sigma_m=bound)
    engine = OnlineMatcher(load_map(tmp_path / "map"),
                           EngineConfig(lane_offset_m=0.0, tuning=tuning))
    decoder = MeasurementDecoder(profile_for(rec, None))
    outs = [out for record in iter_recording(rec) for m in decoder.decode(record)
            for out in engine.feed(m)]
    return np.array([o.along_sigma_m for o in outs]), np.array([o.decided for o in outs])


def test_no_position_with_a_sigma_of_tens_of_metres_is_decided(tmp_path):
    sigma, decided = _outputs(tmp_path, EngineTuning().decided_max_sigma_m)
    assert (sigma > 20.0).sum() >= 10  # the drive has such epochs
    assert not decided[sigma > 20.0].any()
    assert decided[sigma <= 20.0].mean() > 0.8  # and the rest are decided as before


def test_without_the_bound_some_of_them_were_decided(tmp_path):
    sigma, decided = _outputs(tmp_path, math.inf)
    assert decided[sigma > 20.0].sum() >= 3
