"""A log's timestamps made fit for a tick grid: bad stamps screened out, gaps measured.

Offline replay puts each frame on the first tick at or after its stamp, so one wrong stamp
moves everything after it: an ``inf`` or a stamp 10⁵ s ahead would make the replay tick
through the void, one restamped frame would drag the rest of the drive onto its time. The
rules, each for one kind of stamp (``jump_s`` is the longest input timeout: a step in log time
longer than that is one no input can have spanned without timing out):

* a non-finite stamp (``nan``, ``inf``) is not used, nor one beyond ±``MAX_STAMP_S`` or moved
  there by a step back's offset (below);
* a stamp more than ``jump_s`` ahead of the log clock (the newest stamp used so far) is held
  back, and so are the frames after it, up to ``CONFIRM_FRAMES`` of them. If one of them is
  stamped more than ``jump_s`` before the first held one, the held frames jumped alone and are
  not used (outliers); once ``CONFIRM_FRAMES`` are held without that, the jump is real (a gap,
  which ``offline.replay`` bounds) and they are used, by the rules below. The log's first frame
  is held for one frame only: an outlier if the next comes back, else it sets the clock. At the
  end of the log, held frames are used if there are two or more of them or nothing was used
  before; a lone one is an outlier: nothing confirms it;
* a stamp more than ``jump_s`` behind the log clock is held back too, with the frames after it
  that stay behind at its level (within ``jump_s`` of the newest of them), up to
  ``CONFIRM_FRAMES`` of them. If one comes back within ``jump_s`` of the clock (or ahead of it),
  the held ones are not used: time on the tick grid does not run backwards, and a frame that old
  would land on a tick long after it was sent; if one lies at another level behind the clock,
  the held ones were strays, not used, and it starts a new hold. Once ``CONFIRM_FRAMES`` frames
  with usable stamps are held, the log's clock stepped back for good (a logger restarted, epoch
  stamps followed by relative ones, a clock corrected): every frame from the first held one on
  counts at its stamp plus one offset, and no frame after the step is lost. A step shorter than
  ``restart_s`` puts that frame at the clock, so the drive goes on as one stream; a longer one
  puts it ``restart_s`` after the clock, where the replay sees a silence and starts afresh
  (``StampReport.restarts``): such a step may be where another log begins. Held frames the log
  ends on are not used (nothing confirms the step);
* a stamp behind the clock by ``jump_s`` or less (merged logs: a few ms out of order) counts at
  the clock's time, as it always did.

So a log whose stamps never step by more than ``jump_s`` passes unchanged, frame for frame
(holding frames back delays them, never reorders them), and one whose clock steps back passes
with the frames after each step moved later by that step's offset, in their order.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

#: Frames held after a jump ahead before it is taken as real: a burst restamped together (a
#: logger's buffer written out with a wrong clock) up to this long is screened out as outliers;
#: 32 frames is 64 ms of the simulated drives' bus, 3 cycles of its 50 Hz messages, 6 of its 100 Hz.
CONFIRM_FRAMES = 32

#: Stamps beyond ± this [s] are not used: no log clock in seconds reads that (it is the year 2286
#: as a Unix time; epoch milliseconds or nanoseconds read as seconds are past it), and beyond it
#: float64 spacing (2 µs at 1e10 s) would start to blur the tick grid ``t_first + k·period``.
MAX_STAMP_S = 1e10


@dataclass
class StampReport:
    """What the screen and the replay found wrong with a log's time.

    Attributes
    ----------
    frames : int
        Frames read.
    nonfinite, out_of_range, outliers, behind : int
        Frames not used: stamp ``nan`` / ``inf``; beyond ±``MAX_STAMP_S``; jumped more than
        ``jump_s`` ahead and a frame after it came back; more than ``jump_s`` behind the log
        clock.
    first_bad : tuple (int, float) or None
        (frame number, 1-based in file order; its stamp [s]) of the first frame not used for
        its stamp.
    gaps : int
        Silences in the log longer than ``offline.replay``'s ``gap_s``, each ticked through
        for ``gap_s`` only.
    gap_skipped_s : float
        Log time [s] inside those gaps that got no ticks.
    first_gap : tuple (int, float, float) or None
        (frame number after the first gap; the stamps [s] before and after it).
    steps_back : int
        Times the log clock stepped back for good; the frames after each count at their stamp
        plus an offset, summed in ``shift_s``.
    shift_s : float
        The offset [s] of the last frames: the sum of the steps' offsets.
    first_step_back : tuple (int, float, float) or None
        (frame number of the first frame after the first step; the log clock [s] before it and
        that frame's stamp [s]).
    restarts : set of int
        Numbers of the first frames after the steps back long enough for the replay to start
        afresh there: it does, but they are no silence in the log and count in no gap.
    """

    frames: int = 0
    nonfinite: int = 0
    out_of_range: int = 0
    outliers: int = 0
    behind: int = 0
    first_bad: tuple[int, float] | None = None
    gaps: int = 0
    gap_skipped_s: float = 0.0
    first_gap: tuple[int, float, float] | None = None
    steps_back: int = 0
    shift_s: float = 0.0
    first_step_back: tuple[int, float, float] | None = None
    restarts: set[int] = field(default_factory=set)

    @property
    def bad(self) -> int:
        """Frames not used because of their stamps."""
        return self.nonfinite + self.out_of_range + self.outliers + self.behind

    def _note_bad(self, number: int, stamp: float) -> None:
        # held frames are judged late: keep the earliest in file order
        if self.first_bad is None or number < self.first_bad[0]:
            self.first_bad = (number, stamp)

    def gap(self, number: int, t_before_s: float, t_after_s: float, skipped_s: float) -> None:
        """Note a gap before frame ``number`` of which ``skipped_s`` seconds got no ticks."""
        self.gaps += 1
        self.gap_skipped_s += skipped_s
        if self.first_gap is None:
            self.first_gap = (number, t_before_s, t_after_s)

    def warnings(self, jump_s: float, gap_s: float) -> list[str]:
        """One line per kind of trouble found, for the log; empty for a clean log."""
        lines = []
        if self.bad:
            number, stamp = self.first_bad
            kinds = ", ".join(f"{n} {why}" for n, why in (
                (self.nonfinite, "not finite"),
                (self.out_of_range, f"beyond ±{MAX_STAMP_S:g} s"),
                (self.outliers, f"jumping more than {jump_s:g} s ahead alone"),
                (self.behind, f"more than {jump_s:g} s behind the log clock")) if n)
            lines.append(f"{self.bad} frame(s) not used for their timestamps ({kinds}); the first: "
                         f"frame {number}, stamp {stamp!r}")
        if self.steps_back:
            number, before, after = self.first_step_back
            lines.append(f"log clock stepped back {self.steps_back} time(s) by more than {jump_s:g} s, "
                         f"for good: the frames after each count from the log clock on "
                         f"({len(self.restarts)} of the steps long enough to start the replay afresh), "
                         f"{self.shift_s:+.6f} s from their stamps after the last; the first: frame "
                         f"{number}, stamp {after!r} after {before!r}")
        if self.gaps:
            number, before, after = self.first_gap
            lines.append(f"{self.gaps} gap(s) in log time longer than {gap_s:g} s, ticked through for "
                         f"{gap_s:g} s each, {self.gap_skipped_s:.3f} s without ticks in all; the first: "
                         f"{after - before:.3f} s before frame {number} ({before!r} s -> {after!r} s)")
        return lines


def screen(frames: Iterable, jump_s: float, report: StampReport, restart_s: float
           ) -> Iterator[tuple[int, object, float]]:
    """The frames to use, with the time each counts at; rules in the module docstring.

    Parameters
    ----------
    frames : iterable of can.Message-like
        Anything with a float ``timestamp`` [s], in file order.
    jump_s : float
        The largest step [s] in log time taken at face value, > 0.
    report : StampReport
        Counts what is not used; ``report.frames`` is the number read once the iterator ends.
    restart_s : float
        A step back at least this long [s] puts its first frame this far after the log clock, so
        that the replay starts afresh there (longer than the silence after which it does); a
        shorter one puts it at the clock. Must exceed ``jump_s``.

    Yields
    ------
    (int, frame, float)
        Frame number (1-based, file order), the frame, its time [s]: non-decreasing.
    """
    if not restart_s > jump_s:
        raise ValueError(f"restart_s ({restart_s!r}) must exceed jump_s ({jump_s!r})")
    held: list = []  # (number, frame, time) from the first one that jumped ahead, unconfirmed
    back: list = []  # the same from the first one far behind the clock, unconfirmed
    back_clock = 0.0  # the newest time among them [s]
    clock = None  # the newest time used [s]
    offset = 0.0  # [s] added to every stamp since the last step back
    number = 0
    for number, msg in enumerate(frames, 1):
        stamp = msg.timestamp
        t = stamp + offset
        # One test on the clean path (t is the stamp there); nan fails it too.
        if not (-MAX_STAMP_S <= t <= MAX_STAMP_S and -MAX_STAMP_S <= stamp <= MAX_STAMP_S):
            if math.isfinite(stamp):
                report.out_of_range += 1
            else:
                report.nonfinite += 1
            report._note_bad(number, stamp)
            continue
        if back:
            if t >= clock - jump_s:  # back on the clock: the held ones were old frames
                _not_used_behind(back, report)
                back = []
            elif not back_clock - jump_s <= t <= back_clock + jump_s:  # another level: those were strays
                _not_used_behind(back, report)
                back = [(number, msg, t)]
                back_clock = t
                continue
            else:
                back.append((number, msg, t))
                back_clock = max(back_clock, t)
                if len(back) < CONFIRM_FRAMES:
                    continue
                step = clock - back[0][2]
                # A step shorter than a restart is a clock correction within one stream: the frames
                # go on at the clock. A longer one may be another log: the replay starts afresh.
                shift = step if step < restart_s else step + restart_s
                if back_clock + shift > MAX_STAMP_S:  # a clock at the year 2286: as before the rule
                    _not_used_behind(back, report)
                    back = []
                    continue
                offset += shift
                report.steps_back += 1
                report.shift_s = offset
                if shift > step:
                    report.restarts.add(back[0][0])
                if report.first_step_back is None:
                    report.first_step_back = (back[0][0], clock, back[0][1].timestamp)
                clock = yield from _confirmed([(n, m, bt + shift) for n, m, bt in back], jump_s, report)
                back = []
                continue
        if held:
            if t < held[0][2] - jump_s:
                for h_number, h_msg, _ in held:
                    report.outliers += 1
                    report._note_bad(h_number, h_msg.timestamp)
            elif clock is None:
                clock = yield from _confirmed(held, jump_s, report)
            else:
                held.append((number, msg, t))
                if len(held) < CONFIRM_FRAMES:
                    continue
                clock = yield from _confirmed(held, jump_s, report)
                held = []
                continue
            held = []
        if clock is None or t > clock + jump_s:
            held.append((number, msg, t))
            continue
        if t < clock - jump_s:
            back = [(number, msg, t)]
            back_clock = t
            continue
        t, clock = _on_clock(number, msg, t, clock, jump_s, report)
        if t is not None:
            yield number, msg, t
    report.frames = number
    _not_used_behind(back, report)
    if len(held) > 1 or (held and clock is None):
        yield from _confirmed(held, jump_s, report)
    elif held:
        report.outliers += 1
        report._note_bad(held[0][0], held[0][1].timestamp)


def _not_used_behind(back: list, report: StampReport) -> None:
    for number, msg, _ in back:
        _behind(number, msg, report)


def _behind(number: int, msg, report: StampReport) -> None:
    report.behind += 1
    report._note_bad(number, msg.timestamp)


def _confirmed(held: list, jump_s: float, report: StampReport) -> Iterator[tuple[int, object, float]]:
    """``screen``'s held frames once their jump is taken as real, by its other rules; returns
    the log clock after them."""
    clock = held[0][2]
    for number, msg, t in held:
        t, clock = _on_clock(number, msg, t, clock, jump_s, report)
        if t is not None:
            yield number, msg, t
    return clock


def _on_clock(number: int, msg, t: float, clock: float, jump_s: float, report: StampReport
              ) -> tuple[float | None, float]:
    """(the time frame ``number`` (``msg``, at time ``t``) counts at, None if it is not used; the
    log clock after it) for a time at most ``jump_s`` ahead of ``clock``: more than ``jump_s``
    behind is not used, a little behind counts at the clock's time."""
    if t < clock - jump_s:
        _behind(number, msg, report)
        return None, clock
    clock = max(t, clock)
    return clock, clock
