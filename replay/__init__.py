"""Replay: play trasse recordings in host-time order into sinks, and convert other tools' logs.

``replay.reader`` reads (fast, several files merged, damage tolerated), ``replay.player``
schedules (real time, ``rate``, or as fast as possible), ``replay.sinks`` deliver (in-process
callback, python-can bus, serial/pty, stdout), ``replay.importers`` and ``replay.exporters``
convert from and to other formats.
"""

from vehicle.mdf_support import defer as _defer_asammdf

_defer_asammdf()  # before anything imports can (a second of start-up): vehicle/mdf_support.py
