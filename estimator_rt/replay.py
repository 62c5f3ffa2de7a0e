"""Live replay: a logged drive played onto a CAN bus at its recorded pace (``estimator-rt replay``).

Frames come from python-can's ``LogReader`` (candump ``-L`` ``.log`` as the simulator and
``candump -L`` on a car write it, ``.asc``, ``.blf``, ...) and are paced by ``MessageSync``.
``speed`` and ``loop`` are applied before pacing, by rewriting each frame's timestamp onto one
playback time line (log time divided by ``speed``, each further pass shifted by one log span plus
one mean frame gap); ``duration_s`` ends that line. So which frames are sent depends only on the
log and the options, never on how the machine keeps up: a late send is sent late, not dropped.
"""

from __future__ import annotations

import itertools
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import can

from .errors import BusError, LogError
from .logfile import checked_log_path

#: Consecutive failed sends after which the bus is taken to be gone, not just busy.
MAX_CONSECUTIVE_SEND_ERRORS = 100


@dataclass
class ReplayStats:
    """What one replay did.

    Attributes
    ----------
    frames_sent : int
        Frames the bus accepted.
    frames_skipped : int
        Error frames in the log (a node cannot send them) not played.
    send_errors : int
        Sends the bus refused (full queue, CAN FD frame on a classic bus, ...).
    passes : int
        Passes over the log begun (more than 1 only with ``loop``).
    log_span_s : float
        First to last frame of one pass [s of log time]; 0 when the first pass did not end.
    wall_s : float
        Wall-clock time of the replay [s].
    stopped : bool
        True when ``should_stop`` ended it early.
    """

    frames_sent: int = 0
    frames_skipped: int = 0
    send_errors: int = 0
    passes: int = 0
    log_span_s: float = 0.0
    wall_s: float = 0.0
    stopped: bool = False


def read_frames(path: str | Path) -> Iterator[tuple[can.Message, float]]:
    """Frames of one log file with the fraction of the file read so far.

    Raises
    ------
    LogError
        When the file is missing, of a kind python-can cannot read, or malformed.
    """
    path = checked_log_path(path)
    try:
        reader = can.LogReader(str(path))
    except Exception as exc:  # python-can raises assorted types for unknown or unreadable files
        raise LogError(f"{path}: cannot open log: {exc}") from exc
    size = max(os.path.getsize(path), 1)
    # A text file being iterated refuses tell(); its binary buffer (read ahead in chunks) does not.
    handle = getattr(reader, "file", None)
    handle = getattr(handle, "buffer", handle)
    fraction = 0.0
    i = 0
    try:
        for i, msg in enumerate(reader):
            if handle is not None and i % 256 == 0:
                fraction = min(handle.tell() / size, 1.0)
            yield msg, fraction
    except (ValueError, IndexError, OSError) as exc:
        raise LogError(f"{path}: malformed log after {i} frames: {exc}") from exc
    finally:
        reader.stop()


class _Timeline:
    """The frames of all passes with timestamps on the playback clock (see the module docstring)."""

    def __init__(self, path: Path, speed: float, loop: bool, duration_s: float | None, stats: ReplayStats):
        self.path, self.speed, self.loop, self.duration_s, self.stats = path, speed, loop, duration_s, stats
        self.fraction = 0.0
        self.log_time_s = 0.0

    def __iter__(self) -> Iterator[can.Message]:
        t_first = None
        offset = 0.0
        while True:
            self.stats.passes += 1
            n = 0
            t_last = None
            for msg, fraction in read_frames(self.path):
                self.fraction = fraction
                if t_first is None:
                    t_first = msg.timestamp
                t_last = msg.timestamp
                n += 1
                self.log_time_s = offset + msg.timestamp - t_first
                t_play = self.log_time_s / self.speed
                if self.duration_s is not None and t_play > self.duration_s:
                    return
                if msg.is_error_frame:
                    self.stats.frames_skipped += 1
                    continue
                msg.timestamp = t_play
                yield msg
            self.fraction = 1.0  # the reader's position lags the read-ahead buffer: the pass is done
            if n == 0:
                if self.stats.passes == 1:
                    raise LogError(f"{self.path}: no frames in log")
                return
            if self.stats.passes == 1:
                self.stats.log_span_s = t_last - t_first
            if not self.loop:
                return
            span = self.stats.log_span_s
            offset += span + (span / (n - 1) if n > 1 else 0.001)


class _StatusLine:
    """One progress line on a terminal (redrawn), or a plain line every ``every_s`` elsewhere."""

    def __init__(self, stream, every_s: float | None = None):
        self.stream = stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.every_s = every_s if every_s is not None else (0.25 if self.tty else 10.0)
        self.next_s = time.monotonic() + self.every_s

    def update(self, text: str, final: bool = False) -> None:
        now = time.monotonic()
        if not final and now < self.next_s:
            return
        self.next_s = now + self.every_s
        if self.tty:
            self.stream.write(f"\r{text}\x1b[K" + ("\n" if final else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()


def play(log_path: str | Path, bus: can.BusABC, *, speed: float = 1.0, loop: bool = False,
         duration_s: float | None = None, skip_s: float = 60.0, status_stream=None,
         status_every_s: float | None = None, should_stop: Callable[[], bool] | None = None) -> ReplayStats:
    """Send a log's frames onto ``bus`` at their recorded pace.

    Parameters
    ----------
    log_path : path
        Any log python-can's ``LogReader`` reads (``.log`` candump -L, ``.asc``, ``.blf``, ...).
    bus : can.BusABC
        An open bus; it is not shut down here.
    speed : float
        Playback rate: 2 plays twice as fast as recorded.
    loop : bool
        Start over at the end, until ``duration_s`` or ``should_stop``.
    duration_s : float, optional
        Stop after this much playback time [s] (wall clock at the intended pace).
    skip_s : float
        Silences in the log longer than this [s, playback time] are cut to it (``MessageSync``).
    status_stream : file, optional
        Where the progress line goes; None for no progress line.
    status_every_s : float, optional
        Progress line interval; 0.25 s on a terminal, else 10 s.
    should_stop : callable, optional
        Polled before each frame; True ends the replay (a signal handler sets it).

    Returns
    -------
    ReplayStats

    Raises
    ------
    LogError
        When the log cannot be read or holds no frames.
    BusError
        When the bus refuses ``MAX_CONSECUTIVE_SEND_ERRORS`` frames in a row.
    ValueError
        For a speed or duration that is not a positive finite number.
    """
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be a positive number, not {speed}")
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration must be a positive number of seconds, not {duration_s}")
    stats = ReplayStats()
    timeline = _Timeline(Path(log_path), speed, loop, duration_s, stats)
    line = _StatusLine(status_stream, status_every_s) if status_stream is not None else None
    label = f"replay {Path(log_path).name} → {bus.channel_info} at {speed:g}×"
    t0 = time.monotonic()
    consecutive_errors = 0

    def report(final: bool = False) -> None:
        if line is not None:
            line.update(f"{label}: pass {stats.passes}, {100 * timeline.fraction:3.0f} % of file, "
                        f"{timeline.log_time_s:.1f} s of log, {stats.frames_sent} frames sent"
                        + (f", {stats.send_errors} refused" if stats.send_errors else ""), final)

    frames = iter(timeline)
    # MessageSync starts its clock when iteration starts: open the log and read the first frame
    # before, or the first frames go out late and the rest in a burst to catch up.
    first = next(frames, None)
    paced = can.MessageSync(itertools.chain([first] if first is not None else [], frames), timestamps=True,
                            skip=skip_s)
    for msg in paced:
        if should_stop is not None and should_stop():
            stats.stopped = True
            break
        try:
            bus.send(msg)
        except can.CanError as exc:
            stats.send_errors += 1
            consecutive_errors += 1
            if consecutive_errors >= MAX_CONSECUTIVE_SEND_ERRORS:
                raise BusError(f"{bus.channel_info}: {consecutive_errors} sends refused in a row, "
                               f"last: {exc}") from exc
            continue
        consecutive_errors = 0
        stats.frames_sent += 1
        report()
    stats.wall_s = time.monotonic() - t0
    report(final=True)
    return stats


def open_bus(interface: str, channel: str) -> can.BusABC:
    """A python-can bus for sending; one clear error when it cannot be opened.

    Raises
    ------
    ValueError
        When python-can has no such interface (an argument error).
    BusError
        When the interface exists but the bus does not open (no SocketCAN, no such device, ...).
    """
    if interface not in can.interfaces.BACKENDS:
        raise ValueError(f"unknown CAN interface {interface!r}; python-can has: "
                         f"{', '.join(sorted(can.interfaces.BACKENDS))}")
    try:
        return can.Bus(interface=interface, channel=channel)
    except (can.CanError, OSError, ImportError) as exc:
        raise BusError(f"cannot open {interface} bus on {channel}: {exc}") from exc

