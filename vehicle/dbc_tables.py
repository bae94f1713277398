"""A DBC compiled once into the fast extractor's tables, kept in a cache keyed by its content.

Decoding the few mapped signals needs, per message, its id, length, signal names, whether it
carries a rolling ``COUNTER`` and an XOR ``CHECKSUM``, and the signals compiled and checked by
:func:`vehicle.can_fastpath.message_fields`: plain numbers. Importing cantools and parsing a
DBC to get them costs about 40 ms of every ``trasse match`` (more than the map load), so they
are computed once with cantools and stored as JSON under the user's cache directory
(``$TRASSE_CACHE_DIR``, else ``$XDG_CACHE_HOME/trasse``, else ``~/.cache/trasse``), in
``dbc/<sha256 of the DBC's bytes>-v<format>.json``: an edited DBC has another name, so a stale
table is never read; the DBC itself is never written, nor anything beside it.

A cache file that cannot be read, does not parse, or is not the table of that DBC (damage, a
partial copy, another version's format, or compiled by another installation of cantools:
its package file's size and modification time are in the header, since asking the package
metadata for cantools' version costs 90 ms) is ignored and rebuilt; a cache directory that cannot
be written only costs the next process the compilation again. Nothing here is an error a user
sees except a DBC that cantools cannot load. No library keeps such tables: cantools' own cache
(``CANTOOLS_CACHE_DIR``, through diskcache) stores its pickled Database, and unpickling that
imports cantools, the cost this module is for.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vehicle.can_fastpath import FieldSpec, SignalExtractor

__all__ = ["DbcTables", "MessageTable", "cache_dir", "has_xor_checksum", "load_dbc_tables"]

#: bump when the tables' meaning or layout changes (the fast path's compilation included)
FORMAT = 1
_XOR_CHECKSUM_COMMENT = "xor of bytes 1..7"


def has_xor_checksum(message: Any) -> bool:
    """Does this cantools Message declare "CHECKSUM is the XOR of bytes 1..7" (the trasse
    bench DBC's convention)?"""
    comment = (message.comment or "").lower()
    names = {s.name for s in message.signals}
    return "CHECKSUM" in names and _XOR_CHECKSUM_COMMENT in comment


@dataclass(frozen=True, slots=True)
class MessageTable:
    """What decoding needs of one DBC message, without cantools."""

    name: str
    frame_id: int
    is_extended: bool
    length: int  # bytes
    signal_names: tuple[str, ...]
    xor_checksum: bool  # byte 0 is the XOR of bytes 1..7 (declared in the DBC comment)
    #: the fast path's compiled signals (None: it does not decode this message)
    fields: dict[str, FieldSpec] | None

    @property
    def has_counter(self) -> bool:
        return "COUNTER" in self.signal_names

    def extractor(self, names: list[str]) -> SignalExtractor | None:
        """The fast extractor of ``names``, or None where cantools must decode them."""
        return SignalExtractor.of(self.length, self.fields, names)


class DbcTables:
    """Every message of one DBC by name (as cantools' ``get_message_by_name``)."""

    def __init__(self, messages: list[MessageTable], sha256: str) -> None:
        self.sha256 = sha256
        self._by_name = {m.name: m for m in messages}  # a repeated name: the last, as cantools

    @property
    def messages(self) -> list[MessageTable]:
        return list(self._by_name.values())

    def get_message_by_name(self, name: str) -> MessageTable:
        """The message called ``name``; KeyError if the DBC has none."""
        return self._by_name[name]


def cache_dir() -> Path:
    """Where compiled tables are kept (created on first write)."""
    if root := os.environ.get("TRASSE_CACHE_DIR"):
        return Path(root) / "dbc"
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "trasse" / "dbc"


def load_dbc_tables(path: str | Path, *, strict: bool = False) -> DbcTables:
    """The tables of the DBC at ``path``: from the cache when it holds them for these bytes,
    else compiled through cantools (``cantools.database.load_file(path, strict=strict)``,
    as :attr:`vehicle.profile.VehicleProfile.dbc` loads it) and stored there. Raises what
    cantools raises for a DBC it cannot load, OSError if the DBC cannot be read."""
    sha256 = _sha256(path)
    try:
        cached: Path | None = cache_dir() / f"{sha256}-{'strict-' if strict else ''}v{FORMAT}.json"
    except RuntimeError:  # no home directory to keep a cache in (a service user): compile
        cached = None
    tables = _read(cached, sha256, strict) if cached is not None else None
    if tables is None:
        tables = _compile(path, sha256, strict)
        if cached is not None and _sha256(path) == sha256:  # not edited while cantools read it
            _write(cached, tables, strict, path)
    return tables


def _sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _cantools_stamp() -> str:
    """Which cantools installation compiles the tables, without importing it (0.1 ms): its
    package file's size and modification time; an upgraded or reinstalled cantools has
    another, and its tables are compiled again."""
    from importlib.util import find_spec

    try:
        spec = find_spec("cantools")
        st = os.stat(spec.origin) if spec is not None and spec.origin else None
    except (ImportError, OSError, ValueError):
        st = None
    return "absent" if st is None else f"{st.st_size}-{st.st_mtime_ns}"


def _compile(path: str | Path, sha256: str, strict: bool) -> DbcTables:
    import cantools

    from vehicle.can_fastpath import message_fields

    db = cantools.database.load_file(str(path), strict=strict)
    return DbcTables([MessageTable(m.name, int(m.frame_id), bool(m.is_extended_frame),
                                   int(m.length), tuple(s.name for s in m.signals),
                                   has_xor_checksum(m), message_fields(m))
                      for m in db.messages], sha256)


def _encode(tables: DbcTables, strict: bool, source: str | Path) -> bytes:
    """The cache file: a header line (format, the DBC's hash, the body's hash), then the body,
    the messages as JSON. The body's hash makes any damage to it a miss, not wrong tables."""
    body = json.dumps([{"name": m.name, "frame_id": m.frame_id, "extended": m.is_extended,
                        "length": m.length, "signals": list(m.signal_names),
                        "xor_checksum": m.xor_checksum,
                        "fields": None if m.fields is None else
                        {n: [big, list(field), columns]
                         for n, (big, field, columns) in m.fields.items()}}
                       for m in tables.messages], separators=(",", ":")).encode()
    header = json.dumps({"format": FORMAT, "dbc_sha256": tables.sha256, "strict": strict,
                         "cantools": _cantools_stamp(),
                         "body_sha256": hashlib.sha256(body).hexdigest(),
                         "compiled_from": str(source)}).encode()
    return header + b"\n" + body


def _read(cached: Path, sha256: str, strict: bool) -> DbcTables | None:
    """The tables in ``cached`` if it is a whole, well-formed table of this DBC, else None."""
    try:
        header, _newline, body = cached.read_bytes().partition(b"\n")
        head = json.loads(header)
        if (head["format"] != FORMAT or head["dbc_sha256"] != sha256
                or head["strict"] != strict or head["cantools"] != _cantools_stamp()
                or head["body_sha256"] != hashlib.sha256(body).hexdigest()):
            return None
        messages = []
        for m in json.loads(body):
            fields = m["fields"]
            if fields is not None:
                fields = {n: (_bool(big), _field(n, f), _bool(columns))
                          for n, (big, f, columns) in fields.items()}
            messages.append(MessageTable(
                _str(m["name"]), _int(m["frame_id"]), _bool(m["extended"]), _int(m["length"]),
                tuple(_str(n) for n in m["signals"]), _bool(m["xor_checksum"]), fields))
        return DbcTables(messages, sha256)
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None  # absent, damaged or not ours: compile again


def _write(cached: Path, tables: DbcTables, strict: bool, source: str | Path) -> None:
    """Store the tables atomically (whole or not at all); a cache that cannot be written is
    no error (the next process compiles again)."""
    from vehicle.errors import TrasseError
    from vehicle.safe_output import atomic_open

    try:
        with atomic_open(cached, "wb", inputs=[source], what="compiled DBC cache") as f:
            f.write(_encode(tables, strict, source))
    except (OSError, TrasseError):
        pass


def _field(name: str, f: list[Any]) -> tuple[str, int, int, int, Any, Any]:
    if len(f) != 6 or f[0] != name:
        raise ValueError(f"bad field of {name}")
    _name, shift, mask, sign_bit, scale, offset = f
    for number in (scale, offset):
        if type(number) not in (int, float):
            raise ValueError(f"bad scale or offset of {name}")
    return name, _int(shift), _int(mask), _int(sign_bit), scale, offset


def _int(value: Any) -> int:
    if type(value) is not int or value < 0:
        raise ValueError(f"not a count: {value!r}")
    return value


def _bool(value: Any) -> bool:
    if type(value) is not bool:
        raise ValueError(f"not a flag: {value!r}")
    return value


def _str(value: Any) -> str:
    if type(value) is not str:
        raise ValueError(f"not a name: {value!r}")
    return value
