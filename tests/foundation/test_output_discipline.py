"""Every command that writes, run as a user runs it (``python -m trasse ...``) on real files.

The contract (vehicle/safe_output.py): an output that is one of the inputs is refused whatever
its spelling (the same string, ``./x``, a symlink, a hard link), exit 2, one line, the input
byte-identical; an existing recording is refused without ``--force`` and replaced with it; a
run that fails midway leaves an earlier output byte-identical and no ``.part`` temporary file;
``-o`` into a missing directory works, and into an impossible one is one line, never a
traceback. The failure midway is a real one: the file-size limit (``RLIMIT_FSIZE``, with
``SIGXFSZ`` ignored) makes the output's write fail with ``EFBIG`` part-way through, as a full
disk would. Adding a command is one line in :data:`WRITERS`.

Inputs: a 20 s drive simulated on a real OpenStreetMap extract (Bautzen, © OpenStreetMap
contributors, ODbL, from GraphHopper's test files in ../shared/data/osm), its candump export,
a truncated copy, the bundled bench profile.
"""

from __future__ import annotations

import hashlib
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from vehicle.profile import BENCH_PROFILE
from vehicle.recording import read_records
from vehicle.safe_output import MCAP_MAGIC

OSM_MAP = "bautzen.osm"
EARLIER = b"an earlier output that must survive\n"


@dataclass(frozen=True)
class Writer:
    """One command that writes a file; ``argv`` holds ``{out}`` (and ``{pty}``, ``{route}``)."""

    name: str
    argv: tuple[str, ...]
    target: str  # the input (relative to the workspace) the output must never be
    out: str  # a natural name for the output
    recording: bool  # an existing output needs --force
    fsize: int | None = None  # a file-size limit that makes the output's write fail midway
    runs: bool = True  # a run may succeed within a test's time


WRITERS = [
    Writer("simulate", ("simulate", "--map", "map.osm", "--duration", "20", "-o", "{out}"),
           "map.osm", "sim.mcap", True, 8192),
    Writer("simulate-town", ("simulate", "--profile", "car.toml", "--write-town", "{out}"),
           "car.toml", "town.osm", False, 4096),
    Writer("import", ("import", "candump", "drive.log", "-o", "{out}"),
           "drive.log", "imported.mcap", True, 8192),
    Writer("export-candump", ("export", "candump", "drive.mcap", "-o", "{out}"),
           "drive.mcap", "drive.candump", False, 8192),
    Writer("export-blf", ("export", "blf", "drive.mcap", "-o", "{out}"),
           "drive.mcap", "drive.blf", False, 2048),
    Writer("export-gpx", ("export", "gpx", "drive.mcap", "-o", "{out}"),
           "drive.mcap", "drive.gpx", False, 1024),
    Writer("recover", ("recover", "broken.mcap", "-o", "{out}"),
           "broken.mcap", "fixed.mcap", True, 4096),
    Writer("match-o", ("match", "drive.mcap", "--map", "map.osm", "--quiet", "-o", "{out}"),
           "drive.mcap", "matched.mcap", True, 1024),
    Writer("match-csv", ("match", "drive.mcap", "--map", "map.osm", "--quiet", "--csv", "{out}"),
           "drive.mcap", "matched.csv", False, 512),
    Writer("match-geojson", ("match", "drive.mcap", "--map", "map.osm", "--quiet",
                             "--geojson", "{out}"), "map.osm", "matched.geojson", False, 1024),
    # the route list is written at the end: the CSV beside it fails midway, and neither appears
    Writer("match-route", ("match", "drive.mcap", "--map", "map.osm", "--quiet",
                           "--route-out", "{out}", "--csv", "side.csv"),
           "map.osm", "route.txt", False, 512),
    Writer("replay-mcap", ("replay", "drive.mcap", "--max", "--to", "mcap:{out}"),
           "drive.mcap", "cut.mcap", True, 8192),
    Writer("map-profile", ("map", "profile", "map.osm", "--route", "{route}", "-o", "{out}"),
           "map.osm", "profile.csv", False, 1024),
    Writer("record", ("record", "--profile", "car.toml", "--nmea", "{pty}", "-o", "{out}",
                      "--status-interval", "0"), "car.toml", "rec.mcap", True),
    # eval --quick takes minutes: only its refusals (made before any work) run here; the
    # input is the data folder, so none of the files in it may be the output
    Writer("eval-json", ("eval", "--quick", "-o", "report", "--data", "data",
                         "--json-out", "{out}"), "data/notes.txt", "numbers.json", False,
           runs=False),
]
RUNS = [w for w in WRITERS if w.runs]
FAILS = [w for w in WRITERS if w.fsize]


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _trasse(cwd: Path, *argv: str, fsize: int | None = None, timeout: float = 180
            ) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "TRASSE_DEBUG"}
    env["PYTHONDONTWRITEBYTECODE"] = "1"  # nothing but the output may meet the size limit

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of death, as ENOSPC
        resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    return subprocess.run([sys.executable, "-m", "trasse", *argv], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout,
                          preexec_fn=limit if fsize else None)


def _record(cwd: Path, argv: list[str], ready: Callable[[], bool]
            ) -> subprocess.CompletedProcess[str]:
    """`trasse record` until ``ready()`` (its file started), then SIGINT, as Ctrl-C."""
    master, slave = os.openpty()
    try:
        argv = [a.replace("{pty}", os.ttyname(slave)) for a in argv]
        proc = subprocess.Popen([sys.executable, "-m", "trasse", *argv], cwd=cwd,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline and not ready():
            time.sleep(0.05)
        if proc.poll() is None:
            time.sleep(0.5)
            proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
        return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    finally:
        os.close(master)
        os.close(slave)


def _is_recording(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(8) == MCAP_MAGIC
    except OSError:
        return False


def _run(ws: Path, writer: Writer, out: str, *, force: bool = False,
         fsize: int | None = None) -> subprocess.CompletedProcess[str]:
    route = (ws / "route.ids").read_text().strip()
    argv = [a.replace("{out}", out).replace("{route}", route) for a in writer.argv]
    argv += ["--force"] if force else []
    if "{pty}" in writer.argv:
        return _record(ws, argv, lambda: _is_recording(ws / out))
    return _trasse(ws, *argv, fsize=fsize)


def _one_error_line(proc: subprocess.CompletedProcess[str], name: str | None = None) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if ": error:" in line]
    assert len(errors) == 1, proc.stderr
    if name is not None:
        assert name in errors[0], errors[0]
    return errors[0]


def _leftovers(ws: Path) -> list[str]:
    return sorted(str(p.relative_to(ws)) for p in ws.rglob("*") if ".part" in p.name)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, shared_data) -> Path:
    """The real inputs every command reads, made once by the commands themselves."""
    osm = shared_data / "osm" / OSM_MAP
    if not osm.is_file():
        pytest.skip(f"{osm} is absent")
    ws = tmp_path_factory.mktemp("inputs")
    shutil.copy(osm, ws / "map.osm")
    proc = _trasse(ws, "simulate", "--map", "map.osm", "--duration", "20", "-o", "drive.mcap")
    assert proc.returncode == 0, proc.stderr
    proc = _trasse(ws, "export", "candump", "drive.mcap", "-o", "drive.log")
    assert proc.returncode == 0, proc.stderr
    data = (ws / "drive.mcap").read_bytes()
    (ws / "broken.mcap").write_bytes(data[: len(data) * 3 // 5])  # a logger killed midway
    shutil.copy(BENCH_PROFILE.parent / "../../dbc/trasse_bench.dbc", ws / "bench.dbc")
    text = BENCH_PROFILE.read_text().replace('dbc = "../../dbc/trasse_bench.dbc"',
                                             'dbc = "bench.dbc"')
    assert 'dbc = "bench.dbc"' in text
    (ws / "car.toml").write_text(text)
    (ws / "data").mkdir()
    (ws / "data" / "notes.txt").write_text("a file of the data folder\n")
    route = next(r[1]["edges"] for r in read_records(ws / "drive.mcap")
                 if isinstance(r, tuple) and r[0] == "/truth/route")
    (ws / "route.ids").write_text(",".join(map(str, route)))
    return ws


@pytest.fixture
def ws(inputs, tmp_path) -> Path:
    """A private copy of the inputs (links and outputs of one test stay in it)."""
    work = tmp_path / "ws"
    shutil.copytree(inputs, work)
    return work


@pytest.mark.parametrize("spelling", ["same", "dot", "symlink", "hardlink"])
@pytest.mark.parametrize("writer", WRITERS, ids=lambda w: w.name)
def test_an_output_that_is_an_input_is_refused(ws, writer, spelling):
    target = ws / writer.target
    before = _sha(target)
    suffix = Path(writer.out).suffix
    if spelling == "same":
        out = writer.target
    elif spelling == "dot":
        out = f"./{writer.target}"
    elif spelling == "symlink":
        out = f"link{suffix}"
        (ws / out).symlink_to(target.name if target.parent == ws else target)
    else:
        out = f"hard{suffix}"
        os.link(target, ws / out)
    proc = _run(ws, writer, out, force=writer.recording)  # --force never lets it through
    assert proc.returncode == 2, proc.stderr
    _one_error_line(proc, Path(out).name)
    assert _sha(target) == before
    if spelling == "symlink":
        assert (ws / out).is_symlink()
    assert _leftovers(ws) == []


@pytest.mark.parametrize("writer", RUNS, ids=lambda w: w.name)
def test_an_existing_output_is_refused_or_replaced_whole(ws, writer):
    out = ws / writer.out
    out.write_bytes(EARLIER)
    proc = _run(ws, writer, writer.out)
    if writer.recording:
        assert proc.returncode == 2, proc.stderr
        assert "--force" in _one_error_line(proc, writer.out)
        assert out.read_bytes() == EARLIER
        proc = _run(ws, writer, writer.out, force=True)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    data = out.read_bytes()
    assert data != EARLIER and data
    if writer.recording:
        assert data[:8] == MCAP_MAGIC and data[-8:] == MCAP_MAGIC  # a complete MCAP file
    assert _leftovers(ws) == []


@pytest.mark.parametrize("writer", FAILS, ids=lambda w: w.name)
def test_a_run_that_fails_midway_leaves_the_earlier_output(ws, writer):
    out = ws / writer.out
    out.write_bytes(EARLIER)
    proc = _run(ws, writer, writer.out, force=writer.recording, fsize=writer.fsize)
    assert proc.returncode == 1, proc.stderr
    _one_error_line(proc, writer.out)  # named after the output, not its temporary name
    assert out.read_bytes() == EARLIER
    assert _leftovers(ws) == []
    assert not (ws / "side.csv").exists()  # match-route: no output of a failed run appears


@pytest.mark.parametrize("writer", RUNS, ids=lambda w: w.name)
def test_an_output_in_a_missing_directory(ws, writer):
    proc = _run(ws, writer, f"new/sub/{writer.out}")
    assert proc.returncode == 0, proc.stderr
    assert (ws / "new" / "sub" / writer.out).stat().st_size > 0
    (ws / "blocker").write_text("a file where a directory would have to be\n")
    proc = _run(ws, writer, f"blocker/sub/{writer.out}")
    assert proc.returncode in (1, 2), proc.stderr
    _one_error_line(proc, "blocker")
    assert (ws / "blocker").read_text().startswith("a file where")


# ------------------------------------------------------------------- command-specific cases


@pytest.mark.parametrize("flag", ["-o", "--csv", "--geojson", "--route-out"])
def test_match_with_a_map_that_does_not_load_leaves_every_output(ws, flag):
    out = ws / "earlier.out"
    out.write_bytes(EARLIER)
    (ws / "garbage.osm").write_text("<osm><this is not a map")
    proc = _trasse(ws, "match", "drive.mcap", "--map", "garbage.osm", "--quiet", flag,
                   out.name, *(["--force"] if flag == "-o" else []))
    assert proc.returncode in (1, 2), proc.stderr
    _one_error_line(proc, "garbage.osm")
    assert out.read_bytes() == EARLIER and _leftovers(ws) == []


def test_match_refuses_two_outputs_that_are_one_file(ws):
    os.link(ws / "drive.mcap", ws / "other.mcap")  # spelled apart, one file: not allowed
    for pair in ((["--csv", "a.csv", "--geojson", "./a.csv"]),
                 (["--csv", "new/a.csv", "--route-out", "new/../new/a.csv"]),
                 (["-o", "drive.mcap", "--csv", "x.csv"])):
        proc = _trasse(ws, "match", "drive.mcap", "--map", "map.osm", "--quiet", *pair)
        assert proc.returncode == 2, proc.stderr
        _one_error_line(proc)
    assert not (ws / "a.csv").exists() and not (ws / "new" / "a.csv").exists()


@pytest.mark.parametrize("writer", [w for w in RUNS if not w.recording], ids=lambda w: w.name)
def test_a_text_output_does_not_replace_a_recording_without_force(ws, writer):
    out = ws / f"another-drive{Path(writer.out).suffix}"
    shutil.copy(ws / "drive.mcap", out)
    before = _sha(out)
    proc = _run(ws, writer, out.name)
    assert proc.returncode == 2
    assert "--force" in _one_error_line(proc, out.name)
    assert _sha(out) == before
    proc = _run(ws, writer, out.name, force=True)
    assert proc.returncode == 0, proc.stderr
    assert out.read_bytes()[:8] != MCAP_MAGIC


def test_recover_that_saves_nothing_writes_nothing(ws):
    (ws / "fixed.mcap").write_bytes(EARLIER)
    (ws / "magic-only.mcap").write_bytes(MCAP_MAGIC)
    proc = _trasse(ws, "recover", "magic-only.mcap", "-o", "fixed.mcap", "--force")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert (ws / "fixed.mcap").read_bytes() == EARLIER and _leftovers(ws) == []


def test_record_into_a_directory_never_replaces_a_file_in_it(ws):
    """Rotated files are named by start time; an existing name gets the next free one."""
    folder = ws / "drives"
    folder.mkdir()
    proc = _record(ws, ["record", "--nmea", "{pty}", "-o", "drives", "--status-interval", "0"],
                   lambda: any(_is_recording(p) for p in folder.glob("*.mcap")))
    assert proc.returncode in (0, 130) and "Traceback" not in proc.stderr
    files = sorted(folder.iterdir())
    assert len(files) == 1
    from logger.output import RecordingOutput
    from vehicle.recording import RecordingMetadata

    # a second file that starts in the same millisecond, with the same sequence number
    output = RecordingOutput(folder, lambda _i: RecordingMetadata())
    start_ns = _start_ns_of(files[0].name)
    earlier = files[0].read_bytes()
    output.open_next(start_ns)
    output.close()
    assert files[0].read_bytes() == earlier
    assert sorted(p.name for p in folder.iterdir()) == [
        files[0].name, files[0].name.replace(".mcap", "_2.mcap")]


def _start_ns_of(name: str) -> int:
    import datetime as dt

    stamp = name.split("-")[1]  # 20261213T074012.345Z
    when = dt.datetime.strptime(stamp, "%Y%m%dT%H%M%S.%fZ").replace(tzinfo=dt.UTC)
    return int(when.timestamp()) * 1_000_000_000 + when.microsecond * 1000


def test_demo_refuses_a_folder_of_other_files(ws, private_netns):
    (ws / "mine").mkdir()
    (ws / "mine" / "my-own-drive.mcap").write_bytes(EARLIER)
    proc = _trasse(ws, "demo", "--out", "mine", "--no-report", "--duration", "5",
                   "--can", "udp_multicast:239.74.163.78")
    assert proc.returncode == 2
    assert "--force" in _one_error_line(proc, "mine")
    assert sorted(p.name for p in (ws / "mine").iterdir()) == ["my-own-drive.mcap"]
    assert (ws / "mine" / "my-own-drive.mcap").read_bytes() == EARLIER


def test_an_import_that_reads_nothing_writes_nothing(ws):
    (ws / "imported.mcap").write_bytes(EARLIER)
    (ws / "garbage.asc").write_text("this is not a Vector ASC log\n")
    proc = _trasse(ws, "import", "asc", "garbage.asc", "-o", "imported.mcap", "--force")
    assert proc.returncode == 1
    _one_error_line(proc, "garbage.asc")
    assert (ws / "imported.mcap").read_bytes() == EARLIER and _leftovers(ws) == []
