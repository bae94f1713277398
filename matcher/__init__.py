"""Map matching by heading and curvature profiles and by coordinates (Czommer 2000)."""

from vehicle.mdf_support import defer as _defer_asammdf

_defer_asammdf()  # before anything imports can (a second of start-up): vehicle/mdf_support.py
