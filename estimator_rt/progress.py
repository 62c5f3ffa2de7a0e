"""A one-line progress bar on stderr for long offline work (quiet for short runs)."""

from __future__ import annotations

import sys
import time


class Progress:
    """Shows ``label [#####.....] 42 % 3.1 s`` once a run has taken longer than ``after_s``.

    Parameters
    ----------
    label : str
        What is being done.
    after_s : float
        Stay silent for runs shorter than this; most runs then print nothing.
    stream : file
        Where to draw; a non-terminal gets a plain line every ``10 %`` instead of redraws.
    """

    def __init__(self, label: str, *, after_s: float = 2.0, stream=None):
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.monotonic()
        self._next_draw = self.t0 + after_s
        self._last_decile = -1
        self.shown = False

    def update(self, fraction: float) -> None:
        now = time.monotonic()
        if now < self._next_draw:
            return
        fraction = min(max(fraction, 0.0), 1.0)
        if self.tty:
            self._next_draw = now + 0.2
            bar = "#" * int(30 * fraction)
            self.stream.write(f"\r{self.label} [{bar:<30}] {100 * fraction:3.0f} % {now - self.t0:5.1f} s")
        else:
            decile = int(10 * fraction)
            if decile == self._last_decile:
                return
            self._last_decile = decile
            self.stream.write(f"{self.label}: {100 * fraction:3.0f} % after {now - self.t0:.1f} s\n")
        self.stream.flush()
        self.shown = True

    def done(self) -> None:
        if self.shown:
            elapsed = time.monotonic() - self.t0
            end = "\n" if self.tty else ""
            self.stream.write(f"{end}{self.label}: done in {elapsed:.1f} s\n")
            self.stream.flush()
