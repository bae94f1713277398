"""The installed trasse's version, from the package metadata: one lookup for ``trasse
--version``, the recordings' metadata and the batch results (a module of its own so that
``--version`` imports nothing else)."""

from __future__ import annotations

__all__ = ["software_version"]


def software_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("trasse")
    except PackageNotFoundError:  # a source tree that was never installed
        return "0.0.0+unknown"
