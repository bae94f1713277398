"""Speed of the simulator and of the odometry it feeds.

Run: ``.venv/bin/python benchmarks/bench_simulator.py`` (about 30 s). A 300 s city drive on
the synthetic town: time of each stage and simulated seconds per wall second; CAN encode and
decode rates through cantools; the vectorised offline odometry against the streaming
:class:`vehicle.odometry.DifferentialOdometer` (the per-frame baseline) on the same frames.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from matcher.roadmap import load_map
from vehicle.can_mapping import ProfileDecoder, WheelPulses
from vehicle.odometry import DifferentialOdometer, odometry_from_travel, unwrap_counts
from vehicle.profile import load_profile
from vehicle.simulator import simulate as sim_mod
from vehicle.simulator.drive import drive
from vehicle.simulator.route import read_way_tags
from vehicle.town import write_town

DURATION_S = 300.0


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main() -> None:
    profile = load_profile()
    with tempfile.TemporaryDirectory() as tmp:
        town = write_town(Path(tmp) / "town.osm")
        net, t_load = _timed(lambda: load_map(town))
        sim, t_sim = _timed(lambda: sim_mod.simulate(net, "city", seed=1,
                                                     duration_s=DURATION_S))
        route = sim.route
        _, t_drive = _timed(lambda: drive(net, route, read_way_tags(town), profile.geometry,
                                          seed=1, duration_s=DURATION_S))
        _, t_write = _timed(lambda: sim_mod.write_mcap(sim, Path(tmp) / "city.mcap"))
        size = (Path(tmp) / "city.mcap").stat().st_size
    simulated = sim.trajectory.t_s[-1]
    print(f"town: load {t_load * 1000:.0f} ms ({net.num_edges} edges)")
    print(f"simulate {simulated:.0f} s city drive ({sim.trajectory.travelled_m[-1] / 1000:.2f} km):"
          f" {t_sim:.2f} s total, of which drive {t_drive:.2f} s  ->  "
          f"{simulated / t_sim:.0f}× real time")
    print(f"write MCAP: {t_write:.2f} s, {size / 1e6:.1f} MB, "
          f"{len(sim.can_frames) + len(sim.nmea) + len(sim.fixes) + len(sim.truth)} messages")

    decoder = ProfileDecoder(profile)
    decoded, t_dec = _timed(lambda: [decoder.decode(f) for f in sim.can_frames])
    print(f"decode CAN: {len(sim.can_frames) / t_dec:,.0f} frames/s (cantools)")
    pulses = [d for d in decoded if isinstance(d, WheelPulses)]

    def streaming():
        odo = DifferentialOdometer(profile)
        return [odo.update(p) for p in pulses]

    def vectorised():
        ppm = profile.geometry.pulses_per_metre
        left = unwrap_counts([p.counts["front_left"] for p in pulses], 1024) / ppm
        right = unwrap_counts([p.counts["front_right"] for p in pulses], 1024) / ppm
        return odometry_from_travel(left, right, profile.geometry.half_track_m,
                                    profile.geometry.wheelbase_m)

    _, t_stream = _timed(streaming)
    _, t_vec = _timed(vectorised)
    print(f"odometry of {len(pulses)} frames: streaming {t_stream * 1000:.0f} ms "
          f"({len(pulses) / t_stream:,.0f} frames/s), vectorised offline {t_vec * 1000:.1f} ms "
          f"-> {t_stream / t_vec:.0f}× faster")
    err = np.array([e.error_m for e in sim.gnss_epochs if e.valid])
    print(f"DGPS error of the drive: median {np.median(err):.2f} m, "
          f"95 % {np.percentile(err, 95):.2f} m")


if __name__ == "__main__":
    main()
