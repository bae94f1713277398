"""``trasse batch match``: match many recordings on a Dask cluster into one Parquet dataset.

Imports nothing heavy at ``--help`` time: Dask and pyarrow are optional (``trasse[fleet]``),
and without them the command says how to install them (exit 2).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from matcher.online.settings import add_engine_arguments, engine_config_from_args
from vehicle.errors import UsageError

_ERRORS_SHOWN = 20  # failures listed on stderr; all of them are in drives.parquet

_EPILOG = """\
outputs:
  DIR/positions/drive=NAME/part-0.parquet   matched positions: the columns of
        `trasse match --csv` at full precision, plus edge_id and heading_deg
  DIR/drives.parquet   one row per input: drive, path, status (ok/error), error, epochs,
        decided_fraction, duration_s, distance_m, match_s, trasse_version

exit status: 0 every drive matched, 1 some failed (the others are written), 2 bad usage.

examples:
  trasse batch match fleet/ --map krems.osm.gz -o results/
        every *.mcap under fleet/ (names: paths below fleet/), one worker per core
  trasse batch match 'fleet/2026-05-*/*.mcap' --map krems.osm.gz -o results/ --workers 2
  trasse batch match fleet/ --map krems.osm.gz -o results/ --resume
        go on after an interruption: drives already complete are skipped
  dask scheduler --host 10.0.0.5 &   dask worker tcp://10.0.0.5:8786 --nthreads 1 &
  trasse batch match /shared/fleet --map /shared/map.osm.pbf -o /shared/results \\
        --scheduler tcp://10.0.0.5:8786 --json
        a cluster started apart (also dask-jobqueue, dask-kubernetes): the workers need
        trasse[fleet] and the same paths (a shared file system)
  duckdb -c "SELECT drive, count(*) FROM read_parquet('results/positions/*/*.parquet',
        hive_partitioning = true) GROUP BY drive"
  python -c "import pandas as pd; print(pd.read_parquet('results/drives.parquet'))"
"""


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="batch_command", metavar="ACTION")
    match = sub.add_parser(
        "match", help="match every recording to the road network, one Dask task per drive",
        description="Match many recordings with the engine of `trasse match` (same settings, "
                    "same positions), one Dask task per drive, on a local or a remote cluster.",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=_EPILOG)
    match.add_argument("inputs", nargs="+", metavar="INPUT",
                       help="recordings: files, folders (searched for *.mcap below them) or "
                            "globs; a drive is named by its path below the folder given")
    match.add_argument("--map", required=True, type=Path, metavar="MAP",
                       help="road map: .osm, .osm.gz, .osm.pbf or a Kubicka folder (loaded "
                            "once per worker)")
    match.add_argument("-o", "--output", dest="out", type=Path, metavar="DIR", default=None,
                       help="output folder (required): DIR/positions/ and DIR/drives.parquet")
    match.add_argument("--out", type=Path, dest="out", default=argparse.SUPPRESS,
                       help=argparse.SUPPRESS)  # the spelling of the first release, for scripts
    where = match.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="worker processes of the local cluster (default: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="use a running Dask cluster: tcp://host:8786, or a scheduler file")
    match.add_argument("--resume", action="store_true",
                       help="skip drives whose output is complete (same recording, map, "
                            "profile and settings); match the rest")
    match.add_argument("--profile", type=Path, default=None, metavar="TOML",
                       help="vehicle profile for the CAN mapping (default: the copy stored "
                            "in each recording; none = GNSS only)")
    add_engine_arguments(match)
    match.add_argument("--json", action="store_true",
                       help="print the summary as JSON on stdout")
    match.add_argument("-q", "--quiet", action="store_true",
                       help="no progress bar and no summary lines on stderr")
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = _EPILOG[_EPILOG.index("examples:"):]
    parser.set_defaults(_batch_parser=parser)


class _Bar:
    """The shared progress bar (:mod:`vehicle.progress`): drives done of the total, failures,
    and the rate; shown at once (a batch always outlasts the usual delay) and left on the
    terminal at the end as the run's record."""

    def __init__(self, total: int, quiet: bool) -> None:
        from vehicle.progress import Progress

        self.failed = 0
        self._bar = Progress(total, "matching", unit="drive", quiet=quiet, delay_s=0.0,
                             leave=True)
        self._bar.set_postfix(failed=0)

    def update(self, row: dict[str, Any]) -> None:
        if row["status"] != "ok":
            self.failed += 1
            self._bar.set_postfix(failed=self.failed)
        self._bar.update(1)

    def close(self) -> None:
        self._bar.close()


def run(args: argparse.Namespace) -> int:
    if getattr(args, "batch_command", None) is None:
        args._batch_parser.print_help(sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers}: must be at least 1")
    from vehicle.dask_cluster import require_dask

    require_dask("trasse batch", also=("pyarrow",))
    from fleet import batch
    from fleet.inputs import expand_inputs
    from vehicle.dask_cluster import connect

    if args.out is None:
        raise UsageError("trasse batch match: -o/--output DIR is required (the output folder)")
    jobs = expand_inputs(args.inputs)
    positions = batch.check_out_dir(args.out, jobs, args.inputs)
    plan = batch.make_plan(args.map, args.profile, engine_config_from_args(args), positions)
    skipped: dict[str, dict[str, Any]] = {}
    notes: list[str] = []
    if args.resume:
        skipped, notes = batch.plan_resume(jobs, positions, plan)
    if not args.quiet:
        where = args.scheduler or (f"a local cluster of {args.workers} workers" if args.workers
                                   else "a local cluster, one worker per core")
        print(f"batch: {len(jobs)} drives, {len(skipped)} complete earlier; matching "
              f"{len(jobs) - len(skipped)} on {where}", file=sys.stderr)
    try:
        if len(skipped) < len(jobs):
            with connect(args.scheduler, args.workers) as client:
                summary = batch.run_batch(jobs, plan, client, skipped=skipped,
                                          progress=lambda n: _Bar(n, args.quiet))
        else:
            summary = batch.run_batch(jobs, plan, None, skipped=skipped)
    except KeyboardInterrupt:
        print(f"batch: interrupted; the drives finished so far are in {positions}: rerun "
              "with --resume to go on", file=sys.stderr)
        raise
    summary.notes = notes
    summary.scheduler = args.scheduler or "local"
    summary.other_partitions = batch.count_other_partitions(positions, jobs)
    table = batch.write_table(summary, jobs)
    if args.json:
        print(json.dumps(summary.as_dict(), indent=2))
    if not args.quiet:
        _report(summary, table)
    return 1 if summary.failed else 0


def _report(summary: Any, table: Path) -> None:
    """The human summary on stderr: counts, rate, where the outputs are, each failure."""
    d = summary.as_dict()
    rate = f", {d['drives_per_min']:.1f} drives/min" if d["drives_per_min"] else ""
    print(f"batch: {d['drives']} drives: {d['ok']} ok, {d['error']} failed, {d['skipped']} "
          f"skipped as complete; {d['matched']} matched in {d['wall_s']:.1f} s{rate} on "
          f"{d['workers']} workers (map loaded {d['map_loads']} times)", file=sys.stderr)
    print(f"batch: wrote {table} and {d['positions']}/", file=sys.stderr)
    for note in d["notes"]:
        print(f"batch: note: {note}", file=sys.stderr)
    if d["other_partitions"]:
        print(f"batch: note: {d['other_partitions']} partitions in {d['positions']} belong to "
              "drives that are not inputs of this run; left as they are", file=sys.stderr)
    for err in d["errors"][:_ERRORS_SHOWN]:
        print(f"batch: failed: {err['drive']}: {err['error']}", file=sys.stderr)
    if len(d["errors"]) > _ERRORS_SHOWN:
        print(f"batch: failed: … and {len(d['errors']) - _ERRORS_SHOWN} more: see the error "
              f"column of {table}", file=sys.stderr)
