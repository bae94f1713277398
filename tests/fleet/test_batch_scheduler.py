"""`trasse batch match --scheduler` against a real cluster started apart: `dask scheduler` and
`dask worker` as separate processes on 127.0.0.1, as on a real fleet."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fleet_helpers import (
    DAMAGED,
    DRIVES,
    assert_same_as_match,
    drive_rows,
    positions_by_drive,
    run_trasse,
)


def _dask_cli() -> list[str]:
    exe = Path(sys.executable).with_name("dask")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("dask")
    if found is None:
        pytest.skip("the `dask` command is not installed (it comes with trasse[fleet])")
    return [found]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture
def cluster(tmp_path):
    """A scheduler on a free port of 127.0.0.1 (port 0: the kernel picks one; it is read back
    from the scheduler file) and one worker process with two single-threaded workers."""
    dask = _dask_cli()
    sched_file = tmp_path / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    logs = tmp_path / "logs"
    logs.mkdir()
    scheduler = subprocess.Popen(
        [*dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
         "--scheduler-file", str(sched_file)], env=env,
        stdout=subprocess.DEVNULL, stderr=open(logs / "scheduler.log", "w"))  # noqa: SIM115
    procs = [scheduler]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() or not sched_file.read_text().strip():
            if scheduler.poll() is not None or time.monotonic() > deadline:
                pytest.fail("dask scheduler did not start: "
                            + (logs / "scheduler.log").read_text()[-2000:])
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = subprocess.Popen(
            [*dask, "worker", address, "--nworkers", "2", "--nthreads", "1", "--host",
             "127.0.0.1", "--no-dashboard"], env=env, stdout=subprocess.DEVNULL,
            stderr=open(logs / "worker.log", "w"))  # noqa: SIM115
        procs.append(worker)
        yield address, sched_file
    finally:
        for proc in reversed(procs):
            _stop(proc)


def test_scheduler_started_apart(fleet, cluster, tmp_path):
    address, sched_file = cluster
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
