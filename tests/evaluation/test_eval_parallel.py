"""`trasse eval --workers/--scheduler`: the evaluation's units on a real Dask cluster (a
`LocalCluster` of two processes, and a `dask scheduler` + `dask worker` started apart) give
the serial run's numbers, bit for bit; without Dask the serial run works and the parallel one
says how to install it."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from matcher.evaluation import cli_eval
from matcher.evaluation.parallel import Runner, chunks
from matcher.evaluation.scenarios import DriveSpec

REPO = Path(__file__).resolve().parents[2]


def _plan(town: Path) -> cli_eval.SimulatedPlan:
    """--quick's parts on a smaller scale: two short drive specs, two online runs, one hard
    case, two values per sweep (split over the workers)."""
    return cli_eval.SimulatedPlan(
        specs=[DriveSpec(town, None, 1, 70.0), DriveSpec(town, None, 2, 50.0)],
        maps=["town.osm"], online_specs=1, online_configs=("wheel-gps", "city"),
        hard_cases=["long-straight"], junction_limit=1, lengths_m=[200.0, 400.0],
        biases_dps=[0.0, 2.0], scales_pct=[0.0, 5.0])


def _evaluate(town: Path, out: Path, runner: Runner) -> dict[str, Any]:
    (out / "drives").mkdir(parents=True)
    results: dict[str, Any] = {"meta": {"notes": []}}
    series: dict[str, Any] = {}
    cli_eval._simulated(results, series, _plan(town), town, 1, out, runner)
    return {"results": cli_eval._plain(results), "series": cli_eval._plain(series)}


@pytest.fixture(scope="module")
def serial(town, tmp_path_factory) -> dict[str, Any]:
    return _evaluate(town[0], tmp_path_factory.mktemp("serial"), Runner(None))


def _assert_same(parallel: dict[str, Any], serial: dict[str, Any]) -> None:
    # the same numbers, as the JSON of `trasse eval` writes them
    assert json.dumps(parallel, sort_keys=True) == json.dumps(serial, sort_keys=True)
    matrix = serial["results"]["matrix"]["all"]
    from matcher.evaluation.batch import CONFIGS, ENGINE_METHODS

    n = 2 * len(CONFIGS) * len(ENGINE_METHODS)  # two drive specs, every cell of the matrix
    assert len(matrix) == n and sum(r["success"] for r in matrix) > n // 2
    assert [r["value"] for r in serial["results"]["sweeps"]["wheel_scale"]][::5] == [0.0, 5.0]


def test_local_cluster_gives_the_serial_numbers(serial, town, tmp_path) -> None:
    pytest.importorskip("distributed", reason="needs trasse[fleet] (./dev installs it)")
    from vehicle.dask_cluster import connect, worker_count

    lines: list[str] = []
    with connect(None, 2) as client:
        assert worker_count(client) == 2
        runner = Runner(client, lines.append, workers=2)
        parallel = _evaluate(town[0], tmp_path, runner)
    _assert_same(parallel, serial)
    # 2 specs + 2 online runs + 1 hard case + 2 × 2 sweep shares, each reported when done
    assert sum("units done" in line for line in lines) == 9
    assert lines[-1].startswith("9/9 units done")
    assert any(line.startswith("matrix town:random:seed2:gyro-wheel") for line in lines)
    assert (tmp_path / "drives" / "town_random_seed1_odometer.mcap").is_file()


def test_scheduler_started_apart_gives_the_serial_numbers(serial, town, dask_cluster_apart,
                                                          tmp_path) -> None:
    from vehicle.dask_cluster import connect, worker_count

    address, _file = dask_cluster_apart
    with connect(address, None) as client:
        runner = Runner(client, workers=worker_count(client))
        parallel = _evaluate(town[0], tmp_path, runner)
    _assert_same(parallel, serial)


def test_sweep_shares() -> None:
    assert chunks([0.0, 1.0, 2.0], 1) == [[0.0, 1.0, 2.0]]
    assert chunks([0.0, 1.0, 2.0, 3.0, 4.0], 2) == [[0.0, 1.0, 2.0], [3.0, 4.0]]
    assert chunks([0.0, 1.0], 8) == [[0.0], [1.0]]
    assert chunks([], 2) == []


def _trasse(*args: str, env: dict[str, str] | None = None, hide_dask: bool = False
            ) -> subprocess.CompletedProcess[str]:
    """`trasse ARGS` in a separate process; ``hide_dask``: as if Dask were not installed
    (``sys.modules[name] = None`` makes the import fail)."""
    code = ("import sys\n"
            + ("for m in ('distributed', 'dask'): sys.modules[m] = None\n" if hide_dask else "")
            + "from trasse.cli import main\n"
            f"sys.exit(main({list(args)!r}))\n")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=REPO, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(REPO), **(env or {})})


def test_without_dask_workers_say_how_to_install(tmp_path) -> None:
    out = tmp_path / "eval"
    done = _trasse("eval", "--quick", "--workers", "2", "-o", str(out), hide_dask=True)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [
        "trasse eval: error: --workers/--scheduler needs dask[distributed], which is not "
        "installed: pip install 'trasse[fleet]' (or ./dev in a checkout, which installs it "
        "into .venv)"]
    assert not out.exists()  # nothing written before the usage error


def test_without_dask_the_serial_run_works(town, tmp_path) -> None:
    """The serial runner and its units import no Dask (one unit run with Dask hidden)."""
    code = ("import sys\n"
            "for m in ('distributed', 'dask'): sys.modules[m] = None\n"
            "from contextlib import ExitStack\n"
            "import argparse\n"
            "from pathlib import Path\n"
            "from matcher.evaluation import cli_eval\n"
            "from matcher.evaluation.parallel import Unit, gyro_bias_unit\n"
            "from matcher.evaluation.scenarios import DriveSpec\n"
            "p = argparse.ArgumentParser(); cli_eval.configure(p)\n"
            "args = p.parse_args(['--workers', '0'])\n"
            "runner = cli_eval._cluster(args, ExitStack())\n"
            "assert not runner.parallel\n"
            f"spec = DriveSpec(Path({str(town[0])!r}), None, 1, 40.0)\n"
            "rows, = runner.run([Unit('bias', gyro_bias_unit, (spec, [1.0]))])\n"
            "print(len(rows), sum(r['success'] for r in rows))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=REPO, timeout=300, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert done.returncode == 0, done.stderr
    n, ok = map(int, done.stdout.split())
    assert n == 5 and ok >= 1


def test_unreachable_scheduler_is_one_line(tmp_path) -> None:
    pytest.importorskip("distributed", reason="needs trasse[fleet] (./dev installs it)")
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    done = _trasse("eval", "--quick", "-q", "-o", str(tmp_path / "eval"), "--scheduler",
                   f"tcp://127.0.0.1:{port}",
                   env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"})
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and f"--scheduler tcp://127.0.0.1:{port}: cannot connect to a " \
        "Dask scheduler within 2s" in lines[0], done.stderr
    assert not (tmp_path / "eval" / "report.md").exists()


@pytest.mark.parametrize("args, expect", [
    (["--workers", "-1"], "--workers -1: must be 0 (serial) or more"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"], "not allowed with argument"),
])
def test_bad_cluster_options_are_usage_errors(args, expect, tmp_path) -> None:
    done = _trasse("eval", "--quick", "-o", str(tmp_path / "eval"), *args)
    assert done.returncode == 2
    assert expect in done.stderr


def test_bench_outside_a_checkout_is_a_usage_error(tmp_path, monkeypatch, capsys) -> None:
    """An installed trasse has no benchmarks/: ``--bench`` says so before any work."""
    from matcher.evaluation import cli_eval
    from trasse.cli import main

    monkeypatch.setattr(cli_eval, "REPO", tmp_path / "site-packages")
    out = tmp_path / "eval"
    assert main(["eval", "--quick", "--bench", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--bench runs the repository's benchmarks/" in err[0]
    assert not out.exists()
