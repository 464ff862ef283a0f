"""Error types whose messages name the offending file/line/key, so entry points can print one clear line
instead of a traceback."""

from __future__ import annotations

from pathlib import Path


class UndemonError(Exception):
    """Base class of every error the project raises on purpose (bad input, bad config)."""


class DataError(UndemonError):
    """A dataset file is missing, unreadable or malformed.

    The message always starts with the path (and the 1-based line for text files), then says what was
    expected, e.g. ``splits/test_files.txt:12: expected '<folder> <frame> <l|r>', got 'foo'``.
    """

    def __init__(self, path: str | Path, message: str | None = None, line: int | None = None) -> None:
        if message is None:
            # Re-created from text: torch's DataLoader re-raises a worker's exception in the main process
            # as ``DataError(formatted worker traceback)``, and unpickling passes ``str(error)``. The
            # original one-line message is the text's last line, after "DataError: " for a traceback.
            path, message, line = _split_message(str(path))
        self.path = str(path)
        self.line = line
        self.reason = message
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")


def _split_message(text: str) -> tuple[str, str, int | None]:
    """``(path, reason, line)`` of a DataError message ``<path>[:<line>]: <reason>`` (or a traceback
    whose last line is ``...DataError: <message>``)."""
    last = text.rstrip().rsplit("\n", 1)[-1]
    _traceback, sep, message = last.partition("DataError: ")
    where, _, reason = (message if sep else last).partition(": ")
    path, colon, line = where.rpartition(":")
    if colon and line.isdigit():
        return path, reason, int(line)
    return where, reason, None


class ConfigError(UndemonError):
    """A configuration cannot work; the message names the config key, e.g. ``data.height``."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(f"config key '{key}': {message}")
