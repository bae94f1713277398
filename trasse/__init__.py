"""trasse: in-vehicle logging, replay and map matching (command-line front end)."""

import vehicle  # noqa: F401  (holds asammdf back: vehicle/mdf_support.py)


def __getattr__(name: str) -> str:
    """``__version__`` on first use: ``importlib.metadata`` costs more start-up than most
    commands' own imports, and only ``--version`` and the batch results ask for it."""
    if name != "__version__":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from vehicle.version import software_version

    value = software_version()
    globals()["__version__"] = value
    return value
