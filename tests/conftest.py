"""Fixtures every test package shares: where the real data is, and whether CAN traffic may flow.

Real data lives in ``../shared/data`` beside the repository (never copied into it); tests that
need it skip with the reason when it is absent. CAN bus tests use python-can's
``udp_multicast`` interface and run only inside a private network namespace (the CI runs
pytest under ``unshare -n`` with ``lo`` up and multicast routed to it), so no packet can
leave the machine.
"""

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

from vehicle.netns import only_loopback

REPO = Path(__file__).resolve().parent.parent
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data not available: {SHARED_DATA} is absent")
    return SHARED_DATA


@pytest.fixture
def private_netns() -> None:
    """Skip unless CAN multicast traffic provably stays on this machine."""
    if not only_loopback():
        pytest.skip("needs a private network namespace (run via ./dev test or "
                    "`unshare -n` with lo up); refusing to send CAN multicast otherwise")


# a Dask cluster started apart from trasse, as on a real fleet (trasse batch, trasse eval)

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
def dask_cluster_apart(tmp_path):
    """A scheduler on a free port of 127.0.0.1 (port 0: the kernel picks one; it is read back
    from the scheduler file) and one worker process with two single-threaded workers."""
    dask = _dask_cli()
    sched_file = tmp_path / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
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
