"""trasse: in-vehicle logging, replay and map matching (command-line front end)."""

from importlib.metadata import PackageNotFoundError, version

import vehicle  # noqa: F401  (holds asammdf back: vehicle/mdf_support.py)

try:
    __version__ = version("trasse")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"
