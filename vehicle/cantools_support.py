"""cantools without python-can, until something asks for ``cantools.tester``.

``import cantools`` runs ``cantools/__init__``, which imports its bus tester, and the tester
imports python-can (every log format, asyncio, sqlite3): about 60 ms of CPU on the project
machine for each command that only reads a DBC (``trasse match``, ``timeref``, ``decode``),
a sixth of ``trasse match``'s time to its first epoch. :func:`defer` (called by
``vehicle/__init__``, before anything imports cantools) puts a stand-in for the tester in
``sys.modules``; the first attribute anyone reads from it imports the real tester, and with
it python-can, so ``cantools.tester.Tester`` works as before.
"""

from __future__ import annotations

import importlib
import sys
from types import ModuleType

_TESTER = "cantools.tester"


class _DeferredTester(ModuleType):
    """``cantools.tester`` until first use: then the real module, in its place everywhere."""

    def __getattr__(self, name: str) -> object:  # no typing import: every command loads this
        if sys.modules.get(_TESTER) is self:
            del sys.modules[_TESTER]
        real = importlib.import_module(_TESTER)
        package = sys.modules.get("cantools")
        if package is not None and getattr(package, "tester", None) is self:
            package.tester = real
        return getattr(real, name)


def defer() -> None:
    """Hold ``cantools.tester`` (and python-can) back until it is used; a no-op once
    cantools is imported."""
    if "cantools" not in sys.modules and _TESTER not in sys.modules:
        sys.modules[_TESTER] = _DeferredTester(_TESTER)
