"""Other tools' formats and the decode step: MDF4 import/export and ``trasse decode``, each as a
ratio against a baseline measured in the same process.

Run: ``.venv/bin/python -m benchmarks formats`` (about a minute). 50,000 classic CAN frames of
the bench DBC (wheel pulses, yaw rate, speed at equal shares) on one bus.

* MDF4 export / import (python-can's ``MF4Writer``/``MF4Reader`` on asammdf) against BLF export /
  import of the same recording (python-can's ``BLFWriter``/``BLFReader``): the other binary CAN
  log trasse reads and writes.
* ``decode`` (copy every message, cantools ``decode_simple`` per mapped frame, write the
  signals) against copying the recording with :class:`replay.sinks.McapSink` (read and write
  without decoding).

CPU-time rates (frames per CPU second), best of three: the machine is shared, and CPU time is
what the code needs when it has a core to itself.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from benchmarks.bench_format import best_rate
from replay.decode import decode_recording
from replay.exporters import export_recording
from replay.importers import import_log
from replay.player import Player
from replay.sinks import McapSink
from vehicle.can_mapping import CanEncoder, CanSample
from vehicle.profile import load_profile
from vehicle.recording import RecordingMetadata, RecordingWriter

N = 50_000
T0 = 1_700_000_000_000_000_000


def _recording(path: Path) -> None:
    profile = load_profile()
    encoder = CanEncoder(profile)
    with RecordingWriter(path, RecordingMetadata(source="bench"), flush_interval_s=None) as w:
        k = 0
        while k < N:
            sample = CanSample(t_ns=T0 + k * 6_666_667, pulse_counts={
                "front_left": k, "front_right": k + 1, "rear_left": k, "rear_right": k},
                directions={w: 1 for w in ("front_left", "front_right", "rear_left",
                                           "rear_right")},
                yaw_rate_rad_s=0.01 * (k % 50), speed_mps=13.9)
            for frame in encoder.encode(sample):
                w.write(frame)
                k += 1


def main() -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        src = d / "bench.mcap"
        _recording(src)
        results: dict[str, float] = {}
        for fmt in ("mdf4", "blf"):
            out = d / f"out.{fmt}"
            _wall, cpu = best_rate(N, lambda fmt=fmt, out=out: export_recording(fmt, src, out))
            results[f"export_{fmt}_frames_per_cpu_s"] = cpu
            back = d / f"back-{fmt}.mcap"

            def again(fmt=fmt, out=out, back=back) -> None:
                back.unlink(missing_ok=True)
                import_log(fmt, out, back)

            _wall, cpu = best_rate(N, again)
            results[f"import_{fmt}_frames_per_cpu_s"] = cpu
        profile = load_profile()

        def decode() -> None:
            decode_recording(src, d / "decoded.mcap", profile, force=True, quiet=True)

        def copy() -> None:
            sink = McapSink(d / "copy.mcap")
            Player(src, sink, rate=None).run()
            sink.close()

        results["decode_frames_per_cpu_s"] = best_rate(N, decode)[1]
        results["copy_frames_per_cpu_s"] = best_rate(N, copy)[1]
    for what in ("export", "import"):
        ratio = results[f"{what}_mdf4_frames_per_cpu_s"] / results[f"{what}_blf_frames_per_cpu_s"]
        results[f"{what}_mdf4_vs_blf"] = ratio
        print(f"{what}: MDF4 {results[f'{what}_mdf4_frames_per_cpu_s']:,.0f} frames/CPU s, "
              f"BLF {results[f'{what}_blf_frames_per_cpu_s']:,.0f} ({ratio:.2f}× BLF)")
    ratio = results["decode_frames_per_cpu_s"] / results["copy_frames_per_cpu_s"]
    results["decode_vs_copy"] = ratio
    print(f"decode: {results['decode_frames_per_cpu_s']:,.0f} frames/CPU s, plain copy "
          f"{results['copy_frames_per_cpu_s']:,.0f} ({ratio:.2f}× the copy)")
    return results


if __name__ == "__main__":
    main()
