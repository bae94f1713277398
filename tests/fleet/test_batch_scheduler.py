"""`trasse batch match --scheduler` against a real cluster started apart: `dask scheduler` and
`dask worker` as separate processes on 127.0.0.1, as on a real fleet."""

from __future__ import annotations

import json

from fleet_helpers import (
    DAMAGED,
    DRIVES,
    assert_same_as_match,
    drive_rows,
    positions_by_drive,
    run_trasse,
)


def test_scheduler_started_apart(fleet, dask_cluster_apart, tmp_path):
    address, sched_file = dask_cluster_apart
    out = tmp_path / "out"
    done = run_trasse("batch", "match", str(fleet.root), "--map", str(fleet.map), "-o",
                      str(out), "--scheduler", address, "--json", timeout=300)
    assert done.returncode == 1, done.stderr
    summary = json.loads(done.stdout)
    assert summary["scheduler"] == address
    assert (summary["ok"], summary["error"]) == (len(DRIVES), 1)
    assert summary["map_loads"] == summary["worker_processes"] <= 2
    positions = positions_by_drive(out)
    assert set(positions) == set(DRIVES)
    for drive in DRIVES:
        assert_same_as_match(fleet, drive, positions[drive], tmp_path)
    rows = drive_rows(out)
    assert rows[DAMAGED]["status"] == "error" and "damaged recording" in rows[DAMAGED]["error"]

    # the scheduler file `dask scheduler --scheduler-file` wrote (Slurm's shared-FS way)
    one = run_trasse("batch", "match", str(fleet.root / "b.mcap"), "--map", str(fleet.map),
                     "-o", str(tmp_path / "one"), "--scheduler", str(sched_file), "--json",
                     timeout=300)
    assert one.returncode == 0, one.stderr
    assert json.loads(one.stdout)["ok"] == 1
    assert_same_as_match(fleet, "b.mcap", positions_by_drive(tmp_path / "one")["b.mcap"],
                         tmp_path)


def test_unreachable_scheduler_is_one_line(fleet, tmp_path):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    done = run_trasse("batch", "match", str(fleet.root), "--map", str(fleet.map), "-o",
                      str(tmp_path / "out"), "--scheduler", f"tcp://127.0.0.1:{port}",
                      timeout=120, env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"})
    assert done.returncode == 2
    assert "cannot connect to a Dask scheduler within 2s" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 2  # the plan line, then the error
