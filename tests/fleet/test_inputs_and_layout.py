"""The parts of a batch that need no cluster: naming drives, the partition folder swap."""

from __future__ import annotations

import os

import pytest

from fleet.inputs import expand_inputs
from fleet.store import completed_drives, partition_dir, read_drive_record, write_partition
from vehicle.errors import UsageError
from vehicle.safe_output import atomic_dir


def _touch(path, data=b"x"):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


def test_names_are_paths_below_the_input_root(tmp_path):
    fleet = tmp_path / "fleet"
    _touch(fleet / "car1" / "mon.mcap", b"1")
    _touch(fleet / "car1" / "notes.txt")
    _touch(fleet / "car2" / "mon.mcap", b"2")
    single = _touch(tmp_path / "loose" / "one.mcap", b"3")
    jobs = expand_inputs([str(fleet), str(single)])
    assert [j.drive for j in jobs] == ["car1/mon.mcap", "car2/mon.mcap", "one.mcap"]
    assert all(os.path.isabs(j.path) for j in jobs)
    # a glob: names below its fixed part; the same file twice counts once
    globbed = expand_inputs([str(fleet / "car*" / "*.mcap"), str(fleet / "car1" / "mon.mcap")])
    assert [j.drive for j in globbed] == ["car1/mon.mcap", "car2/mon.mcap"]
    assert [j.drive for j in expand_inputs([str(fleet / "car*")])] == ["car1/mon.mcap",
                                                                      "car2/mon.mcap"]


@pytest.mark.parametrize("spec, message", [
    ("absent", "no such file or folder"),
    ("empty", "no *.mcap recordings"),
    ("nothing-*.mcap", "matches no recording"),
])
def test_inputs_that_name_nothing_are_usage_errors(tmp_path, spec, message):
    (tmp_path / "empty").mkdir()
    with pytest.raises(UsageError, match=message.replace("*", r"\*")):
        expand_inputs([str(tmp_path / spec)])


def test_two_files_with_one_name_are_refused(tmp_path):
    a = _touch(tmp_path / "a" / "drive.mcap", b"1")
    b = _touch(tmp_path / "b" / "drive.mcap", b"2")
    with pytest.raises(UsageError, match="common parent folder"):
        expand_inputs([str(a), str(b)])
    assert [j.drive for j in expand_inputs([str(tmp_path)])] == ["a/drive.mcap",
                                                                "b/drive.mcap"]


def test_a_partition_appears_whole_or_not_at_all(tmp_path):
    positions = tmp_path / "positions"
    record = {"row": {"drive": "x/y.mcap"}, "input": {}, "settings": "s1"}
    with write_partition(positions, "x/y.mcap", record) as part:
        part.write_bytes(b"first")
    target = partition_dir(positions, "x/y.mcap")
    assert target.name == "drive=x%2Fy.mcap"
    assert read_drive_record(target) == record
    assert list(completed_drives(positions)) == ["x/y.mcap"]

    # a failed rewrite leaves the earlier partition as it was, and no temporary folder
    with pytest.raises(RuntimeError), write_partition(positions, "x/y.mcap",
                                                      {**record, "settings": "s2"}) as part:
        part.write_bytes(b"second, cut short")
        raise RuntimeError("the match failed")
    assert (target / "part-0.parquet").read_bytes() == b"first"
    assert sorted(p.name for p in positions.iterdir()) == ["drive=x%2Fy.mcap"]

    # a successful one replaces it
    with write_partition(positions, "x/y.mcap", {**record, "settings": "s2"}) as part:
        part.write_bytes(b"second")
    assert (target / "part-0.parquet").read_bytes() == b"second"
    assert read_drive_record(target)["settings"] == "s2"
    assert sorted(p.name for p in positions.iterdir()) == ["drive=x%2Fy.mcap"]


def test_atomic_dir_refuses_to_replace_when_told(tmp_path):
    target = tmp_path / "d"
    target.mkdir()
    with pytest.raises(UsageError, match="exists"), atomic_dir(target, replace=False):
        pass
    assert list(tmp_path.iterdir()) == [target]
