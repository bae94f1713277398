"""The output discipline: an input is never an output, a failed run leaves the earlier file."""

from __future__ import annotations

import os

import pytest

from vehicle.errors import TrasseError, UsageError
from vehicle.safe_output import (
    MCAP_MAGIC,
    PendingOutput,
    atomic_open,
    atomic_path,
    check_distinct,
    check_output,
)


def test_an_output_that_is_an_input_is_refused_whatever_its_spelling(tmp_path):
    src = tmp_path / "drive.mcap"
    src.write_bytes(b"recording")
    link = tmp_path / "link.mcap"
    link.symlink_to(src)
    hard = tmp_path / "hard.mcap"
    os.link(src, hard)
    for spelling in (src, tmp_path / "." / "drive.mcap", link, hard):
        with pytest.raises(UsageError, match="same file as the input"):
            check_output(spelling, inputs=[src])
    assert src.read_bytes() == b"recording"


def test_an_existing_recording_needs_force(tmp_path):
    out = tmp_path / "old.mcap"
    out.write_bytes(b"old")
    with pytest.raises(UsageError, match="--force"), atomic_path(out, replace=False):
        pass
    assert out.read_bytes() == b"old"
    with atomic_open(out, "wb", replace=True) as handle:
        handle.write(b"new")
    assert out.read_bytes() == b"new"


def test_a_failed_run_leaves_the_earlier_output_and_no_stub(tmp_path):
    out = tmp_path / "matched.csv"
    out.write_text("a\nb\nc\n")
    with pytest.raises(RuntimeError), atomic_open(out) as handle:
        handle.write("half")
        raise RuntimeError("the run failed")
    assert out.read_text() == "a\nb\nc\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["matched.csv"]


def test_missing_parents_are_created_and_the_umask_is_honoured(tmp_path):
    out = tmp_path / "a" / "b" / "out.txt"
    old = os.umask(0o027)
    try:
        with atomic_open(out) as handle:
            handle.write("x")
    finally:
        os.umask(old)
    assert out.read_text() == "x"
    assert out.stat().st_mode & 0o777 == 0o640


def test_an_unmakeable_parent_is_one_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(TrasseError, match="cannot create"):
        check_output(blocker / "sub" / "out.txt")


def test_two_outputs_that_are_one_file_are_refused_even_before_they_exist(tmp_path):
    (tmp_path / "sub").mkdir()
    with pytest.raises(UsageError, match="--geojson and --csv"):
        check_distinct([("--csv", tmp_path / "a.csv"),
                        ("--geojson", tmp_path / "sub" / ".." / "a.csv")])
    check_distinct([("--csv", tmp_path / "a.csv"), ("--geojson", tmp_path / "b.csv")])


def test_no_file_of_an_input_folder_is_an_output(tmp_path):
    folder = tmp_path / "kubicka"
    folder.mkdir()
    (folder / "7.arcs").write_text("0\t1\n")
    os.link(folder / "7.arcs", tmp_path / "elsewhere.csv")
    for out in (folder / "7.arcs", tmp_path / "elsewhere.csv"):
        with pytest.raises(UsageError, match="input folder"):
            check_output(out, inputs=[folder])
    check_output(folder / "new.csv", inputs=[folder])  # a new file beside the data is fine


def test_a_text_output_replaces_a_recording_only_when_allowed(tmp_path):
    rec = tmp_path / "drive.mcap"
    rec.write_bytes(MCAP_MAGIC + b"...")
    with pytest.raises(UsageError, match="MCAP recording; pass --force"):
        check_output(rec, replace_recordings=False)
    with atomic_open(rec, "w", replace_recordings=True) as f:
        f.write("t_ns\n")
    assert rec.read_text() == "t_ns\n"


def test_a_pending_output_is_a_fresh_name_renamed_on_commit(tmp_path):
    out = tmp_path / "m.mcap"
    out.write_bytes(b"old")
    pending = PendingOutput(out)
    assert not pending.path.exists() and pending.path.name == "m.mcap"
    pending.path.write_bytes(b"new")
    assert out.read_bytes() == b"old"
    assert pending.commit() == out and out.read_bytes() == b"new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.mcap"]
    again = PendingOutput(out)
    again.path.write_bytes(b"half")
    again.discard()
    assert out.read_bytes() == b"new" and sorted(p.name for p in tmp_path.iterdir()) == ["m.mcap"]


def test_a_rename_replaces_a_hard_link_without_touching_the_other_name(tmp_path):
    precious = tmp_path / "precious.mcap"
    precious.write_bytes(b"precious")
    os.link(precious, tmp_path / "out.mcap")
    with atomic_open(tmp_path / "out.mcap", "wb") as f:
        f.write(b"new")
    assert precious.read_bytes() == b"precious"
    assert (tmp_path / "out.mcap").read_bytes() == b"new"


def test_a_device_is_written_directly():
    with atomic_open("/dev/null", "w") as f:  # nothing to keep, and no rename over a device
        f.write("x")
    assert os.path.exists("/dev/null") and not os.path.isfile("/dev/null")


def test_a_failed_write_is_named_after_the_target_not_the_temporary_file(tmp_path):
    import errno

    out = tmp_path / "x.csv"
    with pytest.raises(TrasseError, match=r"x.csv: cannot write the CSV: .*nothing was written"), \
            atomic_open(out, what="CSV"):
        raise OSError(errno.ENOSPC, "No space left on device")
    assert not out.exists()


def test_the_recording_writer_never_replaces_a_file_unless_told(tmp_path):
    from vehicle.recording import RecordingWriter

    path = tmp_path / "drive.mcap"
    path.write_bytes(b"earlier drive")
    with pytest.raises(UsageError, match="exists"):
        RecordingWriter(path)
    assert path.read_bytes() == b"earlier drive"
    link = tmp_path / "link.mcap"
    link.symlink_to(path)
    RecordingWriter(link, replace=True).close()  # the link's name is replaced, not its target
    assert path.read_bytes() == b"earlier drive"
    assert not link.is_symlink() and link.read_bytes()[:8] == MCAP_MAGIC
