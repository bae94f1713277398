"""Every ``trasse`` command's ``--help`` (each verb's too) and a usage error build parsers only:
nothing but the standard library and trasse's own modules is imported, so none of the heavy
libraries behind the commands (each a fresh interpreter, as a user's shell starts it).

A module-level ``import numpy`` (or an import of a module that has one) added to any command's
parser path fails here, naming the command and the library; the run function is the place for it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys

import pytest

from trasse.cli import COMMANDS, configure_command

#: libraries that cost a command tens to hundreds of milliseconds each to import
HEAVY = ("scipy", "pyproj", "osmium", "shapely", "cantools", "can", "mcap", "numpy",
         "matplotlib", "dask", "distributed", "foxglove", "pandas", "pyarrow", "asammdf",
         "serial", "pynmea2", "gpxpy", "orjson", "tqdm", "google.protobuf",
         "importlib.metadata")
#: trasse's own top-level packages (everything else that loads must be the standard library)
OWN = ("trasse", "vehicle", "logger", "replay", "matcher", "fleet", "dbc")

_PROBE = f"heavy, own = {HEAVY!r}, {OWN!r}\n" + """\
import json, sys
before = set(sys.modules)  # the interpreter's and site's own (the editable-install finder)
import trasse.cli
try:
    code = trasse.cli.main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
# (a stand-in that loads its module on first use is not a load: vehicle/cantools_support.py)
new = {m.partition(".")[0] for m in set(sys.modules) - before if sys.modules.get(m) is not None
       and type(sys.modules[m]).__module__ != "vehicle.cantools_support"}
print(json.dumps({
    "code": code,
    "loaded": [m for m in heavy if sys.modules.get(m) is not None],
    "third_party": sorted(m for m in new if m not in sys.stdlib_module_names
                          and m not in own and not m.startswith("_")),
}))
"""


def _loaded(*argv: str) -> tuple[int, list[str], list[str], str]:
    done = subprocess.run([sys.executable, "-c", _PROBE, *argv], capture_output=True,
                          text=True, check=True)
    result = json.loads(done.stdout.splitlines()[-1])
    return result["code"], result["loaded"], result["third_party"], done.stdout + done.stderr


def _verb_paths(parser: argparse.ArgumentParser, above: tuple[str, ...] = ()
                ) -> list[tuple[str, ...]]:
    """``above`` and the verb paths under it (``map info``, ``batch match``), recursively."""
    paths = [above]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for verb, sub in action.choices.items():
                if sub.prog.endswith(f" {verb}"):  # aliases share a parser: walk it once
                    paths += _verb_paths(sub, (*above, verb))
    return paths


def _commands() -> list[tuple[str, ...]]:
    found = []
    for name in COMMANDS:
        parser = argparse.ArgumentParser(prog=f"trasse {name}")
        configure_command(name, parser)
        found += [(name, *verbs) for verbs in _verb_paths(parser)]
    return found


HELPS = _commands()


def _check(argv: list[str], code: int) -> str:
    got, loaded, third_party, out = _loaded(*argv)
    assert got == code, f"trasse {' '.join(argv)}: exit {got}, not {code}:\n{out}"
    assert loaded == [], f"trasse {' '.join(argv)} imported {loaded}"
    assert third_party == [], f"trasse {' '.join(argv)} imported {third_party}"
    return out


def test_every_command_and_verb_is_checked() -> None:
    assert {path[0] for path in HELPS} == set(COMMANDS)
    assert ("map", "info") in HELPS and ("match",) in HELPS  # verbs are walked


@pytest.mark.parametrize("path", HELPS, ids=[" ".join(p) for p in HELPS])
def test_command_help_imports_no_heavy_library(path: tuple[str, ...]) -> None:
    out = _check([*path, "--help"], 0)
    assert f"usage: trasse {' '.join(path)}" in out
    if path == ("match",):
        assert "--method {auto,heading,curvature,coordinates}" in out
        assert "--fix-mode {gnss,dr}" in out
    if path == ("simulate",):  # the scenario table is listed all the same
        assert "hairpins:" in out and "u-turn:" in out


@pytest.mark.parametrize("name", list(COMMANDS))
def test_usage_error_imports_no_heavy_library(name: str) -> None:
    out = _check([name, "--no-such-option"], 2)
    assert "error: " in out  # unrecognized, or a required argument missing (reported first)


@pytest.mark.parametrize("argv", [["--help"], []], ids=["trasse --help", "trasse"])
def test_top_level_help_imports_no_heavy_library(argv: list[str]) -> None:
    out = _check(argv, 0 if argv else 2)
    assert all(name in out for name in COMMANDS)  # every command listed all the same


def test_version_is_read_only_when_asked_for() -> None:
    code, loaded, _third_party, out = _loaded("--version")
    from trasse import __version__

    assert code == 0 and out.startswith(f"trasse {__version__}\n")
    assert loaded == ["importlib.metadata"]


_DBC_PROBE = """\
import json, sys
from vehicle.profile import load_profile
db = load_profile().dbc  # the bench profile's DBC, through cantools
after_dbc = "can" in sys.modules
from cantools.tester import Tester  # the stand-in gives way to the real tester
import cantools
print(json.dumps({"messages": len(db.messages), "can_after_dbc": after_dbc,
                  "can_after_tester": "can" in sys.modules,
                  "tester": Tester.__module__, "same": cantools.tester.Tester is Tester}))
"""


def test_reading_a_dbc_leaves_python_can_unloaded_until_the_tester_is_used() -> None:
    done = subprocess.run([sys.executable, "-c", _DBC_PROBE], capture_output=True, text=True,
                          check=True)
    result = json.loads(done.stdout)
    assert result["messages"] > 0 and result["can_after_dbc"] is False
    assert result["can_after_tester"] is True and result["tester"] == "cantools.tester"
    assert result["same"] is True


_MATCH_PROBE = """\
import json, sys
import trasse.cli
code = trasse.cli.main(sys.argv[1:])
print(json.dumps({"code": code, "loaded": [m for m in ("cantools", "can", "pyproj", "scipy")
                                           if m in sys.modules]}))
"""


def test_match_on_a_compiled_dbc_imports_neither_cantools_nor_pyproj(tmp_path) -> None:
    """``trasse match`` of a recording with CAN: cantools only to compile its DBC, once (the
    tables are kept in the cache, :mod:`vehicle.dbc_tables`); the local plane without pyproj."""
    env = {**os.environ, "TRASSE_CACHE_DIR": str(tmp_path / "cache")}
    rec, town = tmp_path / "drive.mcap", tmp_path / "town.osm"
    subprocess.run([sys.executable, "-m", "trasse", "simulate", "--duration", "20", "-q",
                    "-o", str(rec), "--write-town", str(town)], env=env, check=True,
                   capture_output=True)
    shutil.rmtree(tmp_path / "cache")  # simulate compiled it too: start cold

    def match() -> dict:
        done = subprocess.run([sys.executable, "-c", _MATCH_PROBE, "match", str(rec), "--map",
                               str(town), "-q", "--csv", str(tmp_path / "m.csv")], env=env,
                              capture_output=True, text=True, check=True)
        return json.loads(done.stdout.splitlines()[-1])

    assert match() == {"code": 0, "loaded": ["cantools"]}  # compiles the DBC, not python-can
    assert len(list((tmp_path / "cache" / "dbc").glob("*.json"))) == 1
    first = (tmp_path / "m.csv").read_text()
    assert match() == {"code": 0, "loaded": []}
    assert (tmp_path / "m.csv").read_text() == first and first.count("\n") > 15
