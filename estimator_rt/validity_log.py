"""Why an input or an output is invalid, said in the log: one line per change, rate-limited.

The product standard for bad input is that the service keeps running, marks what is invalid in
its outputs, and says why in its log. The outputs carry the *what* (``Out.INPUT_VALID``,
``SIDESLIP_VALID``, ``FRICTION_VALID``, ``EST_Health.StaleInputs``); this module the *why*.

Cost. The loop compares the three validity floats of the outputs vector with the previous
cycle's (``loop._validity_changed``, a numba kernel: no object is made) and calls
``ValidityLog.changed`` only when one differs; reasons are worked out and lines formatted only
then, and a line the rate limit holds back is not formatted at all. ``flush`` on the status
cycle is two comparisons while nothing is held.

Lines. For each mapped input slot, on each change of its bit in ``Out.INPUT_VALID``: the slot, its
message and signal, and why (``slot_reason``: no frame yet, timed out, outside the DBC range,
outside the plausible range ``conditioning.SLOT_LIMITS``; else ``_step_reason``: a sample that
stepped faster than the car can, or a frozen sensor, ``conditioning._step_check``). A time-out
also counts the frames of its message that the decoder dropped since the slot was last valid
(too short, checksum, counter), which is how a dropped frame makes a slot invalid. A slot still
invalid ``STARTUP_S`` after the first status cycle, never having been valid, is reported then (a
sender that is off or a wrong signal map), instead of one line per slot at the first tick, when
most have not arrived yet.

For the sideslip output and each wheel's friction output, on each change: the invalid inputs it
needs, else the speed, else the filter. The friction gate opens only while a wheel slips under a
force, ~10 changes a second per braked wheel on ``braking_mu_step_strong``; those changes, with
every input valid, go to DEBUG, those an input causes to WARNING.

Rate limit. At most ``BURST`` lines per key (each slot, each output, stale frames) per
``WINDOW_S``; further changes are counted, and the next line of that key after the window, or
``flush`` once the window has passed, logs the newest with the number not logged, so the log
always ends on the current state.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from . import conditioning as cond
from .config import Config
from .filters.friction_pf import EF_DISTRUST
from .models.longitudinal_speed import SOURCE_REFERENCE, SOURCE_WHEELS
from .outputs import Out
from .slots import BRAKE_TORQUE, DRIVE_TORQUE, N_SLOTS, WHEEL_SPEED, InputState, Slot

log = logging.getLogger(__name__)

#: Lines per key per window: the start and end of one drop-out and a third change still show.
BURST = 3
#: [s] Rate-limit window: a key changing every cycle gives BURST lines a window, the first with
#: the count of the previous window's held changes.
WINDOW_S = 1.0
#: [s] After the first status cycle, the slots never valid yet are reported (module docstring).
STARTUP_S = 1.0

_WHEELS = ("FL", "FR", "RL", "RR")
#: SI unit of each slot's value, for the implausible-value reason.
_UNITS = {Slot.YAW_RATE: "rad/s", Slot.ACCEL_X: "m/s²", Slot.ACCEL_Y: "m/s²",
          Slot.STEERING_WHEEL_ANGLE: "rad", Slot.REAR_WHEEL_ANGLE: "rad", Slot.REFERENCE_SPEED: "m/s"}
_UNITS.update({Slot(int(s)): "m/s" for s in WHEEL_SPEED})
_UNITS.update({Slot(int(s)): "N·m" for s in (*BRAKE_TORQUE, *DRIVE_TORQUE)})

# Rate-limit keys: one per slot, then the sideslip output, the four friction outputs, stale frames.
K_SIDESLIP = N_SLOTS
K_FRICTION = N_SLOTS + 1
K_STALE = N_SLOTS + 5
N_KEYS = N_SLOTS + 6


def slot_reason(value: float, t_rx_s: float, t_s: float, inp: np.ndarray, slot: int,
                dbc_range: tuple[float, float] | None = None) -> str | None:
    """Why slot ``slot`` is invalid at tick ``t_s`` by the tests of ``conditioning._input_validity``;
    None if it is valid.

    Parameters
    ----------
    value : float
        ``InputState.value[slot]`` [SI].
    t_rx_s, t_s : float
        Its receive time and the tick time [s], one clock.
    inp : ndarray, shape (conditioning.N_I, N_SLOTS)
        ``conditioning.input_table``: timeout, mapped, plausible range.
    slot : int
    dbc_range : (float, float), optional
        The DBC [min|max] the decoder checks (``codec.SlotSource.dbc_range``): a value outside
        it is decoded as NaN.
    """
    if inp[cond.I_MAPPED, slot] < 0.5:
        return "not mapped"
    if t_rx_s == -math.inf:
        return "no frame yet (since start or a bus reopen)"
    age = t_s - t_rx_s
    timeout = inp[cond.I_TIMEOUT, slot]
    # Before the value tests: a value that is also bad is, first of all, old.
    if not age <= timeout:
        return f"timed out: last frame {age * 1e3:.0f} ms ago, timeout {timeout * 1e3:.0f} ms"
    if math.isnan(value):
        if dbc_range is not None:
            return f"outside the DBC range [{dbc_range[0]:g}|{dbc_range[1]:g}] (decoded as NaN)"
        return "not a number"
    lo, hi = inp[cond.I_LO, slot], inp[cond.I_HI, slot]
    if not (math.isfinite(value) and lo <= value <= hi):
        return f"implausible: {value:.4g} {_UNITS[Slot(slot)]} outside [{lo:g}, {hi:g}]"
    return None


def _bits(mask: int):
    s = 0
    while mask:
        if mask & 1:
            yield s
        mask >>= 1
        s += 1


class ValidityLog:
    """Logs each change of an input's or an output's validity with its reason (module docstring).

    Parameters
    ----------
    cfg : Config
        ``sideslip.min_speed_m_s``, ``friction.min_speed_m_s``, ``sideslip.speed_source`` and
        whether the friction gate reads the yaw rate (``friction.axle_bound_yaw_accel_cutoff_hz``).
    decoder : InputDecoder
        Timeouts, mapped slots, each slot's message and signal, dropped-frame counts.
    estimator : Estimator
        ``speed_source`` for the speed reasons.
    state : InputState
        The inputs the estimator steps on (the loop's, one object for its life).
    """

    def __init__(self, cfg: Config, decoder, estimator, state: InputState):
        self._decoder = decoder
        self._estimator = estimator
        self._state = state
        self._inp = cond.input_table(decoder.timeouts_s, decoder.mapped)
        mapped = [Slot(int(s)) for s in np.flatnonzero(decoder.mapped)]
        self._mapped = sum(1 << s for s in mapped)
        self._min_ss = cfg.sideslip.min_speed_m_s
        self._min_fr = cfg.friction.min_speed_m_s
        self._names = {s: f"input {s.name.lower()} ({decoder.slot_sources[s].message}."
                          f"{decoder.slot_sources[s].signal})" for s in mapped}
        # What each output needs, as conditioning and the friction gate read it. The sideslip
        # filter: r, a_y, δ (and δ2 when mapped). Each wheel's friction: its own force, and,
        # through the axles' lateral force in its gate, a_y, M_x of all four wheel forces and
        # (with the ṙ term) r.
        rear = [Slot.REAR_WHEEL_ANGLE] if decoder.mapped[Slot.REAR_WHEEL_ANGLE] else []
        self._ss_needs = [Slot.YAW_RATE, Slot.ACCEL_Y, Slot.STEERING_WHEEL_ANGLE, *rear]
        forces = [[Slot(int(WHEEL_SPEED[w])), Slot(int(BRAKE_TORQUE[w]))]
                  + ([Slot(int(DRIVE_TORQUE[w]))] if decoder.mapped[DRIVE_TORQUE[w]] else [])
                  for w in range(4)]
        body = [Slot.ACCEL_Y] + ([Slot.YAW_RATE] if cfg.friction.axle_bound_yaw_accel_cutoff_hz > 0 else [])
        self._fr_needs = [forces[w] + body + [s for v in range(4) if v != w for s in forces[v]]
                          for w in range(4)]
        ref = [Slot.REFERENCE_SPEED] if cfg.sideslip.speed_source == "reference" else []
        self._speed_needs = [Slot(int(s)) for s in WHEEL_SPEED] + ref
        self._input_mask = 0
        self._sideslip = False
        self._friction = 0
        self._report_at: float | None = None
        self._since = [0.0] * N_KEYS
        self._drops = [(0, 0, 0)] * N_SLOTS
        self._win_t = [-math.inf] * N_KEYS
        self._win_n = [0] * N_KEYS
        self._held = [0] * N_KEYS
        self._newest: list[tuple[int, str, tuple] | None] = [None] * N_KEYS
        self._n_held = 0

    # ------------------------------------------------------------------ changes
    def changed(self, out: np.ndarray, t_s: float, failed: bool = False) -> None:
        """Log what changed since the last call; the loop calls it only when a validity float differs.

        Parameters
        ----------
        out : ndarray, shape (N_OUT,)
            This cycle's outputs.
        t_s : float
            The tick time the step ran at [s] (the inputs' clock).
        failed : bool
            The step raised and ``out`` is the all-invalid vector: the inputs are not judged.
        """
        iv = out[Out.INPUT_VALID]
        mask = (int(iv) if math.isfinite(iv) else 0) & self._mapped
        if not failed and mask != self._input_mask:
            old = self._input_mask
            self._input_mask = mask
            for s in _bits(mask ^ old):
                self._slot_changed(s, bool(mask >> s & 1), t_s)
        ss = bool(out[Out.SIDESLIP_VALID] > 0.5)
        if ss != self._sideslip:
            self._sideslip = ss
            self._output_changed(K_SIDESLIP, "sideslip output", ss, t_s, logging.INFO,
                                 None if ss else self._sideslip_cause(out, failed))
        fv = out[Out.FRICTION_VALID]
        bits = int(fv) if math.isfinite(fv) else 0
        if bits != self._friction:
            old = self._friction
            self._friction = bits
            for w in _bits(bits ^ old):
                valid = bool(bits >> w & 1)
                self._output_changed(K_FRICTION + w, f"friction output {_WHEELS[w]}", valid, t_s,
                                     logging.DEBUG, None if valid else self._friction_cause(w, out, failed))

    def _slot_changed(self, s: int, valid: bool, t_s: float, change: bool = True) -> None:
        src = self._decoder.slot_sources[s]
        drops = self._decoder.dropped(src.message_index)
        took = t_s - self._since[s]
        if change:
            self._since[s] = t_s
        if valid:
            if self._newest[s] is None:  # its first frames: only news when it was said invalid
                self._emit(s, logging.DEBUG, t_s, "%s valid", (self._names[s],))
            else:
                self._emit(s, logging.INFO, t_s, "%s valid after %.3g s invalid", (self._names[s], took))
        else:
            why = slot_reason(float(self._state.value[s]), float(self._state.t_rx_s[s]), t_s, self._inp, s,
                              src.dbc_range)
            if why is None:
                why = self._step_reason(s)
            if why is None:  # the estimator judged otherwise (it never should): say so, not nothing
                why = "judged invalid by the estimator, no reason found here"
            elif why.startswith("timed out"):
                short, checksum, counter = (d - d0 for d, d0 in zip(drops, self._drops[s], strict=True))
                if short or checksum or counter:
                    why += (f"; {src.message} frames dropped since it was valid: checksum {checksum}, "
                            f"counter {counter}, too short {short}")
            self._emit(s, logging.WARNING, t_s, "%s invalid: %s", (self._names[s], why))
        self._drops[s] = drops

    def _step_reason(self, s: int) -> str | None:
        """Why ``conditioning._step_check`` refused slot ``s``'s newest sample; None if it did not."""
        if s not in cond.STEP_SLOTS:
            return None
        j = cond.STEP_SLOTS.index(s)
        st, ec = self._estimator.conditioning_state, self._estimator.conditioning_constants
        unit = _UNITS[Slot(s)]
        if s == Slot.STEERING_WHEEL_ANGLE and st[cond.S_STEER_STUCK] > 0.5:
            return (f"held at exactly {st[cond.S_STEP_RAW + j]:.4g} {unit} for "
                    f"{st[cond.S_STEER_HELD]:.2f} s while the yaw rate, "
                    f"{math.degrees(st[cond.S_R]):.3g} °/s, turns the car by more than that angle does "
                    f"at {st[cond.S_U]:.3g} m/s (a stuck sensor, or a spin; not used until it changes)")
        if cond._frozen(ec, st, j):
            return (f"frozen: {st[cond.S_STEP_REPEAT + j] + 1.0:.0f} samples in a row at exactly "
                    f"{st[cond.S_STEP_RAW + j]:.4g} {unit}, which its stated noise makes a chance below "
                    f"{cond.FROZEN_CHANCE:.0e} (a stuck sensor; not used until it changes)")
        if not st[cond.S_STEP_BAD + j] > 0.5:
            return None
        ms = (st[cond.S_STEP_RAW_T + j] - st[cond.S_STEP_ACC_T + j]) * 1e3
        return (f"implausible step: {st[cond.S_STEP_RAW + j]:.4g} {unit}, {ms:.0f} ms after "
                f"{st[cond.S_STEP_ACC + j]:.4g} {unit}; the car changes it by at most "
                f"{ec[cond.EC_STEP_RATE + j]:.4g} {unit} per second (sample not used)")

    def _invalid(self, slots) -> str:
        return ", ".join(s.name.lower() for s in slots if not self._input_mask >> s & 1)

    def _speed_cause(self, out: np.ndarray, u_min: float, key: str, level: int) -> tuple[int, str] | None:
        u = out[Out.V_X]
        if not math.isfinite(u) or self._estimator.speed_source not in (SOURCE_WHEELS, SOURCE_REFERENCE):
            bad = self._invalid(self._speed_needs)
            return logging.WARNING, f"no measured speed: inputs {bad} invalid" if bad else "no measured speed"
        if u < u_min:
            return level, f"speed {u:.3f} m/s below {key} {u_min:g}"
        return None

    def _sideslip_cause(self, out: np.ndarray, failed: bool) -> tuple[int, str]:
        if failed:
            return logging.ERROR, "the estimator step failed"
        bad = self._invalid(self._ss_needs)
        if bad:
            return logging.WARNING, f"inputs {bad} invalid"
        return (self._speed_cause(out, self._min_ss, "sideslip.min_speed_m_s", logging.INFO)
                or (logging.WARNING, "filter re-initialised (EST_Health.FilterReinits)"))

    def _friction_cause(self, w: int, out: np.ndarray, failed: bool) -> tuple[int, str]:
        if failed:
            return logging.ERROR, "the estimator step failed"
        bad = self._invalid(self._fr_needs[w])
        if bad:
            return logging.WARNING, f"inputs {bad} invalid"
        distrust = self._estimator.friction.est[:, EF_DISTRUST]
        if distrust[w] > 0.0:
            return logging.WARNING, ("wheel force implausible (more than a tyre on friction.mu_max "
                                     "carries: a wrong torque or wheel-speed sample), not used for "
                                     f"{distrust[w]:.2f} s")
        others = [_WHEELS[k] for k in range(4) if distrust[k] > 0.0]
        if others:
            return logging.WARNING, (f"wheel force {', '.join(others)} implausible, so the axles' "
                                     "lateral force unknown")
        return (self._speed_cause(out, self._min_fr, "friction.min_speed_m_s", logging.DEBUG)
                or (logging.DEBUG, "not excited (too little slip or force to learn from, or r settling)"))

    def _output_changed(self, key: int, what: str, valid: bool, t_s: float, first: int,
                        cause: tuple[int, str] | None) -> None:
        """``first``: the level of its first valid line; later ones are as loud as the line they
        end, at most INFO, so that a friction gate closing and opening stays at DEBUG."""
        took = t_s - self._since[key]
        self._since[key] = t_s
        if valid:
            prev = self._newest[key]
            if prev is None:
                self._emit(key, first, t_s, "%s valid", (what,))
            else:
                self._emit(key, min(prev[0], logging.INFO), t_s, "%s valid after %.3g s invalid",
                           (what, took))
        else:
            level, why = cause
            self._emit(key, level, t_s, "%s invalid: %s", (what, why))

    def stale_frame(self, frame_id: int, is_extended: bool, age_s: float, count: int, t_s: float) -> None:
        """One frame dropped as stale: stamped older than the arrival window on a wall-clock bus.

        ``count`` is the stale frames since start, the loop's ``frames_stale``.
        """
        name = self._decoder.message_name(frame_id, is_extended) or "unmapped"
        self._emit(K_STALE, logging.WARNING, t_s,
                   "frame 0x%X (%s) stamped %.1f s ago on a bus whose stamps are on the wall clock: "
                   "dropped as stale (%d since start)", (frame_id, name, age_s, count))

    # ------------------------------------------------------------------ rate limit
    def _emit(self, key: int, level: int, t_s: float, fmt: str, args: tuple) -> None:
        self._newest[key] = (level, fmt, args)
        if t_s - self._win_t[key] >= WINDOW_S:
            if self._held[key]:
                self._log_held(key, t_s)
                return
            self._win_t[key] = t_s
            self._win_n[key] = 0
        if self._win_n[key] < BURST:
            self._win_n[key] += 1
            log.log(level, fmt, *args)
            return
        if self._held[key] == 0:
            self._n_held += 1
        self._held[key] += 1

    def _log_held(self, key: int, t_s: float) -> None:
        """The newest line of ``key``, with the changes held since its window began; a new window."""
        level, fmt, args = self._newest[key]
        log.log(level, fmt + " (%d more in %.1f s not logged: rate limit)", *args, self._held[key],
                t_s - self._win_t[key])
        self._held[key] = 0
        self._n_held -= 1
        self._win_t[key] = t_s
        self._win_n[key] = 1

    def flush(self, t_s: float, final: bool = False) -> None:
        """For each key whose window has passed with changes held back: its newest line, and how
        many were not logged; the first call also starts the ``STARTUP_S`` report. Called every
        status cycle, and with ``final`` when the loop stops: then every key with changes held
        back is logged whatever its window, so the log ends on the state the loop stopped in."""
        if self._report_at is None:
            self._report_at = t_s + STARTUP_S
        elif t_s >= self._report_at:
            self._report_at = math.inf
            for s in _bits(self._mapped & ~self._input_mask):
                if self._newest[s] is None:  # never valid, so never logged
                    self._slot_changed(s, False, t_s, change=False)
        if self._n_held == 0:
            return
        for key in range(N_KEYS):
            if self._held[key] and (final or t_s - self._win_t[key] >= WINDOW_S):
                self._log_held(key, t_s)
