"""Reliability harness (issue 6): E2E checks of the reference bus, fuzzing, dropouts, floods.

Each part returns plain numbers that ``estimator-rt bench reliability`` puts in one table:

- ``reference_checks``: the counter + CRC-8 checks of every mapped reference-bus message, read
  from the DBC (the E2E layout of ``io.e2e``, minimum interval half of ``GenMsgCycleTime``);
- ``FuzzRig`` / ``fuzz``: random frames (mapped IDs, sealed or not, and random IDs; random
  lengths and payloads; remote and error frames) through decode → estimator → encode, one tick
  per 4 ms of frame time; after each tick every output must be finite or flagged invalid
  (``output_violations``) and every output frame sealed;
- ``dropout_recovery``: a simulated drive replayed offline with one input message removed for a
  window; the degraded outputs during it and the time after its return until the outputs agree
  with the undisturbed replay again;
- ``wrong_sample``: the same drive with one sealed, in-range but wrong sample (a torque, the yaw
  rate, a wheel speed); the lower bounds on μ_max beside the undisturbed replay's, and how long
  they claim more than the simulator's true μ;
- ``stuck_sensor``: a live sender whose sensor value freezes (sealed, counter running); how soon
  the frozen-sensor checks refuse the slot and what β̂ does meanwhile;
- ``check_cost``: decode time per frame with and without the E2E checks;
- ``flood``: the live loop on a ``virtual`` bus while another thread sends ~4000 irrelevant
  frames/s; every cycle must still send;
- ``service_fault``: the ``run`` service under SIGHUP and a missing or unwritable numba cache;
  ``_corrupt_filters``: NaN particles in both filters.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import threading
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import can
import numpy as np

from .config import Config, MessageCheckConfig
from .estimator import Estimator
from .io.codec import InputDecoder, OutputEncoder, _is_e2e_field
from .io.dbc import LoadedDbc, find_message, load_dbcs
from .io.e2e import is_sealed, seal
from .io.status import new_status
from .outputs import Out
from .slots import InputState

#: |β − β_ref| below which a disturbed replay counts as recovered [rad] (0.3°: about three
#: times the particle-noise difference of two replays whose RNG streams have diverged).
BETA_RECOVERED_RAD = math.radians(0.3)
#: |μ_used − μ_used,ref| per axle below which the friction side counts as recovered [-].
MU_RECOVERED = 0.1
#: Span the outputs must stay recovered for before the recovery time is taken [s].
RECOVERED_HOLD_S = 0.5


# ====================================================================== E2E checks

def reference_checks(cfg: Config, dbcs: Sequence[LoadedDbc] | None = None) -> dict[str, MessageCheckConfig]:
    """CRC-8 + counter checks of every mapped message with the reference E2E layout.

    A message qualifies when it has an unsigned 8-bit field at bit 0 and a 4-bit one at bit 8
    (``io.e2e``); ``min_interval_s`` is half its DBC cycle time (0 when the DBC gives none).
    """
    dbcs = tuple(dbcs) if dbcs is not None else load_dbcs(cfg.dbc, cfg.source)
    checks: dict[str, MessageCheckConfig] = {}
    for scfg in cfg.signals.values():
        _dbc, msg = find_message(dbcs, scfg.message, scfg.dbc)
        e2e = sorted((s for s in msg.signals if _is_e2e_field(s)), key=lambda s: s.start)
        if len(e2e) != 2 or msg.name in checks:
            continue
        cycle_s = (msg.cycle_time or 0) * 1e-3
        checks[msg.name] = MessageCheckConfig(checksum="crc8_j1850", checksum_signal=e2e[0].name,
                                              counter_signal=e2e[1].name, min_interval_s=0.5 * cycle_s)
    return checks


def with_reference_checks(cfg: Config) -> Config:
    """``cfg`` with ``reference_checks`` added to its ``checks``."""
    return dataclasses.replace(cfg, checks={**reference_checks(cfg), **cfg.checks})


# ====================================================================== output invariants

_SIDESLIP_FIELDS = (Out.BETA, Out.V_Y, Out.YAW_RATE, Out.SIGMA_BETA, Out.V_X, Out.MU_FRONT_USED,
                    Out.MU_REAR_USED)


def output_violations(out: np.ndarray) -> int:
    """Outputs that are non-finite although flagged valid, or flags that are not bit masks.

    Invariants: the three validity fields are finite non-negative integers; with SIDESLIP_VALID
    set, β, v_y, r, σ_β, v_x and the μ used are finite; with FRICTION_VALID bit i set, μ̂_i and
    its confidence are finite; the availability state is 0, 1 or 2 and the lower bound finite; the
    axle lower bounds are finite and non-negative.
    """
    bad = 0
    for f in (Out.SIDESLIP_VALID, Out.FRICTION_VALID, Out.INPUT_VALID):
        x = out[f]
        if not (math.isfinite(x) and x >= 0.0 and x == math.floor(x)):
            bad += 1
    if out[Out.SIDESLIP_VALID] == 1.0:
        bad += sum(not math.isfinite(out[f]) for f in _SIDESLIP_FIELDS)
    bits = int(out[Out.FRICTION_VALID]) if math.isfinite(out[Out.FRICTION_VALID]) else 0
    for i in range(4):
        live = bits >> i & 1
        if live and not (math.isfinite(out[Out.MU_FL + i]) and math.isfinite(out[Out.MU_CONF_FL + i])):
            bad += 1
        if out[Out.MU_STATE_FL + i] not in (0.0, 1.0, 2.0) or not math.isfinite(out[Out.MU_LOWER_FL + i]):
            bad += 1
    bad += sum(not (math.isfinite(out[f]) and out[f] >= 0.0)
               for f in (Out.MU_LOWER_AXLE_FRONT, Out.MU_LOWER_AXLE_REAR))
    return bad


# ====================================================================== fuzzing

class FuzzRig:
    """decode → estimator → encode over arbitrary frames, checking outputs after every tick.

    Exceptions are not caught here: a caller (a test) sees every one.

    Attributes
    ----------
    frames, rejected, cycles, violations, unsealed : int
        Frames fed, frames the decoder (or the remote/error guard) refused, ticks run, output
        invariants broken (``output_violations``), output frames whose CRC did not match.
    """

    def __init__(self, cfg: Config, dbcs: Sequence[LoadedDbc] | None = None):
        dbcs = tuple(dbcs) if dbcs is not None else load_dbcs(cfg.dbc, cfg.source)
        self.decoder = InputDecoder(cfg, dbcs)
        self.encoder = OutputEncoder(cfg, dbcs)
        self.estimator = Estimator(cfg, self.decoder.timeouts_s, self.decoder.mapped, self.decoder.quanta_si)
        self.state = InputState()
        self.status = new_status()
        self.period_s = cfg.loop.period_s
        self.t_s = 0.0
        self.frames = self.rejected = self.cycles = self.violations = self.unsealed = 0

    def feed(self, frame_id: int, data, is_extended: bool = False, is_remote: bool = False,
             is_error: bool = False) -> None:
        """One received frame at the current time (the loop's guard: remote and error frames skip)."""
        self.frames += 1
        if is_remote or is_error or not self.decoder.decode(frame_id, data, self.t_s, self.state,
                                                            is_extended):
            self.rejected += 1

    def tick(self) -> np.ndarray:
        """Step, encode (status frames included), check; advances time by one period."""
        self.t_s += self.period_s
        out = self.estimator.step(self.state, self.t_s)
        self.status[0] = self.cycles
        self.encoder.encode(out, self.status, True)
        self.violations += output_violations(out)
        for _fid, payload in self.encoder.frames:
            if not is_sealed(payload.tobytes()):
                self.unsealed += 1
        self.cycles += 1
        return out


def random_frames(rng: np.random.Generator, mapped: Sequence[tuple[int, int, str]], n: int,
                  ) -> Iterable[tuple[int, bytearray, bool, bool, bool]]:
    """``n`` random frames (frame_id, data, extended, remote, error).

    Half use a mapped ID (``mapped``: frame_id, DLC, name); of those, half are sealed with the
    next counter so that they pass E2E checks and reach the signal decoders with random values.
    The rest are random 11- and 29-bit IDs. Lengths are 0–8 (mapped: the DLC two times in three);
    1 in 50 frames is a remote frame and 1 in 50 an error frame.
    """
    counters = [0] * len(mapped)
    for _ in range(n):
        u = rng.random()
        ext = False
        if u < 0.5 and mapped:
            j = int(rng.integers(len(mapped)))
            fid, dlc, _name = mapped[j]
            length = dlc if rng.random() < 2 / 3 else int(rng.integers(0, 9))
            data = bytearray(rng.integers(0, 256, length, dtype=np.uint8).tobytes())
            if length == dlc and length >= 2 and u < 0.25:
                counters[j] = (counters[j] + 1) & 0xF
                seal(data, counters[j])
        else:
            ext = rng.random() < 0.3
            fid = int(rng.integers(0, 1 << 29 if ext else 1 << 11))
            data = bytearray(rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8).tobytes())
        r = rng.random()
        yield fid, data, ext, r < 0.02, 0.02 <= r < 0.04


def mapped_messages(decoder: InputDecoder) -> list[tuple[int, int, str]]:
    """(frame_id, DLC, name) of the standard-ID messages a decoder reads."""
    out = []
    for fid in decoder.frame_ids:
        for db in decoder.dbcs:
            try:
                msg = db.db.get_message_by_frame_id(fid)
            except KeyError:
                continue
            out.append((fid, int(msg.length), msg.name))
            break
    return out


def fuzz(cfg: Config, n_frames: int, seed: int = 0, frames_per_tick: int = 16) -> dict:
    """Random frames through a ``FuzzRig``; exceptions are counted as crashes and end the run.

    16 frames per 4 ms tick is 4000 frames/s, a saturated 500 kbit/s bus.
    """
    rig = FuzzRig(cfg)
    rng = np.random.default_rng(seed)
    crashes = 0
    t = time.perf_counter()
    try:
        for i, (fid, data, ext, remote, error) in enumerate(
                random_frames(rng, mapped_messages(rig.decoder), n_frames)):
            rig.feed(fid, data, ext, remote, error)
            if i % frames_per_tick == frames_per_tick - 1:
                rig.tick()
    except Exception:  # noqa: BLE001 - counted and reported: the figure this run exists for
        crashes += 1
    return {"frames": rig.frames, "rejected": rig.rejected, "accepted": rig.decoder.accepted,
            "cycles": rig.cycles, "crashes": crashes, "violations": rig.violations,
            "unsealed": rig.unsealed, "wall_s": time.perf_counter() - t,
            "checksum_drops": rig.decoder.rejected_checksum, "counter_drops": rig.decoder.rejected_counter}


# ====================================================================== dropouts

def dropout_recovery(cfg: Config, frames: Sequence[can.Message], message: str, t_off_s: float,
                     t_on_s: float) -> dict:
    """Replay ``frames`` with and without ``message`` in [t_off_s, t_on_s) (log time from start).

    Returns
    -------
    dict
        Over the window once the message's inputs are past their timeout:
        ``sideslip_valid_during``: fraction of ticks with SIDESLIP_VALID set;
        ``friction_updates_during``: ticks with any FRICTION_VALID bit;
        ``fixed_mu_during``: fraction of ticks using the fixed μ on both axles;
        and after the window:
        ``input_valid_restored_s``: time after ``t_on_s`` until INPUT_VALID equals the reference;
        ``recovery_s``: time after ``t_on_s`` from which, for ``RECOVERED_HOLD_S``, the validity
        fields equal the reference's and |β − β_ref| < ``BETA_RECOVERED_RAD`` (inf: never);
        ``mu_recovery_s``: the same for μ̂ within ``MU_RECOVERED`` of the reference's on every
        wheel the reference updates; ``mu_used_recovery_s``: the same for the μ the sideslip
        filter uses per axle, which switches back only once μ̂'s confidence has risen again.
    """
    from .offline import replay  # imported late: offline imports the estimator

    dbcs = load_dbcs(cfg.dbc, cfg.source)
    fid = find_message(dbcs, message)[1].frame_id
    t0 = frames[0].timestamp
    kept = [m for m in frames
            if not (m.arbitration_id == fid and t_off_s <= m.timestamp - t0 < t_on_s)]
    ref = replay(frames, cfg)
    dis = replay(kept, cfg)
    n = min(len(ref.t_s), len(dis.t_s))
    t = ref.t_s[:n] - t0
    a, b = dis.outputs[:n], ref.outputs[:n]
    timeout = max(sc.timeout_s for sc in cfg.signals.values() if sc.message == message)
    window = (t >= t_off_s + timeout) & (t < t_on_s)  # the inputs are stale, not just late
    fixed = cfg.sideslip.fixed_mu
    same_flags = ((a[:, Out.INPUT_VALID] == b[:, Out.INPUT_VALID])
                  & (a[:, Out.SIDESLIP_VALID] == b[:, Out.SIDESLIP_VALID]))
    dbeta = np.abs(a[:, Out.BETA] - b[:, Out.BETA])
    close = same_flags & ((b[:, Out.SIDESLIP_VALID] == 0) | (dbeta < BETA_RECOVERED_RAD))
    live = (b[:, Out.FRICTION_VALID, None].astype(np.int64) >> np.arange(4)) & 1 == 1
    mu_err = np.abs(a[:, Out.MU_FL:Out.MU_FL + 4] - b[:, Out.MU_FL:Out.MU_FL + 4])
    mu_close = ~(live & ~(mu_err < MU_RECOVERED)).any(axis=1)
    used_err = np.maximum(np.abs(a[:, Out.MU_FRONT_USED] - b[:, Out.MU_FRONT_USED]),
                          np.abs(a[:, Out.MU_REAR_USED] - b[:, Out.MU_REAR_USED]))
    after = np.flatnonzero(t >= t_on_s)
    hold = int(round(RECOVERED_HOLD_S / cfg.loop.period_s))

    def recovered(ok: np.ndarray) -> float:
        for j in after:
            if j + hold <= n and ok[j:j + hold].all():
                return float(t[j] - t_on_s)
        return math.inf

    iv = after[a[after, Out.INPUT_VALID] == b[after, Out.INPUT_VALID]]
    return {
        "message": message,
        "sideslip_valid_during": float(a[window, Out.SIDESLIP_VALID].mean()),
        "friction_updates_during": int((a[window, Out.FRICTION_VALID] > 0).sum()),
        "fixed_mu_during": float(((a[window, Out.MU_FRONT_USED] == fixed)
                                  & (a[window, Out.MU_REAR_USED] == fixed)).mean()),
        "input_valid_restored_s": float(t[iv[0]] - t_on_s) if iv.size else math.inf,
        "recovery_s": recovered(close),
        "mu_recovery_s": recovered(mu_close),
        "mu_used_recovery_s": recovered(used_err < MU_RECOVERED),
        "violations": int(sum(output_violations(row) for row in a)),
    }


#: [s] When the wrong samples come, in log time from start: braking on μ = 1, before the step.
WRONG_SAMPLE_T_S = 1.3
#: Wrong samples that pass every check (sealed, counter running, inside the DBC range), each one
#: frame of (message, signal, value in the DBC's unit) during the braking drive's high-μ phase.
WRONG_SAMPLES = (("BrakeTorques", "BrakeTorqueFL", 8190.0), ("BrakeTorques", "BrakeTorqueFL", 3000.0),
                 ("IMU_Data", "YawRate", 150.0), ("WheelSpeeds", "WheelSpeedFL", 0.0),
                 ("WheelSpeeds", "WheelSpeedRL", 20.0), ("IMU_Data", "AccelY", -15.0),
                 ("SteeringAngle", "SteeringWheelAngle", 300.0), ("RearSteer", "RearWheelAngle", 10.0))


def with_wrong_sample(cfg: Config, frames: Sequence[can.Message], message: str, signal: str, value: float,
                      t_s: float) -> tuple[list[can.Message], float]:
    """``frames`` with the first frame of ``message`` at or after ``t_s`` (log time from start)
    carrying ``signal`` = ``value`` (DBC unit), re-sealed with its own counter; and that frame's
    stamp."""
    msg = find_message(load_dbcs(cfg.dbc, cfg.source), message)[1]
    t0 = frames[0].timestamp
    i = next(i for i, m in enumerate(frames) if m.arbitration_id == msg.frame_id and m.timestamp - t0 >= t_s)
    out = list(frames)
    out[i] = _resealed(msg, frames[i], signal, value)
    return out, frames[i].timestamp


def _resealed(msg, frame: can.Message, signal: str, value: float) -> can.Message:
    """``frame`` of DBC message ``msg`` with ``signal`` = ``value`` (DBC unit), sealed again with its
    own counter."""
    sig = msg.get_signal_by_name(signal)
    raw = msg.decode(bytes(frame.data), scaling=False, decode_choices=False)
    raw[signal] = int(round((value - float(sig.offset)) / float(sig.scale)))
    data = bytearray(msg.encode(raw, scaling=False, strict=False))
    seal(data, data[1] & 0x0F)
    return can.Message(timestamp=frame.timestamp, arbitration_id=frame.arbitration_id, data=bytes(data),
                       is_extended_id=frame.is_extended_id, channel=frame.channel)


#: [s] When the stuck signals freeze, in log time from start (steady_cornering: its a_y still rising).
STUCK_T_S = 4.0
#: Signals held at one value behind a live sender, (drive, message, signal): the IMU's, which the
#: frozen test covers, and the hand-wheel angle, which the yaw rate covers where the car turns by
#: more than the held angle does (sine_steer) and not where it turns by less (steady_cornering).
STUCK_SIGNALS = (("steady_cornering", "IMU_Data", "AccelY"), ("steady_cornering", "IMU_Data", "YawRate"),
                 ("steady_cornering", "IMU_Data", "AccelX"),
                 ("steady_cornering", "SteeringAngle", "SteeringWheelAngle"),
                 ("sine_steer", "SteeringAngle", "SteeringWheelAngle"))


def with_stuck_signal(cfg: Config, frames: Sequence[can.Message], message: str, signal: str,
                      t_s: float) -> tuple[list[can.Message], float]:
    """``frames`` with ``signal`` of ``message`` held from its first frame at or after ``t_s`` (log
    time from start) at that frame's value, every frame re-sealed with its own counter: a stuck
    sensor behind a live sender; and that frame's stamp."""
    msg = find_message(load_dbcs(cfg.dbc, cfg.source), message)[1]
    t0 = frames[0].timestamp
    out = list(frames)
    held = None
    for i, m in enumerate(frames):
        if m.arbitration_id != msg.frame_id or m.timestamp - t0 < t_s:
            continue
        if held is None:
            held = msg.decode(bytes(m.data), decode_choices=False)[signal], m.timestamp
        out[i] = _resealed(msg, m, signal, held[0])
    if held is None:
        raise ValueError(f"no {message} frame at or after {t_s} s")
    return out, held[1]


def stuck_sensor(cfg: Config, frames: Sequence[can.Message], truth: dict, message: str, signal: str,
                 t_s: float) -> dict:
    """Replay ``frames`` with ``signal`` stuck from ``t_s`` on (``with_stuck_signal``), against the
    simulator's ``truth``.

    Returns ``detected_s``, the time from the freeze to the first tick with the signal's slot
    invalid (inf if never, as the other recovery times); and for the stuck and the undisturbed
    replay (``_stuck`` / ``_clean``) over the ticks after the freeze: ``sideslip_valid_*``, the
    share with the sideslip output valid, and ``beta_err_max_*_deg``, the largest |β̂ − β| over
    those valid ticks; ``faults`` (``fault_counts``) and ``violations`` of the stuck replay.
    """
    from .offline import replay

    stuck, t_stuck = with_stuck_signal(cfg, frames, message, signal, t_s)
    sources = InputDecoder(cfg).slot_sources.items()
    slot = next(s for s, src in sources if (src.message, src.signal) == (message, signal))
    out: dict = {"signal": signal}
    for name, run in (("clean", frames), ("stuck", stuck)):
        replayed = {}
        res = replay(run, cfg, on_step=lambda est, _t, replayed=replayed: replayed.setdefault("est", est))
        after = res.t_s >= t_stuck
        o = res.outputs[after]
        valid = o[:, Out.SIDESLIP_VALID] > 0.5
        beta = np.interp(res.t_s[after][valid], truth["t_s"], truth["beta_rad"])
        err = np.degrees(np.abs(o[valid, Out.BETA] - beta))
        out[f"sideslip_valid_{name}"] = float(valid.mean())
        out[f"beta_err_max_{name}_deg"] = float(err.max()) if err.size else 0.0
    bit_off = (o[:, Out.INPUT_VALID].astype(np.int64) >> slot & 1) == 0
    out["detected_s"] = float(res.t_s[after][bit_off][0] - t_stuck) if bit_off.any() else math.inf
    out["faults"] = fault_counts(replayed["est"])
    out["violations"] = int(sum(output_violations(row) for row in res.outputs))
    return out


def fault_counts(estimator: Estimator) -> tuple[int, int, int, int]:
    """(wheel-force faults seen, all wheels; steps of the prefiltered r no car can make; samples
    of a_x, a_y, r or a steering angle refused for their step; times a sensor was taken for stuck:
    a_x, a_y or r frozen, a held hand-wheel angle against the yaw rate), ``friction_pf``,
    ``axle_bound`` and ``conditioning._step_check`` / ``_held_steering_check``."""
    from .conditioning import S_FROZEN_FAULTS, S_STEER_FAULTS, S_STEP_FAULTS
    from .filters.axle_bound import AB_R_IMPLAUSIBLE
    from .filters.friction_pf import EF_IMPLAUSIBLE

    st = estimator.conditioning_state
    return (int(estimator.friction.est[:, EF_IMPLAUSIBLE].sum()), int(estimator._ab[AB_R_IMPLAUSIBLE]),
            int(st[S_STEP_FAULTS]), int(st[S_FROZEN_FAULTS] + st[S_STEER_FAULTS]))


def wrong_sample(cfg: Config, frames: Sequence[can.Message], truth: dict, message: str, signal: str,
                 value: float, t_s: float, span_s: float = 2.0) -> dict:
    """Replay ``frames`` with and without one wrong sample (``with_wrong_sample``), against the
    simulator's ``truth`` (``offline.read_csv`` of its truth CSV).

    Returns, over the ``span_s`` after the sample: the largest per-wheel and per-axle lower bounds
    on μ_max, ``wheel_clean`` / ``wheel_wrong`` (4,) and ``axle_clean`` / ``axle_wrong`` (2,), and
    ``false_clean_s`` / ``false_wrong_s``: how long any bound claimed more than the truth allows,
    by over 0.05 (a wheel's μ_max; an axle's higher one); ``faults_clean`` / ``faults_wrong``
    (``fault_counts``); ``beta_off_deg``, the largest |β̂ − β̂ of the clean replay| [deg] where both
    are valid, and ``sideslip_invalid_ticks``, the ticks the wrong replay's sideslip output is
    invalid and the clean one's valid.
    """
    from .offline import replay
    from .outputs import MU_LOWER, MU_LOWER_AXLE, Out

    wrong, t_wrong = with_wrong_sample(cfg, frames, message, signal, value, t_s)
    t_true = truth["t_s"]
    mu_true = np.stack([truth[f"mu_max_{w}"] for w in ("fl", "fr", "rl", "rr")], axis=1)
    out: dict = {"sample": f"{signal} = {value:g}"}
    kept = {}
    for name, run in (("clean", frames), ("wrong", wrong)):
        replayed = {}  # the replay's estimator, for its fault counts
        res = replay(run, cfg, on_step=lambda est, _t, replayed=replayed: replayed.setdefault("est", est))
        after = (res.t_s >= t_wrong) & (res.t_s < t_wrong + span_s)
        o = res.outputs[after]
        mu = mu_true[np.clip(np.searchsorted(t_true, res.t_s[after]), 0, t_true.size - 1)]
        axle_mu = np.maximum(mu[:, 0::2], mu[:, 1::2])
        false = ((o[:, MU_LOWER] > mu + 0.05).any(axis=1)
                 | (o[:, MU_LOWER_AXLE] > axle_mu + 0.05).any(axis=1))
        out[f"wheel_{name}"] = o[:, MU_LOWER].max(axis=0).tolist()
        out[f"axle_{name}"] = o[:, MU_LOWER_AXLE].max(axis=0).tolist()
        out[f"false_{name}_s"] = float(false.sum() * cfg.loop.period_s)
        out[f"violations_{name}"] = int(sum(output_violations(row) for row in res.outputs))
        out[f"faults_{name}"] = fault_counts(replayed["est"])
        kept[name] = o
    valid = {k: o[:, Out.SIDESLIP_VALID] > 0.5 for k, o in kept.items()}
    both = valid["clean"] & valid["wrong"]
    off = np.abs(kept["wrong"][both, Out.BETA] - kept["clean"][both, Out.BETA])
    out["beta_off_deg"] = float(np.degrees(off.max())) if off.size else 0.0
    out["sideslip_invalid_ticks"] = int((valid["clean"] & ~valid["wrong"]).sum())
    return out


# ====================================================================== flood

def flood(cfg: Config, seconds: float, rate_hz: float = 4000.0, channel: str = "reliability-flood") -> dict:
    """The live loop on a ``virtual`` bus while a thread floods it with irrelevant frames.

    The flood cycles through IDs the map does not read (0x600-0x7FF) at ``rate_hz``, sent in
    bursts every millisecond. ``virtual`` has no kernel filter: python-can's ``BusABC.recv``
    applies ``can_filters`` in software, so the loop still wakes for every frame. A listener on
    the same channel counts the EST_Sideslip frames: one per cycle is the promise.
    """
    from .io.bus import BusLink
    from .loop import Loop

    bus_cfg = dataclasses.replace(cfg.bus, interface="virtual", channel=channel)
    cfg = dataclasses.replace(cfg, bus=bus_cfg)
    dbcs = load_dbcs(cfg.dbc, cfg.source)
    decoder, encoder = InputDecoder(cfg, dbcs), OutputEncoder(cfg, dbcs)
    est = Estimator(cfg, decoder.timeouts_s, decoder.mapped, decoder.quanta_si)
    link = BusLink(bus_cfg, decoder.can_filters)
    loop = Loop(cfg, est, decoder, encoder, link)
    loop.warm_up()
    # No filter on the listener: BusABC.recv(0) returns None at the first filtered-out frame.
    listener = can.Bus(interface="virtual", channel=channel)
    sender = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()
    sent = [0]

    def blast() -> None:
        per_ms = rate_hz / 1000.0
        owed = 0.0
        msg = can.Message(arbitration_id=0x600, data=bytes(8), is_extended_id=False)
        nxt = time.monotonic()
        while not stop.is_set():
            owed += per_ms
            while owed >= 1.0:
                msg.arbitration_id = 0x600 + sent[0] % 0x200
                sender.send(msg)
                sent[0] += 1
                owed -= 1.0
            nxt += 1e-3
            time.sleep(max(0.0, nxt - time.monotonic()))

    link.open()
    th = threading.Thread(target=blast, daemon=True)
    t = time.perf_counter()
    th.start()
    try:
        loop.run(max_cycles=int(round(seconds / cfg.loop.period_s)))
    finally:
        stop.set()
        th.join()
        link.close()
    wall = time.perf_counter() - t
    received = 0
    sideslip_id = encoder.sideslip_frame[0]
    while (m := listener.recv(0.0)) is not None:
        received += m.arbitration_id == sideslip_id
    listener.shutdown()
    sender.shutdown()
    cpu_max, cpu_p99 = loop.stats_ns(loop.cpu_ns, loop.cycles)
    return {"cycles": loop.cycles, "sideslip_frames": received, "flood_frames": sent[0],
            "flood_rate_hz": sent[0] / wall, "frames_seen_by_loop": loop.frames_rx,
            "send_failures": loop.send_failures, "missed": loop.missed,
            "cpu_p99_us": cpu_p99 / 1e3, "cpu_max_us": cpu_max / 1e3, "wall_s": wall}


# ====================================================================== E2E cost

def check_cost(cfg: Config, n: int = 20000, runs: int = 7) -> dict:
    """Decode time per sealed reference frame without and with ``reference_checks`` [ns].

    Frames carry the DBC's mid-range values, consecutive counters and valid CRCs, so every
    check passes and the checked path runs in full. Runs alternate; the minimum of each is kept
    (the least disturbed run on a shared machine).
    """
    dbcs = load_dbcs(cfg.dbc, cfg.source)
    plain = InputDecoder(cfg, dbcs)
    checked = InputDecoder(with_reference_checks(cfg), dbcs)
    msgs = []
    for fid, _dlc, name in mapped_messages(plain):
        msg = find_message(dbcs, name)[1]
        values = {s.name: (0 if _is_e2e_field(s) else
                           0.5 * ((s.minimum or 0) + (s.maximum or 0))) for s in msg.signals}
        msgs.append((fid, bytearray(msg.encode(values, strict=False))))
    seq = []
    for i in range(n):
        fid, base = msgs[i % len(msgs)]
        data = bytearray(base)
        seal(data, i // len(msgs))
        seq.append((fid, np.frombuffer(bytes(data), dtype=np.uint8), 0.01 * (i // len(msgs))))
    state = InputState()

    def run(dec: InputDecoder) -> float:
        dec.reset_checks()
        t0 = time.perf_counter_ns()
        for fid, data, t in seq:
            dec.decode(fid, data, t, state)
        return (time.perf_counter_ns() - t0) / n

    run(plain)
    run(checked)
    a, b = [], []
    for _ in range(runs):
        a.append(run(plain))
        b.append(run(checked))
    return {"plain_ns": min(a), "checked_ns": min(b), "accepted": checked.accepted,
            "dropped": checked.rejected_checksum + checked.rejected_counter}


# ====================================================================== process faults

def _service_config(path: Path, realtime_extra: str = "") -> Path:
    root = Path(__file__).resolve().parents[1]
    path.write_text(
        f"vehicle: {root / 'config' / 'vehicles' / 'evoque.yaml'}\n"
        f"dbc: [{root / 'dbc' / 'estimator_rt.dbc'}]\n"
        "signals:\n"
        "  yaw_rate: {message: IMU_Data, signal: YawRate, factor: 0.017453292519943295, timeout_s: 0.05}\n"
        f"realtime: {{priority: 0, lock_memory: false{realtime_extra}}}\n", encoding="utf-8")
    return path


def service_fault(work_dir: Path, fault: str, channel: str, ready_timeout_s: float = 120.0) -> dict:
    """Run ``estimator-rt run`` on a virtual bus, inject ``fault``, stop it with SIGTERM.

    Faults: ``sighup`` (the config file is overwritten with garbage, then SIGHUP: the service
    must keep running on the config it started with); ``cache_missing`` / ``cache_unwritable``
    (``realtime.numba_cache_dir`` a directory still to be made / a path below a regular file,
    which not even root can create) and ``cache_env_unwritable`` (NUMBA_CACHE_DIR in the
    environment such a path): the service must still start, compiling what it cannot load.

    Returns
    -------
    dict
        ``ready`` (READY=1 arrived), ``alive_after_fault``, ``returncode``, ``start_s`` (to
        READY), ``stderr`` (its last 4000 characters).
    """
    import os
    import signal
    import socket
    import subprocess
    import sys

    # The service runs in the checkout, so every path it is given must not depend on our cwd.
    work_dir = work_dir.resolve()
    work_dir.mkdir(parents=True, exist_ok=True)
    extra = ""
    if fault == "cache_missing":
        shutil.rmtree(work_dir / "no", ignore_errors=True)  # an earlier run's cache would be found
        extra = f", numba_cache_dir: {work_dir / 'no' / 'such' / 'cache'}"
    elif fault in ("cache_unwritable", "cache_env_unwritable"):
        (work_dir / "file").write_text("", encoding="utf-8")
        if fault == "cache_unwritable":
            extra = f", numba_cache_dir: {work_dir / 'file' / 'cache'}"
    cfg = _service_config(work_dir / "cfg.yaml", extra)
    notify = work_dir / "notify"
    notify.unlink(missing_ok=True)
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(notify))
    env = dict(os.environ, NOTIFY_SOCKET=str(notify))
    if fault.startswith("cache_"):
        env.pop("NUMBA_CACHE_DIR", None)
    if fault == "cache_env_unwritable":  # as the systemd unit would set it, but unusable
        env["NUMBA_CACHE_DIR"] = str(work_dir / "file" / "cache")
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "estimator_rt.cli", "run", "--config", str(cfg),
                             "--interface", "virtual", "--channel", channel],
                            cwd=Path(__file__).resolve().parents[1], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ready = False
    start_s = math.inf
    alive = False
    try:
        deadline = t0 + ready_timeout_s
        # Wait for READY in short slices: a service that exits before it (a bad config) ends the wait.
        while not ready and time.monotonic() < deadline and proc.poll() is None:
            sock.settimeout(min(0.5, max(0.01, deadline - time.monotonic())))
            try:
                ready = b"READY=1" in sock.recv(4096)
            except TimeoutError:
                continue
        start_s = time.monotonic() - t0 if ready else math.inf
        if ready and fault == "sighup":
            cfg.write_text("this: [is not, valid config\n", encoding="utf-8")
            proc.send_signal(signal.SIGHUP)
        time.sleep(0.5)
        alive = proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            _out, err = proc.communicate()
        sock.close()
    return {"fault": fault, "ready": ready, "alive_after_fault": alive, "returncode": proc.returncode,
            "start_s": start_s, "stderr": err[-4000:]}


# ====================================================================== the README table

#: Input messages removed in turn, and the windows [s of log time] they are removed for.
DROPOUT_MESSAGES = ("IMU_Data", "SteeringAngle", "WheelSpeeds", "BrakeTorques", "DriveTorques",
                    "VehicleSpeed")
DROPOUT_WINDOWS = ((1.0, 2.0), (2.0, 3.0), (2.0, 3.5))


def _corrupt_filters(cfg: Config, frames: Sequence[can.Message], t_corrupt_s: float) -> dict:
    """Replay with every particle of both filters set to NaN at ``t_corrupt_s``."""
    from .filters.friction_pf import EF_REINIT
    from .filters.sideslip_pf import E_REINIT

    dec = InputDecoder(cfg)
    est = Estimator(cfg, dec.timeouts_s, dec.mapped, dec.quanta_si)
    state = InputState()
    t0 = frames[0].timestamp
    span = frames[-1].timestamp - t0
    k_bad = int(round(t_corrupt_s / cfg.loop.period_s))
    i = bad = invalid_after = 0
    back = math.inf
    for k in range(int(span / cfg.loop.period_s)):
        t = k * cfg.loop.period_s
        while i < len(frames) and frames[i].timestamp - t0 < t:
            m = frames[i]
            dec.decode(m.arbitration_id, m.data, m.timestamp - t0, state)
            i += 1
        if k == k_bad:
            est.sideslip.x[:] = np.nan
            est.friction.mu[:] = np.nan
        out = est.step(state, t)
        bad += output_violations(out)
        if k >= k_bad and out[Out.SIDESLIP_VALID] == 0.0 and math.isinf(back):
            invalid_after += 1
        elif k >= k_bad and math.isinf(back):
            back = t - t_corrupt_s
    return {"sideslip_reinits": float(est.sideslip.est[E_REINIT]),
            "friction_reinits": float(est.friction.est[:, EF_REINIT].sum()),
            "violations": bad, "cycles_invalid": invalid_after, "sideslip_valid_again_s": back}


FAULTS = ("sighup", "cache_missing", "cache_unwritable", "cache_env_unwritable")


def _fmt_mu(values) -> str:
    return "/".join(f"{v:.2f}" for v in values)


def _fmt_s(x: float) -> str:
    return "never" if math.isinf(x) else f"{x:.3f} s"


def reliability_report(cfg: Config, work_dir: Path, fuzz_frames: int = 400_000,
                       flood_s: float = 5.0, progress=None) -> tuple[str, dict]:
    """Run every part of the harness; returns the markdown table and the raw figures.

    The drive for dropouts and filter corruption is the simulator's ``braking_mu_step_strong``
    (seed 3): it brakes from 14 m/s on a μ step, so both filters are live in it.
    """
    from .offline import read_csv, read_log
    from .sim import simulate

    say = progress or (lambda _s: None)
    res: dict = {}
    rows: list[tuple[str, str, str]] = []
    checked = with_reference_checks(cfg)
    for name, c, seed in (("fuzz, no E2E checks", cfg, 1), ("fuzz, reference E2E checks", checked, 2)):
        say(name)
        f = fuzz(c, fuzz_frames, seed=seed)
        res[name] = f
        rows.append((name, f"{f['frames']} random frames (mapped and random IDs, lengths 0-8, "
                           f"remote/error), {f['cycles']} cycles",
                     f"crashes {f['crashes']}, outputs non-finite yet valid {f['violations']}, "
                     f"unsealed output frames {f['unsealed']}, accepted {f['accepted']}, "
                     f"checksum drops {f['checksum_drops']}"))
    say("E2E check cost")
    cc = check_cost(cfg)
    res["check_cost"] = cc
    rows.append(("E2E check cost", f"{cc['accepted'] // 7} sealed frames per message x 7 messages, "
                 "runs alternated, min of 7",
                 f"{cc['plain_ns']:.0f} ns/frame unchecked, {cc['checked_ns']:.0f} ns/frame checked"))
    say("simulating braking_mu_step_strong")
    sim = simulate("braking_mu_step_strong", cfg.vehicle, work_dir / "sim", seed=3, noise=True)
    frames = list(read_log(sim.log_path))
    truth = read_csv(sim.truth_path)
    drops = []
    for msg in DROPOUT_MESSAGES:
        for a, b in DROPOUT_WINDOWS:
            say(f"dropout {msg} {a}-{b} s")
            d = dropout_recovery(cfg, frames, msg, a, b)
            d["window"] = (a, b)
            drops.append(d)
            rows.append((f"{msg} missing {a:g}-{b:g} s",
                         f"sideslip valid {d['sideslip_valid_during']:.0%}, friction updates "
                         f"{d['friction_updates_during']}, fixed mu {d['fixed_mu_during']:.0%}",
                         f"inputs valid after {_fmt_s(d['input_valid_restored_s'])}; recovered: beta "
                         f"{_fmt_s(d['recovery_s'])}, mu {_fmt_s(d['mu_recovery_s'])}, mu used "
                         f"{_fmt_s(d['mu_used_recovery_s'])}; violations {d['violations']}"))
    res["dropouts"] = drops
    for message, signal, value in WRONG_SAMPLES:
        say(f"wrong sample {signal} = {value:g}")
        w = wrong_sample(cfg, frames, truth, message, signal, value, WRONG_SAMPLE_T_S)
        res.setdefault("wrong_samples", []).append(w)
        rows.append((f"one wrong {signal} = {value:g} at {WRONG_SAMPLE_T_S:g} s",
                     "sealed, counter running, inside the DBC range",
                     f"largest lower bound in 2 s, wheels {_fmt_mu(w['wheel_wrong'])} (clean "
                     f"{_fmt_mu(w['wheel_clean'])}), axles {_fmt_mu(w['axle_wrong'])} (clean "
                     f"{_fmt_mu(w['axle_clean'])}); a bound above the true μ + 0.05 for "
                     f"{w['false_wrong_s']:.3f} s (clean {w['false_clean_s']:.3f} s); β off the "
                     f"clean replay by at most {w['beta_off_deg']:.3f}°, sideslip invalid "
                     f"{w['sideslip_invalid_ticks']} ticks; faults seen (wheel force, yaw-rate "
                     f"steps, input steps, stuck) {w['faults_wrong']}; violations {w['violations_wrong']}"))
    drives = {}
    for name, message, signal in STUCK_SIGNALS:
        if name not in drives:
            say(f"simulating {name}")
            sim_d = simulate(name, cfg.vehicle, work_dir / "sim", seed=0, noise=True)
            drives[name] = list(read_log(sim_d.log_path)), read_csv(sim_d.truth_path)
        say(f"stuck {signal} ({name})")
        w = stuck_sensor(cfg, *drives[name], message, signal, STUCK_T_S)
        res.setdefault("stuck_signals", []).append({"drive": name, **w})
        rows.append((f"{signal} stuck from {STUCK_T_S:g} s ({name})",
                     "held behind a live sender: sealed, counter running, inside the DBC range",
                     ("not detected" if math.isinf(w["detected_s"])
                      else f"slot invalid {w['detected_s']:.3f} s after the freeze")
                     + f"; after it sideslip valid {w['sideslip_valid_stuck']:.1%} (clean "
                     f"{w['sideslip_valid_clean']:.1%}), β error "
                     f"on valid ticks at most {w['beta_err_max_stuck_deg']:.3f}° (clean "
                     f"{w['beta_err_max_clean_deg']:.3f}°); faults seen {w['faults']}; "
                     f"violations {w['violations']}"))
    say("filter corruption")
    cf = _corrupt_filters(cfg, frames, 2.5)
    res["corruption"] = cf
    rows.append(("NaN particles in both filters at 2.5 s", "every particle of sideslip and friction PFs",
                 f"re-inits: sideslip {cf['sideslip_reinits']:g}, friction {cf['friction_reinits']:g}; "
                 f"sideslip valid again after {_fmt_s(cf['sideslip_valid_again_s'])}; "
                 f"violations {cf['violations']}"))
    say(f"flood {flood_s:g} s")
    fl = flood(cfg, flood_s)
    res["flood"] = fl
    rows.append((f"flood, {flood_s:g} s live loop on virtual",
                 f"{fl['flood_frames']} irrelevant frames ({fl['flood_rate_hz']:.0f}/s)",
                 f"cycles {fl['cycles']}, cycles without output {fl['cycles'] - fl['sideslip_frames']}, "
                 f"frames reaching the loop {fl['frames_seen_by_loop']}, cpu p99 {fl['cpu_p99_us']:.0f} us "
                 f"max {fl['cpu_max_us']:.0f} us, missed deadlines {fl['missed']}"))
    for fault in FAULTS:
        say(f"service fault {fault}")
        sf = service_fault(work_dir / fault, fault, f"bench-{fault}", ready_timeout_s=540.0)
        sf.pop("stderr")
        res[fault] = sf
        rows.append((f"service: {fault}", "estimator-rt run on virtual, then SIGTERM",
                     f"ready {sf['ready']} after {_fmt_s(sf['start_s'])}, alive after fault "
                     f"{sf['alive_after_fault']}, exit {sf['returncode']}"))
    crashes = sum(res[k]["crashes"] for k in ("fuzz, no E2E checks", "fuzz, reference E2E checks"))
    crashes += sum(res[f]["returncode"] != 0 for f in FAULTS)
    res["crashes"] = crashes
    res["cycles_without_output"] = fl["cycles"] - fl["sideslip_frames"]
    lines = ["| what | tried | result |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    lines.append(f"| **total** | | crashes {crashes}, cycles without output "
                 f"{res['cycles_without_output']} |")
    return "\n".join(lines), res
