"""Evaluation of the matcher against ground truth, the dissertation's tables and peer matchers.

``trasse eval [--quick] [-o DIR] [--json | --json-out FILE] [--bench]`` (:mod:`.cli_eval`)
runs it all and writes ``DIR/report.md`` with its figures. Modules, one job each:

- :mod:`.metrics` — true along/cross-track errors, correct-road rate, exclusion distance after
  junctions, Newson & Krumm route accuracy ``1 − (d₊ + d₋)/d₀`` (the Kubicka measure);
- :mod:`.drives` — a simulated drive (MCAP or in memory) as arrays in the map plane;
- :mod:`.batch` — one drive × sensor configuration × method matched against its true route
  (Table 8-1 with true errors);
- :mod:`.scenarios` — the matrix, junction p-curves, hard cases, sweeps, the online engine run;
- :mod:`.kubicka` / :mod:`.peers` — the Kubicka benchmark with trasse, leuvenmapmatching and
  fastmm (FMM) on the same tracks and machine;
- :mod:`.timeref` — time referencing on real drives with a known added delay;
- :mod:`.findings` — the dissertation's qualitative findings checked on a run's numbers;
- :mod:`.report` — Markdown and matplotlib figures.
"""
