"""Vehicle and sensor models, the drive simulator, and the record types every package shares."""

from vehicle.cantools_support import defer as _defer_cantools_tester
from vehicle.mdf_support import defer as _defer_asammdf

_defer_asammdf()  # before anything imports can (a second of start-up): vehicle/mdf_support.py
_defer_cantools_tester()  # python-can only when used: vehicle/cantools_support.py
