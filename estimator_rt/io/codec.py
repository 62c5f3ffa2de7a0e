"""CAN codec: signal map → compiled input decoder, Outputs vector → sealed EST_* frames.

Both directions are compiled once at start-up from cantools' signal definitions (start bit,
length, byte order, signedness, scale, offset, range) into flat numpy tables that the numba
kernels of ``_codec_kernels`` walk. Per frame the only Python work is one dict look-up of the
frame ID; a bad frame (unknown ID, too short, failing its E2E check) is counted, never raised.

E2E checks (``cfg.checks``, per input message, as opendbc's parser does): a checksum mismatch
or a counter repeating the previous frame's drops the frame; a counter that skips values and a
frame sooner than ``min_interval_s`` after the previous one are counted and accepted.

value_SI = sign · (factor · physical + offset), with physical = raw · scale + offset of the DBC
and sign = -1 for ``invert: true``, flipped again while ``sign_signal`` reads
``sign_negative_value`` (VW-style magnitude + sign bit). See config.SignalConfig.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from cantools.database.can import Message, Signal

from ..config import Config, MessageCheckConfig, SignalConfig
from ..errors import CodecError, ConfigError
from ..outputs import N_OUT, Out
from ..slots import N_SLOTS, SLOT_KEYS, InputState, Slot
from . import _codec_kernels as k
from .dbc import LoadedDbc, MessageLookupError, find_message, load_dbcs
from .e2e import CRC8_SAE_J1850_TABLE
from .status import GROUP_MASKS, N_STATUS, Status

_RAD_TO_DEG = 180.0 / math.pi
_WHEELS = ("FL", "FR", "RL", "RR")


def field_geometry(sig: Signal) -> tuple[int, int, int, int]:
    """Bit geometry of a cantools signal for the kernels.

    Returns
    -------
    byte0, shift, step, n_bytes : int
        Byte holding the least significant bit, that bit's position in it, +1 (little endian)
        or -1 (big endian, cantools' sawtooth start bit = MSB) towards the more significant
        bytes, and the number of bytes the field touches.
    """
    if sig.byte_order == "little_endian":
        byte0, shift, step = sig.start // 8, sig.start % 8, 1
    else:
        msb = 8 * (sig.start // 8) + 7 - sig.start % 8  # network (sequential) bit number
        lsb = msb + sig.length - 1
        byte0, shift, step = lsb // 8, 7 - lsb % 8, -1
    n_bytes = (shift + sig.length + 7) // 8
    return byte0, shift, step, n_bytes


def _check_fits(sig: Signal, msg: Message) -> None:
    byte0, _shift, step, n_bytes = field_geometry(sig)
    far = byte0 + step * (n_bytes - 1)
    if not 1 <= sig.length <= 64 or min(byte0, far) < 0 or max(byte0, far) >= msg.length:
        raise CodecError(
            f"{msg.name}.{sig.name}: {sig.length} bits from start bit {sig.start} do not fit in "
            f"{msg.length} bytes"
        )


def _range_limits(sig: Signal) -> tuple[bool, float, float]:
    """Checked physical range: the DBC [min|max] widened by 1 % of a step for decimal rounding.

    A DBC range of [0|0] (or min ≥ max) means "not given" and is not checked.
    """
    lo, hi = sig.minimum, sig.maximum
    if lo is None or hi is None or not lo < hi:
        return False, -math.inf, math.inf
    tol = 0.01 * abs(float(sig.scale))
    return True, float(lo) - tol, float(hi) + tol


log = logging.getLogger(__name__)

#: The config keys that state a message's cycle for the step tests, and the slots whose message it is.
CYCLE_KEYS = (
    ("friction.wheel_speed_period_s", (Slot.WHEEL_SPEED_FL, Slot.WHEEL_SPEED_FR, Slot.WHEEL_SPEED_RL,
                                       Slot.WHEEL_SPEED_RR)),
    ("friction.imu_period_s", (Slot.YAW_RATE, Slot.ACCEL_X, Slot.ACCEL_Y)),
    ("sideslip.steering_period_s", (Slot.STEERING_WHEEL_ANGLE,)),
    ("sideslip.rear_steer_period_s", (Slot.REAR_WHEEL_ANGLE,)),
)


def cycle_mismatches(cfg: Config, slot_messages: dict[int, Message]) -> list[str]:
    """One line per config cycle key (``CYCLE_KEYS``) below the GenMsgCycleTime the DBC gives a
    message of its slots (``slot_messages``: slot → its message). The step tests take two samples
    to span at least the key's time: below the real cycle, receive stamps bunched by a stalled host
    can read as a step no car makes; above it they are only less sensitive, so one key over
    messages of several cycles is right at the longest."""
    lines = []
    for key, slots in CYCLE_KEYS:
        section, name = key.split(".")
        stated = getattr(getattr(cfg, section), name)
        cycles = {}
        for slot in slots:
            msg = slot_messages.get(int(slot))
            if msg is not None and msg.cycle_time:
                cycles[f"{msg.name} (0x{msg.frame_id:X})"] = msg.cycle_time * 1e-3
        longest = max(cycles.values(), default=0.0)
        if longest > stated + 1e-9:
            which = ", ".join(f"{m} {c * 1e3:g} ms" for m, c in cycles.items() if c > stated + 1e-9)
            lines.append(f"{key} is {stated:g} s, below the DBC's cycle of {which}; set it to at least "
                         f"{longest:g} s")
    return lines


class SlotSource(NamedTuple):
    """Where a mapped slot's value comes from, for the log's reasons (``validity_log``)."""

    message: str
    signal: str
    #: Index of the message in ``InputDecoder.messages``.
    message_index: int
    #: The DBC [min|max] a value must lie in (physical units), None when not checked.
    dbc_range: tuple[float, float] | None


class InputDecoder:
    """Compiled decoder of the signal map: frame → InputState slots.

    Parameters
    ----------
    cfg : Config
        ``cfg.dbc`` and ``cfg.signals`` are used; ``cfg.source`` names the file in errors.
    dbcs : sequence of LoadedDbc, optional
        Already parsed databases (tests, simulator); default: parse ``cfg.dbc``.

    Attributes
    ----------
    frame_ids : tuple of int
        IDs of the messages the map reads, for kernel receive filters (see ``can_filters``).
    can_filters : list of dict
        python-can filters accepting exactly those frames.
    timeouts_s : ndarray, shape (N_SLOTS,), float64
        Per-slot timeout [s]; inf for slots that are not mapped.
    mapped : ndarray, shape (N_SLOTS,), bool
    counters : ndarray, shape (3,), int64
        Frames accepted, rejected for an unknown ID, rejected as shorter than the DLC (see
        ``accepted``, ``rejected_unknown_id``, ``rejected_short``).
    out_of_range : ndarray, shape (N_SLOTS,), int64
        Per slot, values decoded as NaN because they fell outside the DBC range.
    messages : tuple of str
        Names of the mapped input messages, in the order ``short_counts`` and
        ``SlotSource.message_index`` index them.
    short_counts : ndarray, shape (len(messages),), int64
        Per message, frames rejected as shorter than its DLC (their sum is ``rejected_short``).
    slot_sources : dict of int to SlotSource
        Per mapped slot: its message, signal and checked DBC range.
    checked_messages : tuple of str
        Names of the input messages with E2E checks (``cfg.checks``), in row order of
        ``check_counts``.
    check_counts : ndarray, shape (len(checked_messages), 4), int64
        Per checked message: frames dropped for a checksum mismatch, dropped for a repeated
        counter, accepted with a skipped counter, accepted sooner than ``min_interval_s``
        (``_codec_kernels.CC_*``).

    Raises
    ------
    ConfigError
        Naming ``signals.<slot>...`` and the config file, when the map names an unknown file,
        message or signal, an ambiguous message, or a signal this codec cannot decode.
    CodecError
        When a DBC cannot be loaded, or two mapped messages share one frame ID.
    ConfigError
        Naming ``checks.<message>...`` when a check names a message the map does not read, or a
        counter or checksum signal the message lacks or that does not fit the check.
    """

    def __init__(self, cfg: Config, dbcs: Sequence[LoadedDbc] | None = None):
        self._file = str(cfg.source) if cfg.source is not None else "<config>"
        self.dbcs = tuple(dbcs) if dbcs is not None else load_dbcs(cfg.dbc, cfg.source)
        self.timeouts_s = np.full(N_SLOTS, np.inf)
        self.mapped = np.zeros(N_SLOTS, dtype=bool)
        #: Per slot, the resolution of its signal in SI (|DBC scale × factor|); NaN where unmapped.
        self.quanta_si = np.full(N_SLOTS, np.nan)
        self._counts = np.zeros(k.N_COUNTERS + N_SLOTS, dtype=np.int64)
        self.counters = self._counts[: k.N_COUNTERS]
        self.out_of_range = self._counts[k.N_COUNTERS :]

        groups: dict[tuple[int, bool], tuple[LoadedDbc, Message, list]] = {}
        for key, scfg in cfg.signals.items():
            if key not in SLOT_KEYS:
                raise ConfigError(self._file, f"signals.{key}", "unknown input slot")
            slot = int(SLOT_KEYS[key])
            dbc, msg, sig, sign_sig = self._resolve(key, scfg)
            gk = (msg.frame_id, bool(msg.is_extended_frame))
            if gk in groups and groups[gk][1] is not msg:
                other = groups[gk]
                raise CodecError(
                    f"frame ID 0x{msg.frame_id:X} is {msg.name} in {dbc.name} and "
                    f"{other[1].name} in {other[0].name}; the signal map reads both"
                )
            groups.setdefault(gk, (dbc, msg, []))[2].append((slot, scfg, sig, sign_sig))
            self.timeouts_s[slot] = scfg.timeout_s
            self.mapped[slot] = True
            self.quanta_si[slot] = abs(scfg.factor * float(sig.scale))

        if not groups:
            # dbc: and signals: are the sections without a usable default: they describe the car's bus.
            raise ConfigError(self._file, "signals", "no input is mapped, so the estimator would see "
                              "nothing: a config names its bus's dbc: and signals: (config/default.yaml "
                              "has the reference bus's)")
        checks = self._check_rows(cfg, groups)
        rows_i, rows_f = [], []
        self._std: dict[int, tuple[int, int, int, int, int]] = {}
        self._ext: dict[int, tuple[int, int, int, int, int]] = {}
        self.messages = tuple(msg.name for _dbc, msg, _m in groups.values())
        self.short_counts = np.zeros(len(groups), dtype=np.int64)
        self._msg_check_row: list[int] = []
        self.slot_sources: dict[int, SlotSource] = {}
        for i, (gk, (_dbc, msg, members)) in enumerate(groups.items()):
            frame_id, ext = gk
            lo = len(rows_i)
            for slot, scfg, sig, sign_sig in members:
                ri, rf = self._row(slot, scfg, sig, sign_sig)
                rows_i.append(ri)
                rows_f.append(rf)
                checked = ri[k.D_RANGE] != 0
                self.slot_sources[slot] = SlotSource(msg.name, sig.name, i,
                                                     (sig.minimum, sig.maximum) if checked else None)
            m = checks[gk] if gk in checks else -1
            self._msg_check_row.append(m)
            (self._ext if ext else self._std)[frame_id] = (lo, len(rows_i), int(msg.length), m, i)
        self._itab = np.array(rows_i, dtype=np.int64).reshape(-1, k.D_NCOLS)
        self._ftab = np.array(rows_f, dtype=np.float64).reshape(-1, k.DF_NCOLS)
        self.frame_ids = tuple(fid for fid, _ in groups)
        slot_messages = {slot: msg for _dbc, msg, members in groups.values() for slot, *_ in members}
        for line in cycle_mismatches(cfg, slot_messages):
            log.warning("%s: %s", self._file, line)
        self.can_filters = [
            {"can_id": fid, "can_mask": 0x1FFFFFFF if ext else 0x7FF, "extended": ext}
            for fid, ext in groups
        ]

    # ------------------------------------------------------------------ start-up
    def _check_rows(self, cfg: Config, groups: dict) -> dict[tuple[int, bool], int]:
        """E2E check tables of ``cfg.checks``; returns the check row of each checked message."""
        by_name = {msg.name: gk for gk, (_dbc, msg, _m) in groups.items()}
        rows_i, rows_f, names, row_of = [], [], [], {}
        for name, chk in cfg.checks.items():
            if name not in by_name:
                raise ConfigError(self._file, f"checks.{name}",
                                  f"not a message the signal map reads (reads: {', '.join(by_name)})")
            gk = by_name[name]
            ri, rf = self._check_row(name, chk, groups[gk][1])
            row_of[gk] = len(rows_i)
            rows_i.append(ri)
            rows_f.append(rf)
            names.append(name)
        self.checked_messages = tuple(names)
        self._mtab = np.array(rows_i, dtype=np.int64).reshape(-1, k.M_NCOLS)
        self._mf = np.array(rows_f, dtype=np.float64).reshape(-1, k.MF_NCOLS)
        self.check_counts = np.zeros((len(names), k.N_CHECK_COUNTERS), dtype=np.int64)
        self._crc = np.ascontiguousarray(CRC8_SAE_J1850_TABLE)
        return row_of

    def _check_row(self, name: str, chk: MessageCheckConfig, msg: Message):
        ri = [0] * k.M_NCOLS
        rf = [0.0] * k.MF_NCOLS
        rf[k.MF_MIN_INTERVAL], rf[k.MF_LAST_COUNTER], rf[k.MF_LAST_T] = chk.min_interval_s, -1.0, -math.inf
        names = {s.name: s for s in msg.signals}
        for sub, sig_name in (("checksum_signal", chk.checksum_signal),
                              ("counter_signal", chk.counter_signal)):
            if sig_name is not None and sig_name not in names:
                raise ConfigError(self._file, f"checks.{name}.{sub}",
                                  f"message {name} has no signal {sig_name!r} (has: {', '.join(names)})")
        if chk.checksum != "none":
            sig = names[chk.checksum_signal]
            byte0, shift, _step, n_bytes = field_geometry(sig)
            if sig.length != 8 or shift != 0 or n_bytes != 1 or sig.is_signed:
                raise ConfigError(self._file, f"checks.{name}.checksum_signal",
                                  f"{name}.{sig.name} is not an unsigned byte-aligned 8-bit field")
            ri[k.M_CHECKSUM] = k.CS_CRC8_J1850 if chk.checksum == "crc8_j1850" else k.CS_XOR
            ri[k.M_CS_BYTE] = byte0
        if chk.counter_signal is not None:
            sig = names[chk.counter_signal]
            if sig.is_signed or not 2 <= sig.length <= 16:
                raise ConfigError(self._file, f"checks.{name}.counter_signal",
                                  f"{name}.{sig.name} is not an unsigned counter of 2 to 16 bits")
            _check_fits(sig, msg)
            ri[k.M_HAS_COUNTER] = 1
            ri[k.M_C_BYTE], ri[k.M_C_SHIFT], ri[k.M_C_STEP], ri[k.M_C_NBYTES] = field_geometry(sig)
            ri[k.M_C_LEN] = sig.length
        return ri, rf

    def _resolve(self, key: str, scfg: SignalConfig):
        try:
            dbc, msg = find_message(self.dbcs, scfg.message, scfg.dbc)
        except MessageLookupError as exc:
            raise ConfigError(self._file, f"signals.{key}.{exc.key}", str(exc)) from None
        sig = self._signal(key, "signal", msg, scfg.signal, dbc)
        sign_sig = None
        if scfg.sign_signal is not None:
            sign_sig = self._signal(key, "sign_signal", msg, scfg.sign_signal, dbc)
        return dbc, msg, sig, sign_sig

    def _signal(self, key: str, sub: str, msg: Message, name: str, dbc: LoadedDbc) -> Signal:
        try:
            sig = msg.get_signal_by_name(name)
        except KeyError:
            raise ConfigError(
                self._file, f"signals.{key}.{sub}",
                f"message {msg.name} in {dbc.name} has no signal {name!r} "
                f"(has: {', '.join(s.name for s in msg.signals)})",
            ) from None
        why = None
        if sig.is_float:
            why = "is an IEEE float signal, which this codec does not decode"
        elif sig.multiplexer_ids:
            why = "is multiplexed, which this codec does not decode"
        if why:
            raise ConfigError(self._file, f"signals.{key}.{sub}", f"{msg.name}.{name} {why}")
        _check_fits(sig, msg)
        return sig

    @staticmethod
    def _row(slot: int, scfg: SignalConfig, sig: Signal, sign_sig: Signal | None):
        ri = [0] * k.D_NCOLS
        rf = [0.0] * k.DF_NCOLS
        ri[k.D_SLOT] = slot
        ri[k.D_BYTE], ri[k.D_SHIFT], ri[k.D_STEP], ri[k.D_NBYTES] = field_geometry(sig)
        ri[k.D_LEN], ri[k.D_SIGNED] = sig.length, int(sig.is_signed)
        rf[k.DF_SCALE], rf[k.DF_OFFSET] = float(sig.scale), float(sig.offset)
        rf[k.DF_FACTOR], rf[k.DF_SI_OFFSET] = scfg.factor, scfg.offset
        rf[k.DF_SIGN] = -1.0 if scfg.invert else 1.0
        if sign_sig is not None:
            ri[k.D_HAS_SIGN] = 1
            ri[k.D_S_BYTE], ri[k.D_S_SHIFT], ri[k.D_S_STEP], ri[k.D_S_NBYTES] = field_geometry(sign_sig)
            ri[k.D_S_LEN], ri[k.D_S_SIGNED] = sign_sig.length, int(sign_sig.is_signed)
            rf[k.DF_S_SCALE], rf[k.DF_S_OFFSET] = float(sign_sig.scale), float(sign_sig.offset)
            rf[k.DF_S_NEGATIVE] = float(scfg.sign_negative_value)
        checked, lo, hi = _range_limits(sig)
        ri[k.D_RANGE] = int(checked and scfg.range_check)
        rf[k.DF_MIN], rf[k.DF_MAX] = lo, hi
        return ri, rf

    # ------------------------------------------------------------------ per frame
    def decode(self, frame_id: int, data, t_s: float, state: InputState,
               is_extended: bool = False) -> bool:
        """Decode one received frame into ``state`` (value and receive time of its slots).

        Parameters
        ----------
        frame_id : int
            Arbitration ID without flag bits.
        data : bytearray, bytes, memoryview or ndarray of uint8
            Payload, decoded without a copy; any other sequence of byte values is converted
            first. Longer than the DBC length is accepted, shorter is rejected.
        t_s : float
            Receive time [s] on the caller's clock.
        state : InputState
        is_extended : bool
            True for a 29-bit ID.

        Returns
        -------
        bool
            True when the frame was decoded; False (and a counter incremented) for an ID the
            map does not read, a payload shorter than the message's DLC, or a frame failing its
            checksum or repeating its counter (``check_counts``).
        """
        entry = (self._ext if is_extended else self._std).get(frame_id)
        if entry is None:
            self.counters[k.C_UNKNOWN_ID] += 1
            return False
        try:
            ok = self._decode(data, entry, t_s, state)
        except TypeError:
            # Not one of the payload types compiled for (a list, a strided array): convert once.
            if isinstance(data, np.ndarray):
                buf = np.ascontiguousarray(data, dtype=np.uint8)
            else:
                buf = np.frombuffer(bytearray(data), dtype=np.uint8)
            ok = self._decode(buf, entry, t_s, state)
        if not ok and len(data) < entry[2]:
            self.short_counts[entry[4]] += 1  # the kernel counts all messages' together
        return ok

    def _decode(self, data, entry, t_s: float, state: InputState) -> bool:
        lo, hi, min_len, m, _i = entry
        if m < 0:
            return k._decode_frame(data, lo, hi, min_len, self._itab, self._ftab, t_s,
                                   state.value, state.t_rx_s, self._counts)
        return k._decode_checked_frame(data, m, lo, hi, min_len, self._itab, self._ftab, t_s,
                                       state.value, state.t_rx_s, self._counts, self._mtab, self._mf,
                                       self._crc, self.check_counts)

    def message_name(self, frame_id: int, is_extended: bool = False) -> str | None:
        """Name of the mapped message with this ID; None for an ID the map does not read."""
        entry = (self._ext if is_extended else self._std).get(frame_id)
        return self.messages[entry[4]] if entry is not None else None

    def dropped(self, message: int) -> tuple[int, int, int]:
        """Frames of message index ``message`` dropped so far: (too short, checksum, counter)."""
        m = self._msg_check_row[message]
        if m < 0:
            return int(self.short_counts[message]), 0, 0
        row = self.check_counts[m]
        return int(self.short_counts[message]), int(row[k.CC_CHECKSUM]), int(row[k.CC_REPEAT])

    @property
    def rejected_checksum(self) -> int:
        """Frames dropped for a checksum mismatch, all checked messages."""
        return int(self.check_counts[:, k.CC_CHECKSUM].sum())

    @property
    def rejected_counter(self) -> int:
        """Frames dropped for repeating the previous frame's counter, all checked messages."""
        return int(self.check_counts[:, k.CC_REPEAT].sum())

    @property
    def counter_skips(self) -> int:
        """Frames accepted whose counter skipped values (frames lost before them), all checked
        messages."""
        return int(self.check_counts[:, k.CC_SKIP].sum())

    @property
    def too_fast(self) -> int:
        """Frames accepted sooner than their message's ``min_interval_s``, all checked messages."""
        return int(self.check_counts[:, k.CC_TOO_FAST].sum())

    @property
    def values_out_of_range(self) -> int:
        """Signal values outside their DBC range, decoded as NaN (``range_check``), all slots."""
        return int(self.out_of_range.sum())

    @property
    def accepted(self) -> int:
        return int(self.counters[k.C_ACCEPTED])

    @property
    def rejected_unknown_id(self) -> int:
        return int(self.counters[k.C_UNKNOWN_ID])

    @property
    def rejected_short(self) -> int:
        return int(self.counters[k.C_SHORT])

    def reset_counters(self) -> None:
        self._counts[:] = 0
        self.check_counts[:] = 0
        self.short_counts[:] = 0

    def warm_up(self) -> None:
        """Decode a zero payload of every mapped message into throwaway inputs, then forget it.

        numba resolves a payload type on a kernel's first call (~0.4 ms here), which would
        otherwise land in the live loop's first cycle. Counters and checks are reset after.
        """
        scratch = InputState()
        for table, extended in ((self._std, False), (self._ext, True)):
            for frame_id, (_lo, _hi, min_len, _m, _i) in table.items():
                self.decode(frame_id, bytearray(min_len), 0.0, scratch, extended)
        self.reset_counters()
        self.reset_checks()

    def reset_checks(self) -> None:
        """Forget the last counter and receive time of every checked message (after bus loss)."""
        self._mf[:, k.MF_LAST_COUNTER] = -1.0
        self._mf[:, k.MF_LAST_T] = -math.inf


# ====================================================================== output encoder

_OUT, _STATUS = 0, 1


def _value(src: int, index: int, unit: float = 1.0, valid: str | None = None) -> dict:
    return {"kind": k.K_VALUE, "src": src, "index": int(index), "unit": unit, "valid": valid}


def _bit(src: int, index: int, bit: int) -> dict:
    return {"kind": k.K_BIT, "src": src, "index": int(index), "bit": bit}


def _sideslip_sources() -> dict[str, dict]:
    return {
        "SideslipValid": _bit(_OUT, Out.SIDESLIP_VALID, 0),
        "FixedMuUsed": _bit(_OUT, Out.FIXED_MU_USED, 0),
        "SideslipAngle": _value(_OUT, Out.BETA, _RAD_TO_DEG, "SideslipValid"),
        "LateralVelocity": _value(_OUT, Out.V_Y, 1.0, "SideslipValid"),
        "YawRateEst": _value(_OUT, Out.YAW_RATE, _RAD_TO_DEG, "SideslipValid"),
        "SideslipSigma": _value(_OUT, Out.SIGMA_BETA, _RAD_TO_DEG, "SideslipValid"),
    }


def _friction_sources() -> dict[str, dict]:
    src: dict[str, dict] = {}
    for i, w in enumerate(_WHEELS):
        src[f"FrictionValid{w}"] = _bit(_OUT, Out.FRICTION_VALID, i)
        src[f"Mu{w}"] = _value(_OUT, Out.MU_FL + i, 1.0, f"FrictionValid{w}")
        src[f"MuConf{w}"] = _value(_OUT, Out.MU_CONF_FL + i, 1.0, f"FrictionValid{w}")
    return src


def _friction_state_sources() -> dict[str, dict]:
    src: dict[str, dict] = {}
    for i, w in enumerate(_WHEELS):
        src[f"MuState{w}"] = _value(_OUT, Out.MU_STATE_FL + i)
        src[f"MuLower{w}"] = _value(_OUT, Out.MU_LOWER_FL + i)
    src["MuLowerAxleFront"] = _value(_OUT, Out.MU_LOWER_AXLE_FRONT)
    src["MuLowerAxleRear"] = _value(_OUT, Out.MU_LOWER_AXLE_REAR)
    return src


def _status_sources() -> dict[str, dict]:
    return {
        "CycleCounter": {"kind": k.K_WRAP, "src": _STATUS, "index": int(Status.CYCLE_COUNTER)},
        "MissedDeadlines": _value(_STATUS, Status.MISSED_DEADLINES),
        "CpuTimeMax": _value(_STATUS, Status.CPU_TIME_MAX_S, 1e6),
        "CpuTimeP99": _value(_STATUS, Status.CPU_TIME_P99_S, 1e6),
        "InputsValid": {"kind": k.K_GROUPS, "src": _OUT, "index": int(Out.INPUT_VALID),
                        "aux": int(Status.BUS_HEALTHY)},
    }


def _health_sources() -> dict[str, dict]:
    return {
        "BusFault": _value(_STATUS, Status.BUS_FAULT),
        "StaleInputs": _value(_STATUS, Status.STALE_INPUTS),
        "BusErrors": _value(_STATUS, Status.BUS_ERRORS),
        "FilterReinits": _value(_STATUS, Status.FILTER_REINITS),
        "LatenessMax": _value(_STATUS, Status.LATENESS_MAX_S, 1e3),
    }


def _is_e2e_field(sig: Signal) -> bool:
    """The checksum byte 0 and the counter nibble, bits 8-11 (estimator_rt.io.e2e layout)."""
    return sig.byte_order == "little_endian" and not sig.is_signed and (
        (sig.start, sig.length) in ((0, 8), (8, 4))
    )


class OutputEncoder:
    """Compiled encoder of the output frames EST_Sideslip, EST_Friction, EST_FrictionState,
    EST_Status, EST_Health.

    Parameters
    ----------
    cfg : Config
        ``cfg.outputs`` names the five messages, looked up in ``cfg.dbc``.
    dbcs : sequence of LoadedDbc, optional
        Already parsed databases; default: parse ``cfg.dbc``.

    Attributes
    ----------
    sideslip_frame, friction_frame, friction_state_frame, status_frame, health_frame : tuple
        (int, ndarray of uint8): frame ID and payload. The payload arrays are preallocated and
        rewritten in place by ``encode``; send them (or a copy) before the next call. The status
        and health frames together carry the status vector and are rewritten only by
        ``encode(with_status=True)``.
    frames : tuple of (int, ndarray of uint8)
        The five frames above in that order: the ``n_every_cycle`` frames due every cycle
        first, then the status frames.
    n_every_cycle : int
        How many of ``frames``, from the first, ``encode(with_status=False)`` rewrites: the ones
        sent every cycle (3).
    extended : tuple of bool
        Whether each of the five IDs is 29-bit.

    Raises
    ------
    ConfigError
        Naming ``outputs.<key>`` when a message is missing or ambiguous.
    CodecError
        When a message lacks the E2E fields (CRC byte 0, counter bits 8-11) or one of the
        expected signals, or holds a signal the encoder has no source for.
    """

    def __init__(self, cfg: Config, dbcs: Sequence[LoadedDbc] | None = None):
        self._file = str(cfg.source) if cfg.source is not None else "<config>"
        dbcs = tuple(dbcs) if dbcs is not None else load_dbcs(cfg.dbc, cfg.source)
        plan = (
            ("sideslip_message", cfg.outputs.sideslip_message, _sideslip_sources()),
            ("friction_message", cfg.outputs.friction_message, _friction_sources()),
            ("friction_state_message", cfg.outputs.friction_state_message, _friction_state_sources()),
            ("status_message", cfg.outputs.status_message, _status_sources()),
            ("health_message", cfg.outputs.health_message, _health_sources()),
        )
        rows_i, rows_f, frame_rows, msgs = [], [], [0], []
        for key, name, sources in plan:
            try:
                _dbc, msg = find_message(dbcs, name)
            except MessageLookupError as exc:
                raise ConfigError(self._file, f"outputs.{key}", str(exc)) from None
            self._rows(msg, sources, rows_i, rows_f)
            frame_rows.append(len(rows_i))
            msgs.append(msg)
        self._itab = np.array(rows_i, dtype=np.int64).reshape(-1, k.E_NCOLS)
        self._ftab = np.array(rows_f, dtype=np.float64).reshape(-1, k.EF_NCOLS)
        self._frame_rows = np.array(frame_rows, dtype=np.int64)
        self._frame_len = np.array([m.length for m in msgs], dtype=np.int64)
        self._frames = np.zeros((len(plan), int(self._frame_len.max())), dtype=np.uint8)
        self._counters = np.zeros(len(plan), dtype=np.int64)
        self._raw = np.zeros(len(rows_i), dtype=np.int64)
        self._invalid = np.zeros(len(rows_i), dtype=np.uint8)
        self._crc = np.ascontiguousarray(CRC8_SAE_J1850_TABLE)
        self.frames = tuple((int(m.frame_id), self._frames[i, : int(self._frame_len[i])])
                            for i, m in enumerate(msgs))
        (self.sideslip_frame, self.friction_frame, self.friction_state_frame, self.status_frame,
         self.health_frame) = self.frames
        self.n_every_cycle = len(plan) - 2  # all but EST_Status and EST_Health
        self.extended = tuple(bool(m.is_extended_frame) for m in msgs)

    @staticmethod
    def _rows(msg: Message, sources: dict[str, dict], rows_i: list, rows_f: list) -> None:
        names = {s.name for s in msg.signals}
        e2e = [s for s in msg.signals if _is_e2e_field(s)]
        if len(e2e) != 2 or msg.length < 2:
            raise CodecError(f"{msg.name}: needs an 8-bit CRC at bit 0 and a 4-bit counter at bit 8")
        missing = [n for n in sources if n not in names]
        if missing:
            raise CodecError(f"{msg.name}: missing signal(s) {', '.join(missing)}")
        base = len(rows_i)
        order = list(sources)
        for s in msg.signals:
            if s in e2e:
                continue
            if s.name not in sources:
                raise CodecError(f"{msg.name}.{s.name}: the encoder has no source for this signal")
            if s.is_float or s.length > 63:
                raise CodecError(f"{msg.name}.{s.name}: only integer signals up to 63 bits are encoded")
            _check_fits(s, msg)
        for name in order:
            src = sources[name]
            sig = msg.get_signal_by_name(name)
            ri = [0] * k.E_NCOLS
            rf = [0.0] * k.EF_NCOLS
            ri[k.E_KIND] = src["kind"]
            ri[k.E_SRC] = src.get("src", _OUT)
            ri[k.E_INDEX] = src.get("index", 0)
            ri[k.E_BIT] = src.get("bit", 0)
            ri[k.E_VALID_ROW] = base + order.index(src["valid"]) if src.get("valid") else -1
            ri[k.E_AUX] = src.get("aux", 0)
            ri[k.E_BYTE], ri[k.E_SHIFT], ri[k.E_STEP], ri[k.E_NBYTES] = field_geometry(sig)
            ri[k.E_LEN] = sig.length
            scale, offset = float(sig.scale), float(sig.offset)
            if sig.is_signed:
                f_lo, f_hi = -(2 ** (sig.length - 1)), 2 ** (sig.length - 1) - 1
            else:
                f_lo, f_hi = 0, 2**sig.length - 1
            raw_lo, raw_hi = f_lo, f_hi
            if sig.minimum is not None and sig.maximum is not None and sig.minimum < sig.maximum:
                a = (float(sig.minimum) - offset) / scale
                b = (float(sig.maximum) - offset) / scale
                a, b = min(a, b), max(a, b)
                raw_lo = max(f_lo, math.ceil(a - 1e-9))
                raw_hi = min(f_hi, math.floor(b + 1e-9))
            rf[k.EF_UNIT] = src.get("unit", 1.0)
            rf[k.EF_SCALE], rf[k.EF_OFFSET] = scale, offset
            rf[k.EF_RAW_LO], rf[k.EF_RAW_HI] = float(raw_lo), float(raw_hi)
            rf[k.EF_RAW_ZERO] = float(min(max(round(-offset / scale), raw_lo), raw_hi))
            rf[k.EF_CONST] = float(src.get("const", 0.0))
            rows_i.append(ri)
            rows_f.append(rf)

    def encode(self, outputs: np.ndarray, status: np.ndarray, with_status: bool = True) -> None:
        """Fill the output frames from one cycle's vectors; allocation-free.

        Parameters
        ----------
        outputs : ndarray, shape (N_OUT,), float64
            The Outputs vector (estimator_rt.outputs.Out), SI units.
        status : ndarray, shape (N_STATUS,), float64
            The status vector (estimator_rt.io.status.Status).
        with_status : bool
            False rewrites only the first ``n_every_cycle`` frames and leaves the status and
            health frames and their alive counters untouched, for cycles in which they are not
            due (they are sent every ``outputs.status_period_s``).
        """
        if outputs.shape[0] != N_OUT or status.shape[0] != N_STATUS:
            raise ValueError(f"expected outputs ({N_OUT},) and status ({N_STATUS},) vectors")
        n_frames = self._frames.shape[0] if with_status else self.n_every_cycle
        k._encode_frames(outputs, status, self._itab, self._ftab, self._frame_rows, n_frames, GROUP_MASKS,
                         self._frames, self._frame_len, self._counters, self._crc, self._raw, self._invalid)


def load_codec(cfg: Config) -> tuple[InputDecoder, OutputEncoder]:
    """Decoder and encoder of one config, parsing its DBC files once."""
    dbcs = load_dbcs(cfg.dbc, cfg.source)
    return InputDecoder(cfg, dbcs), OutputEncoder(cfg, dbcs)

