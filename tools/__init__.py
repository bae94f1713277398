"""Developer tools: code the tests and benchmarks use that the installed package does not ship.

Top-level on purpose: ``pyproject.toml`` packages only ``trasse``, ``vehicle``, ``logger``,
``replay`` and ``matcher``, so nothing here reaches the wheel (``tests/foundation/test_wheel.py``
checks). Tests may import from here; they do not import ``benchmarks``.
"""

import vehicle  # noqa: F401  (holds asammdf back before a tool imports can: vehicle/mdf_support.py)
