"""The matcher's batch input path gives exactly the per-record measurement stream.

A simulated drive through the synthetic town (bench profile: front-wheel pulses with 10-bit
counters that wrap every 20 m, reversing into a parking space) is written to a real MCAP file
with damaged and foreign frames injected; the per-record path (``iter_recording`` +
``MeasurementDecoder.decode``) and the batch path (``.batches()`` +
``MeasurementDecoder.decode_batch``) must agree value for value, to the last bit of every
float, with the same diagnostics at the same places and the same odometer state afterwards.
"""

from __future__ import annotations

import itertools
import math
import random
import struct
from dataclasses import fields, replace
from pathlib import Path

import pytest
from test_feed_run import _steps

from matcher.online.inputs import MeasurementDecoder, split_runs
from matcher.online.pipeline import match_records
from matcher.online.source import iter_recording
from matcher.roadmap import load_map
from replay.importers import import_log
from vehicle.can_columns import ColumnBatch
from vehicle.profile import load_profile
from vehicle.recording import RecordingWriter
from vehicle.records import CanFrame, Diagnostic
from vehicle.simulator.simulate import simulate
from vehicle.town import write_town

REPO = Path(__file__).resolve().parents[2]
PULSES, YAW, SPEED = 0x1A0, 0x1B0, 0x1C0


def _bits(value: object) -> object:
    """Floats by their bits (so 0.0 != -0.0 and a last-bit difference fails), else as is."""
    if isinstance(value, float):
        return ("float", struct.pack("<d", value))
    return (type(value).__name__, value)


def _key(m: object) -> tuple:
    return (type(m).__name__, *(_bits(getattr(m, f.name)) for f in fields(m)))


def _decode_each(decoder: MeasurementDecoder, records) -> list[object]:
    """The reference: record by record, diagnostics in stream order."""
    out: list[object] = []
    for record in records:
        out.extend(decoder.decode(record))
        out.extend(decoder.diagnostics)
        decoder.diagnostics.clear()
    return out


def _per_record(path, profile) -> tuple[list[object], MeasurementDecoder]:
    decoder = MeasurementDecoder(profile)
    return _decode_each(decoder, iter_recording(path)), decoder


def _batched(path, profile) -> tuple[list[object], MeasurementDecoder, int]:
    decoder = MeasurementDecoder(profile)
    out: list[object] = []
    n = 0
    for batch in iter_recording(path).batches():
        out.extend(decoder.decode_batch(batch))
        n += 1
    return out, decoder, n


def _assert_same_stream(reference: list[object], got: list[object]) -> None:
    assert len(got) == len(reference)
    for k, (a, b) in enumerate(zip(reference, got, strict=True)):
        assert _key(a) == _key(b), f"measurement {k}: {a} != {b}"


def _assert_same_state(a: MeasurementDecoder, b: MeasurementDecoder) -> None:
    oa, ob = a._odometer, b._odometer
    if oa is None:
        return
    assert oa.unwrapper.totals == ob.unwrapper.totals
    assert oa.unwrapper.ambiguous == ob.unwrapper.ambiguous
    assert (oa._last_t, oa._last_motion_t) == (ob._last_t, ob._last_motion_t)
    assert list(oa._window) == list(ob._window) and oa._window_sum == ob._window_sum
    sa, sb = oa._settler, ob._settler
    assert (sa.settled, sa.total_s, sa.total_phi, list(sa.provisional)) == \
        (sb.settled, sb.total_s, sb.total_phi, list(sb.provisional))


def _damaged(frames: list[CanFrame]) -> list[CanFrame]:
    """The drive's frames with every kind of trouble a real bus log has, at known places."""
    pulses = [k for k, f in enumerate(frames) if f.arbitration_id == PULSES]
    yaws = [k for k, f in enumerate(frames) if f.arbitration_id == YAW]
    speeds = [k for k, f in enumerate(frames) if f.arbitration_id == SPEED]
    out = list(frames)
    bad = {
        pulses[100]: replace(frames[pulses[100]], data=frames[pulses[100]].data[:5]),  # short
        yaws[200]: replace(frames[yaws[200]], data=bytes([frames[yaws[200]].data[0] ^ 0x5A])
                           + frames[yaws[200]].data[1:]),  # bad checksum
        speeds[300]: replace(frames[speeds[300]], is_error_frame=True),
        pulses[400]: replace(frames[pulses[400]], is_remote=True, data=b"", dlc=8),
    }
    for k, frame in bad.items():
        out[k] = frame
    # 60 lost pulse frames in motion: the counters jump by more than half their range
    lost = set(pulses[2000:2060])
    out = [f for k, f in enumerate(out) if k not in lost]
    t = frames[pulses[500]].t_ns + 1
    out += [
        CanFrame(t, "chassis", 0x555, bytes(8)),  # an id the profile does not map
        CanFrame(t + 1, "chassis", PULSES, bytes(8), is_extended=True),  # extended: not ours
        replace(frames[yaws[600]], bus="body", t_ns=frames[yaws[600]].t_ns + 3),  # other bus
        replace(frames[yaws[700]], data=frames[yaws[700]].data + b"\x00" * 4),  # too long: ok
    ]
    out.sort(key=lambda f: f.t_ns)
    return out


def _write(path, sim, frames, chunk_size):
    records = sorted([*frames, *sim.fixes, *sim.nmea], key=lambda r: r.t_ns)
    with RecordingWriter(path, sim.metadata(), chunk_size=chunk_size,
                         flush_interval_s=None) as writer:
        for record in records:
            writer.write(record)
    return path


@pytest.fixture(scope="module")
def town(tmp_path_factory):
    return load_map(write_town(tmp_path_factory.mktemp("town") / "town.osm"))


@pytest.fixture(scope="module")
def parking_drive(town, tmp_path_factory):
    sim = simulate(town, "parking", seed=0)  # ends reversing into the space
    frames = _damaged(sim.can_frames)
    folder = tmp_path_factory.mktemp("drive")
    small = _write(folder / "small_chunks.mcap", sim, frames, chunk_size=20_000)
    big = _write(folder / "one_chunk.mcap", sim, frames, chunk_size=1 << 24)
    return sim, small, big


def test_the_drive_has_what_the_test_is_about(parking_drive):
    sim, small, _big = parking_drive
    reference, decoder = _per_record(small, sim.profile)
    diags = [m for m in reference if isinstance(m, Diagnostic)]
    reasons = sorted(d.message.split(": ", 1)[1].split(" ")[0] for d in diags)
    assert reasons == ["5", "checksum", "error", "error"]  # short, checksum, error, remote
    assert decoder._odometer.unwrapper.ambiguous >= 1
    front_left = [int.from_bytes(f.data[2:4], "little") & 0x3FF for f in sim.can_frames
                  if f.arbitration_id == PULSES]
    assert any(b < a for a, b in itertools.pairwise(front_left)), "no wrap"
    assert any(m.ds_m < 0 for m in reference if type(m).__name__ == "OdometryStep")


@pytest.mark.parametrize("which", ["small", "big"])
def test_batch_path_is_the_per_record_path_bit_for_bit(parking_drive, which):
    sim, small, big = parking_drive
    path = small if which == "small" else big
    reference, ref_decoder = _per_record(path, sim.profile)
    got, decoder, n_batches = _batched(path, sim.profile)
    assert n_batches > 20 if which == "small" else n_batches == 1
    _assert_same_stream(reference, got)
    _assert_same_state(ref_decoder, decoder)
    assert not decoder.diagnostics  # they came in the stream, at their places


def test_written_out_of_time_order(parking_drive, tmp_path):
    """Chunks whose messages are not in time order (a logger with several writer threads):
    both paths play them in host-time order."""
    sim, _small, _big = parking_drive
    records = sorted([*sim.can_frames[:20_000], *sim.fixes[:100]], key=lambda r: r.t_ns)
    rng = random.Random(3)
    for k in range(0, len(records) - 8, 8):  # shuffle within runs of 8 (about 50 ms)
        run = records[k:k + 8]
        rng.shuffle(run)
        records[k:k + 8] = run
    path = tmp_path / "shuffled.mcap"
    with RecordingWriter(path, sim.metadata(), chunk_size=50_000,
                         flush_interval_s=None) as writer:
        for record in records:
            writer.write(record)
    reference, _ = _per_record(path, sim.profile)
    got, _, _ = _batched(path, sim.profile)
    _assert_same_stream(reference, got)


def test_records_and_batches_mix_on_one_decoder(parking_drive):
    """Live use decodes record by record, a file in batches: the state carries over."""
    sim, small, _big = parking_drive
    reference, _ = _per_record(small, sim.profile)
    records = list(iter_recording(small))
    decoder = MeasurementDecoder(sim.profile)
    got: list[object] = []
    cut = [0, 777, 5_000, 5_001, 13_000, 30_000, len(records)]
    for k, (lo, hi) in enumerate(itertools.pairwise(cut)):
        if k % 2:
            got.extend(decoder.decode_batch(records[lo:hi]))  # plain records as one batch
        else:
            got.extend(_decode_each(decoder, records[lo:hi]))
    _assert_same_stream(reference, got)


def test_frames_left_as_records_keep_their_place(parking_drive):
    """A batch whose CAN frames are records (merged files, odd payloads) decodes in order."""
    sim, small, _big = parking_drive
    records = list(iter_recording(small))[:3000]
    expected = _decode_each(MeasurementDecoder(sim.profile), records)
    assert any(isinstance(m, Diagnostic) for m in expected[len(expected) // 3:])
    batch = ColumnBatch.from_records(records[1000:])
    batch.others.append((-1, (records[999].t_ns, "/can/chassis/raw", records[999])))
    decoder = MeasurementDecoder(sim.profile)
    got = _decode_each(decoder, records[:999]) + decoder.decode_batch(batch)
    _assert_same_stream(expected, got)


def test_no_profile_passes_fixes_only(parking_drive):
    _sim, small, _big = parking_drive
    reference, _ = _per_record(small, None)
    got, _, _ = _batched(small, None)
    assert reference and all(type(m).__name__ == "GnssFix" for m in reference)
    _assert_same_stream(reference, got)


def test_without_speeds_only_the_speed_samples_are_missing(parking_drive):
    """``speeds=False`` (the matcher pipeline's) drops the vehicle-speed samples on both
    paths and nothing else: same other measurements, same odometer state."""
    sim, small, _big = parking_drive
    reference, ref_decoder = _per_record(small, sim.profile)
    kept = [m for m in reference if type(m).__name__ != "SpeedSample"]
    assert len(reference) - len(kept) > 1000
    decoder = MeasurementDecoder(sim.profile, speeds=False)
    _assert_same_stream(kept, _decode_each(decoder, iter_recording(small)))
    _assert_same_state(ref_decoder, decoder)
    decoder = MeasurementDecoder(sim.profile, speeds=False)
    got = [m for batch in iter_recording(small).batches() for m in decoder.decode_batch(batch)]
    _assert_same_stream(kept, got)
    _assert_same_state(ref_decoder, decoder)


@pytest.mark.shared
def test_vw_mqb_rear_pulses_and_signed_yaw(town, tmp_path, shared_data):
    profile = load_profile(REPO / "vehicle/profiles/vw_mqb.toml")
    sim = simulate(town, "city", seed=2, duration_s=40, profile=profile)
    path = _write(tmp_path / "vw.mcap", sim, _every_fifth_broken(sim.can_frames), 30_000)
    reference, ref_decoder = _per_record(path, profile)
    got, decoder, _ = _batched(path, profile)
    assert sum(isinstance(m, Diagnostic) for m in reference) >= 7  # the short frames
    assert any(type(m).__name__ == "YawRateSample" and m.rate_rad_s < 0 for m in reference)
    _assert_same_stream(reference, got)
    _assert_same_state(ref_decoder, decoder)


@pytest.mark.shared
@pytest.mark.slow
def test_toyota_wheel_speeds_of_comma2k19(shared_data, tmp_path):
    out = tmp_path / "rav4.mcap"
    import_log("comma2k19", shared_data / "comma2k19/rav4_2018-08-02_segment40", out)
    profile = load_profile(REPO / "vehicle/profiles/toyota_rav4.toml")
    reference, _ = _per_record(out, profile)
    got, _, _ = _batched(out, profile)
    steps = [m for m in reference if type(m).__name__ == "OdometryStep"]
    assert len(steps) > 4000 and max(m.ds_m for m in steps) > 0.1
    _assert_same_stream(reference, got)


def _every_fifth_broken(frames: list[CanFrame]) -> list[CanFrame]:
    """Short frames now and then (VW's mapping has no checksum to break)."""
    return [replace(f, data=f.data[:3]) if k % 500 == 7 else f for k, f in enumerate(frames)]


def test_float_keys_see_signed_zero():
    assert _bits(0.0) != _bits(-0.0) and _bits(math.pi) == _bits(math.pi)


class _Collect:
    """A match sink that keeps everything in the order it arrives."""

    def __init__(self) -> None:
        self.items: list[object] = []

    def write(self, match) -> None:
        self.items.append(match)

    def diagnostic(self, diag) -> None:
        self.items.append(diag)

    def close(self) -> None:
        pass


def test_match_records_batch_by_batch_writes_what_record_by_record_writes(town, parking_drive):
    """The pipeline on a recording (batches) and on the same records as a plain iterable."""
    sim, small, _big = parking_drive
    by_batch, by_record = _Collect(), _Collect()
    fast = match_records(iter_recording(small), town, sim.profile, sinks=[by_batch])
    slow = match_records(list(iter_recording(small)), town, sim.profile, sinks=[by_record])
    assert by_batch.items == by_record.items
    assert sum(isinstance(d, Diagnostic) and d.kind == "undecodable_frame"
               for d in by_batch.items) == 4
    assert fast.epochs == slow.epochs > 100 and fast.diagnostics == slow.diagnostics
    assert (fast.span_s, fast.route, fast.methods) == (slow.span_s, slow.route, slow.methods)


@pytest.mark.parametrize("which", ["small", "big"])
def test_decode_runs_is_decode_batch_in_runs(parking_drive, which):
    """The engine's file path (``decode_runs``: odometry between fixes and diagnostics as
    column runs) on the damaged drive: the same steps with the same yaw samples, the same
    fixes and diagnostics at the same places, the same odometer state."""
    sim, small, big = parking_drive
    path = small if which == "small" else big
    ref = MeasurementDecoder(sim.profile, speeds=False)
    new = MeasurementDecoder(sim.profile, speeds=False)
    ref_items, new_items = [], []
    for batch in iter_recording(path).batches():
        ref_items += split_runs(ref.decode_batch(batch))
        new_items += new.decode_runs(batch)
    assert sum(isinstance(m, Diagnostic) for m in new_items) == 4
    assert _steps(new_items) == _steps(ref_items)
    _assert_same_state(ref, new)
