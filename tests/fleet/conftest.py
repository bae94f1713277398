"""A small fleet for the batch tests: simulated drives on a real OSM extract, one damaged file,
and what a separate `trasse match` process makes of each good drive (the reference).

The map is GraphHopper's Bautzen test extract (``../shared/data/osm/bautzen.osm``, map data ©
OpenStreetMap contributors, ODbL); the drives come from the simulator's ``city`` scenario.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

pytest.importorskip("distributed", reason="trasse batch needs trasse[fleet] (./dev installs it)")
pytest.importorskip("pyarrow", reason="trasse batch needs trasse[fleet] (./dev installs it)")

from fleet_helpers import DAMAGED, DRIVES, run_trasse


@dataclass(frozen=True)
class Fleet:
    root: Path  # the input folder
    map: Path
    reference: Path  # <name>.csv and <name>.mcap from `trasse match`, per good drive

    def csv(self, drive: str) -> Path:
        return self.reference / (drive.replace("/", "__") + ".csv")

    def mcap(self, drive: str) -> Path:
        return self.reference / (drive.replace("/", "__") + ".out.mcap")


@pytest.fixture(scope="session")
def fleet(shared_data, tmp_path_factory) -> Fleet:
    from matcher.roadmap import load_map
    from vehicle.simulator.simulate import simulate, write_mcap

    map_path = shared_data / "osm" / "bautzen.osm"
    if not map_path.is_file():
        pytest.skip(f"{map_path} is absent")
    base = tmp_path_factory.mktemp("fleet")
    root, reference = base / "drives", base / "reference"
    reference.mkdir()
    net = load_map(map_path)
    for name, (seed, seconds) in DRIVES.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        write_mcap(simulate(net, "city", seed=seed, duration_s=seconds, map_path=map_path),
                   path)
    # a recording cut off mid-chunk, as after a power loss
    good = (root / "sub/c.mcap").read_bytes()
    (root / DAMAGED).write_bytes(good[: len(good) // 2])
    fleet = Fleet(root, map_path, reference)
    for name in DRIVES:
        done = run_trasse("match", str(root / name), "--map", str(map_path), "--csv",
                          str(fleet.csv(name)), "-o", str(fleet.mcap(name)), "--quiet")
        assert done.returncode == 0, done.stderr
    return fleet
