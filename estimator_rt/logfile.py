"""The CAN log files the offline replay and the bus replay read: which kinds, and a path check.

Both read through python-can's ``LogReader`` (the offline replay parses candump ``.log`` itself,
``offline._candump_frames``), so both accept the same kinds and say the same about a bad path.
"""

from __future__ import annotations

from pathlib import Path

from .errors import LogError

#: The log kinds both replays read: candump -L, Vector ASC, Vector BLF.
LOG_SUFFIXES = (".log", ".asc", ".blf")


def checked_log_path(path: str | Path) -> Path:
    """``path`` as a Path, once it names an existing file of a kind in ``LOG_SUFFIXES``.

    Raises
    ------
    LogError
        One line naming the path: an unknown kind, nothing there, or not a file (a directory).
    """
    path = Path(path)
    if path.suffix.lower() not in LOG_SUFFIXES:
        raise LogError(f"{path}: unknown log format (use one of {', '.join(LOG_SUFFIXES)})")
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if not path.is_file():
        raise LogError(f"{path}: not a file")
    return path
