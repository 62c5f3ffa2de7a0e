"""The input/output mapping of a config as a table, for ``estimator-rt check-config``.

Inputs: each slot with the DBC message, frame ID and signal it is read from and how the value
becomes SI. Outputs: each frame the loop sends, its ID, length, period and signals.
"""

from __future__ import annotations

from ..config import Config
from ..slots import Slot
from .dbc import MessageLookupError, find_message


def _table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in [header, *rows]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _to_si(scfg) -> str:
    parts = []
    if scfg.factor != 1.0:
        parts.append(f"x {scfg.factor:.6g}")
    if scfg.offset != 0.0:
        parts.append(f"+ {scfg.offset:g}")
    if scfg.invert:
        parts.append("inverted")
    if scfg.sign_signal:
        parts.append(f"negative when {scfg.sign_signal} = {scfg.sign_negative_value}")
    if not scfg.range_check:
        parts.append("no range check")
    return ", ".join(parts) or "as is"


def mapping_table(cfg: Config, dbcs) -> str:
    """Both tables as text; the signal map must already have passed ``InputDecoder``."""
    rows = []
    for slot in Slot:
        scfg = cfg.signals.get(slot.name.lower())
        if scfg is None:
            rows.append([slot.name.lower(), "-", "-", "(not mapped)", "", ""])
            continue
        try:
            dbc, msg = find_message(dbcs, scfg.message, scfg.dbc)
        except MessageLookupError as exc:
            rows.append([slot.name.lower(), scfg.message, "?", scfg.signal, str(exc), ""])
            continue
        fid = f"0x{msg.frame_id:X}" + (" ext" if msg.is_extended_frame else "")
        unit = msg.get_signal_by_name(scfg.signal).unit or ""
        signal = f"{scfg.signal} [{unit}]" if unit else scfg.signal
        rows.append([slot.name.lower(), f"{msg.name} ({dbc.name})", fid, signal, _to_si(scfg),
                     f"{scfg.timeout_s * 1e3:g} ms"])
    inputs = _table(["input slot", "message (DBC)", "ID", "signal [unit]", "to SI", "timeout"], rows)

    period = f"{cfg.loop.period_s * 1e3:g} ms"
    status = f"{cfg.outputs.status_period_s * 1e3:g} ms"
    rows = []
    for name, every in ((cfg.outputs.sideslip_message, period), (cfg.outputs.friction_message, period),
                        (cfg.outputs.friction_state_message, period),
                        (cfg.outputs.status_message, status), (cfg.outputs.health_message, status)):
        try:
            _dbc, msg = find_message(dbcs, name)
        except MessageLookupError as exc:
            rows.append([name, "?", "", every, str(exc)])
            continue
        # Byte 0 and bits 8-11 are the E2E checksum and alive counter (the codec checks the layout).
        signals = ", ".join(s.name for s in msg.signals if (s.start, s.length) not in ((0, 8), (8, 4)))
        rows.append([name, f"0x{msg.frame_id:X}", f"{msg.length} B", every, f"CRC, counter, {signals}"])
    outputs = _table(["output frame", "ID", "length", "every", "signals"], rows)
    return f"{inputs}\n\n{outputs}"
