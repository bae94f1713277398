"""Every reading command, as a real subprocess, over the hostile corpus: the exit contract.

For every (command, input): the exit status is 0, 1 or 2, and 0 only when the output can be
trusted (never for an input whose data cannot all be read); no Python traceback reaches the
user; a failure's stderr names the file; and every file that existed before the run (inputs,
configs, maps, earlier outputs) is byte-identical afterwards.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from corpus import snapshot

REPO = Path(__file__).resolve().parents[2]

#: MCAP inputs: the good file, foreign and damaged ones, and things that are not files
MCAP_INPUTS = [
    "good.mcap", "foreign.mcap", "garbage_topics.mcap", "truncated_half.mcap",
    "truncated_tail.mcap", "truncated_header.mcap", "magic_only.mcap", "flipped_chunk.mcap",
    "flipped_chunk_header.mcap", "flipped_summary.mcap", "zeroed_chunk.mcap",
    "flipped_magic.mcap", "bad_footer.mcap", "empty.mcap", "random.mcap", "text.mcap",
    "directory", "missing", "fifo", "dev_null",
]
#: a few of them for the slower commands: one of each kind of damage
SOME_INPUTS = ["good.mcap", "garbage_topics.mcap", "truncated_half.mcap", "flipped_chunk.mcap",
               "random.mcap", "directory", "fifo"]
#: for the formats that share a path with another (ASC and BLF with candump, GeoJSON with GPX)
FEW_INPUTS = ["good.mcap", "garbage_topics.mcap", "truncated_half.mcap"]
#: for the commands that take over a second even on a small file (the matcher)
SLOW_INPUTS = ["good.mcap", "garbage_topics.mcap", "truncated_half.mcap", "random.mcap",
               "fifo"]
#: inputs whose data cannot all be read: a command that reads it must not exit 0
LOSSY = {"truncated_half.mcap", "truncated_header.mcap", "magic_only.mcap",
         "flipped_chunk.mcap", "zeroed_chunk.mcap", "flipped_magic.mcap", "empty.mcap",
         "random.mcap", "text.mcap", "directory", "missing", "fifo", "dev_null"}
#: inputs with garbage payloads on trasse topics: decoding commands skip, count, exit 1
GARBAGE = {"garbage_topics.mcap"}

Argv = Callable[[Path, Path, dict[str, Path]], list[str]]


def _export(fmt: str, suffix: str) -> Argv:
    return lambda i, o, f: ["export", fmt, str(i), "-o", str(o / f"out.{suffix}")]


#: command -> (argv, decodes payloads, the inputs it runs over)
READERS: dict[str, tuple[Argv, bool, list[str]]] = {
    "info": (lambda i, o, f: ["info", str(i)], False, MCAP_INPUTS),
    "info --scan": (lambda i, o, f: ["info", "--scan", str(i)], False, SOME_INPUTS),
    "replay null": (lambda i, o, f: ["replay", "--to", "null", "--max", str(i)], True,
                    MCAP_INPUTS),
    "replay stdout": (lambda i, o, f: ["replay", "--to", "stdout", "--max", str(i)], True,
                      FEW_INPUTS),
    "export candump": (_export("candump", "log"), True, SOME_INPUTS),
    "export asc": (_export("asc", "asc"), True, FEW_INPUTS),
    "export blf": (_export("blf", "blf"), True, FEW_INPUTS),
    "export gpx": (_export("gpx", "gpx"), True, SOME_INPUTS),
    "export geojson": (_export("geojson", "geojson"), True, FEW_INPUTS),
    "match": (lambda i, o, f: ["match", str(i), "--map", str(f["town.osm"]), "--quiet",
                               "--csv", str(o / "m.csv")], True, SLOW_INPUTS),
    "timeref": (lambda i, o, f: ["timeref", str(i)], True, SLOW_INPUTS),
    "recover": (lambda i, o, f: ["recover", str(i), "-o", str(o / "fixed.mcap")], False,
                [*SOME_INPUTS, "zeroed_chunk.mcap", "truncated_tail.mcap", "empty.mcap"]),
}


def _path(files: dict[str, Path], name: str) -> Path:
    return {"dev_null": Path("/dev/null")}.get(name) or files[name]


def run_trasse(args: list[str], timeout: float = 60) -> subprocess.CompletedProcess[str]:
    try:
        return subprocess.run([sys.executable, "-m", "trasse", *args], cwd=REPO,
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"trasse {' '.join(args)} hung for {timeout} s (opened a FIFO?)")


def check_contract(proc: subprocess.CompletedProcess[str], named: str,
                   allowed: set[int] = frozenset({0, 1, 2})) -> None:
    """The exit status, no traceback, and the file named in a failure's stderr."""
    assert proc.returncode in allowed, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout, proc.stderr
    assert "internal error" not in proc.stderr, proc.stderr
    if proc.returncode:
        assert named in proc.stderr, (named, proc.stderr[-2000:])


def _reader_cases() -> list[tuple[str, str]]:
    return [(cmd, name) for cmd, (_argv, _dec, inputs) in READERS.items() for name in inputs]


@pytest.mark.parametrize(("command", "name"), _reader_cases())
def test_reading_command_keeps_the_contract(hostile, tmp_path, command, name):
    argv, decodes, _inputs = READERS[command]
    path = _path(hostile, name)
    before = snapshot([hostile["good.mcap"].parent])
    proc = run_trasse(argv(path, tmp_path, hostile))
    check_contract(proc, path.name if name != "dev_null" else "/dev/null")
    assert snapshot([hostile["good.mcap"].parent]) == before  # every input byte-identical
    lossy = name in LOSSY
    if command == "info" and name == "flipped_chunk.mcap":
        lossy = False  # by design: the summary is intact, and info reads only it (--scan)
    if command == "recover" and name in {"truncated_half.mcap", "flipped_chunk.mcap",
                                         "zeroed_chunk.mcap"}:
        # recover's output is what could be saved: exit 0, and it says what was not
        assert proc.returncode == 0 and ("NOT saved" in proc.stderr or "lost" in proc.stderr)
        return
    if lossy:
        assert proc.returncode != 0, proc.stderr
    if decodes and name in GARBAGE:
        assert proc.returncode == 1 and "undecodable" in proc.stderr, proc.stderr
        assert len([ln for ln in proc.stderr.splitlines() if "undecodable" in ln]) == 1
    if name == "good.mcap" or (name == "foreign.mcap" and not decodes):
        assert proc.returncode == 0, proc.stderr


# --------------------------------------------------------------------------- importers

IMPORT_CASES = [
    ("candump", "garbage.log"), ("asc", "garbage.asc"), ("asc", "empty.asc"),
    ("blf", "garbage.blf"), ("blf", "empty.blf"), ("trc", "garbage.trc"),
    ("trc", "empty.trc"), ("nmea", "empty.nmea"), ("genivi", "garbage.gvsl"),
    ("kubicka", "garbage.asc"), ("comma2k19", "directory"), ("blf", "directory"),
    ("nmea", "directory"), ("asc", "missing"), ("candump", "fifo"), ("trc", "dev_null"),
]


@pytest.mark.parametrize(("fmt", "name"), IMPORT_CASES)
def test_import_that_reads_nothing_fails_in_one_line(hostile, tmp_path, fmt, name):
    path = _path(hostile, name)
    before = snapshot([hostile["good.mcap"].parent])
    proc = run_trasse(["import", fmt, str(path), "-o", str(tmp_path / "imported.mcap")])
    check_contract(proc, path.name if name != "dev_null" else "/dev/null", {1, 2})
    assert snapshot([hostile["good.mcap"].parent]) == before


@pytest.mark.parametrize(("fmt", "name"), [
    ("blf", "empty.blf"),
    ("asc", "garbage.asc"),
    ("trc", "garbage.trc"),
    ("blf", "directory"),
    ("asc", "missing"),
])
def test_failed_import_leaves_no_stub(hostile, tmp_path, fmt, name):
    out = tmp_path / "imported.mcap"
    proc = run_trasse(["import", fmt, str(_path(hostile, name)), "-o", str(out)])
    assert proc.returncode in (1, 2)
    assert not out.exists(), "a failed import left a stub output"


@pytest.mark.parametrize("args", [
    pytest.param(["export", "candump", "{random}", "-o", "{out}"], id="export"),
    pytest.param(["recover", "{random}", "-o", "{out}", "--force"], id="recover"),
    pytest.param(["match", "{random}", "--map", "{town}", "--quiet", "--csv", "{out}"],
                 id="match-csv"),
], ids=lambda a: a[0] if isinstance(a, list) else None)
def test_failed_run_keeps_an_earlier_output(hostile, tmp_path, args):
    out = tmp_path / "earlier_output"
    out.write_bytes(b"a good earlier output\n" * 100)
    before = snapshot([tmp_path, hostile["good.mcap"].parent])
    argv = [a.format(random=hostile["random.mcap"], out=out, town=hostile["town.osm"])
            for a in args]
    proc = run_trasse(argv)
    check_contract(proc, "random.mcap", {1, 2})
    assert snapshot([tmp_path, hostile["good.mcap"].parent]) == before


# --------------------------------------------------------------------------- configuration

CONFIG_CASES = [
    (["profile", "{non_utf8_profile.toml}"], "non_utf8_profile.toml", 2),
    (["profile", "{garbage_profile.toml}"], "garbage_profile.toml", 2),
    (["profile", "{directory}"], "a_directory.mcap", 2),
    (["profile", "{missing}"], "no_such_file.mcap", 2),
    (["profile", "{fifo}"], "fifo.mcap", 2),
    (["record", "--profile", "{non_utf8_profile.toml}", "--can", "virtual:hostile", "-o",
      "{out}/rec.mcap"], "non_utf8_profile.toml", 2),
    (["daemon", "--check", "--config", "{non_utf8_daemon.toml}"], "non_utf8_daemon.toml", 2),
    (["daemon", "--check", "--config", "{daemon_non_utf8.toml}"], "daemon_non_utf8.toml", 2),
    (["daemon", "--check", "--config", "{daemon_non_utf8_profile.toml}"],
     "non_utf8_profile.toml", 2),
    (["daemon", "--check", "--config", "{daemon_garbage_map.toml}"], "garbage_map.osm", 2),
    (["daemon", "--check", "--config", "{daemon_random_pbf_map.toml}"], "random_map.osm.pbf",
     2),
    (["daemon", "--check", "--config", "{daemon_empty_map.toml}"], "empty_map.osm", 2),
    (["daemon", "--check", "--config", "{directory}"], "a_directory.mcap", 2),
    (["daemon", "--check", "--config", "{missing}"], "no_such_file.mcap", 2),
    (["daemon", "--check", "--config", "{fifo}"], "fifo.mcap", 2),
    (["daemon", "--check", "--config", "{daemon_good.toml}"], "daemon_good.toml", 0),
    (["map", "info", "{garbage_map.osm}"], "garbage_map.osm", 1),
    (["map", "info", "{random_map.osm.pbf}"], "random_map.osm.pbf", 1),
    (["map", "info", "{empty_map.osm}"], "empty_map.osm", 1),
    (["map", "info", "{binary_map.osm.gz}"], "binary_map.osm.gz", 1),
    (["map", "info", "{directory}"], "a_directory.mcap", 1),
    (["map", "info", "{missing}"], "no_such_file.mcap", 1),
    (["map", "info", "{fifo_map.osm}"], "fifo_map.osm", 1),
    (["match", "{good.mcap}", "--map", "{fifo_map.osm}", "--quiet"], "fifo_map.osm", 1),
    (["map", "info", "{town.osm}"], "town.osm", 0),
]


@pytest.mark.parametrize(("args", "named", "status"), CONFIG_CASES,
                         ids=[f"{a[0]}-{n}" for a, n, _s in CONFIG_CASES])
def test_configuration_errors_are_exit_2_and_maps_exit_1(hostile, tmp_path, args, named,
                                                         status):
    files = {k: str(v) for k, v in hostile.items()}
    argv = [files[a[1:-1]] if a.startswith("{") and a[1:-1] in files
            else a.replace("{out}", str(tmp_path)) for a in args]
    before = snapshot([hostile["good.mcap"].parent])
    proc = run_trasse(argv)
    check_contract(proc, named, {status})
    assert snapshot([hostile["good.mcap"].parent]) == before
    assert not (tmp_path / "rec.mcap").exists()


# --------------------------------------------------------------------------- the account


def _diagnostics(path: Path) -> list[dict]:
    import json

    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [json.loads(m.data) for _s, _c, m in
                make_reader(f).iter_messages(topics=["/diagnostics"])]


@pytest.mark.parametrize("command", ["replay", "match"])
def test_a_recording_written_from_damaged_input_says_what_was_skipped(hostile, tmp_path,
                                                                      command):
    out = tmp_path / "out.mcap"
    src = hostile["garbage_topics.mcap"]
    args = (["replay", "--max", str(src), "--to", f"mcap:{out}"] if command == "replay" else
            ["match", str(src), "--map", str(hostile["town.osm"]), "--quiet", "-o", str(out)])
    proc = run_trasse(args)
    check_contract(proc, src.name, {1})
    [diag] = [d for d in _diagnostics(out) if d["kind"] == "input_damaged"]
    assert diag["detail"]["file"] == str(src)
    # every garbage message on the topics the command reads, counted per topic
    counted = diag["detail"]["undecodable"]
    assert counted["/can/chassis/raw"] == counted["/gnss/gps/fix"] == 40
    assert f"skipped {sum(counted.values())} undecodable messages" in diag["message"]
