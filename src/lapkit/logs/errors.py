"""The one error class of :mod:`lapkit.logs`."""

from __future__ import annotations

from lapkit.errors import InputError


class LogError(InputError):
    """A log file cannot be read or written: one line naming the file and what is wrong."""
