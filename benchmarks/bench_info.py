"""`trasse info` from the summary: under 3× a stock summary read on a 20 MB recording.

Run: ``.venv/bin/python -m benchmarks info`` (about 15 s). A 20 MB trasse recording (two CAN
buses with random payloads, so zstd cannot shrink it much, 1 MiB chunks, the trasse metadata)
is written once; then, in this process, the best of 30 runs each of

* the baseline: ``mcap.reader.make_reader(f).get_summary()`` on a freshly opened file (what
  any MCAP tool has to do at least to say what a file holds);
* :func:`replay.cli_info.summarise`: the same summary, its CRC and every chunk index checked
  against its chunk record, the trasse metadata read, the per-topic table built.

and the ratio of the two; ``--scan`` (every chunk decompressed and counted) for scale.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from replay.cli_info import summarise
from vehicle.recording import RecordingMetadata, RecordingWriter
from vehicle.records import CanFrame

TARGET_BYTES = 20_000_000
T0 = 1_700_000_000_000_000_000


def write_recording(path: Path, target: int = TARGET_BYTES) -> int:
    """Frames until the file holds ``target`` bytes; returns how many."""
    rng = np.random.default_rng(7)
    n = 0
    with RecordingWriter(path, RecordingMetadata(source="bench"), flush_interval_s=None
                         ) as writer:
        while path.stat().st_size < target:
            payloads = rng.integers(0, 256, (20_000, 8), np.uint8)
            for row in payloads:
                t = T0 + n * 250_000
                writer.write_can(CanFrame(t, "chassis" if n % 4 else "body", 0x100 + n % 40,
                                          row.tobytes(), source_ts_ns=t - 40_000))
                n += 1
    return n


def best_of(run, repeats: int = 30) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - t0)
    return best


def stock_summary(path: Path) -> None:
    with open(path, "rb") as f:
        make_reader(f).get_summary()


def main() -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "info.mcap"
        frames = write_recording(path)
        size = path.stat().st_size
        info = summarise(path)
        assert info["read_from"] == "summary" and info["messages"] == frames, info
        stock = best_of(lambda: stock_summary(path))
        ours = best_of(lambda: summarise(path))
        scan = best_of(lambda: summarise(path, scan=True), repeats=2)
    ratio = ours / stock
    print(f"{size / 1e6:.1f} MB, {frames} frames, {info['chunks']} chunks")
    print(f"stock get_summary   {stock * 1e3:8.2f} ms")
    print(f"trasse info         {ours * 1e3:8.2f} ms  ({ratio:.2f}× the stock summary read; "
          f"must be < 3)")
    print(f"trasse info --scan  {scan * 1e3:8.2f} ms  (every chunk read)")
    return {"file_mb": size / 1e6, "chunks": info["chunks"], "stock_summary_ms": stock * 1e3,
            "info_ms": ours * 1e3, "ratio": ratio, "scan_ms": scan * 1e3}


if __name__ == "__main__":
    main()
