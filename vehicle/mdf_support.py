"""asammdf, loaded only when an MDF4 file is read or written.

python-can's table of log formats (``can.io``) imports its MDF4 module, and that imports asammdf
and, through it, pandas: ``import can`` went from 0.22 s to 1.2 s on the project machine
(loaded), for every command that touches CAN, and numexpr put an INFO line on the daemon's log.
:func:`defer` (called by each trasse package's ``__init__``) holds asammdf back, so
python-can treats it as absent; :func:`mf4` brings it in for the MDF4 importer and exporter and
reloads python-can's MDF4 module with it.
"""

from __future__ import annotations

import importlib
import sys
from types import ModuleType

from vehicle.errors import TrasseError

_HELD = "asammdf"


def defer() -> None:
    """Make ``import asammdf`` fail (as if it were not installed) until :func:`mf4` runs."""
    if _HELD not in sys.modules:
        sys.modules[_HELD] = None  # type: ignore[assignment]  # the import system's "absent"


def mf4() -> ModuleType:
    """python-can's ``can.io.mf4`` with asammdf loaded (``MF4Reader``, ``MF4Writer``)."""
    if _HELD in sys.modules and sys.modules[_HELD] is None:
        del sys.modules[_HELD]
    import can.io.mf4 as module

    if module.asammdf is None:  # imported while asammdf was held back (or it is missing)
        try:
            importlib.import_module(_HELD)
        except ImportError:
            raise TrasseError("MDF4 needs asammdf, which is not installed: "
                              "pip install 'asammdf>=8,<9'") from None
        module = importlib.reload(module)
    return module
