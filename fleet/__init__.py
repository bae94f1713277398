"""Fleet batch: match many recorded drives at once on a Dask cluster (``trasse batch``).

One drive is one task running the same matching core as ``trasse match``
(:func:`matcher.online.pipeline.match_records`), so a drive's positions are the same whichever
command matched it. The layers, top down:

- :mod:`fleet.cli_batch` — the command line (imports nothing heavy until it runs);
- :mod:`fleet.batch` — one batch: which drives to match, the summary, the drive table;
- :mod:`vehicle.dask_cluster` (one layer down, shared with ``trasse eval``) — a Dask client on a
  local or a remote cluster, tasks in, results out;
- :mod:`fleet.task` — what runs on a worker: the map loaded once per process, one drive;
- :mod:`fleet.store` — the output layout: a hive-partitioned Parquet dataset and its table;
- :mod:`fleet.inputs` — files, folders and globs to named drives.

We write no scheduler or pool of our own: Dask distributed schedules, retries tasks whose
worker died, and runs the same on one laptop or a Slurm / Kubernetes cluster.
"""
