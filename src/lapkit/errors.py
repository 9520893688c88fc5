"""One error family for lapkit.

Every user-facing mistake (a missing file, a bad TOML key, an unknown track) raises a
:class:`LapkitError` subclass whose message is one line naming the file or key and what is
wrong. The CLI turns these into ``error: <message>`` and exit code 2, never a traceback.
"""

from __future__ import annotations

from pathlib import Path


class LapkitError(Exception):
    """Base class of every error lapkit raises on purpose."""


class InputError(LapkitError):
    """A user-supplied file or value is unreadable or invalid.

    ``source`` (a path or a name) is prefixed to the message so the user knows where to look.
    """

    def __init__(self, message: str, source: str | Path | None = None) -> None:
        self.source = None if source is None else str(source)
        self.detail = message
        super().__init__(message if source is None else f"{source}: {message}")


class ParameterError(InputError):
    """A parameter file has an unknown, missing or out-of-range key."""


class TrackError(InputError):
    """A track cannot be found, read, or built."""


class OutputExistsError(LapkitError):
    """An output file exists and ``--force`` was not given."""
