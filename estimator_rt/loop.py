"""The live loop: absolute deadlines, drain the bus between them, step, publish, measure.

One thread does all of it (docs/DESIGN.md, "Data flow of one cycle"). It sleeps to the next deadline,
then drains ``BusLink.recv`` without waiting and decodes each frame that arrived before the
deadline (by its receive timestamp) into the ``InputState``; then it steps the estimator once
with ``t_s`` = that deadline (the tick semantics of ``offline``: a tick sees the frames received
before it), encodes, and sends EST_Sideslip, EST_Friction and EST_FrictionState, plus
EST_Status and EST_Health every ``outputs.status_period_s``. Only while frames come without a
usable receive stamp does it wait on the bus instead, to read each as it arrives. No second
thread blocks on the bus: with the GIL's 5 ms switch interval it would add up to that much
latency to every frame.

Deadlines are ``t0 + k·period`` on the clock's monotonic nanoseconds, so a late tick never
shifts the schedule. When the loop wakes more than a period late (this machine's VM stalls for
20–250 ms several times a minute), the deadlines it slept through are *missed*: counted, never
replayed in a burst, and the tick runs for the newest due deadline. Each cycle records its
lateness (wall clock behind the deadline when the step starts: the wake-up's delay plus the
drain of the queued frames) and the thread CPU time of the whole cycle — drain,
decode, step, encode, send, housekeeping — into preallocated rings; EST_Status carries the max
and p99 of the CPU time over the last ``loop.stats_window_s``, because on a VM the lateness says
more about the host than about the code, and the CPU time is what a budget is judged on.

Per cycle the loop allocates nothing of its own: the rings, the status vector, the input state
and one ``can.Message`` per output frame (whose payload is rewritten in place) exist from the
start. python-can allocates the received ``Message`` objects (and ``virtual`` a copy per send).
Why an input or an output became invalid is logged by ``validity_log.ValidityLog``, called only
in a cycle where one of the three validity fields changed (``_validity_changed``).

Stale frames. A bus whose frames have carried wall-clock stamps of the last
``ARRIVAL_AGE_MAX_NS`` is taken to stamp on the wall clock (until it fails and is reopened);
a frame on it stamped older than that, but within ``STALE_AGE_MAX_NS``, was queued while the
loop did not read (a stall, a stopped process): it is dropped, counted in ``frames_stale`` and
logged, where before it counted as arrived when read and went into the estimates as new.
Stamps further off are another clock's and keep counting as arrived when read, as do all
stamps of a bus never seen on the wall clock (relative or monotonic stamps).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

import can
import numpy as np
from numba import njit

from .clock import SYSTEM_CLOCK
from .config import Config
from .filters.friction_pf import EF_REINIT
from .filters.sideslip_pf import E_REINIT
from .io.status import Status, new_status
from .outputs import Out, new_outputs
from .slots import InputState
from .validity_log import ValidityLog

log = logging.getLogger(__name__)


#: Receive timestamps older than this [ns] are taken for another clock's (some interfaces stamp
#: in device time): such a frame counts as arrived when it is read.
ARRIVAL_AGE_MAX_NS = 10_000_000_000
#: Timestamps this far [ns] ahead of the wall clock are still accepted as clock granularity.
ARRIVAL_AHEAD_MAX_NS = 1_000_000
#: On a bus that stamps on the wall clock, a stamp older than ARRIVAL_AGE_MAX_NS and at most this
#: [ns] is a stale frame; one older still is another clock's (0.0 from a source without stamps,
#: uptime from a monotonic one: decades before the wall clock's now), as on any other bus.
STALE_AGE_MAX_NS = 86_400 * 1_000_000_000


def stamp_age_ns(timestamp_s: float, wall_ns: int) -> int | None:
    """How long ago [ns] a frame arrived by its receive timestamp; None for an implausible stamp.

    ``timestamp_s`` is python-can's receive time (SocketCAN: the kernel's, on the wall clock),
    ``wall_ns`` the wall clock now. A stamp up to ``ARRIVAL_AHEAD_MAX_NS`` ahead counts as now;
    one that is not a wall-clock time of the last ``ARRIVAL_AGE_MAX_NS`` gives None: such a
    frame counts as arrived when it is read.
    """
    age = wall_ns - round(timestamp_s * 1e9)
    if -ARRIVAL_AHEAD_MAX_NS <= age <= ARRIVAL_AGE_MAX_NS:
        return age if age > 0 else 0
    return None


def stale_age_ns(timestamp_s: float, wall_ns: int) -> int | None:
    """Age [ns] of a frame whose stamp ``stamp_age_ns`` rejects as too old, when it is a
    wall-clock stamp of the last ``STALE_AGE_MAX_NS``; else None."""
    age = wall_ns - round(timestamp_s * 1e9)
    return age if ARRIVAL_AGE_MAX_NS < age <= STALE_AGE_MAX_NS else None


@njit("boolean(float64[::1], float64[::1])", cache=True)
def _validity_changed(out, prev):
    """True when SIDESLIP_VALID, FRICTION_VALID or INPUT_VALID differ from ``prev`` (3,), which
    then takes them. A kernel, because reading them from Python makes three numpy scalars a cycle."""
    changed = False
    for i in range(3):
        v = out[Out.SIDESLIP_VALID + i]
        if v != prev[i]:
            prev[i] = v
            changed = True
    return changed


@njit("void(int64[::1], int64, int64, int64[::1], int64[::1])", cache=True)
def _window_stats(ring, head, n, scratch, out):
    """Max and nearest-rank 99th percentile of the newest ``n`` samples of a ring.

    ``head`` is the index the next sample will be written to; ``out`` receives (max, p99). The
    p99 is the smallest sample with at least 99 % of the window at or below it, rank
    ceil(0.99·n), i.e. the k-th largest with k = n − ceil(0.99·n) + 1 (3 of a 250-cycle status
    window): one pass keeps the k largest in ``scratch[:k]``, sorted descending, instead of
    sorting the window, because this runs in the status cycle's deadline path.
    """
    size = ring.shape[0]
    if n <= 0:
        out[0] = 0
        out[1] = 0
        return
    k = n - (99 * n + 99) // 100 + 1
    filled = 0
    start = head - n + size
    for i in range(n):
        v = ring[(start + i) % size]
        if filled < k:
            j = filled
            filled += 1
        elif v > scratch[k - 1]:
            j = k - 1
        else:
            continue
        while j > 0 and scratch[j - 1] < v:
            scratch[j] = scratch[j - 1]
            j -= 1
        scratch[j] = v
    out[0] = scratch[0]
    out[1] = scratch[k - 1]


def window_stats(ring: np.ndarray, head: int, n: int, scratch: np.ndarray, out: np.ndarray) -> None:
    """Max and p99 of the newest ``n`` entries of ``ring`` into ``out`` (see ``_window_stats``).

    Parameters
    ----------
    ring : ndarray, shape (size,), int64
    head : int
        Index of the next write, 0 ≤ head < size.
    n : int
        Number of newest samples, 0 ≤ n ≤ size.
    scratch : ndarray, shape (≥ n,), int64
        Overwritten.
    out : ndarray, shape (2,), int64
        (max, p99); (0, 0) for n = 0.
    """
    if not 0 <= n <= ring.shape[0] <= scratch.shape[0] or not 0 <= head < ring.shape[0]:
        raise ValueError(f"window of {n} from a ring of {ring.shape[0]} (head {head}, "
                         f"scratch {scratch.shape[0]})")
    _window_stats(ring, int(head), int(n), scratch, out)


def reinit_count(estimator) -> float:
    """Re-initialisations since start: the sideslip filter's plus the four friction filters'.

    Element by element: a numpy reduction over the column cost ~45 µs of a live status cycle
    here (its code is cold by then), four scalar reads ~1 µs.
    """
    friction = estimator.friction.est
    total = float(estimator.sideslip.est[E_REINIT])
    for wheel in range(friction.shape[0]):
        total += float(friction[wheel, EF_REINIT])
    return total


class Loop:
    """Fixed-period loop over one bus, one decoder, one estimator and one encoder.

    Parameters
    ----------
    cfg : Config
        ``loop`` (period, stats window, summary period), ``outputs.status_period_s``.
    estimator : Estimator
        Stepped once per tick; re-initialisation counts are read from its ``sideslip.est`` and
        ``friction.est``.
    decoder : InputDecoder
    encoder : OutputEncoder
    link : BusLink
        Receives and sends; never raises.
    clock : optional
        ``now_ns``, ``cpu_ns``, ``wall_ns`` and ``sleep`` (also used by the link);
        ``clock.SystemClock`` by default.
    housekeeping : callable (Loop, now_ns) -> None, optional
        Run in slack time right after each status frame (watchdog, gc, log summary).

    Attributes
    ----------
    state : InputState
        Newest inputs, receive times on the loop's time base (seconds since ``t0_ns``).
    status : ndarray, shape (N_STATUS,)
        The status vector last sent (``io.status.Status``).
    cycles, missed : int
        Ticks run and deadlines skipped since start.
    frames_rx, frames_bad : int
        Frames received, and those the decoder did not accept (unknown ID, too short, remote).
    frames_stale : int
        Frames dropped undecoded as stale (module docstring), part of ``frames_rx``.
    validity_log : ValidityLog
        Says why inputs and outputs became invalid.
    validity_log_failures : int
        Calls into it that raised (a bug there costs its lines, never the cycle's frames).
    send_failures : int
        Frames the link could not send (bus closed or refused).
    cpu_ns, lateness_ns : ndarray, shape (history,), int64
        Rings of the per-cycle thread CPU time and lateness; entry ``(head - 1) % history`` is
        the newest, ``min(cycles, history)`` entries are filled.
    head : int
    """

    def __init__(self, cfg: Config, estimator, decoder, encoder, link, *, clock=SYSTEM_CLOCK,
                 housekeeping: Callable[[Loop, int], None] | None = None):
        self.cfg = cfg
        self.estimator = estimator
        self.decoder = decoder
        self.encoder = encoder
        self.link = link
        self.clock = clock
        self.housekeeping = housekeeping
        self.period_ns = int(round(cfg.loop.period_s * 1e9))
        self.status_every = max(1, int(round(cfg.outputs.status_period_s / cfg.loop.period_s)))
        self.window = max(1, int(round(cfg.loop.stats_window_s / cfg.loop.period_s)))
        history = max(self.window, int(round(cfg.loop.summary_period_s / cfg.loop.period_s)))
        self.cpu_ns = np.zeros(history, dtype=np.int64)
        self.lateness_ns = np.zeros(history, dtype=np.int64)
        self._scratch = np.zeros(history, dtype=np.int64)
        self._stats = np.zeros(2, dtype=np.int64)
        self.head = 0
        self.state = InputState()
        self.status = new_status()
        self._mapped_mask = sum(1 << int(s) for s in np.flatnonzero(decoder.mapped))
        self._messages = []
        self._dst = []
        for (frame_id, payload), ext in zip(encoder.frames, encoder.extended, strict=True):
            msg = can.Message(arbitration_id=frame_id, is_extended_id=ext, data=bytearray(payload.size),
                              is_fd=payload.size > 8)
            self._messages.append(msg)
            self._dst.append(np.frombuffer(msg.data, dtype=np.uint8))
        self.t0_ns = 0
        self.cycles = 0
        self.missed = 0
        self.frames_rx = 0
        self.frames_bad = 0
        self.frames_stale = 0
        self.send_failures = 0
        #: Ticks whose estimator step raised: published as invalid, the filters reset.
        self.step_failures = 0
        self.validity_log_failures = 0
        self._invalid_out = new_outputs()
        self.validity_log = ValidityLog(cfg, decoder, estimator, self.state)
        # The validity fields of new_outputs, which is what ValidityLog starts from.
        self._validity = np.zeros(3)
        self._stop = False

    # ------------------------------------------------------------------ control
    def request_stop(self) -> None:
        """Finish the current cycle (its estimates are sent), then return from ``run``.

        Safe to call from a signal handler or another thread: it only sets a flag.
        """
        self._stop = True

    def warm_up(self) -> None:
        """Compile or load every kernel of a cycle before the first tick, then start clean.

        ``Estimator.warm_up`` (one step on empty inputs and a refill of the sideslip normals,
        2.5 ms on its first call here, once the first cycle's largest part; then a reset, so the
        first real tick is the same as offline's first tick) and one decode per mapped message.
        """
        self.estimator.warm_up()
        self.decoder.warm_up()
        window_stats(self.cpu_ns, 0, 0, self._scratch, self._stats)
        _validity_changed(self._invalid_out, self._validity)  # both new_outputs: no change

    def _validity_log_failed(self) -> None:
        """A call into the validity log raised: logged once and counted; the cycle goes on to
        send its frames."""
        self.validity_log_failures += 1
        if self.validity_log_failures == 1:
            log.exception("validity log failed; estimates and status still go out")

    # ------------------------------------------------------------------ stats
    def stats_ns(self, ring: np.ndarray, n: int) -> tuple[int, int]:
        """(max, p99) of the newest ``n`` cycles of ``ring`` (``cpu_ns`` or ``lateness_ns``)."""
        n = min(n, self.cycles, ring.shape[0])
        _window_stats(ring, self.head, n, self._scratch, self._stats)
        return int(self._stats[0]), int(self._stats[1])

    def _update_status(self, now_ns: int) -> None:
        st = self.status
        link = self.link
        cpu_max, cpu_p99 = self.stats_ns(self.cpu_ns, self.window)
        late_max, _ = self.stats_ns(self.lateness_ns, self.window)
        st[Status.CYCLE_COUNTER] = self.cycles
        st[Status.MISSED_DEADLINES] = self.missed
        st[Status.CPU_TIME_MAX_S] = cpu_max * 1e-9
        st[Status.CPU_TIME_P99_S] = cpu_p99 * 1e-9
        st[Status.BUS_HEALTHY] = 1.0 if link.healthy(now_ns) else 0.0
        st[Status.BUS_FAULT] = int(link.fault(now_ns))
        valid = self.estimator.out[Out.INPUT_VALID]
        valid_mask = int(valid) if math.isfinite(valid) else 0
        st[Status.STALE_INPUTS] = self._mapped_mask & ~valid_mask
        st[Status.BUS_ERRORS] = link.errors
        st[Status.FILTER_REINITS] = reinit_count(self.estimator)
        st[Status.LATENESS_MAX_S] = late_max * 1e-9

    def summary(self) -> str:
        """One line: cycles, misses, CPU and lateness over the summary history, frames and what the
        decoder found in them (with E2E checks: frames after lost ones, frames early), bus."""
        n = self.cpu_ns.shape[0]
        cpu_max, cpu_p99 = self.stats_ns(self.cpu_ns, n)
        late_max, late_p99 = self.stats_ns(self.lateness_ns, n)
        now = self.clock.now_ns()
        fault = self.link.fault(now)
        bus = "ok" if self.link.healthy(now) else (fault.name.lower() if fault else "closed")
        dec = self.decoder
        e2e = f", {dec.counter_skips} counter skips, {dec.too_fast} early" if dec.checked_messages else ""
        return (f"cycles {self.cycles}, missed {self.missed}, cpu p99 {cpu_p99 / 1e3:.0f} us max "
                f"{cpu_max / 1e3:.0f} us, late p99 {late_p99 / 1e3:.0f} us max {late_max / 1e3:.0f} us "
                f"(last {min(self.cycles, n)} cycles), frames {self.frames_rx} ({self.frames_bad} bad, "
                f"{self.frames_stale} stale), {dec.values_out_of_range} values out of range{e2e}, "
                f"bus {bus}, {self.link.errors} bus errors, {self.send_failures} unsent")

    # ------------------------------------------------------------------ the loop
    def run(self, max_cycles: int | None = None) -> None:
        """Tick until ``request_stop`` (or ``max_cycles`` ticks); the last tick is sent."""
        clock = self.clock
        link = self.link
        decode = self.decoder.decode
        state = self.state
        step = self.estimator.step
        refill = getattr(self.estimator, "refill_normals", None)
        encode = self.encoder.encode
        status = self.status
        messages, dst, payloads = self._messages, self._dst, [p for _fid, p in self.encoder.frames]
        period = self.period_ns
        history = self.cpu_ns.shape[0]
        n_all = len(messages)
        n_cycle = self.encoder.n_every_cycle
        failures_seen = link.failures
        vlog = self.validity_log
        validity = self._validity
        wall_stamped = False  # this bus's stamps have been on the wall clock (module docstring)

        t0 = clock.now_ns()
        self.t0_ns = t0
        k = 1
        cpu_prev = clock.cpu_ns()
        held = None  # received while draining a deadline, but arrived after it: the next tick's
        held_ns = 0
        # Frames carry their receive stamps, so the loop need not wake for each one: it sleeps
        # to the deadline and then takes what is queued, one wake-up per cycle instead of one
        # per frame (each costs ~20 µs of thread CPU on this VM). A frame without a usable
        # stamp arrives when it is read, so after one the loop waits on the bus instead and
        # reads each frame as it comes, until stamped frames come again.
        prompt = False
        while True:
            deadline = t0 + k * period
            if not prompt:
                left = deadline - clock.now_ns()
                if left > 0:
                    clock.sleep(left * 1e-9)
            now = clock.now_ns()
            if now - deadline >= period:
                skipped = (now - deadline) // period
                self.missed += skipped
                k += skipped
                deadline += skipped * period
            # Frames are assigned to ticks by their arrival time, as offline does by log time:
            # take what is queued and arrived before the deadline (waiting for it until the
            # deadline when reading promptly); past it, for at most one more period.
            while True:
                now = clock.now_ns()
                if held is None:
                    left = deadline - now
                    if left <= -period:
                        break
                    msg = link.recv(left * 1e-9 if left > 0 else 0.0)
                    if msg is None:
                        if left <= 0:
                            break
                        continue
                    self.frames_rx += 1
                    now = clock.now_ns()
                    wall = clock.wall_ns()
                    age = stamp_age_ns(msg.timestamp, wall)
                    if age is not None:
                        wall_stamped = True
                        prompt = False
                        t_arr = now - age
                    else:
                        stale = stale_age_ns(msg.timestamp, wall) if wall_stamped else None
                        if stale is not None:
                            self.frames_stale += 1
                            try:
                                vlog.stale_frame(msg.arbitration_id, msg.is_extended_id, stale * 1e-9,
                                                 self.frames_stale, (now - t0) * 1e-9)
                            except Exception:
                                self._validity_log_failed()
                            continue
                        prompt = True
                        t_arr = now
                else:
                    msg, t_arr, held = held, held_ns, None
                if t_arr > deadline:
                    held, held_ns = msg, t_arr
                    break
                if msg.is_remote_frame or not decode(msg.arbitration_id, msg.data, (t_arr - t0) * 1e-9,
                                                     state, msg.is_extended_id):
                    self.frames_bad += 1
            if link.failures != failures_seen:
                # Inputs from before a bus failure are not vouched for: start them afresh,
                # and the senders' counters with them (a reopened bus may resume anywhere).
                failures_seen = link.failures
                held = None
                wall_stamped = False  # a reopened bus is judged afresh
                state.reset()
                self.decoder.reset_checks()

            t_tick = (deadline - t0) * 1e-9
            failed = False
            try:
                out = step(state, t_tick)
            except Exception:  # nothing escapes a tick: publish the cycle invalid and start afresh
                failed = True
                self.step_failures += 1
                if self.step_failures == 1:
                    log.exception("estimator step failed; publishing invalid estimates, filters reset")
                self.estimator.reset()
                out = self._invalid_out
            if _validity_changed(out, validity):
                try:
                    vlog.changed(out, t_tick, failed)
                except Exception:
                    self._validity_log_failed()
            with_status = self.cycles % self.status_every == 0
            if with_status:
                self._update_status(now)
            encode(out, status, with_status)
            for i in range(n_all if with_status else n_cycle):
                dst[i][:] = payloads[i]
                if not link.send(messages[i]):
                    self.send_failures += 1
            if with_status:
                try:
                    vlog.flush(t_tick)
                except Exception:
                    self._validity_log_failed()
                if self.housekeeping is not None:
                    self.housekeeping(self, now)
            if refill is not None:
                refill()  # the next step's normals, drawn once this cycle's frames are out

            cpu = clock.cpu_ns()
            h = self.head
            self.cpu_ns[h] = cpu - cpu_prev
            self.lateness_ns[h] = now - deadline
            self.head = h + 1 if h + 1 < history else 0
            cpu_prev = cpu
            self.cycles += 1
            k += 1
            if self._stop or (max_cycles is not None and self.cycles >= max_cycles):
                try:
                    vlog.flush(t_tick, final=True)
                except Exception:
                    self._validity_log_failed()
                return
