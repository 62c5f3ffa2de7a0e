"""Decode-time benchmark: the compiled InputDecoder against cantools ``decode_message``.

Both decode the same frames (one payload per mapped message, encoded by cantools with each
signal at the middle of its DBC range) as bytearrays, as python-can delivers them, each including its frame
ID look-up. cantools decodes every signal of the message into a new dict; the compiled decoder
decodes the mapped signals, converts them to SI and writes the InputState, which is the work the
loop needs.
"""

from __future__ import annotations

import gc
import statistics
import time

from ..config import Config
from ..slots import InputState
from .codec import InputDecoder
from .dbc import find_message, load_dbcs


def _sample_frames(cfg: Config, dbcs) -> list[tuple[int, bytearray, bool, object]]:
    frames, seen = [], set()
    for scfg in cfg.signals.values():
        dbc, msg = find_message(dbcs, scfg.message, scfg.dbc)
        if (msg.frame_id, msg.is_extended_frame) in seen:
            continue
        seen.add((msg.frame_id, msg.is_extended_frame))
        raw = {}
        for s in msg.signals:
            lo = s.minimum if s.minimum is not None else s.offset
            hi = s.maximum if s.maximum is not None else s.offset
            r = round(((lo + hi) / 2.0 - s.offset) / s.scale)
            f_lo, f_hi = (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed \
                else (0, (1 << s.length) - 1)
            raw[s.name] = min(max(r, f_lo), f_hi)  # DBC ranges can exceed the field
        data = bytearray(msg.encode(raw, scaling=False, strict=False))
        frames.append((msg.frame_id, data, bool(msg.is_extended_frame), dbc.db))
    return frames


def bench_decode(cfg: Config, n: int = 20000, runs: int = 15) -> dict:
    """Median decode time per frame of the compiled decoder and of cantools.

    Parameters
    ----------
    cfg : Config
        Its DBC files and signal map (e.g. ``load_config("config/default.yaml")``).
    n : int
        Frames per timed run (cycling over the mapped messages).
    runs : int
        Timed runs of each decoder; the median is reported.

    Returns
    -------
    dict
        ``messages``, ``frames_per_run``, ``runs``, ``codec_ns_per_frame`` and
        ``cantools_ns_per_frame`` (medians over runs), their ``_min`` variants, and
        ``speedup`` (cantools median / codec median).
    """
    dbcs = load_dbcs(cfg.dbc, cfg.source)
    dec = InputDecoder(cfg, dbcs)
    frames = _sample_frames(cfg, dbcs)
    seq = [frames[i % len(frames)] for i in range(n)]
    state = InputState()

    def run_codec() -> int:
        t0 = time.perf_counter_ns()
        for fid, data, ext, _db in seq:
            dec.decode(fid, data, 0.0, state, ext)
        return time.perf_counter_ns() - t0

    def run_cantools() -> int:
        t0 = time.perf_counter_ns()
        for fid, data, _ext, db in seq:
            db.decode_message(fid, data, decode_choices=False)
        return time.perf_counter_ns() - t0

    run_codec()
    run_cantools()
    codec, cantools_ = [], []
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(runs):
            codec.append(run_codec() / n)
            cantools_.append(run_cantools() / n)
    finally:
        if was_enabled:
            gc.enable()
    c_med, t_med = statistics.median(codec), statistics.median(cantools_)
    return {
        "messages": len(frames),
        "frames_per_run": n,
        "runs": runs,
        "codec_ns_per_frame": c_med,
        "cantools_ns_per_frame": t_med,
        "codec_ns_per_frame_min": min(codec),
        "cantools_ns_per_frame_min": min(cantools_),
        "speedup": t_med / c_med,
    }
