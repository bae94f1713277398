"""What the commands say about damage is true: counts checked against the files' own content."""

from __future__ import annotations

from mcap.reader import make_reader

from logger.recover import recover
from replay.cli_info import summarise
from replay.reader import ReplayReport, iter_column_batches, iter_messages


def test_info_from_the_summary_agrees_with_a_full_scan(hostile):
    fast = summarise(hostile["good.mcap"])
    full = summarise(hostile["good.mcap"], scan=True)
    assert fast["read_from"] == "summary" and full["read_from"] == "scan"
    assert fast["messages"] == full["messages"] > 1000
    assert {t: c["messages"] for t, c in fast["channels"].items()} == \
        {t: c["messages"] for t, c in full["channels"].items()}
    assert (fast["start_ns"], fast["end_ns"]) == (full["start_ns"], full["end_ns"])
    assert fast["metadata"] == full["metadata"] and fast["metadata"]["source"] == "simulator"
    assert fast["damaged"] is None and full["damaged"] is None


def test_info_scan_finds_the_flipped_chunk_the_summary_cannot_show(hostile):
    info = summarise(hostile["flipped_chunk.mcap"], scan=True)
    good = summarise(hostile["good.mcap"])
    assert "CRC mismatch" in info["damaged"]
    assert f"the summary counts {good['messages']} messages" in info["damaged"]
    assert info["messages"] < good["messages"]


def test_recover_counts_exactly_what_a_damaged_chunk_held(hostile, tmp_path):
    with open(hostile["good.mcap"], "rb") as f:
        total = make_reader(f).get_summary().statistics.message_count
    report = recover(hostile["flipped_chunk.mcap"], tmp_path / "fixed.mcap")
    assert report.damaged_chunks == 1
    assert report.messages + report.damaged_messages == total  # from the message indexes
    assert report.lost_messages == total - report.messages and report.lost_exactly
    text = report.describe()
    assert f"NOT saved: {total - report.messages} messages" in text
    assert "nothing was lost" not in text and "at least" not in text


def test_recover_of_a_cut_file_says_what_cannot_be_counted(hostile, tmp_path):
    report = recover(hostile["truncated_half.mcap"], tmp_path / "fixed.mcap")
    text = report.describe()
    assert not report.complete and report.lost_end_ns is not None
    assert "cut-off last chunk" in text and "cannot be counted" in text
    assert "nothing was lost" not in text


def test_garbage_payloads_are_skipped_counted_and_the_good_ones_kept(hostile):
    for read in (iter_messages, lambda p, report: (r for b in iter_column_batches(
            p, report=report) for r in b.timed())):
        report = ReplayReport()
        n = sum(1 for _ in read(hostile["garbage_topics.mcap"], report=report))
        f = report.files[0]
        assert n == f.messages == 80  # the 40 good CAN frames and 40 good fixes
        assert f.undecodable.total() == 320 and set(f.undecodable.values()) == {40}
        assert report.summary().count("\n") == 0  # one line
