"""Offline mode: a logged drive through the estimator, ticking every period of log time.

The frames go through the same ``InputDecoder.decode`` → ``Estimator.step`` path the live loop
uses; only the clock differs (the log's own timestamps instead of ``time.monotonic_ns``). Tick k
is at ``t_first + k·period`` and sees every frame stamped at or before it, so the same frames and
config always give the same estimates, bit for bit. Frames with unusable stamps are screened out
first (``logtime``); a silence in the log longer than ``gap_horizon_s`` is ticked through for
that long only, then the grid's ticks up to the next frame are skipped (not re-anchored: every
tick stays at ``t_first + k·period``) and the replay starts afresh there, so a replay's rows grow
with its frames, never with its stamps.
"""

from __future__ import annotations

import logging
import math
import os
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np

from .config import Config
from .errors import LogError
from .estimator import Estimator
from .io.codec import InputDecoder
from .logfile import checked_log_path
from .logtime import MAX_STAMP_S, StampReport, screen
from .outputs import COLUMNS, N_OUT
from .progress import Progress
from .slots import InputState

#: Log time [s] ticked through in a silence of the log before the ticks up to the next frame are
#: skipped: past the longest input timeout (0.1 s in config/default.yaml), so the CSV shows every
#: input go invalid; a longer timeout in a config lengthens it (``gap_horizon_s``). The ticks
#: skipped would have decayed the friction confidence and lower bounds to nothing (1 s of ticks
#: leaves e⁻¹ of them), so the estimator, inputs and message checks are reset at the next frame
#: instead: nothing from before a gap vouches for the road after it.
GAP_TICKED_S = 1.0

log = logging.getLogger(__name__)


@dataclass
class OfflineResult:
    """Estimates of one replay.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Tick times [s] on the log's clock.
    outputs : ndarray, shape (n, N_OUT)
        One Outputs vector per tick (``estimator_rt.outputs.Out`` columns).
    frames : int
        Frames read from the log (error and remote frames included).
    frames_rejected : int
        Frames not used: the decoder did not accept them (unknown ID, too short, error/remote
        frame) or their stamps were unusable (``stamps.bad`` of them).
    stamps : StampReport
        Frames not used for their stamps, and the gaps in log time (``logtime``).
    """

    t_s: np.ndarray
    outputs: np.ndarray
    frames: int
    frames_rejected: int
    stamps: StampReport


def read_log(path: str | Path) -> Iterator[can.Message]:
    """Frames of a CAN log of any kind python-can reads (``logfile``; candump ``.log``, ``.asc``,
    ``.blf``, ``.csv``, ``.db``, ``.trc``, ``.mf4``, and ``.gz`` of any), in file order.

    Raises
    ------
    LogError
        When the file is missing, of an unknown kind, or unreadable.
    """
    path = checked_log_path(path)
    try:
        reader = can.LogReader(str(path))
    except Exception as exc:  # python-can raises assorted types for unreadable files
        raise LogError(f"{path}: cannot open log: {exc}") from exc
    size = max(os.path.getsize(path), 1)
    progress = Progress(f"replaying {path.name}")
    # A text file being iterated refuses tell(); its binary buffer (read ahead in chunks) does not.
    handle = getattr(reader, "file", None)
    handle = getattr(handle, "buffer", handle)
    i = 0
    try:
        for i, msg in enumerate(reader):
            if handle is not None and i % 2048 == 0:
                progress.update(handle.tell() / size)
            yield msg
    except (ValueError, IndexError, OSError) as exc:
        raise LogError(f"{path}: malformed log after {i} frames: {exc}") from exc
    finally:
        reader.stop()
        progress.done()


class _Frame:
    """The fields of a ``can.Message`` that ``replay`` reads, for the fast candump reader."""

    __slots__ = ("timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "data")

    def __init__(self, timestamp, arbitration_id, is_extended_id, is_remote_frame, is_error_frame, data):
        self.timestamp = timestamp
        self.arbitration_id = arbitration_id
        self.is_extended_id = is_extended_id
        self.is_remote_frame = is_remote_frame
        self.is_error_frame = is_error_frame
        self.data = data


_CAN_ERR_FLAG = 0x20000000
_CAN_ERR_BUSERROR = 0x00000080


def _candump_frames(path: Path) -> Iterator[_Frame]:
    """A candump ``.log`` parsed as python-can's ``CanutilsLogReader`` parses it (same timestamp,
    ID, flags and bytes), without building a ``can.Message`` per line or its data byte by byte:
    a third of a replay's time went there (issue #5).
    """
    size = max(os.path.getsize(path), 1)
    progress = Progress(f"replaying {path.name}")
    i = done = 0
    try:
        with path.open(encoding="utf-8") as fh:
            for i, line in enumerate(fh):
                done += len(line)  # candump is ASCII: characters are bytes
                if i % 2048 == 0:
                    progress.update(done / size)
                parts = line.split()
                if not parts:
                    continue
                frame = parts[2]
                can_id_string, data = frame.split("#", 1)
                can_id = int(can_id_string, 16)
                if data[:1] == "#":  # CAN FD: one flags digit first
                    int(data[1])
                    data = data[2:]
                remote = data[:1] in ("r", "R")
                if remote:
                    payload = bytearray()
                elif len(data) % 2 == 0:
                    payload = bytearray.fromhex(data)
                else:  # python-can reads a lone last digit as a byte of its own
                    payload = bytearray(int(data[j:j + 2], 16) for j in range(0, len(data), 2))
                if can_id & _CAN_ERR_FLAG and can_id & _CAN_ERR_BUSERROR:
                    yield _Frame(float(parts[0][1:-1]), 0, True, False, True, bytearray())
                else:
                    yield _Frame(float(parts[0][1:-1]), can_id & 0x1FFFFFFF, len(can_id_string) > 3, remote,
                                 False, payload)
    except (ValueError, IndexError, OSError) as exc:
        raise LogError(f"{path}: line {i + 1} is not a candump -L frame '(time) interface id#data' "
                       f"({type(exc).__name__}: {exc})") from exc
    finally:
        progress.done()


def stamp_jump_s(decoder: InputDecoder, period_s: float) -> float:
    """The largest step [s] in log time ``logtime.screen`` takes at face value: the longest
    timeout of a mapped input (a longer silence times every input out), at least one period."""
    mapped = decoder.timeouts_s[decoder.mapped]
    return max(float(mapped.max()) if mapped.size else 0.0, period_s)


def gap_horizon_s(jump_s: float, period_s: float) -> float:
    """Log time [s] ticked through in a silence: ``GAP_TICKED_S``, or longer where an input's
    timeout (``jump_s``) needs it to be seen timing out on a tick."""
    return max(GAP_TICKED_S, jump_s + period_s)


def replay(frames: Iterable[can.Message], cfg: Config, on_step=None) -> OfflineResult:
    """Feed frames through decoder and estimator, one estimator step per tick of log time.

    Frames with unusable stamps are not used (``logtime.screen``). Where the log falls silent for
    longer than ``gap_horizon_s``, ticks run on for that long, then skip to the next frame, where
    the replay starts afresh as at the log's start (``GAP_TICKED_S``); where its clock steps back
    for good by more than such a silence, the screen moves the frames after the step to just past
    one, and the replay starts afresh there too; each kind of trouble is one
    warning on the ``estimator_rt.offline`` logger and counted in ``OfflineResult.stamps``.

    ``on_step(estimator, t_tick)``, when given, is called after every step (to read the filters'
    inputs, e.g. for the residuals behind the sideslip weights, ``limit_study``).
    """
    decoder = InputDecoder(cfg)
    estimator = Estimator(cfg, decoder.timeouts_s, decoder.mapped, decoder.quanta_si)
    state = InputState()
    # Every kernel compiled (or loaded from the cache) before the first frame is read, so that a
    # first run's compile time is not taken for replay time by the reader's progress line.
    estimator.warm_up()
    decoder.warm_up()
    period = cfg.loop.period_s
    jump_s = stamp_jump_s(decoder, period)
    gap_s = gap_horizon_s(jump_s, period)
    report = StampReport()

    rows = np.empty((4096, N_OUT))
    times = np.empty(4096)
    n = 0
    rejected = 0
    t_first = None
    k_next = 0

    def tick_until(t_frame: float, t_stop: float) -> None:
        """Step every tick before ``t_frame`` and at or before ``t_stop``."""
        nonlocal n, k_next, rows, times
        while (t_tick := t_first + k_next * period) < t_frame and t_tick <= t_stop:
            if n == rows.shape[0]:
                rows = np.concatenate([rows, np.empty_like(rows)])
                times = np.concatenate([times, np.empty_like(times)])
            rows[n] = estimator.step(state, t_tick)
            times[n] = t_tick
            if on_step is not None:
                on_step(estimator, t_tick)
            n += 1
            k_next += 1

    def skip_to(t_frame: float) -> None:
        """Move ``k_next`` to the first tick at or after ``t_frame``."""
        nonlocal k_next
        k = max(k_next, math.ceil((t_frame - t_first) / period))
        while k > k_next and t_first + (k - 1) * period >= t_frame:  # ceil of a rounded quotient
            k -= 1
        while t_first + k * period < t_frame:
            k += 1
        k_next = k

    last_t = None
    for number, msg, t in screen(frames, jump_s, report, gap_s + period):
        if t_first is None:
            t_first = t
        if last_t is not None and t - last_t > gap_s:
            tick_until(t, last_t + gap_s)
            skipped_from = t_first + k_next * period
            skip_to(t)
            if number not in report.restarts:
                report.gap(number, last_t, t, t_first + k_next * period - skipped_from)
            estimator.reset()
            state.reset()
            decoder.reset_checks()
        tick_until(t, math.inf)
        last_t = t
        if msg.is_error_frame or msg.is_remote_frame:
            rejected += 1
            continue
        if not decoder.decode(msg.arbitration_id, msg.data, t, state, msg.is_extended_id):
            rejected += 1
    if t_first is not None:
        tick_until(np.nextafter(last_t, np.inf), math.inf)  # the tick at the last frame's time, if any
    for line in report.warnings(jump_s, gap_s):
        log.warning("%s", line)
    return OfflineResult(times[:n].copy(), rows[:n].copy(), report.frames, rejected + report.bad, report)


def replay_file(path: str | Path, cfg: Config) -> OfflineResult:
    """``replay`` over a log file; raises LogError for an unreadable or empty log."""
    path = Path(path)
    if path.suffix.lower() == ".log" and path.is_file():
        result = replay(_candump_frames(path), cfg)
    else:
        result = replay(read_log(path), cfg)
    if result.frames == 0:
        raise LogError(f"{path}: no frames in log")
    if result.t_s.size == 0:
        stamps = result.stamps
        raise LogError(f"{path}: no frame with a usable timestamp ({result.frames} frames: "
                       f"{stamps.nonfinite} stamps not finite, "
                       f"{stamps.out_of_range} beyond ±{MAX_STAMP_S:g} s)")
    return result


def write_csv(result: OfflineResult, path: str | Path) -> None:
    """One row per tick: ``t_s`` then every Outputs column, as round-trippable decimals."""
    header = ",".join(("t_s",) + COLUMNS)
    table = np.column_stack([result.t_s, result.outputs])
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.17g")


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a CSV with a header row (estimates or simulator truth) by name."""
    path = Path(path)
    try:
        with path.open(encoding="utf-8") as fh:
            names = fh.readline().strip().split(",")
        with warnings.catch_warnings():  # an empty table is said below, not as numpy's warning
            warnings.simplefilter("ignore", UserWarning)
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        raise LogError(f"{path}: cannot read CSV: {exc}") from exc
    if data.shape[0] == 0:
        raise LogError(f"{path}: no rows below its header")
    if data.shape[1] != len(names):
        raise LogError(f"{path}: header names {len(names)} columns, rows have {data.shape[1]}")
    return {name: data[:, i] for i, name in enumerate(names)}
