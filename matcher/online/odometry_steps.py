"""The file path's per-step wheel odometry for the online engine.

``OnlineMatcher._odometry`` is the live path, one measurement at a time; for a file the engine
hands whole runs of steps between fixes to :func:`run`, the same float operations in the same
order (bit for bit: ``tests/online/test_feed_run.py``), compiled: ``_kernels.c`` documents its
arguments, ``tests/oracles/kernels.py`` states it in Python.
"""

from __future__ import annotations

from matcher.online._kernels import odometry_loop as run  # built by pip install

__all__ = ["run"]
