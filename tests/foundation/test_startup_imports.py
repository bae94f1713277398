"""``trasse --help`` and ``trasse match --help`` build parsers only: none of the heavy libraries
behind the commands is imported (each a fresh interpreter, as a user's shell starts it)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from trasse.cli import COMMANDS

#: libraries that cost a command tens to hundreds of milliseconds each to import
HEAVY = ("scipy", "pyproj", "osmium", "shapely", "cantools", "can", "mcap", "numpy",
         "matplotlib", "dask", "distributed", "foxglove", "pandas", "pyarrow", "asammdf",
         "google.protobuf", "importlib.metadata")

_PROBE = f"heavy = {HEAVY!r}\n" + """\
import json, sys
import trasse.cli
try:
    code = trasse.cli.main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "loaded": [m for m in heavy if sys.modules.get(m) is not None]}))
"""


def _loaded(*argv: str) -> tuple[int, list[str], str]:
    done = subprocess.run([sys.executable, "-c", _PROBE, *argv], capture_output=True,
                          text=True, check=True)
    result = json.loads(done.stdout.splitlines()[-1])
    return result["code"], result["loaded"], done.stdout


@pytest.mark.parametrize("argv", [["--help"], ["match", "--help"], []],
                         ids=["trasse --help", "trasse match --help", "trasse"])
def test_help_imports_no_heavy_library(argv: list[str]) -> None:
    code, loaded, out = _loaded(*argv)
    assert code == (0 if argv else 2)
    assert loaded == [], f"trasse {' '.join(argv)} imported {loaded}"
    if argv == ["--help"]:
        assert all(name in out for name in COMMANDS)  # every command listed all the same
    if argv == ["match", "--help"]:
        assert "--method {auto,heading,curvature,coordinates}" in out
        assert "--fix-mode {gnss,dr}" in out


def test_version_is_read_only_when_asked_for() -> None:
    code, loaded, out = _loaded("--version")
    from trasse import __version__

    assert code == 0 and out.startswith(f"trasse {__version__}\n")
    assert loaded == ["importlib.metadata"]
