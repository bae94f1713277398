"""The hostile corpus, built once per session from a real simulated drive (see corpus.py)."""

from __future__ import annotations

from pathlib import Path

import corpus
import pytest


@pytest.fixture(scope="session")
def hostile(tmp_path_factory) -> dict[str, Path]:
    """name -> path of every hostile input, plus ``good.mcap``, ``town.osm`` and configs."""
    root = tmp_path_factory.mktemp("hostile")
    drive, town = root / "drive.mcap", root / "town.osm"
    corpus.simulate(drive, town, duration_s=20)
    good = root / "good.mcap"
    corpus.rechunk(drive, good, chunk_size=16 * 1024)
    drive.unlink()
    files = corpus.build(root / "corpus", good, town)
    files["good.mcap"] = good
    files["town.osm"] = town
    configs = root / "configs"
    configs.mkdir()
    for name, text in corpus.daemon_configs(files).items():
        (configs / name).write_bytes(text)
        files[name] = configs / name
    return files
