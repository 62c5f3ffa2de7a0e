"""The CAN log files the offline replay and the bus replay read: which kinds, and a path check.

Both read through python-can's ``LogReader`` (the offline replay parses candump ``.log`` itself,
``offline._candump_frames``), so both accept the kinds it reads, gzip-compressed too, and say the
same about a bad path.
"""

from __future__ import annotations

from pathlib import Path

from can.io.player import MESSAGE_READERS

from .errors import LogError

#: The log kinds python-can reads: candump -L ``.log``, Vector ``.asc`` / ``.blf``, its own
#: ``.csv`` and ``.db``, PCAN ``.trc``, ASAM ``.mf4`` (with asammdf installed).
LOG_SUFFIXES = tuple(MESSAGE_READERS)


def _kind(path: Path) -> str:
    """The log kind of ``path``: its suffix, or the one before ``.gz`` (python-can decompresses)."""
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes[-1:] == [".gz"]:
        suffixes.pop()
    return suffixes[-1] if suffixes else ""


def checked_log_path(path: str | Path) -> Path:
    """``path`` as a Path, once it names an existing file of a kind in ``LOG_SUFFIXES``.

    Raises
    ------
    LogError
        One line naming the path: an unknown kind, nothing there, or not a file (a directory).
    """
    path = Path(path)
    if _kind(path) not in LOG_SUFFIXES:
        raise LogError(f"{path}: unknown log format (use one of {', '.join(LOG_SUFFIXES)}, or one of "
                       "them .gz)")
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if not path.is_file():
        raise LogError(f"{path}: not a file")
    return path
