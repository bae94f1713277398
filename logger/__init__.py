"""The logger: CAN buses and NMEA serial ports into MCAP recordings, losing nothing silently.

Sources (``can_source``, ``serial_source``) turn frames and bytes into the records of
:mod:`vehicle.records`; the ``recorder`` writes them through :mod:`vehicle.recording` into
the files ``output`` manages (one file or a rotating directory, valid even on a full disk);
``recover`` salvages a crashed recording. The NMEA framing and decoding it uses live in
:mod:`vehicle` (importers and the simulator share them); the bench traffic that proves a
set-up loses nothing is a developer tool (``tools/bench_traffic.py``, not in the wheel).
``cli_record``/``cli_recover`` are ``trasse record`` and ``trasse recover``; ``daemon`` runs
the recorder as a service.
"""

from vehicle.mdf_support import defer as _defer_asammdf

_defer_asammdf()  # before anything imports can (a second of start-up): vehicle/mdf_support.py
