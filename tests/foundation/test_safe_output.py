"""The output discipline: an input is never an output, a failed run leaves the earlier file."""

from __future__ import annotations

import os

import pytest

from vehicle.errors import TrasseError, UsageError
from vehicle.safe_output import atomic_open, atomic_path, check_output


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
