"""The hostile-input corpus: damaged, foreign and non-file inputs built from real files.

Every damaged recording starts from a real trasse recording (the simulator's) and is cut,
bit-flipped or overwritten; foreign recordings are written with the stock ``mcap`` writer, as
another tool would write them. Nothing here is mocked: the commands under test open these
paths as a user's files.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import subprocess
import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from vehicle import layout

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable

#: a profile that is valid TOML only as bytes: Latin-1 "ä" is not UTF-8
NON_UTF8_TOML = b'name = "K\xe4fer"\n[geometry]\nwheelbase_m = 2.6\n'


def simulate(out: Path, town: Path, duration_s: int = 30) -> None:
    """A real trasse recording (raw CAN, NMEA, fixes, truth) and the town it was driven in."""
    subprocess.run([PY, "-m", "trasse", "simulate", "--duration", str(duration_s), "-o",
                    str(out), "--write-town", str(town)], cwd=REPO, check=True,
                   capture_output=True, timeout=120)


def rechunk(source: Path, out: Path, chunk_size: int = 32 * 1024) -> None:
    """The same recording (schemas, channels, messages, metadata) in small chunks, so that
    damage to one chunk leaves others to read, as in a long drive."""
    with open(source, "rb") as f, open(out, "wb") as g:
        reader = make_reader(f)
        header = reader.get_header()
        w = Writer(g, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start(profile=header.profile, library=header.library)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding,
                                                       schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding,
                    schemas.get(channel.schema_id, 0), dict(channel.metadata))
            w.add_message(channels[channel.id], log_time=message.log_time, data=message.data,
                          publish_time=message.publish_time, sequence=message.sequence)
        for meta in reader.iter_metadata():
            w.add_metadata(meta.name, dict(meta.metadata))
        w.finish()


def chunk_offsets(path: Path) -> list[tuple[int, int]]:
    """(start offset, length) of every chunk, from the summary of a good file."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return [(ci.chunk_start_offset, ci.chunk_length) for ci in summary.chunk_indexes]


def flip_bit(data: bytes, at: int, bit: int = 3) -> bytes:
    b = bytearray(data)
    b[at] ^= 1 << bit
    return bytes(b)


def write_foreign(path: Path) -> None:
    """A valid MCAP from the stock writer with topics and encodings trasse has never seen."""
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="someone else")
        sid = w.register_schema("std_msgs/String", "ros2msg", b"string data")
        cid = w.register_channel("/chatter", "cdr", sid)
        jid = w.register_channel("/weather", "json", 0)
        for i in range(200):
            t = 1_600_000_000_000_000_000 + i * 10_000_000
            w.add_message(cid, log_time=t, data=b"\x00\x01\x00\x00hello" + bytes([i % 256]),
                          publish_time=t)
            w.add_message(jid, log_time=t + 1, data=json.dumps({"t": i}).encode(),
                          publish_time=t)
        w.add_metadata("robot", {"name": "r2"})
        w.finish()


#: garbage payloads per trasse topic: not protobuf, not JSON, JSON of the wrong shape
GARBAGE_PAYLOADS: dict[str, tuple[str, list[bytes]]] = {
    "/can/chassis/raw": ("protobuf", [b"\xff\xff\xff\xff", b"\x0a\x05ab", b"\x22\x10xx",
                                      b"\x08\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff\x01"]),
    "/gnss/gps/fix": ("json", [b"[1, 2]", b"not json", b'{"latitude": "north"}',
                               b'{"latitude": 1, "longitude": 2, "gnss": []}',
                               b'{"latitude": 1, "longitude": 2, "gnss": {"quality": 99}}',
                               b"null", b'"text"', b'{"latitude": [], "longitude": {}}']),
    "/nmea/gps/raw": ("json", [b"[]", b'{"text": 5}', b"\xc3\x28"]),
    "/vehicle/imu/signals": ("json", [b'{"signals": [1]}', b'{"signals": {"yaw_rate_dps": "x"}}',
                                      b"[]", b"7"]),
    "/diagnostics": ("json", [b"[]", b'{"source": 1}', b"{}"]),
    "/truth/pose": ("json", [b'{"lat": 1}', b"[]", b'{"t_ns": 1, "bogus": 2}']),
    "/match/position": ("json", [b"{}", b"[[]]"]),
    "/can/chassis/signals": ("json", [b"[]", b'{"signals": 3}']),
}


def write_garbage_on_trasse_topics(path: Path, good_fixes: int = 40) -> int:
    """A valid MCAP whose trasse topics carry garbage between good messages; returns how many
    garbage messages it holds. Good CAN frames and fixes surround them, so a reader that stops
    at the first bad payload loses the good ones after it."""
    from vehicle.records import CanFrame, FixQuality, GnssFix

    t0 = 1_700_000_000_000_000_000
    bad = 0
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile=layout.PROFILE, library="hostile corpus")
        can_sid = w.register_schema(layout.CAN_FRAME_SCHEMA_NAME, "protobuf",
                                    layout.can_frame_schema_data())
        ids = {}
        for topic, (encoding, _payloads) in GARBAGE_PAYLOADS.items():
            kind = layout.topic_kind(topic)
            if encoding == "protobuf":
                sid = can_sid
            else:
                name = layout.SCHEMA_OF_KIND[kind]
                sid = w.register_schema(name, "jsonschema", layout.json_schema_data(name))
            ids[topic] = w.register_channel(topic, encoding, sid, {})
        t = t0
        for i in range(good_fixes):
            frame = CanFrame(t, "chassis", 0x100 + i, bytes([i]) * 8)
            w.add_message(ids["/can/chassis/raw"], log_time=t, publish_time=t,
                          data=layout.encode_can_frame(frame))
            fix = GnssFix(t + 1, "gps", 48.0 + i * 1e-5, 9.0, FixQuality.GPS, hdop=1.0,
                          speed_mps=10.0, course_deg=90.0)
            w.add_message(ids["/gnss/gps/fix"], log_time=t + 1, publish_time=t + 1,
                          data=layout.encode_json(layout.fix_to_json(fix)))
            for topic, (_enc, payloads) in GARBAGE_PAYLOADS.items():
                w.add_message(ids[topic], log_time=t + 2, publish_time=t + 2,
                              data=payloads[i % len(payloads)])
                bad += 1
            t += 100_000_000
        w.finish()
    return bad


def build(root: Path, good: Path, town: Path) -> dict[str, Path]:
    """The corpus under ``root``: name -> path (files, a directory, a FIFO, /dev/null...)."""
    root.mkdir(parents=True, exist_ok=True)
    data = good.read_bytes()
    chunks = chunk_offsets(good)
    out: dict[str, Path] = {}

    def put(name: str, content: bytes) -> Path:
        p = root / name
        p.write_bytes(content)
        out[name] = p
        return p

    mid_offset, mid_len = chunks[len(chunks) // 2]
    # about half: inside the middle chunk (a cut between chunks, in a message index, is
    # another case, and where len // 2 falls depends on the topics the drive has)
    put("truncated_half.mcap", data[: mid_offset + mid_len // 2])
    put("truncated_tail.mcap", data[: len(data) - 100])
    put("truncated_header.mcap", data[:20])
    put("magic_only.mcap", data[:8])
    put("flipped_chunk.mcap", flip_bit(data, mid_offset + mid_len // 2))
    put("flipped_chunk_header.mcap", flip_bit(data, mid_offset + 12, 6))
    put("flipped_summary.mcap", flip_bit(data, len(data) - 60))
    put("zeroed_chunk.mcap", data[:mid_offset + 40] + bytes(mid_len - 40)
        + data[mid_offset + mid_len:])
    put("flipped_magic.mcap", flip_bit(data, 2))
    put("empty.mcap", b"")
    put("random.mcap", os.urandom(4096))
    put("text.mcap", b"hello, this is not an MCAP file\n" * 10)
    # a footer that points the summary past the end of the file
    footer_at = len(data) - 8 - 29
    bad_footer = bytearray(data)
    struct.pack_into("<Q", bad_footer, footer_at + 9, len(data) * 4)
    put("bad_footer.mcap", bytes(bad_footer))
    write_foreign(root / "foreign.mcap")
    out["foreign.mcap"] = root / "foreign.mcap"
    write_garbage_on_trasse_topics(root / "garbage_topics.mcap")
    out["garbage_topics.mcap"] = root / "garbage_topics.mcap"
    directory = root / "a_directory.mcap"
    directory.mkdir(exist_ok=True)
    out["directory"] = directory
    out["missing"] = root / "no_such_file.mcap"
    fifo = root / "fifo.mcap"
    if not fifo.exists():
        os.mkfifo(fifo)
    out["fifo"] = fifo
    fifo_map = root / "fifo_map.osm"
    if not fifo_map.exists():
        os.mkfifo(fifo_map)
    out["fifo_map.osm"] = fifo_map
    out["dev_null"] = Path("/dev/null")
    # configuration and maps
    put("non_utf8_profile.toml", NON_UTF8_TOML)
    put("non_utf8_daemon.toml", b"[recording]\ndirectory = \"/tmp/tr\xe4sse\"\n")
    put("garbage_profile.toml", b"[[[ not toml\n")
    put("garbage_map.osm", b"<osm><node id='1' lat='x'/><way id=\x00\x01 garbage")
    put("random_map.osm.pbf", os.urandom(2048))
    put("empty_map.osm", b"")
    put("binary_map.osm.gz", os.urandom(512))
    # import sources
    put("empty.blf", b"")
    put("empty.asc", b"")
    put("empty.trc", b"")
    put("garbage.blf", os.urandom(3000))
    put("garbage.asc", b"\x00\x01 this is no ASC at all\n" * 20)
    put("garbage.trc", b"??? not a trace ???\n" * 20)
    put("garbage.log", b"not a candump line\n" * 5)
    put("garbage.nmea", b"$GPXXX,garbage*00\n\xff\xfe\n" * 5)
    put("garbage.gvsl", b"\x00garbage genivi\n" * 5)
    put("empty.nmea", b"")
    put("good_town.osm", town.read_bytes())
    return out


def daemon_configs(files: dict[str, Path]) -> dict[str, bytes]:
    """Daemon configurations: name -> TOML bytes (a garbage map, a map that is a directory,
    a profile that is not UTF-8, a config that is not UTF-8, and a good one to compare)."""
    base = '[recording]\noutput = "rec"\n{profile}[sources]\nnmea = ["/dev/ttyUSB0"]\n'

    def config(matcher_map: Path | None = None, profile: Path | None = None) -> bytes:
        text = base.format(profile=f'profile = "{profile}"\n' if profile else "")
        if matcher_map is not None:
            text += f'[matcher]\nenabled = true\nmap = "{matcher_map}"\n'
        return text.encode()

    return {
        "daemon_good.toml": config(files["town.osm"]),
        "daemon_garbage_map.toml": config(files["garbage_map.osm"]),
        "daemon_random_pbf_map.toml": config(files["random_map.osm.pbf"]),
        "daemon_empty_map.toml": config(files["empty_map.osm"]),
        "daemon_non_utf8_profile.toml": config(profile=files["non_utf8_profile.toml"]),
        "daemon_non_utf8.toml": NON_UTF8_TOML.replace(b"[geometry]", b"[recording]"),
    }


def snapshot(paths: list[Path]) -> dict[Path, str]:
    """SHA-256 of every regular file under ``paths`` (inputs, configs, earlier outputs)."""
    out = {}
    for root in paths:
        for p in [root] if root.is_file() else sorted(root.rglob("*")):
            if p.is_file() and not p.is_symlink():
                out[p] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out
