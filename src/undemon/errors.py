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

    def __init__(self, path: str | Path, message: str, line: int | None = None) -> None:
        self.path = str(path)
        self.line = line
        self.reason = message
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")


class ConfigError(UndemonError):
    """A configuration cannot work; the message names the config key, e.g. ``data.height``."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(f"config key '{key}': {message}")
