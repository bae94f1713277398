"""Property-based mutation (hypothesis) of real recordings and payloads, through the library
entry points the commands use (a subprocess per example would be too slow; the subprocess
contract is test_hostile_cli's).

Properties: whatever the bytes, the readers never raise (damage is reported and counted),
``info`` and ``recover`` raise nothing but a one-line :class:`TrasseError`, the payload
decoders raise nothing but :class:`UndecodablePayload`, and no input is ever modified.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import corpus
import pytest
from google.protobuf.message import DecodeError
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from logger.recover import recover
from matcher.online.inputs import MeasurementDecoder
from matcher.online.source import iter_recording
from replay.cli_info import summarise
from replay.reader import ReplayReport, iter_column_batches, iter_messages
from vehicle import layout
from vehicle.errors import TrasseError
from vehicle.profile import load_profile
from vehicle.recording import decode_fix_message
from vehicle.records import CanFrame, GnssFix

# derandomized: the same examples on every run, so CI is reproducible (a failure prints the
# example); sized so the module takes about 15 s of one core
_CHECKS = [HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
           HealthCheck.data_too_large]
SETTINGS = settings(max_examples=40, deadline=None, derandomize=True,
                    suppress_health_check=_CHECKS)
PAYLOAD_SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                            suppress_health_check=_CHECKS)


@pytest.fixture(scope="module")
def small_recording(tmp_path_factory) -> bytes:
    """A real recording (CAN, NMEA, fixes, truth) cut to 6 s, in 4 KiB chunks: many chunks
    and chunk boundaries for the mutations to hit, quick to read."""
    root = tmp_path_factory.mktemp("mutation")
    drive, town = root / "drive.mcap", root / "town.osm"
    corpus.simulate(drive, town, duration_s=6)
    small = root / "small.mcap"
    corpus.rechunk(drive, small, chunk_size=4 * 1024)
    return small.read_bytes()


def _mutations(size: int) -> st.SearchStrategy:
    """A list of edits: flip a byte, overwrite a run, or cut the file."""
    at = st.integers(0, size - 1)
    flip = st.tuples(st.just("flip"), at, st.integers(1, 255))
    overwrite = st.tuples(st.just("overwrite"), at, st.binary(min_size=1, max_size=64))
    cut = st.tuples(st.just("cut"), at, st.just(0))
    return st.lists(st.one_of(flip, flip, overwrite, cut), min_size=1, max_size=6)


def _apply(data: bytes, edits: list[tuple]) -> bytes:
    b = bytearray(data)
    for kind, at, arg in edits:
        if at >= len(b):
            continue
        if kind == "flip":
            b[at] ^= arg
        elif kind == "overwrite":
            b[at:at + len(arg)] = arg
        else:
            del b[at:]
    return bytes(b)


def _write(tmp: Path, data: bytes) -> tuple[Path, str]:
    path = tmp / "mutated.mcap"
    path.write_bytes(data)
    return path, hashlib.sha256(data).hexdigest()


def test_mutated_recordings_never_break_the_readers(small_recording, tmp_path):
    profile = load_profile(None)

    @SETTINGS
    @given(edits=_mutations(len(small_recording)))
    def check(edits):
        path, digest = _write(tmp_path, _apply(small_recording, edits))
        report = ReplayReport()
        n = sum(1 for _ in iter_messages(path, report=report))
        assert n == report.messages
        columns = ReplayReport()
        m = sum(len(b.timed()) for b in iter_column_batches(path, report=columns))
        assert m == columns.messages == n  # both reader paths agree on what was readable
        # the matcher's decoding of whatever was readable: measurements, never an exception
        decoder = MeasurementDecoder(profile)
        for batch in iter_recording(path, ReplayReport()).batches():
            decoder.decode_runs(batch)
        assert hashlib.sha256(path.read_bytes()).hexdigest() == digest

    check()


def test_mutated_recordings_give_info_and_recover_one_line_errors(small_recording, tmp_path):
    @SETTINGS
    @given(edits=_mutations(len(small_recording)), scan=st.booleans())
    def check(edits, scan):
        path, digest = _write(tmp_path, _apply(small_recording, edits))
        try:
            info = summarise(path, scan=scan)
            assert info["messages"] >= 0
            if info["damaged"]:
                assert "\n" not in info["damaged"] and "unpack" not in info["damaged"]
        except TrasseError as exc:
            assert "\n" not in str(exc) and "unpack" not in str(exc)
        out = tmp_path / "recovered.mcap"
        try:
            report = recover(path, out)
        except TrasseError as exc:
            assert "\n" not in str(exc)
        else:
            text = report.describe()
            assert "unpack requires" not in text
            if report.lost_messages or report.damaged_chunks:
                assert "nothing was lost" not in text
            # what recover wrote is a complete file that its own reader plays in full
            r = ReplayReport()
            assert sum(1 for _ in iter_messages(out, report=r)) == report.messages
            assert not r.damaged, r.summary()
        assert hashlib.sha256(path.read_bytes()).hexdigest() == digest

    check()


# --------------------------------------------------------------------------- payloads

_json = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats(allow_nan=True)
    | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4)
    | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=12)
_FIX_KEYS = ["latitude", "longitude", "frame_id", "gnss", "altitude", "timestamp"]
_GNSS_KEYS = list(layout._GNSS_TYPES)
_fix_like = st.fixed_dictionaries(
    {"latitude": _json | st.floats(-90, 90), "longitude": _json | st.floats(-180, 180)},
    optional={"frame_id": _json, "gnss": st.dictionaries(st.sampled_from(_GNSS_KEYS), _json)
              | _json})


@PAYLOAD_SETTINGS
@given(payload=st.binary(max_size=64))
def test_can_payload_decoder_raises_only_undecodable(payload):
    try:
        fast = layout.decode_can_frame(payload, 1, "c")
    except layout.UndecodablePayload:
        with pytest.raises(DecodeError):  # the protobuf library refuses it too
            layout.can_frame_message_class().FromString(payload)
        return
    assert isinstance(fast, CanFrame)
    msg = layout.can_frame_message_class().FromString(payload)  # and reads the same fields
    assert (fast.arbitration_id, fast.data, fast.length, fast.source_ts_ns or 0) == (
        msg.id, msg.data, msg.dlc, msg.source_time_ns)


@PAYLOAD_SETTINGS
@given(obj=_json | _fix_like)
def test_fix_decoder_gives_a_fix_of_numbers_or_refuses(obj):
    try:
        data = json.dumps(obj).encode()
    except (ValueError, TypeError):
        return
    try:
        fix = decode_fix_message(data, 5)
    except layout.UndecodablePayload:
        return
    assert isinstance(fix, GnssFix)
    assert math.isfinite(fix.lat) and math.isfinite(fix.lon)
    assert isinstance(fix.port, str)
    for name in ("hdop", "speed_mps", "course_deg", "altitude_m", "correction_age_s"):
        value = getattr(fix, name)
        assert value is None or (isinstance(value, (int, float)) and not isinstance(value, bool))


@PAYLOAD_SETTINGS
@given(kind=st.sampled_from(["diagnostic", "truth_pose", "match", "nmea"]), obj=_json)
def test_record_decoders_raise_only_undecodable(kind, obj):
    decode = {"diagnostic": layout.diagnostic_from_json,
              "truth_pose": layout.truth_pose_from_json, "match": layout.match_from_json,
              "nmea": lambda o, t: layout.nmea_from_json(o, t, "p")}[kind]
    try:
        record = decode(obj, 5)
    except layout.UndecodablePayload:
        return
    assert type(record).__module__ == "vehicle.records"  # a record, built from a valid object
