"""Vehicle and sensor models, the drive simulator, and the record types every package shares."""

from vehicle.mdf_support import defer as _defer_asammdf

_defer_asammdf()  # before anything imports can (a second of start-up): vehicle/mdf_support.py
