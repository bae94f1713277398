"""Strict reading of TOML tables: every key typed and range-checked, every unknown key an error.

The one validator behind the vehicle profile (:mod:`vehicle.profile`) and the daemon
configuration (:mod:`logger.daemon.config`). A :class:`Table` knows its dotted name, so an error
says which file, table and key are wrong (``bench.toml: [geometry].wheelbase_m: must be > 0,
not -1``), records which keys were read, and :meth:`Table.finish` rejects the rest as typos.
Written by hand because ``tomllib`` only parses, and a schema library would not word errors
this way; the error class is the caller's (``ProfileError``, ``ConfigError``), so exit codes
stay theirs.
"""

from __future__ import annotations

import difflib
import os
from pathlib import Path
from typing import Any

from vehicle.errors import TrasseError


class Table:
    """A TOML table of file ``where`` named ``name`` ("" for the top level).

    ``suggest_typos``: a missing required key names the nearest key that is there.
    ``base``: the directory relative paths (:meth:`path`) are taken from.
    """

    def __init__(self, where: str, name: str, data: Any, error: type[TrasseError], *,
                 base: Path | None = None, suggest_typos: bool = False) -> None:
        if not isinstance(data, dict):
            raise error(f"{where}: [{name}]: must be a table")
        self.where, self.name, self.data = where, name, data
        self.error, self.base, self.suggest_typos = error, base, suggest_typos
        self.used: set[str] = set()

    def err(self, key: str, msg: str) -> TrasseError:
        where = f"[{self.name}].{key}" if self.name else key
        return self.error(f"{self.where}: {where}: {msg}")

    def get(self, key: str, default: Any = ...) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is ...:
                near = (difflib.get_close_matches(key, [str(k) for k in self.data], n=1)
                        if self.suggest_typos else [])
                hint = f" (found {near[0]!r}: a typo?)" if near else ""
                raise self.err(key, "is required" + hint)
            return default
        return self.data[key]

    def sub(self, key: str, required: bool = False) -> Table | None:
        """The nested table ``key`` (None when absent and not required)."""
        if key not in self.data:
            if required:
                raise self.err(key, "is required")
            return None
        self.used.add(key)
        return Table(self.where, f"{self.name}.{key}" if self.name else key, self.data[key],
                     self.error, base=self.base, suggest_typos=self.suggest_typos)

    def boolean(self, key: str, default: Any = ...) -> bool:
        value = self.get(key, default)
        if not isinstance(value, bool):
            raise self.err(key, f"must be true or false, not {value!r}")
        return value

    def number(self, key: str, default: Any = ..., *, lo: float | None = None,
               hi: float | None = None, strict_lo: bool = False) -> float | None:
        """A float; ``lo``/``hi`` bound it (``strict_lo``: ``> lo``). NaN fails every bound."""
        value = self.get(key, default)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.err(key, f"must be a number, not {value!r}")
        if lo is not None and not (value > lo if strict_lo else value >= lo):
            raise self.err(key, f"must be {'>' if strict_lo else '≥'} {lo}, not {value!r}")
        if hi is not None and not value <= hi:
            raise self.err(key, f"must be ≤ {hi}, not {value!r}")
        return float(value)

    def positive(self, key: str, default: Any = ...) -> float | None:
        """A number > 0 (a length, a count per metre)."""
        return self.number(key, default, lo=0, strict_lo=True)

    def integer(self, key: str, default: Any = ..., lo: int = 0, hi: int | None = None
                ) -> int | None:
        value = self.get(key, default)
        if value is None:
            return None
        if (isinstance(value, bool) or not isinstance(value, int) or value < lo
                or (hi is not None and value > hi)):
            bound = f"in {lo}..{hi}" if hi is not None else f"≥ {lo}"
            raise self.err(key, f"must be an integer {bound}, not {value!r}")
        return value

    def string(self, key: str, default: Any = ..., choices: tuple[str, ...] | None = None,
               *, allow_empty: bool = False) -> str | None:
        value = self.get(key, default)
        if value is None:
            return None
        if not isinstance(value, str) or (not value and not allow_empty):
            raise self.err(key, f"must be a non-empty string, not {value!r}")
        if choices and value not in choices:
            raise self.err(key, f"must be one of {', '.join(choices)}, not {value!r}")
        return value

    def strings(self, key: str) -> tuple[str, ...]:
        """A list of non-empty strings (one string alone counts as a list of one)."""
        value = self.get(key, [])
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list):
            raise self.err(key, f"must be a list of strings, not {value!r}")
        for i, item in enumerate(value):
            if not isinstance(item, str) or not item:
                raise self.err(f"{key}[{i}]", f"must be a non-empty string, not {item!r}")
        return tuple(value)

    def path(self, key: str, default: Any = None) -> Path | None:
        """A path; relative ones are taken from ``base`` (the file's directory).

        Made absolute and normalised by spelling only, never resolved: resolving would follow
        a symlink that sits where a file is to be created and act on the link's target.
        """
        value = self.string(key, default, allow_empty=True)
        if not value:
            return None
        base = self.base if self.base is not None else Path.cwd()
        return Path(os.path.normpath(base / Path(value).expanduser()))

    def finish(self) -> None:
        """Reject the keys nobody read: in a strict file they are typos."""
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise self.err(unknown[0], "unknown key (a typo?)")


