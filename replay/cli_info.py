"""`trasse info`: what is in a recording, from its summary section, without reading the data.

A closed MCAP file ends with a summary (statistics, channels, chunk indexes, metadata indexes)
that says everything this command prints, so by default only that is read: checked by its CRC,
its chunk indexes checked against the chunk records they point at (one small read each, which
finds a truncated or overwritten file), then printed. The messages themselves are read only
with ``--scan`` (every chunk decompressed and its CRC checked, every message counted) or when
the summary is missing or damaged (a crashed logger's file), and the output says which it did.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import zlib
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from vehicle.errors import TrasseError
from vehicle.input_file import check_input_file
from vehicle.mcap_walk import MCAP_MAGIC as MAGIC

if TYPE_CHECKING:  # mcap and the recording layout load with the first file, not for --help
    from mcap.reader import SeekingReader
    from mcap.summary import Summary

    from vehicle.recording import RecordingMetadata

_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary start, summary offset start, crc
# opcode, length, message start and end time, uncompressed size, CRC, compression length
_CHUNK_HEAD = struct.Struct("<BQQQQII")
#: a closed file whose writer chose not to write a summary: read in full, but not damage
NO_SUMMARY = "the writer wrote no summary section"
NO_STATISTICS = "the summary has no statistics"


def _summary_errors() -> tuple[type[Exception], ...]:
    """What mcap's summary parser raises on damage (struct.error: a record cut short); none
    of their texts reaches the user, who learns that the summary is damaged and what was done.
    A function, so that ``except`` names mcap's error only when one is being handled."""
    from mcap.exceptions import McapError

    return (McapError, ValueError, struct.error, EOFError, AssertionError, KeyError,
            IndexError, UnicodeDecodeError, OSError)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = (
        "By default only the file's summary section is read (instant on any size); a file "
        "without one (a crashed logger's) or with a damaged one is read message by message, "
        "and the output says so. Exit status 1 when a file is damaged.\n\n"
        "examples:\n"
        "  trasse info drive.mcap                # channels, counts, span, metadata\n"
        "  trasse info --scan drive.mcap         # also decompress and CRC-check every chunk\n"
        "  trasse info --json rec/*.mcap         # one JSON object per file")
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE.mcap")
    parser.add_argument("--json", action="store_true", help="print one JSON object per file")
    parser.add_argument("--scan", action="store_true",
                        help="read every message: check every chunk's CRC and count the "
                             "messages instead of trusting the summary")


def read_summary(f: IO[bytes], size: int) -> tuple[SeekingReader | None, str | None]:
    """A reader whose summary is checked, or (None, why the summary cannot be used)."""
    from mcap.reader import make_reader

    tail = _FOOTER.size + len(MAGIC)
    if size < len(MAGIC) + tail:
        return None, "no summary (the file is too short to have a footer)"
    f.seek(size - tail)
    footer = f.read(tail)
    if footer[-len(MAGIC):] != MAGIC or footer[0] != 0x02:
        return None, "no footer (the recording was not closed, or the file is cut short)"
    _op, _ln, summary_start, _offsets, crc = _FOOTER.unpack_from(footer)
    footer_at = size - tail
    if summary_start == 0:
        return None, NO_SUMMARY
    if not len(MAGIC) < summary_start <= footer_at:
        return None, "the footer points outside the file (damaged footer)"
    if crc:
        f.seek(summary_start)
        section = f.read(footer_at - summary_start)
        if zlib.crc32(footer[:_FOOTER.size - 4], zlib.crc32(section)) != crc:
            return None, "the summary section is damaged (CRC mismatch)"
    try:
        f.seek(0)
        reader = make_reader(f)
        summary = reader.get_summary()
    except _summary_errors():
        return None, "the summary section is unreadable (damaged)"
    if summary is None:
        return None, NO_SUMMARY
    if summary.statistics is None:
        return None, NO_STATISTICS
    for ci in summary.chunk_indexes:  # one small read per chunk: truncated or overwritten?
        end = ci.chunk_start_offset + ci.chunk_length
        if ci.chunk_start_offset < len(MAGIC) or end > summary_start:
            return None, (f"the summary indexes a chunk at byte {ci.chunk_start_offset} "
                          "outside the data section (damaged summary or file)")
        if not _chunk_matches(f, ci):
            return None, (f"no chunk where the summary indexes one (byte "
                          f"{ci.chunk_start_offset}): the data section is damaged")
    return reader, None


def _chunk_matches(f: IO[bytes], ci: Any) -> bool:
    """Whether the chunk record the index points at has the index's length, times, sizes and
    compression (its fixed fields: about 50 bytes)."""
    f.seek(ci.chunk_start_offset)
    head = f.read(_CHUNK_HEAD.size + len(ci.compression) + 8)
    if len(head) < _CHUNK_HEAD.size + len(ci.compression) + 8:
        return False
    op, length, start, end, usize, _crc, clen = _CHUNK_HEAD.unpack_from(head)
    at = _CHUNK_HEAD.size
    (records_len,) = struct.unpack_from("<Q", head, at + clen) if clen == len(ci.compression) \
        else (-1,)
    return (op, length, start, end, usize, head[at:at + clen]) == (
        0x06, ci.chunk_length - 9, ci.message_start_time, ci.message_end_time,
        ci.uncompressed_size, ci.compression.encode()) and \
        records_len == ci.compressed_size


def _metadata(reader: SeekingReader | None) -> RecordingMetadata | None:
    from vehicle import layout
    from vehicle.recording import RecordingMetadata

    summary = reader.get_summary() if reader is not None else None
    if summary is None or not summary.metadata_indexes:
        return None
    try:
        for record in reader.iter_metadata():
            if record.name == layout.METADATA_NAME:
                return RecordingMetadata.from_mcap(record.metadata)
    except (*_summary_errors(), TypeError):
        return None
    return None


def _from_summary(summary: Summary) -> tuple[dict[str, Any], int, int, int]:
    """Per-topic counts and spans (chunk-bounded), total, start, end from the summary."""
    stats = summary.statistics  # read_summary returns only summaries that have them
    spans: dict[int, list[int]] = {}
    for ci in summary.chunk_indexes:
        for cid in ci.message_index_offsets:
            span = spans.setdefault(cid, [ci.message_start_time, ci.message_end_time])
            span[0] = min(span[0], ci.message_start_time)
            span[1] = max(span[1], ci.message_end_time)
    channels: dict[str, dict[str, Any]] = {}
    for cid, n in stats.channel_message_counts.items():
        channel = summary.channels.get(cid)
        topic = channel.topic if channel is not None else f"<channel {cid}>"
        start, end = spans.get(cid, (stats.message_start_time, stats.message_end_time))
        _add(channels, topic, n, start, end)
    for channel in summary.channels.values():  # channels without messages are shown too
        if channel.id not in stats.channel_message_counts:
            channels.setdefault(channel.topic, {"messages": 0, "start_ns": 0, "end_ns": 0})
    return channels, stats.message_count, stats.message_start_time, stats.message_end_time


def _add(channels: dict[str, dict[str, Any]], topic: str, n: int, start: int, end: int) -> None:
    c = channels.get(topic)
    if c is None or not c["messages"]:
        channels[topic] = {"messages": n, "start_ns": start, "end_ns": end}
        return
    c["messages"] += n
    c["start_ns"] = min(c["start_ns"], start)
    c["end_ns"] = max(c["end_ns"], end)


def _scan(path: Path, quiet: bool = False) -> tuple[dict[str, Any], int, int, int, list[str],
                                                   RecordingMetadata | None]:
    """Every message counted by walking the records (the tolerant replay reader's walk)."""
    from replay.reader import FileReport, McapFile  # only when the messages must be read
    from vehicle import layout
    from vehicle.progress import progress
    from vehicle.recording import RecordingMetadata

    report = FileReport(str(path))
    mf = McapFile(path, report, use_summary=False)
    with progress(len(mf.chunks), f"scan {path.name}", unit="chunk", quiet=quiet) as bar:
        counts = mf.message_counts(on_chunk=bar.update)
    meta = mf.metadata.get(layout.METADATA_NAME)
    channels: dict[str, dict[str, Any]] = {}
    for cid, (n, first, last) in counts.items():
        channel = mf.channels.get(cid)
        topic = channel.topic if channel is not None else f"<channel {cid}>"
        _add(channels, topic, n, first, last)
    total = sum(c[0] for c in counts.values())
    start = min((c[1] for c in counts.values()), default=0)
    end = max((c[2] for c in counts.values()), default=0)
    try:
        metadata = RecordingMetadata.from_mcap(meta) if meta is not None else None
    except (KeyError, ValueError, TypeError):  # damaged metadata: nothing to show
        metadata = None
    return channels, total, start, end, list(report.problems), metadata


def summarise(path: Path, scan: bool = False, quiet: bool = True) -> dict[str, Any]:
    """Channels with message counts and time span, plus the trasse metadata, of one file;
    ``damaged`` says in one line what is wrong, or None."""
    size = check_input_file(path, "recording (MCAP file)")
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise TrasseError(f"{path}: not an MCAP file (no MCAP magic at the start)")
        reader, why = read_summary(f, size)
        summary = reader.get_summary() if reader is not None else None
        meta = _metadata(reader)
    damaged = None
    problems: list[str] = []
    if summary is not None and not scan:
        channels, total, start, end = _from_summary(summary)
        source = "summary"
    else:
        channels, total, start, end, problems, scanned_meta = _scan(path, quiet)
        source = "scan"
        expected = summary.statistics.message_count if summary and summary.statistics else None
        if expected is not None and expected != total:
            problems.insert(0, f"the summary counts {expected} messages, {total} are readable")
        if why is not None and why not in (NO_SUMMARY, NO_STATISTICS):
            problems.insert(0, why)
        if problems:
            damaged = "; ".join(problems[:3]) + (f"; and {len(problems) - 3} more problems"
                                                 if len(problems) > 3 else "")
        meta = meta or scanned_meta
    chunks = summary.chunk_indexes if summary is not None else []
    return {
        "file": str(path),
        "read_from": source,
        "summary_missing": why,
        "messages": total,
        "start_ns": start,
        "end_ns": end,
        "duration_s": (end - start) / 1e9,
        "chunks": len(chunks) if summary is not None else None,
        "compression": sorted({ci.compression for ci in chunks}) if chunks else [],
        "compressed_bytes": sum(ci.compressed_size for ci in chunks),
        "uncompressed_bytes": sum(ci.uncompressed_size for ci in chunks),
        "attachments": len(summary.attachment_indexes) if summary is not None else None,
        "channels": dict(sorted(channels.items())),
        "metadata": None if meta is None else {
            "source": meta.source, "vehicle_profile_name": meta.vehicle_profile_name,
            "dbc_files": meta.dbc_files, "software_version": meta.software_version,
            "host": meta.host, **meta.extra},
        "damaged": damaged,
    }


def run(args: argparse.Namespace) -> int:
    status = 0
    for path in args.files:
        info = summarise(path, scan=args.scan, quiet=args.quiet)
        if info["damaged"]:
            status = 1
        if args.json:
            print(json.dumps(info))
            continue
        how = ("from its summary (chunks not read: --scan checks them)"
               if info["read_from"] == "summary"
               else f"by reading every message ({info['summary_missing']})"
               if info["summary_missing"] else "by reading every message")
        print(f"{info['file']}: {info['messages']} messages over {info['duration_s']:.3f} s, "
              f"read {how}")
        for topic, c in info["channels"].items():
            span = (c["end_ns"] - c["start_ns"]) / 1e9
            rate = (c["messages"] - 1) / span if span > 0 else 0.0
            print(f"  {topic:<32} {c['messages']:>10}  {rate:9.1f}/s")
        if info["chunks"]:
            ratio = (f", {info['uncompressed_bytes'] / info['compressed_bytes']:.1f}:1"
                     if info["compressed_bytes"] else "")
            print(f"  {info['chunks']} chunks ({'/'.join(info['compression']) or 'none'}"
                  f"{ratio}), {info['attachments']} attachments")
        if info["metadata"]:
            m = info["metadata"]
            dbcs = ", ".join(f"{d['name']} ({d['sha256'][:12]})" for d in m["dbc_files"])
            print(f"  source {m['source']}, profile {m['vehicle_profile_name'] or '-'}, "
                  f"DBC {dbcs or '-'}, trasse {m['software_version']} on {m['host']}")
        if info["damaged"]:
            print(f"trasse info: {info['file']}: damaged: {info['damaged']}", file=sys.stderr)
    return status
