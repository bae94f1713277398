"""Errors that carry enough context (file, line, key, frame) for a user to act on them.

Each error says which exit status it stands for: 1 for bad data or a runtime failure, 2 for
bad usage or configuration (the convention of argparse and of systemd's
``RestartPreventExitStatus``), so the CLI never has to guess.
"""

from __future__ import annotations


class TrasseError(Exception):
    """Base of every error trasse reports to a user; the CLI prints it without a traceback."""

    #: the process exit status this error stands for (1: bad data or runtime failure)
    exit_code: int = 1


class UsageError(TrasseError):
    """Bad usage or configuration: a flag, an output that would clobber an input, a config."""

    exit_code = 2


class ProfileError(UsageError):
    """A vehicle profile is invalid; the message names the file and the offending key."""


class RecordingError(TrasseError):
    """An MCAP recording cannot be written or read as the trasse layout expects."""
