"""`trasse batch match` on an embedded LocalCluster of worker processes: positions identical to
`trasse match`, an error row for the damaged file, exit 1; then `--resume`."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from fleet_helpers import (
    DAMAGED,
    DRIVES,
    assert_same_as_match,
    drive_rows,
    positions_by_drive,
    run_trasse,
    run_trasse_on_a_terminal,
)

from fleet.store import DRIVE_SCHEMA, POSITION_SCHEMA, partition_dir
from trasse import __version__


@pytest.fixture(scope="module")
def first_run(fleet, tmp_path_factory):
    """One batch over the whole fleet folder on two worker processes, as a user runs it."""
    out = tmp_path_factory.mktemp("batch") / "out"
    done = run_trasse_on_a_terminal("batch", "match", str(fleet.root), "--map",
                                    str(fleet.map), "-o", str(out), "--workers", "2",
                                    "--json")
    return out, done


def test_local_cluster_matches_like_trasse_match(fleet, first_run, tmp_path):
    out, done = first_run
    assert done.returncode == 1, done.stderr  # one drive failed, the others are written
    summary = json.loads(done.stdout)
    assert (summary["drives"], summary["ok"], summary["error"]) == (len(DRIVES) + 1,
                                                                   len(DRIVES), 1)
    assert summary["workers"] == 2
    # the map is loaded once per worker process, not once per drive
    assert 1 <= summary["map_loads"] == summary["worker_processes"] <= 2

    positions = positions_by_drive(out)
    assert set(positions) == set(DRIVES)  # "sub/c.mcap": the hive value decodes back
    for drive in DRIVES:
        assert_same_as_match(fleet, drive, positions[drive], tmp_path)

    rows = drive_rows(out)
    assert list(rows) == sorted([*DRIVES, DAMAGED])  # one row per input, in input order
    bad = rows[DAMAGED]
    assert bad["status"] == "error" and bad["path"] == str(fleet.root / DAMAGED)
    assert "damaged recording" in bad["error"] and "truncated" in bad["error"]
    assert bad["epochs"] is None
    assert not partition_dir(out / "positions", DAMAGED).exists()
    for drive in DRIVES:
        row = rows[drive]
        assert row["status"] == "ok" and row["error"] is None
        assert row["epochs"] == len(positions[drive])
        decided = sum(r["decided"] for r in positions[drive])
        assert row["decided_fraction"] == pytest.approx(decided / row["epochs"])
        assert row["duration_s"] == pytest.approx(DRIVES[drive][1], abs=1.5)
        assert 20 < row["distance_m"] < 40 * DRIVES[drive][1]  # a car in town, not a jet
        assert row["match_s"] > 0 and row["trasse_version"] == __version__
    assert f"failed: {DAMAGED}: damaged recording" in done.stderr
    # on a terminal, the progress bar: drives done of the total, failures, the rate
    assert f"{len(DRIVES) + 1}/{len(DRIVES) + 1}" in done.stderr
    assert "failed=1" in done.stderr and "drive/s" in done.stderr


def test_outputs_have_the_documented_schema(first_run):
    import pyarrow.parquet as pq

    out, _ = first_run
    assert pq.read_schema(out / "drives.parquet").names == DRIVE_SCHEMA.names
    part = partition_dir(out / "positions", "sub/c.mcap")
    assert part.name == "drive=sub%2Fc.mcap"
    assert pq.read_schema(part / "part-0.parquet") == POSITION_SCHEMA
    # nothing half-written is left beside the partitions or the table
    assert not [p for p in out.rglob(".*")]


def test_resume_skips_complete_drives(fleet, first_run, tmp_path):
    out0, _ = first_run
    out = tmp_path / "out"
    shutil.copytree(out0, out)
    a = partition_dir(out / "positions", "a.mcap") / "part-0.parquet"
    kept = os.stat(a)
    shutil.rmtree(partition_dir(out / "positions", "b.mcap"))  # as if interrupted before b

    done = run_trasse("batch", "match", str(fleet.root), "--map", str(fleet.map), "-o",
                      str(out), "--workers", "1", "--resume", "--json", timeout=300)
    assert done.returncode == 1, done.stderr
    assert "drive/s" not in done.stderr and "\r" not in done.stderr  # no bar off a terminal
    summary = json.loads(done.stdout)
    # b is matched again, the damaged file is tried again, a and sub/c are skipped
    assert (summary["skipped"], summary["matched"]) == (2, 2)
    after = os.stat(a)
    assert (after.st_ino, after.st_mtime_ns) == (kept.st_ino, kept.st_mtime_ns)
    positions = positions_by_drive(out)
    assert set(positions) == set(DRIVES)
    assert_same_as_match(fleet, "b.mcap", positions["b.mcap"], tmp_path)
    rows = drive_rows(out)
    assert len(rows) == len(DRIVES) + 1 and rows[DAMAGED]["status"] == "error"
    assert rows["a.mcap"] == drive_rows(out0)["a.mcap"]  # the earlier row, as it was

    # other settings: nothing counts as complete any more
    again = run_trasse("batch", "match", str(fleet.root / "a.mcap"), "--map", str(fleet.map),
                       "-o", str(out), "--workers", "1", "--resume", "--window", "250",
                       "--json", timeout=300)
    assert again.returncode == 0, again.stderr
    summary = json.loads(again.stdout)
    assert (summary["skipped"], summary["matched"]) == (0, 1)
    assert any("other settings" in note for note in summary["notes"])
    assert summary["other_partitions"] == 2  # b.mcap and sub/c.mcap: left as they are
    assert os.stat(a).st_ino != kept.st_ino  # replaced by the new match


def test_resume_with_everything_done_starts_no_cluster(fleet, first_run, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(first_run[0], out)
    done = run_trasse("batch", "match", str(fleet.root / "a.mcap"), "--map", str(fleet.map),
                      "-o", str(out), "--resume", "--json")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert (summary["drives"], summary["skipped"], summary["workers"]) == (1, 1, 0)
    assert list(drive_rows(out)) == ["a.mcap"]


def test_dead_worker_is_retried_then_the_drive_fails(fleet, tmp_path):
    """A task that kills its worker: Dask restarts the worker and retries the task until
    ``allowed-failures`` is spent; that drive gets an error row, the others are matched. The
    killer comes first, so the other drive is waiting when the worker dies: it must not be
    blamed (and failed) with it."""
    import cloudpickle
    import dask
    import fleet_helpers

    from fleet import batch
    from fleet.inputs import expand_inputs
    from matcher.online.engine import EngineConfig
    from vehicle.dask_cluster import connect

    inputs = tmp_path / "in"
    inputs.mkdir()
    shutil.copy(fleet.root / "b.mcap", inputs / "later.mcap")
    shutil.copy(fleet.root / "b.mcap", inputs / "kill.mcap")
    jobs = expand_inputs([str(inputs)])
    assert [j.drive for j in jobs] == ["kill.mcap", "later.mcap"]
    positions = batch.check_out_dir(tmp_path / "out", jobs, [str(inputs)])
    plan = batch.make_plan(fleet.map, None, EngineConfig(), positions)
    cloudpickle.register_pickle_by_value(fleet_helpers)  # the workers cannot import tests/
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}), \
            connect(None, 1) as client:
        summary = batch.run_batch(jobs, plan, client, task=fleet_helpers.dying_match)
    rows = {r["drive"]: r for r in summary.rows}
    assert rows["later.mcap"]["status"] == "ok"
    assert rows["kill.mcap"]["status"] == "error"
    assert "died 2 times" in rows["kill.mcap"]["error"]
    assert sorted(p.name for p in positions.iterdir()) == ["drive=later.mcap"]


def test_help_ends_with_examples():
    done = run_trasse("batch", "match", "--help")
    assert done.returncode == 0
    assert "examples:" in done.stdout and "--scheduler tcp://" in done.stdout
    assert done.stdout.rstrip().endswith("print(pd.read_parquet('results/drives.parquet'))\"")
    assert "exit status: 0 every drive matched, 1 some failed" in done.stdout


@pytest.mark.parametrize("case", ["out-is-input", "no-input", "collision", "no-map"])
def test_bad_usage_exits_2(fleet, tmp_path, case):
    args = [str(fleet.root), "--map", str(fleet.map), "-o", str(tmp_path / "out")]
    if case == "out-is-input":
        args[args.index("-o") + 1] = str(fleet.root)
        expect = "is the input folder"
    elif case == "no-input":
        args[0] = str(tmp_path / "absent")
        expect = "no such file or folder"
    elif case == "collision":
        twin = tmp_path / "twin"
        twin.mkdir()
        shutil.copy(fleet.root / "a.mcap", twin / "a.mcap")
        args[0:1] = [str(fleet.root / "a.mcap"), str(twin / "a.mcap")]
        expect = "would both be drive 'a.mcap'"
    else:
        args[args.index("--map") + 1] = str(tmp_path / "nope.osm")
        expect = "nope.osm: no such map"
    done = run_trasse("batch", "match", *args)
    assert done.returncode == 2, done.stderr
    assert expect in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1  # one line, no traceback
    assert not (tmp_path / "out" / "drives.parquet").exists()


def test_without_dask_it_says_how_to_install(tmp_path):
    """Dask and pyarrow hidden from the interpreter (``sys.modules[name] = None`` makes their
    import fail as if they were not installed)."""
    import subprocess
    import sys

    code = ("import sys\n"
            "for m in ('distributed', 'dask', 'pyarrow'): sys.modules[m] = None\n"
            "from trasse.cli import main\n"
            f"sys.exit(main(['batch', 'match', 'x.mcap', '--map', 'm.osm', '--out', "
            f"{str(tmp_path / 'o')!r}]))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 2
    assert "pip install 'trasse[fleet]'" in done.stderr
    assert "dask[distributed] and pyarrow" in done.stderr
