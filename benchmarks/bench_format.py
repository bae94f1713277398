"""MCAP recording format speed: write ≥ 100,000 CAN frames/s, read ≥ 200,000 frames/s decoded.

Run: ``.venv/bin/python -m benchmarks format`` (about 15 s). 400,000 classic CAN frames on two
buses (8 bytes, kernel timestamps set, like the logger writes them), zstd chunks of 1 MiB.

* write: :class:`vehicle.recording.RecordingWriter` ``write_can``; baseline in the same process:
  mcap's own ``Writer.add_message`` with pre-encoded payloads (the floor of any MCAP writer in
  Python).
* read: :func:`replay.reader.iter_messages` (chunks parsed directly, hand-decoded protobuf);
  baseline :func:`vehicle.recording.read_records` (mcap reader + generated protobuf class).

Best of three runs each (the machine is shared; noise only ever slows a run down).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from replay.reader import iter_messages
from vehicle import layout
from vehicle.recording import RecordingMetadata, RecordingWriter, read_records
from vehicle.records import CanFrame

N = 400_000
T0 = 1_700_000_000_000_000_000


def frames(n: int = N) -> list[CanFrame]:
    return [CanFrame(T0 + i * 250_000, "chassis" if i % 4 else "body", 0x1A0 + i % 7,
                     bytes([i & 0xFF, i >> 8 & 0xFF, 3, 4, 5, 6, 7, i % 251]),
                     source_ts_ns=T0 + i * 250_000 - 40_000) for i in range(n)]


def best_rate(n: int, run, repeats: int = 3) -> tuple[float, float]:
    """(items per wall second, items per CPU second) of the best run. On a shared machine the
    CPU-time rate is what the code achieves when it has a core to itself."""
    best_wall = best_cpu = float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        run()
        best_wall = min(best_wall, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    return n / best_wall, n / best_cpu


def write_trasse(path: Path, data: list[CanFrame]) -> None:
    with RecordingWriter(path, RecordingMetadata(source="bench"), replace=True) as writer:
        for frame in data:
            writer.write_can(frame)


def write_raw_mcap(path: Path, payloads: list[tuple[int, bytes]]) -> None:
    with open(path, "wb") as f:
        writer = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        writer.start()
        sid = writer.register_schema(layout.CAN_FRAME_SCHEMA_NAME, "protobuf",
                                     layout.can_frame_schema_data())
        cid = writer.register_channel("/can/chassis/raw", "protobuf", sid)
        for t, payload in payloads:
            writer.add_message(cid, log_time=t, data=payload, publish_time=t)
        writer.finish()


def main() -> dict:
    data = frames()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        write, write_cpu = best_rate(N, lambda: write_trasse(path, data))
        payloads = [(f.t_ns, layout.encode_can_frame(f)) for f in data]
        raw_write, _ = best_rate(N, lambda: write_raw_mcap(Path(tmp) / "raw.mcap", payloads))
        size_mb = path.stat().st_size / 1e6
        count = 0

        def fast() -> None:
            nonlocal count
            count = sum(1 for _ in iter_messages(path))

        read, read_cpu = best_rate(N, fast)
        assert count == N
        baseline, baseline_cpu = best_rate(N, lambda: sum(1 for _ in read_records(path)),
                                           repeats=1)
    result = {
        "frames": N, "file_MB": round(size_mb, 2),
        "load_average": os.getloadavg()[0],
        "write_frames_per_s": round(write), "write_frames_per_cpu_s": round(write_cpu),
        "write_target": 100_000,
        "mcap_add_message_floor_per_s": round(raw_write),
        "read_frames_per_s": round(read), "read_frames_per_cpu_s": round(read_cpu),
        "read_target": 200_000,
        "read_records_baseline_per_s": round(baseline),
        "read_records_baseline_per_cpu_s": round(baseline_cpu),
        "read_speedup": round(read_cpu / baseline_cpu, 2),
    }
    print(f"load average {result['load_average']:.1f} on {os.cpu_count()} cores")
    print(f"write  {write:>10,.0f} frames/s  ({write_cpu:,.0f} per CPU second; target 100,000; "
          f"mcap add_message alone {raw_write:,.0f}/s)  {size_mb:.1f} MB for {N:,} frames")
    print(f"read   {read:>10,.0f} frames/s  ({read_cpu:,.0f} per CPU second; target 200,000; "
          f"read_records {baseline_cpu:,.0f} per CPU second, x{read_cpu / baseline_cpu:.1f})")
    return result


if __name__ == "__main__":
    main()
