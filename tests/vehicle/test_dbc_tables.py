"""The compiled DBC tables: what cantools says of every message, read back from the cache
without cantools, keyed by the DBC's content, rebuilt when damaged, never beside the DBC."""

from __future__ import annotations

import json
import os
import random
import shutil
import subprocess
import sys
from pathlib import Path

import cantools
import pytest

from vehicle import dbc_tables
from vehicle.can_fastpath import compile_extractor
from vehicle.dbc_tables import cache_dir, load_dbc_tables
from vehicle.profile import DBC_DIR

SHARED_DBCS = ("vw_mqb.dbc", "_toyota_2017.dbc", "hyundai_2015_ccan.dbc",
               "tesla_model3_party.dbc")


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("TRASSE_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache" / "dbc"


def _cached_files() -> list[Path]:
    return sorted(cache_dir().glob("*.json")) if cache_dir().is_dir() else []


def _assert_tables_are_the_dbc(tables, dbc: Path) -> int:
    """Every message as cantools reads it, and every compiled signal decoding random payloads
    exactly as cantools (value and type); returns the number of compiled messages."""
    db = cantools.database.load_file(str(dbc), strict=False)
    rng = random.Random(11)
    compiled = 0
    assert [m.name for m in tables.messages] == list(dict.fromkeys(m.name for m in db.messages))
    for message in db.messages:
        table = tables.get_message_by_name(message.name)
        assert (table.frame_id, table.is_extended, table.length) == (
            message.frame_id, message.is_extended_frame, message.length)
        assert table.signal_names == tuple(s.name for s in message.signals)
        names = list(table.fields or ())
        extractor = table.extractor(names)
        reference = compile_extractor(message, names)
        assert (extractor is None) == (reference is None), message.name
        if extractor is None:
            continue
        compiled += 1
        assert extractor.vectorised == reference.vectorised
        for _ in range(50):
            data = rng.randbytes(message.length)
            want = message.decode(data, decode_choices=False, scaling=True)
            got = extractor(data)
            assert all(type(got[n]) is type(want[n]) and got[n] == want[n] for n in got)
    return compiled


def test_bench_dbc_tables_from_cantools_then_from_the_cache():
    dbc = DBC_DIR / "trasse_bench.dbc"
    first = load_dbc_tables(dbc)
    files = _cached_files()
    assert len(files) == 1 and files[0].name.startswith(first.sha256)
    second = load_dbc_tables(dbc)
    assert second.messages == first.messages  # read back, to the last field
    assert _assert_tables_are_the_dbc(second, dbc) == 3
    bench = second.get_message_by_name("WHEEL_PULSES")
    assert bench.xor_checksum and bench.has_counter


@pytest.mark.parametrize("name", SHARED_DBCS)
def test_real_dbc_tables_read_back_equal_cantools(shared_data, name):
    dbc = shared_data / "dbc" / name
    first = load_dbc_tables(dbc)
    second = load_dbc_tables(dbc)
    assert second.messages == first.messages
    assert _assert_tables_are_the_dbc(second, dbc) > 0


def test_a_cache_hit_does_not_import_cantools(tmp_path):
    load_dbc_tables(DBC_DIR / "trasse_bench.dbc")  # compiled into this test's cache
    probe = ("import sys\n"
             "from vehicle.profile import load_profile\n"
             "from vehicle.can_mapping import ProfileDecoder\n"
             "decoder = ProfileDecoder(load_profile())\n"
             "assert all(e[-1] is not None for e in decoder._by_id.values())\n"
             "print(sorted(m for m in ('cantools', 'can') if m in sys.modules))\n")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          check=True, env=os.environ.copy())
    assert done.stdout.strip() == "[]", done.stderr


def test_an_edited_dbc_is_compiled_again(tmp_path):
    dbc = tmp_path / "bench.dbc"
    shutil.copy(DBC_DIR / "trasse_bench.dbc", dbc)
    before = load_dbc_tables(dbc).get_message_by_name("YAW_RATE")
    old_files = _cached_files()
    old_bytes = old_files[0].read_bytes()
    text = dbc.read_text()
    assert "16|16@1- (0.005,0)" in text
    dbc.write_text(text.replace("16|16@1- (0.005,0)", "16|16@1- (0.01,0)"))  # the yaw scale
    after = load_dbc_tables(dbc).get_message_by_name("YAW_RATE")
    assert before.fields["YAW_RATE"][1][4] == 0.005 and after.fields["YAW_RATE"][1][4] == 0.01
    new_files = _cached_files()
    assert len(new_files) == 2 and old_files[0] in new_files
    assert old_files[0].read_bytes() == old_bytes  # the other DBC's table is left alone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bench.dbc", "cache"]


def test_tables_from_another_cantools_installation_are_compiled_again(monkeypatch):
    """An upgraded (or reinstalled) cantools has another package file: the tables it
    compiled before are not read, but compiled again and stored over the old ones."""
    dbc = DBC_DIR / "trasse_bench.dbc"
    load_dbc_tables(dbc)
    (cached,) = _cached_files()
    stamp = json.loads(cached.read_bytes().partition(b"\n")[0])["cantools"]
    assert stamp == dbc_tables._cantools_stamp() != "absent"
    compiled = []
    real = dbc_tables._compile
    monkeypatch.setattr(dbc_tables, "_compile", lambda *a: compiled.append(a) or real(*a))
    load_dbc_tables(dbc)
    assert not compiled  # the same installation: a hit
    monkeypatch.setattr(dbc_tables, "_cantools_stamp", lambda: "3648-1")
    tables = load_dbc_tables(dbc)
    assert len(compiled) == 1 and tables.get_message_by_name("YAW_RATE").fields
    assert json.loads(cached.read_bytes().partition(b"\n")[0])["cantools"] == "3648-1"


@pytest.mark.parametrize("damage", ["empty", "truncated", "not json", "digit flipped",
                                    "other format", "other dbc", "bad field"])
def test_a_damaged_cache_file_is_ignored_and_rebuilt(damage):
    dbc = DBC_DIR / "trasse_bench.dbc"
    good = load_dbc_tables(dbc)
    (cached,) = _cached_files()
    data = cached.read_bytes()
    header, _, body = data.partition(b"\n")
    head = json.loads(header)
    if damage == "empty":
        data = b""
    elif damage == "truncated":
        data = data[:len(data) // 2]
    elif damage == "not json":
        data = b"\x00\xff" * 100
    elif damage == "digit flipped":  # valid JSON, wrong numbers: the body's hash says so
        data = header + b"\n" + body.replace(b'"frame_id":416', b'"frame_id":417', 1)
        assert data != cached.read_bytes()
    elif damage == "other format":
        data = json.dumps({**head, "format": -1}).encode() + b"\n" + body
    elif damage == "other dbc":
        data = json.dumps({**head, "dbc_sha256": "0" * 64}).encode() + b"\n" + body
    elif damage == "bad field":  # consistent hashes, impossible contents
        body = body.replace(b'"length":8', b'"length":"8"', 1)
        data = json.dumps({**head, "body_sha256": dbc_tables.hashlib.sha256(body).hexdigest()}
                          ).encode() + b"\n" + body
    cached.write_bytes(data)
    assert dbc_tables._read(cached, good.sha256, False) is None  # not taken for a table
    again = load_dbc_tables(dbc)
    assert again.messages == good.messages
    rebuilt = dbc_tables._read(cached, good.sha256, False)  # and written whole again
    assert rebuilt is not None and rebuilt.messages == good.messages


def test_an_unwritable_cache_only_costs_the_compilation(tmp_path, monkeypatch):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the cache directory would be")
    monkeypatch.setenv("TRASSE_CACHE_DIR", str(blocker))
    tables = load_dbc_tables(DBC_DIR / "trasse_bench.dbc")
    assert tables.get_message_by_name("WHEEL_PULSES").length == 8
    assert blocker.read_text() == "a file where the cache directory would be"


def test_the_cache_directory_defaults_to_xdg_then_home(monkeypatch, tmp_path):
    monkeypatch.delenv("TRASSE_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "trasse" / "dbc"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "trasse" / "dbc"


def test_a_dbc_cantools_cannot_load_is_its_error(tmp_path):
    bad = tmp_path / "bad.dbc"
    bad.write_text('VERSION ""\nBO_ 12 M: 8 X\n SG_ S : 0|8@1+ (1,0) [0|1] "" X\nBO_ zz\n')
    with pytest.raises(cantools.database.UnsupportedDatabaseFormatError,
                       match="Invalid syntax at line 4"):
        load_dbc_tables(bad, strict=True)
    assert _cached_files() == []
