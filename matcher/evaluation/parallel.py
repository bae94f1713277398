"""The evaluation's work as independent units, run in this process or on a Dask cluster.

A unit is one call that needs nothing from another unit: the matrix of one drive spec (its
five configurations, their junction curves and, for the first spec, the length curve), one
online run (spec × configuration), one hard case, a share of a sensor sweep's values, one
Kubicka track. Every unit seeds its own random generators (the simulator's are seeded by the
spec), so a unit computes the same numbers wherever and in whatever order it runs: the
parallel report equals the serial one. Serial (the default) calls the units one after the
other here, exactly as before; with a client (:func:`vehicle.dask_cluster.connect`) each unit
is one task of :func:`vehicle.dask_cluster.run_tasks`, and its progress lines are printed when
it is done. Results come back in the units' order either way.

Units return plain results (rows, :class:`~matcher.evaluation.batch.BatchResult`, arrays):
never a :class:`~matcher.evaluation.drives.DriveData`, which holds the road network (a worker
loads a map once, :func:`matcher.evaluation.scenarios.network`; it never travels).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["Runner", "Unit", "chunks", "gyro_bias_unit", "hard_case_unit", "kubicka_unit",
           "matrix_unit", "online_unit", "wheel_scale_unit"]

Progress = Callable[[str], None]


@dataclass(frozen=True)
class Unit:
    """``fn(*args, progress=...)``: ``fn`` a module-level function (workers import it)."""

    label: str
    fn: Callable[..., Any]
    args: tuple[Any, ...] = ()


def _collecting(fn: Callable[..., Any], args: tuple[Any, ...]) -> tuple[Any, list[str]]:
    """On a worker: run the unit and keep its progress lines for the client to print."""
    lines: list[str] = []
    return fn(*args, progress=lines.append), lines


class Runner:
    """Runs lists of units: serially in this process (``client`` None) or on ``client``'s
    cluster. ``progress`` gets the units' own lines and, on a cluster, one line per finished
    unit (units done/total)."""

    def __init__(self, client: Any = None, progress: Progress | None = None,
                 workers: int = 1) -> None:
        self.client = client
        self.progress = progress or (lambda _msg: None)
        self.workers = max(1, workers)
        self._batches = 0

    @property
    def parallel(self) -> bool:
        return self.client is not None

    def run(self, units: Sequence[Unit]) -> list[Any]:
        if self.client is None:
            return [u.fn(*u.args, progress=self.progress) for u in units]
        from vehicle.dask_cluster import run_tasks

        self._batches += 1  # task keys unique per batch: a released key may still be known
        index = {id(u): i for i, u in enumerate(units)}
        out: list[Any] = [None] * len(units)
        finished = run_tasks(self.client, _collecting, units, lambda u: (u.fn, u.args),
                             name=f"trasse-eval-{self._batches}")
        for done, (unit, result, exc) in enumerate(finished, 1):
            if exc is not None:
                raise exc  # as in a serial run: the part fails (a KilledWorker says why)
            value, lines = result
            for line in lines:
                self.progress(line)
            self.progress(f"{done}/{len(units)} units done ({unit.label})")
            out[index[id(unit)]] = value
        return out


def chunks(values: Sequence[float], parts: int) -> list[list[float]]:
    """``values`` cut into at most ``parts`` consecutive runs of near equal length."""
    values = list(values)
    if not values:
        return []
    size = math.ceil(len(values) / max(1, min(parts, len(values))))
    return [values[k:k + size] for k in range(0, len(values), size)]


# ------------------------------------------------------------------------------ units

def matrix_unit(spec: Any, configs: list[str], mcap_dir: Path | None, junction_limit: int,
                lengths_m: list[float] | None, *, progress: Progress) -> dict[str, Any]:
    """One spec of the Table 8-1 matrix (every configuration drives the same route), the
    junction p curves of its gyro-wheel drive, the share of (D)GPS fixes passing the one GNSS
    gate per drive (its 0.5 m increment test, diss. 8.2.3–8.2.4: DGPS ≈ 62 %, GPS ≈ 40 %), and,
    given
    ``lengths_m``, the length curve of the gyro-wheel drive."""
    from matcher.evaluation.batch import gate_fixes
    from matcher.evaluation.scenarios import junction_p_curves, length_curve, run_matrix
    from matcher.online.gating import GateConfig

    batch, drives = run_matrix([spec], configs, progress=progress, mcap_dir=mcap_dir)
    # per drive, through the one gate (matcher.online.gating): the share passing its 0.5 m
    # increment test, the share it accepts at 0.5 m, the share trasse match's gate accepts
    gate: dict[str, list[dict[str, float]]] = {}
    for config, corrected in (("wheel-dgps", True), ("wheel-gps", False)):
        gate[config] = []
        for name, d in drives.items():
            if name.endswith(f":{config}") and d.fix_t_s.size:
                seed = gate_fixes(d, corrected)
                match = gate_fixes(d, corrected, GateConfig())
                gate[config].append({"increment": seed.increment_pass_rate,
                                     "accepted": seed.pass_rate,
                                     "accepted_match": match.pass_rate})
    jcases: list[dict[str, Any]] = []
    curve = None
    for name, d in drives.items():
        if name.endswith(":gyro-wheel"):
            jcases += junction_p_curves(d, "gyro-wheel", limit=junction_limit)
            progress(f"junctions {name}: {len(jcases)} curves")
            if lengths_m is not None and curve is None:
                curve = length_curve(d, "gyro-wheel", lengths_m)
    return {"batch": batch, "gate": gate, "junctions": jcases, "length_curve": curve}


def online_unit(spec: Any, config: str, *, progress: Progress
                ) -> tuple[dict[str, Any], dict[str, Any]]:
    """The online engine on one spec × configuration (the figures' series only for city)."""
    from matcher.evaluation.scenarios import online_run

    row, series = online_run(spec, config)
    progress(f"online {spec.label} {config}: {row.get('epochs')} epochs, correct road "
             f"{row.get('correct_road_rate')}")
    return row, (series if config == "city" else {})


def hard_case_unit(town: Path, seed: int, case: str, *, progress: Progress
                   ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """One town hard case (with its rival road, junction curves, Table 8-2's heading error)."""
    from matcher.evaluation.scenarios import hard_cases

    rows, jcases, _drives = hard_cases(town, seed=seed, cases=[case], progress=progress)
    return rows, jcases


def gyro_bias_unit(spec: Any, biases_dps: list[float], *, progress: Progress
                   ) -> list[dict[str, Any]]:
    from matcher.evaluation.scenarios import sweep_gyro_bias

    rows = sweep_gyro_bias(spec, biases_dps)
    progress(f"gyro bias sweep {', '.join(f'{b:g}' for b in biases_dps)} °/s")
    return rows


def wheel_scale_unit(spec: Any, errors_pct: list[float], *, progress: Progress
                     ) -> list[dict[str, Any]]:
    """A share of the wheel scale sweep. Each share's first drive picks its route afresh: the
    simulator's route depends only on the spec's map, seed and duration (its own random
    generator), so every share drives the route the whole sweep would."""
    from matcher.evaluation.scenarios import sweep_wheel_scale

    rows = sweep_wheel_scale(spec, errors_pct)
    progress(f"wheel scale sweep {', '.join(f'{e:g}' for e in errors_pct)} %")
    return rows


def kubicka_unit(name: str, root: Path, peers: list[str], *, progress: Progress
                 ) -> list[dict[str, Any]]:
    """Every matcher on one Kubicka track (on one worker, so their times compare)."""
    from functools import partial

    from matcher.evaluation.kubicka import run_kubicka, run_trasse
    from matcher.evaluation.peers import run_peer

    matchers: dict[str, Callable[[Any], object]] = {
        "trasse (GNSS only)": partial(run_trasse, root=root)}
    for peer in peers:
        matchers[peer] = partial(run_peer, peer)
    return list(run_kubicka([name], matchers, root, progress=progress)["tracks"])
