"""DBC files → cantools databases, and message look-up by name across several files.

Each file is parsed with cantools ``strict=True`` first. Production DBCs often break strict
rules (overlapping signals in a message nobody maps); those are parsed again with
``strict=False`` and a warning naming the file, so one bad message does not take the whole bus.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cantools
from cantools.database import UnsupportedDatabaseFormatError
from cantools.database.can import Database, Message

from ..errors import CodecError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LoadedDbc:
    """One parsed DBC file.

    Attributes
    ----------
    name : str
        File name (``vw_mqb.dbc``), the key a SignalConfig's ``dbc:`` refers to.
    path : Path or None
        Where it was read from; None for a database built in memory.
    db : cantools.database.can.Database
    strict : bool
        False when the file only parsed with cantools ``strict=False``.
    """

    name: str
    path: Path | None
    db: Database
    strict: bool = True


def load_dbc(path: str | Path) -> LoadedDbc:
    """Parse one DBC file, strict first, then lenient with a warning.

    Raises
    ------
    CodecError
        When the file cannot be read or does not parse even with ``strict=False``.
    """
    path = Path(path)
    try:
        db = cantools.database.load_file(path, database_format="dbc", strict=True)
        return LoadedDbc(path.name, path, db, True)
    except OSError as exc:
        raise CodecError(f"{path}: cannot read DBC: {exc.strerror or exc}") from exc
    except (UnsupportedDatabaseFormatError, ValueError) as strict_exc:
        try:
            db = cantools.database.load_file(path, database_format="dbc", strict=False)
        except (UnsupportedDatabaseFormatError, ValueError) as exc:
            raise CodecError(f"{path}: not a valid DBC file: {_short(exc)}") from exc
        log.warning("%s: loaded with strict=False (%s)", path, strict_exc)
        return LoadedDbc(path.name, path, db, False)


def _short(exc: Exception) -> str:
    # cantools quotes the offending line whole: of a binary file, kilobytes of control characters.
    lines = str(exc).splitlines()
    text = "".join(c if c.isprintable() else "?" for c in (lines[0] if lines else type(exc).__name__))
    return text if len(text) <= 160 else text[:160] + "…"


def load_dbcs(paths: Sequence[str | Path], source: str | Path | None = None) -> tuple[LoadedDbc, ...]:
    """Parse every DBC of ``Config.dbc``; two files with one file name are an error.

    ``source``, the config file that lists them, is named with the key (``dbc[i]``) of a file
    that cannot be read or parsed.
    """
    loaded: list[LoadedDbc] = []
    for i, p in enumerate(paths):
        try:
            loaded.append(load_dbc(p))
        except CodecError as exc:
            if not source:
                raise
            raise CodecError(f"{source}: dbc[{i}]: {exc}") from exc
    names = [d.name for d in loaded]
    for n in set(names):
        if names.count(n) > 1:
            same = ", ".join(str(d.path) for d in loaded if d.name == n)
            where = f"{source}: dbc: " if source else ""
            raise CodecError(f"{where}two DBC files share the file name {n} ({same}); rename one")
    return tuple(loaded)


class MessageLookupError(LookupError):
    """A message name that does not resolve to exactly one message.

    ``key`` is the SignalConfig field to fix: ``"message"`` (no such message) or ``"dbc"`` (no
    such file, or the name is in several files and needs ``dbc:``).
    """

    def __init__(self, why: str, key: str):
        super().__init__(why)
        self.key = key


def find_message(dbcs: Sequence[LoadedDbc], name: str, dbc: str | None = None
                 ) -> tuple[LoadedDbc, Message]:
    """The message called ``name``, from the file named ``dbc`` or from the only file holding it.

    Raises
    ------
    MessageLookupError
        With a message for the user: no such message, no such file, or the name is in more
        than one file and ``dbc`` does not pick one. The caller turns it into a ConfigError
        naming its key.
    """
    if dbc is not None:
        pool = [d for d in dbcs if d.name == dbc or (d.path is not None and str(d.path) == dbc)]
        if not pool:
            loaded = ", ".join(d.name for d in dbcs)
            raise MessageLookupError(f"no DBC file named {dbc!r} (loaded: {loaded})", "dbc")
    else:
        pool = list(dbcs)
    hits = []
    for d in pool:
        try:
            hits.append((d, d.db.get_message_by_name(name)))
        except KeyError:
            continue
    if not hits:
        where = dbc if dbc is not None else ", ".join(d.name for d in dbcs) or "no DBC files"
        raise MessageLookupError(f"no message {name!r} in {where}", "message")
    if len(hits) > 1:
        files = ", ".join(d.name for d, _ in hits)
        raise MessageLookupError(f"message {name!r} is defined in {files}; name one with dbc:", "dbc")
    return hits[0]
