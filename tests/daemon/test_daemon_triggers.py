"""Recording triggers on real DBC-encoded frames, and the matcher worker's isolation."""

from __future__ import annotations

import time

import pytest

from logger.daemon.config import ConfigError, MatcherConfig, TriggerConfig
from logger.daemon.matching import MAX_CONSECUTIVE_ERRORS, MatcherWorker
from logger.daemon.triggers import RecordingTrigger
from vehicle.can_mapping import CanEncoder, CanSample
from vehicle.profile import load_profile
from vehicle.records import CanFrame, FixQuality, GnssFix, MatchedPosition, NmeaSentence


@pytest.fixture(scope="module")
def bench():
    return load_profile()


def _speed_frame(encoder: CanEncoder, speed_mps: float) -> CanFrame:
    frames = encoder.encode(CanSample(t_ns=time.time_ns(), speed_mps=speed_mps))
    (frame,) = [f for f in frames if f.arbitration_id == 0x1C0]
    return frame


def test_moving_trigger_from_can_speed_with_hold(bench):
    trigger = RecordingTrigger(TriggerConfig(mode="moving", min_speed_mps=1.0, hold_s=0.3,
                                             speed_source="can"), bench)
    encoder = CanEncoder(bench)
    assert not trigger.active()
    trigger.observe(_speed_frame(encoder, 0.2))
    trigger.observe(CanFrame(0, "chassis", 0x1A0, bytes(8)))  # other frames: ignored
    assert not trigger.active() and trigger.last_value == pytest.approx(0.2, abs=0.01)
    trigger.observe(_speed_frame(encoder, 8.0))
    assert trigger.active()
    trigger.observe(_speed_frame(encoder, 0.0))
    assert trigger.active()  # held
    time.sleep(0.35)
    assert not trigger.active()
    assert trigger.status()["observed"] == 3


def test_moving_trigger_from_gnss(bench):
    trigger = RecordingTrigger(TriggerConfig(mode="moving", speed_source="gnss", hold_s=0),
                               bench)
    trigger.observe(_speed_frame(CanEncoder(bench), 30.0))  # CAN ignored for gnss
    assert not trigger.active()
    trigger.observe(GnssFix(0, "gps", 48.0, 11.0, FixQuality.DGPS, speed_mps=3.0))
    assert trigger.active(time.monotonic_ns())


def test_signal_trigger_range(bench):
    config = TriggerConfig(mode="signal", message="YAW_RATE", signal="YAW_RATE", min=5.0,
                           max=20.0, hold_s=0)
    trigger = RecordingTrigger(config, bench)
    encoder = CanEncoder(bench)

    def yaw(deg_s: float) -> CanFrame:
        frames = encoder.encode(CanSample(t_ns=0, yaw_rate_rad_s=deg_s * 3.14159265 / 180))
        return next(f for f in frames if f.arbitration_id == 0x1B0)

    trigger.observe(yaw(2.0))
    assert not trigger.active()
    trigger.observe(yaw(10.0))
    assert trigger.active(time.monotonic_ns()) and trigger.last_value == pytest.approx(10, 0.01)
    trigger.observe(yaw(30.0))
    assert not trigger.active(time.monotonic_ns() + 1)


def test_trigger_names_unknown_signal(bench):
    with pytest.raises(ConfigError, match=r"\[trigger\].signal: 'NOPE'"):
        RecordingTrigger(TriggerConfig(mode="signal", message="YAW_RATE", signal="NOPE",
                                       min=0), bench)
    with pytest.raises(ConfigError, match=r"\[trigger\].message: 'NOPE'"):
        RecordingTrigger(TriggerConfig(mode="signal", message="NOPE", signal="X", min=0), bench)


# ------------------------------------------------------------------ matcher worker


class FlakyEngine:
    """A real engine shape: emits a position per fix, raises on fixes south of 40°."""

    def __init__(self, *_args) -> None:
        self.fed = 0

    def feed(self, record):
        self.fed += 1
        if isinstance(record, GnssFix):
            if record.lat < 40:
                raise RuntimeError(f"no road near {record.lat}")
            yield MatchedPosition(record.t_ns, record.lat, record.lon, 1, 0.0, 1.0, "test",
                                  0.0, 1.0, True)


def flaky_factory(config, profile):
    return FlakyEngine()


def broken_factory(config, profile):
    raise FileNotFoundError("map.osm.pbf")


@pytest.fixture
def test_engines(monkeypatch):
    """Two test engines in the daemon's fixed engine table, for this test only."""
    from logger.daemon import matching

    monkeypatch.setitem(matching.ENGINES, "flaky", flaky_factory)
    monkeypatch.setitem(matching.ENGINES, "broken", broken_factory)


def _wait(cond, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def _fix(i: int, lat: float) -> GnssFix:
    return GnssFix(i, "gps", lat, 11.0, FixQuality.GPS)


def test_matcher_failures_are_contained_and_counted(bench, test_engines):
    got: list[MatchedPosition] = []
    config = MatcherConfig(enabled=True, queue_size=100, engine="flaky")
    worker = MatcherWorker(config, bench, got.append)
    try:
        worker.submit(_fix(1, 48.0))
        worker.submit(_fix(2, 10.0))  # raises inside the engine
        worker.submit(_fix(3, 48.1))
        worker.submit(CanFrame(4, "chassis", 0x7FF, b""))  # not in the profile: not fed
        _wait(lambda: worker.fed == 3)
        assert [m.t_ns for m in got] == [1, 3]
        status = worker.status()
        assert status["errors"] == 1 and status["state"] == "running"
        assert "no road near 10.0" in status["last_error"]
        assert status["last_position"]["lat"] == 48.1
        # persistent failure: the engine is rebuilt, the worker lives on
        for i in range(MAX_CONSECUTIVE_ERRORS):
            worker.submit(_fix(10 + i, 0.0))
        _wait(lambda: worker.restarts == 1)
    finally:
        worker.stop()
    assert worker.state == "stopped"


def test_matcher_overload_drops_instead_of_blocking(bench, test_engines):
    config = MatcherConfig(enabled=True, queue_size=10, engine="flaky")

    def slow(_match):
        time.sleep(0.05)

    worker = MatcherWorker(config, bench, slow)
    try:
        t0 = time.perf_counter()
        for i in range(1000):
            worker.submit(_fix(i, 48.0))
        assert time.perf_counter() - t0 < 5  # waiting would take 1000 × 50 ms = 50 s
        assert worker.dropped >= 900
    finally:
        worker.stop(timeout_s=1)


def test_matcher_that_cannot_start_reports_it(bench, test_engines):
    worker = MatcherWorker(MatcherConfig(enabled=True, engine="broken"),
                           bench, lambda m: None)
    try:
        _wait(lambda: worker.errors >= 1)
        assert worker.status()["state"] == "failed"
        assert "map.osm.pbf" in worker.status()["last_error"]
        worker.submit(_fix(1, 48.0))  # still accepts (and discards) records
    finally:
        worker.stop()


def test_trim_recording_keeps_the_tail(tmp_path):
    from logger.daemon.triggers import trim_recording
    from vehicle.recording import RecordingMetadata, RecordingWriter, read_metadata, read_records

    path = tmp_path / "idle.mcap"
    with RecordingWriter(path, RecordingMetadata(vehicle_profile_name="bench"),
                         chunk_size=512) as w:  # small chunks: the index skips most of them
        for i in range(1000):
            w.write_can(CanFrame(i * 1_000_000, "chassis", 0x1C0, bytes([i % 256]) * 8))
            if i % 100 == 0:
                w.write_nmea(NmeaSentence(i * 1_000_000 + 1, "gps", f"$GPTXT,{i}"))
    assert trim_recording(path, 900_000_000) == 100 + 1
    records = list(read_records(path))
    assert records[0].t_ns == 900_000_000 and records[-1].t_ns == 999_000_000
    assert sum(isinstance(r, NmeaSentence) for r in records) == 1
    metadata = read_metadata(path)
    assert metadata.vehicle_profile_name == "bench"
    assert metadata.extra["trigger_trimmed_from_ns"] == "900000000"
    assert trim_recording(path, 10**12) == 0 and not path.exists()
    assert list(tmp_path.iterdir()) == []  # no temporary file left behind
