"""Small real MCAP recordings for the replay tests, written with the project's writer."""

from __future__ import annotations

from pathlib import Path

from vehicle import layout
from vehicle.recording import RecordingMetadata, RecordingWriter
from vehicle.records import CanFrame, FixQuality, GnssFix, NmeaSentence

T0 = 1_700_000_000_000_000_000


def can_frames(n: int, t0: int = T0, step_ns: int = 1_000_000, bus: str = "chassis",
               ident: int = 0x1A0) -> list[CanFrame]:
    return [CanFrame(t0 + i * step_ns, bus, ident + i % 3, bytes([i & 0xFF, i >> 8 & 0xFF]) +
                     bytes(6), source_ts_ns=t0 + i * step_ns - 500) for i in range(n)]


def write_recording(path: Path, records, chunk_size: int = 1 << 20) -> Path:
    with RecordingWriter(path, RecordingMetadata(source="test"), chunk_size=chunk_size,
                         flush_interval_s=None) as writer:
        for record in records:
            writer.write(record)
    return path


def write_unchunked(path: Path, frames: list[CanFrame]) -> Path:
    """Raw CAN in an MCAP file without chunks or index (the stock writer, unchunked), as
    other tools may write it: readers must not rely on chunk indexes."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        writer = Writer(f, use_chunking=False)
        writer.start()
        sid = writer.register_schema(layout.CAN_FRAME_SCHEMA_NAME, "protobuf",
                                     layout.can_frame_schema_data())
        cid = writer.register_channel("/can/chassis/raw", "protobuf", sid, {"bus": "chassis"})
        for frame in frames:
            writer.add_message(cid, log_time=frame.t_ns, data=layout.encode_can_frame(frame),
                               publish_time=frame.t_ns)
        writer.finish()
    return path


def drive_records(n_can: int = 300) -> list[object]:
    """CAN at 1 kHz plus NMEA and fixes at 10 Hz, interleaved in host-time order."""
    records: list[object] = list(can_frames(n_can))
    for k in range(n_can // 100):
        t = T0 + k * 100_000_000 + 50_000
        records.append(NmeaSentence(t, "/dev/ttyUSB0", f"$GPGGA,{k:06d}.00,,,,,0,,,,,,,,*66"))
        records.append(GnssFix(t + 1, "/dev/ttyUSB0", 48.0 + k * 1e-5, 9.0, FixQuality.DGPS,
                               satellites=9, hdop=0.8))
    records.sort(key=lambda r: r.t_ns)
    return records
