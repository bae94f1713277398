"""Plain-Python statements of the compiled loops' arithmetic, as test oracles.

trasse's innermost loops exist once, in C (``vehicle/_odometer.c``, ``matcher/online/_kernels.c``;
the C build is required). The functions here do the same IEEE double operations in the same
order in Python, so the tests can check the C against them bit for bit on random inputs, next
to the worked examples that pin the formulas themselves. Nothing in trasse imports them.
"""
