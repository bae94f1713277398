"""The player: order, rate, pause/step/quit, loop, and delivery into the in-process sink."""

from __future__ import annotations

import threading
import time

from replay_fixtures import T0, can_frames, write_recording

from replay.player import Player
from replay.reader import iter_messages
from replay.scheduler import Controls, Scheduler
from replay.sinks import CallbackSink, NullSink
from vehicle.records import CanFrame, GnssFix


def test_max_rate_delivers_everything_in_order_to_the_callback(drive):
    got: list[object] = []
    stats = Player(drive, CallbackSink(got.append), rate=None).run()
    assert got == list(iter_messages(drive))
    assert stats.messages == stats.delivered == len(got) == 306
    assert stats.per_topic["/can/chassis/raw"] == 300
    assert stats.schedule is None


def test_the_null_sink_counts_the_columns_as_the_callback_counts_records(drive, tmp_path):
    # --to null reads CAN as columns (no frame objects): the same account as the record path
    rotated = [write_recording(tmp_path / f"p{k}.mcap", can_frames(500, t0=T0 + k * 10**9,
                                                                    bus=f"b{k % 2}"))
               for k in range(3)]
    for paths in (drive, rotated):
        by_record = Player(paths, CallbackSink(lambda r: None), rate=None, loop=True,
                           max_loops=2).run()
        by_columns = Player(paths, NullSink(), rate=None, loop=True, max_loops=2).run()
        assert by_columns.messages == by_columns.delivered == by_record.messages > 0
        assert by_columns.per_topic == by_record.per_topic
        assert by_columns.recording_s == by_record.recording_s > 0
        assert by_columns.loops == 2


def test_callback_sink_type_filter(drive):
    fixes: list[object] = []
    stats = Player(drive, CallbackSink(fixes.append, types=(GnssFix,)), rate=None).run()
    assert len(fixes) == 3 and all(isinstance(f, GnssFix) for f in fixes)
    assert stats.messages == 306 and stats.delivered == 3


def test_rate_scales_the_schedule(tmp_path):
    # 0.5 s of recording at rate 5 takes about 0.1 s, released in order at scaled times
    path = write_recording(tmp_path / "r.mcap", can_frames(51, step_ns=10_000_000))
    released: list[tuple[int, int]] = []
    sink = CallbackSink(lambda f: released.append((time.perf_counter_ns(), f.t_ns)))
    stats = Player(path, sink, rate=5.0).run()
    wall0, t0 = released[0]
    lags = [(w - wall0) - (t - t0) / 5.0 for w, t in released]
    assert [t for _w, t in released] == sorted(t for _w, t in released)
    assert stats.schedule is not None and stats.schedule.count == 51
    assert 0.09 < stats.wall_s < 2.0
    assert max(lags) - min(lags) < 250e6  # generous for loaded CI; the benchmark measures p99


def test_pause_holds_the_schedule_and_step_releases_one(tmp_path):
    path = write_recording(tmp_path / "p.mcap", can_frames(20, step_ns=1_000_000))
    controls = Controls()
    controls.pause()
    got: list[CanFrame] = []
    player = Player(path, CallbackSink(got.append), rate=1.0, controls=controls)
    thread = threading.Thread(target=player.run)
    thread.start()
    time.sleep(0.15)
    assert got == []  # paused before the first message
    controls.step()
    deadline = time.monotonic() + 2
    while len(got) < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.1)
    assert len(got) == 1  # exactly one message per step
    controls.resume()
    thread.join(5)
    assert not thread.is_alive() and len(got) == 20


def test_quit_stops_early(tmp_path):
    path = write_recording(tmp_path / "q.mcap", can_frames(1000, step_ns=10_000_000))
    controls = Controls()
    got: list[object] = []

    def on_frame(frame: object) -> None:
        got.append(frame)
        if len(got) == 5:
            controls.quit()

    stats = Player(path, CallbackSink(on_frame), rate=1.0, controls=controls).run()
    assert stats.quit_early and len(got) == 5


def test_loop_repeats_the_recording(drive):
    got: list[object] = []
    stats = Player(drive, CallbackSink(got.append), rate=None, loop=True, max_loops=3).run()
    assert stats.loops == 3 and len(got) == 3 * 306


def test_start_and_end_window(drive):
    got: list[CanFrame] = []
    Player(drive, CallbackSink(got.append, types=(CanFrame,)), rate=None,
           start_ns=T0 + 10_000_000, end_ns=T0 + 19_000_000).run()
    assert [f.t_ns for f in got] == [T0 + k * 1_000_000 for k in range(10, 20)]


def test_scheduler_statistics_are_quantiles_of_release_errors():
    scheduler = Scheduler(rate=1.0)
    for err_ns in [0] * 98 + [1_500_000, 3_000_000]:
        scheduler._record(err_ns)
    stats = scheduler.stats()
    assert stats.count == 100 and stats.late_over_2ms == 1
    assert stats.p50_ms <= 0.01 and stats.max_ms == 3.0
    assert 0.01 < stats.p99_ms <= 1.51
