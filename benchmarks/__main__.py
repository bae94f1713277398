"""Run every benchmark module (``bench_*.py``) or the ones named, each through its ``main()``.

Results are printed and also written as JSON to ``out/bench/<name>.json`` when a benchmark's
``main()`` returns a dict, so a report can collect them. ``./dev bench compare [OPTIONS]``
runs :mod:`benchmarks.compare` (trasse against python-can and FMM, row by row).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def available() -> list[str]:
    return sorted(p.stem.removeprefix("bench_") for p in HERE.glob("bench_*.py"))


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["compare"]:  # trasse vs its peers, with its own options (--help)
        from benchmarks import compare

        compare.main(argv[1:])
        return 0
    parser = argparse.ArgumentParser(prog="./dev bench", description=__doc__)
    parser.add_argument("names", nargs="*", help=f"benchmarks to run (default all: "
                                                 f"{', '.join(available())})")
    parser.add_argument("--out", type=Path, default=HERE.parent / "out" / "bench")
    args = parser.parse_args(argv)
    names = args.names or available()
    unknown = sorted(set(names) - set(available()))
    if unknown:
        parser.error(f"unknown benchmark(s): {', '.join(unknown)}")
    args.out.mkdir(parents=True, exist_ok=True)
    failed = 0
    for name in names:
        print(f"== {name}", flush=True)
        t0 = time.perf_counter()
        sys.argv = [f"benchmarks/bench_{name}.py"]  # benchmarks with own options: defaults
        try:
            result = importlib.import_module(f"benchmarks.bench_{name}").main()
        except Exception as exc:  # one broken benchmark must not hide the others' numbers
            print(f"!! {name} failed: {exc!r}", file=sys.stderr)
            failed += 1
            continue
        if isinstance(result, dict):
            (args.out / f"{name}.json").write_text(json.dumps(result, indent=2, default=str))
        print(f"   ({time.perf_counter() - t0:.1f} s)")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
