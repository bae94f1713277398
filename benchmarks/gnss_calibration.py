"""The simulated GNSS receivers against the figures they are calibrated to, through the gate.

Two measurements (benchmarks/README.md, "GNSS models through the one gate"):

- ``--long``: long seeded runs of the ``gps2000`` and ``dgps`` presets on the city trajectory of
  ``tests/vehicle/test_sensor_models.py`` (perfect wheels): horizontal error percentiles, the
  SA error's autocorrelation, and the share passing the 0.5 m increment test of the matcher's
  gate (dissertation 8.2.3: 40 % GPS; 8.2.4: 62 % DGPS);
- ``--drives MAP[,MAP…]``: simulated ``wheel-gps`` / ``wheel-dgps`` drives (cheap wheels)
  through :func:`matcher.evaluation.batch.gate_fixes`: the increment share, and the share the
  whole gate accepts with the 0.5 m bound and with ``trasse match``'s default.

    python benchmarks/gnss_calibration.py --long
    python benchmarks/gnss_calibration.py --drives ../shared/data/osm/krems.osm.gz --seeds 1,2,3
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from vehicle.errors import TrasseError

ROOT = Path(__file__).resolve().parent.parent


def long_runs() -> None:
    sys.path.insert(0, str(ROOT / "tests" / "vehicle"))
    import test_sensor_models as t

    for preset, hours, seed in (("gps2000", 24.0, 11), ("dgps", 8.0, 12)):
        r = t._receiver_run(preset, hours, seed)
        e = r["error"]
        line = (f"{preset}: median {np.median(e):.1f} m, 95 % {np.percentile(e, 95):.1f} m, "
                f"99.99 % {np.percentile(e, 99.99):.0f} m, 0.5 m increment test "
                f"{100 * r['gate_pass']:.1f} %, valid {100 * r['valid'].mean():.1f} %")
        if preset == "gps2000":
            line += ", autocorrelation " + ", ".join(
                f"{lag} s {t._autocorrelation(r['error_x'], lag):.2f}" for lag in (60, 120, 900))
        print(line)


def drives(maps: list[Path], seeds: list[int], duration_s: float) -> None:
    from matcher.evaluation.batch import gate_fixes
    from matcher.evaluation.scenarios import DriveSpec, _drive
    from matcher.online.gating import GateConfig

    pooled: dict[str, list[tuple[float, float, float, int]]] = {}
    for path in maps:
        for seed in seeds:
            for config, corrected in (("wheel-dgps", True), ("wheel-gps", False)):
                d, _sim = _drive(DriveSpec(path, None, seed, duration_s), config)
                seed_gate = gate_fixes(d, corrected)
                default = gate_fixes(d, corrected, GateConfig())
                n = len(seed_gate.rejected_by)
                pooled.setdefault(config, []).append(
                    (seed_gate.increment_pass_rate, seed_gate.pass_rate, default.pass_rate, n))
                print(f"{d.name}: {n} fixes, increment {100 * seed_gate.increment_pass_rate:.1f}"
                      f" %, accepted {100 * seed_gate.pass_rate:.1f} % (0.5 m) / "
                      f"{100 * default.pass_rate:.1f} % (default)")
    for config, rows in pooled.items():
        a = np.array(rows)
        w = a[:, 3]
        inc, acc, dflt = (100 * np.sum(a[:, k] * w) / w.sum() for k in range(3))
        print(f"{config} pooled over {len(rows)} drives ({int(w.sum())} fixes): increment "
              f"{inc:.1f} %, accepted {acc:.1f} % (0.5 m) / {dflt:.1f} % (default)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--long", action="store_true", help="the long receiver runs")
    parser.add_argument("--drives", default=None, metavar="MAP[,MAP…]",
                        help="simulated drives on these maps")
    parser.add_argument("--seeds", default="1,2,3", help="simulation seeds (default 1,2,3)")
    parser.add_argument("--duration", type=float, default=240.0, help="seconds per drive")
    args = parser.parse_args()
    if not args.long and not args.drives:
        parser.error("give --long and/or --drives")
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        parser.error(f"--seeds {args.seeds!r}: expected integers separated by commas")
    if args.duration <= 0:
        parser.error(f"--duration {args.duration}: must be > 0")
    try:
        if args.long:
            long_runs()
        if args.drives:
            drives([Path(p) for p in args.drives.split(",")], seeds, args.duration)
    except TrasseError as exc:  # a missing or broken map: one line, not a traceback
        print(f"gnss_calibration: {exc}", file=sys.stderr)
        return exc.exit_code
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
