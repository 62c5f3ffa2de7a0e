"""Tests of estimator_rt.io.codec (decoder, encoder), its kernels, DBC loading and signal maps.

The references are cantools itself (decode_message / encode_message on the same Message
objects) and plain-Python twins of the bit kernels below, written from the DBC definition of
bit numbering rather than from the kernels' geometry tables.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import subprocess
import sys
from pathlib import Path

import cantools
import numpy as np
import pytest
from cantools.database.can import Database, Message, Signal
from cantools.database.conversion import BaseConversion
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from estimator_rt.config import Config, G, OutputsConfig, SideslipConfig, SignalConfig, load_config
from estimator_rt.errors import CodecError, ConfigError
from estimator_rt.io import _codec_kernels as k
from estimator_rt.io.codec import InputDecoder, OutputEncoder, field_geometry, load_codec
from estimator_rt.io.codec_bench import bench_decode
from estimator_rt.io.dbc import LoadedDbc, load_dbc, load_dbcs
from estimator_rt.io.e2e import crc8_sae_j1850, is_sealed
from estimator_rt.io.status import INPUT_GROUPS, N_STATUS, Status, inputs_valid_groups, new_status
from estimator_rt.outputs import N_OUT, Out, new_outputs
from estimator_rt.slots import N_SLOTS, SLOT_KEYS, InputState, Slot

ROOT = Path(__file__).resolve().parents[1]
REF_DBC = ROOT / "dbc" / "estimator_rt.dbc"
DEG = math.pi / 180.0
KMH = 1.0 / 3.6
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ------------------------------------------------------------------ plain-Python twins


def naive_extract(data: bytes, start: int, length: int, byte_order: str, signed: bool) -> int:
    """Raw value by the DBC definition (cantools numbering), via one big integer."""
    if byte_order == "little_endian":
        v = (int.from_bytes(data, "little") >> start) & ((1 << length) - 1)
    else:
        msb = 8 * (start // 8) + 7 - start % 8  # network bit number, 0 = MSB of byte 0
        v = (int.from_bytes(data, "big") >> (8 * len(data) - msb - length)) & ((1 << length) - 1)
    if signed and v >> (length - 1):
        v -= 1 << length
    return v


def naive_insert(data: bytearray, raw: int, start: int, length: int, byte_order: str) -> None:
    """Write ``raw`` (two's complement) into the field, by the same big-integer definition."""
    raw &= (1 << length) - 1
    n = len(data)
    if byte_order == "little_endian":
        whole = int.from_bytes(data, "little")
        whole &= ~(((1 << length) - 1) << start)
        whole |= raw << start
        data[:] = whole.to_bytes(n, "little")
    else:
        msb = 8 * (start // 8) + 7 - start % 8
        shift = 8 * n - msb - length
        whole = int.from_bytes(data, "big")
        whole &= ~(((1 << length) - 1) << shift)
        whole |= raw << shift
        data[:] = whole.to_bytes(n, "big")


def le_bits(byte_order: str, start: int, length: int) -> set[int]:
    """Payload bits (8·byte + bit) a signal occupies, to keep random signals apart."""
    if byte_order == "little_endian":
        return set(range(start, start + length))
    msb = 8 * (start // 8) + 7 - start % 8
    return {8 * (q // 8) + 7 - q % 8 for q in range(msb, msb + length)}


def make_signal(name, start, length, byte_order="little_endian", signed=False, scale=1, offset=0,
                minimum=None, maximum=None) -> Signal:
    return Signal(name, start, length, byte_order=byte_order, is_signed=signed,
                  conversion=BaseConversion.factory(scale=scale, offset=offset),
                  minimum=minimum, maximum=maximum)


def mem_dbc(*messages: Message, name: str = "mem.dbc") -> LoadedDbc:
    return LoadedDbc(name, None, Database(messages=list(messages)))


# ------------------------------------------------------------------ strategies

SCALES = st.one_of(
    st.sampled_from([1, 2, 0.5, 0.1, 0.01, 0.001, 0.03125, 0.0075, 0.3, 20, 2.5e-5]),
    st.floats(-1e3, 1e3, allow_nan=False).filter(lambda x: abs(x) > 1e-6),
)
OFFSETS = st.one_of(st.sampled_from([0, -40.95, -10.23, -1.27, -16, -30, 100]),
                    st.floats(-1e4, 1e4, allow_nan=False))


@st.composite
def field(draw, n_bytes: int, max_len: int = 64):
    """(start, length, byte_order, signed) of one field fitting in ``n_bytes``."""
    byte_order = draw(st.sampled_from(["little_endian", "big_endian"]))
    length = draw(st.integers(1, min(max_len, 8 * n_bytes)))
    signed = draw(st.booleans()) if length > 1 else False
    seq = draw(st.integers(0, 8 * n_bytes - length))
    start = seq if byte_order == "little_endian" else 8 * (seq // 8) + 7 - seq % 8
    return start, length, byte_order, signed


@st.composite
def random_message(draw):
    """A cantools Message with 1..4 non-overlapping signals of random geometry and scaling."""
    n_bytes = draw(st.integers(1, 8))
    extended = draw(st.booleans())
    frame_id = draw(st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
    signals, used = [], set()
    for i in range(draw(st.integers(1, 4))):
        start, length, order, signed = draw(field(n_bytes))
        bits = le_bits(order, start, length)
        if bits & used:
            continue
        used |= bits
        signals.append(make_signal(f"S{i}", start, length, order, signed, draw(SCALES), draw(OFFSETS)))
    msg = Message(frame_id, "RND", n_bytes, signals, is_extended_frame=extended)
    payload = draw(st.binary(min_size=n_bytes, max_size=n_bytes))
    return msg, payload


# ------------------------------------------------------------------ kernels vs twins


@SETTINGS
@given(data=st.data(), n_bytes=st.integers(1, 16))
def test_twin_extract_raw(data, n_bytes):
    start, length, order, signed = data.draw(field(n_bytes))
    payload = data.draw(st.binary(min_size=n_bytes, max_size=n_bytes))
    geo = field_geometry(make_signal("s", start, length, order, signed))
    got = k._extract_raw(np.frombuffer(payload, np.uint8), *geo, length, int(signed))
    assert got == float(naive_extract(payload, start, length, order, signed))


@SETTINGS
@given(data=st.data(), n_bytes=st.integers(1, 16))
def test_twin_insert_raw(data, n_bytes):
    start, length, order, signed = data.draw(field(n_bytes, max_len=63))
    lo, hi = (-(1 << (length - 1)), (1 << (length - 1)) - 1) if signed else (0, (1 << length) - 1)
    raw = data.draw(st.integers(lo, hi))
    frame = np.zeros(n_bytes, np.uint8)
    k._insert_raw(frame, np.int64(raw), *field_geometry(make_signal("s", start, length, order)), length)
    want = bytearray(n_bytes)
    naive_insert(want, raw, start, length, order)
    assert bytes(frame) == bytes(want)
    assert naive_extract(bytes(frame), start, length, order, signed) == raw


@SETTINGS
@given(mask=st.integers(0, (1 << N_SLOTS) - 1), healthy=st.booleans())
def test_twin_inputs_valid_groups(mask, healthy):
    want = sum(1 << g for g, slots in enumerate(INPUT_GROUPS) if all(mask >> int(s) & 1 for s in slots))
    want |= int(healthy) << len(INPUT_GROUPS)
    assert inputs_valid_groups(mask, healthy) == want


def test_inputs_valid_groups_follow_dbc_comment():
    db = cantools.database.load_file(REF_DBC)
    comment = db.get_message_by_name("EST_Status").get_signal_by_name("InputsValid").comment
    assert comment.startswith("bit0 IMU, bit1 steering wheel angle, bit2 rear wheel angle, bit3 wheel speeds")
    imu = (1 << Slot.YAW_RATE) | (1 << Slot.ACCEL_X) | (1 << Slot.ACCEL_Y)
    assert inputs_valid_groups(imu, False) == 0b1
    assert inputs_valid_groups(imu & ~(1 << Slot.ACCEL_X), False) == 0
    assert inputs_valid_groups(0, True) == 0x80
    assert inputs_valid_groups((1 << N_SLOTS) - 1, True) == 0xFF


# ------------------------------------------------------------------ decoder == cantools


@SETTINGS
@given(random_message())
def test_decode_equals_cantools(case):
    msg, payload = case
    keys = list(SLOT_KEYS)
    signals = {keys[i]: SignalConfig(message="RND", signal=s.name) for i, s in enumerate(msg.signals)}
    dec = InputDecoder(Config(signals=signals), [mem_dbc(msg)])
    state = InputState()
    assert dec.decode(msg.frame_id, payload, 12.5, state, is_extended=msg.is_extended_frame)
    want = msg.decode(payload, decode_choices=False)
    for i, s in enumerate(msg.signals):
        assert state.value[i] == pytest.approx(float(want[s.name]), rel=1e-12, abs=1e-300), s
        assert state.t_rx_s[i] == 12.5
    assert dec.accepted == 1


def test_decode_big_endian_known_frame():
    # SteeringWheelAngle is 23|16@0- (Motorola): MSB in byte 2, LSB in byte 3.
    msg = cantools.database.load_file(REF_DBC).get_message_by_name("SteeringAngle")
    sig = msg.get_signal_by_name("SteeringWheelAngle")
    assert field_geometry(sig) == (3, 0, -1, 2)
    payload = bytes([0, 0, 0xFE, 0x0C, 0, 0, 0, 0])  # 0xFE0C = -500 → -50.0 deg
    dec = InputDecoder(Config(signals={"steering_wheel_angle": SignalConfig("SteeringAngle",
                                                                            "SteeringWheelAngle")}),
                       [mem_dbc(msg)])
    state = InputState()
    dec.decode(msg.frame_id, payload, 0.0, state)
    assert state.value[Slot.STEERING_WHEEL_ANGLE] == pytest.approx(-50.0)


# ------------------------------------------------------------------ sign signal, invert


def _sign_message() -> Message:
    return Message(0x120, "MAG", 3, [
        make_signal("Mag", 0, 15, scale=0.01),
        make_signal("Sign", 15, 1),
        make_signal("Dir", 16, 2),  # 2-bit direction code: 2 means negative here
    ])


@pytest.mark.parametrize("invert", [False, True])
@pytest.mark.parametrize("sign_bit", [0, 1])
def test_sign_signal_and_invert(invert, sign_bit):
    msg = _sign_message()
    cfg = Config(signals={
        "yaw_rate": SignalConfig("MAG", "Mag", factor=DEG, sign_signal="Sign", invert=invert),
        "accel_y": SignalConfig("MAG", "Mag", factor=2.0, offset=1.0, invert=invert),
        "accel_x": SignalConfig("MAG", "Mag", sign_signal="Dir", sign_negative_value=2),
    })
    dec = InputDecoder(cfg, [mem_dbc(msg)])
    state = InputState()
    for direction in (0, 1, 2, 3):
        payload = msg.encode({"Mag": 12.34, "Sign": sign_bit, "Dir": direction})
        dec.decode(0x120, payload, 1.0, state)
        sign = (-1.0 if sign_bit else 1.0) * (-1.0 if invert else 1.0)
        assert state.value[Slot.YAW_RATE] == pytest.approx(sign * 12.34 * DEG)
        # value_SI = sign · (factor · physical + offset): the offset is inside the sign.
        assert state.value[Slot.ACCEL_Y] == pytest.approx((-1 if invert else 1) * (2.0 * 12.34 + 1.0))
        assert state.value[Slot.ACCEL_X] == pytest.approx(-12.34 if direction == 2 else 12.34)


# ------------------------------------------------------------------ bad frames


def _ref_decoder():
    cfg = load_config(ROOT / "config" / "default.yaml")
    return cfg, InputDecoder(cfg), cantools.database.load_file(REF_DBC)


def test_unknown_id_and_short_frame_are_counted_not_raised():
    cfg, dec, db = _ref_decoder()
    state = InputState()
    imu = db.get_message_by_name("IMU_Data")
    good = imu.encode({"IMU_Checksum": 0, "IMU_Counter": 0, "YawRate": 5.0, "AccelY": 1.0, "AccelX": 0.5})
    assert not dec.decode(0x7FF, good, 1.0, state)
    assert not dec.decode(imu.frame_id, good, 1.0, state, is_extended=True)  # same ID, 29-bit
    assert not dec.decode(imu.frame_id, good[:7], 1.0, state)
    assert not dec.decode(imu.frame_id, b"", 1.0, state)
    assert (dec.rejected_unknown_id, dec.rejected_short, dec.accepted) == (2, 2, 0)
    assert np.isnan(state.value).all() and np.isneginf(state.t_rx_s).all()
    assert dec.decode(imu.frame_id, good + b"\x00" * 4, 2.0, state)  # longer is fine
    assert state.value[Slot.YAW_RATE] == pytest.approx(5.0 * DEG)
    assert state.t_rx_s[Slot.YAW_RATE] == 2.0 and state.t_rx_s[Slot.WHEEL_SPEED_FL] == -np.inf
    dec.reset_counters()
    assert dec.counters.tolist() == [0, 0, 0]


@pytest.mark.parametrize("kind", ["bytes", "bytearray", "memoryview", "ndarray", "readonly", "list",
                                  "strided"])
def test_payload_types(kind):
    _cfg, dec, db = _ref_decoder()
    ws = db.get_message_by_name("WheelSpeeds")
    raw = ws.encode({"WS_Checksum": 0, "WS_Counter": 0, "WheelSpeedFL": 36.0, "WheelSpeedFR": 72.0,
                     "WheelSpeedRL": 0.0, "WheelSpeedRR": 409.55})
    payload = {
        "bytes": raw, "bytearray": bytearray(raw), "memoryview": memoryview(bytearray(raw)),
        "ndarray": np.array(list(raw), np.uint8), "readonly": np.frombuffer(raw, np.uint8),
        "list": list(raw), "strided": np.repeat(np.frombuffer(raw, np.uint8), 2)[::2],
    }[kind]
    state = InputState()
    assert dec.decode(ws.frame_id, payload, 3.0, state)
    assert state.value[Slot.WHEEL_SPEED_FL : Slot.WHEEL_SPEED_RR + 1] == pytest.approx(
        [10.0, 20.0, 0.0, 409.55 * KMH])


def test_extended_ids():
    msg = Message(0x18FEF100, "EXT", 2, [make_signal("V", 0, 16, scale=0.1)], is_extended_frame=True)
    std = Message(0x100, "STD", 2, [make_signal("V", 0, 16, scale=1)])
    cfg = Config(signals={"yaw_rate": SignalConfig("EXT", "V"), "accel_x": SignalConfig("STD", "V")})
    dec = InputDecoder(cfg, [mem_dbc(msg, std)])
    assert dec.can_filters == [
        {"can_id": 0x18FEF100, "can_mask": 0x1FFFFFFF, "extended": True},
        {"can_id": 0x100, "can_mask": 0x7FF, "extended": False},
    ]
    state = InputState()
    assert not dec.decode(0x18FEF100, b"\x10\x00", 0.0, state)  # not flagged extended
    assert dec.decode(0x18FEF100, b"\x10\x00", 0.0, state, is_extended=True)
    assert not dec.decode(0x100, b"\x10\x00", 0.0, state, is_extended=True)
    assert state.value[Slot.YAW_RATE] == pytest.approx(1.6) and np.isnan(state.value[Slot.ACCEL_X])


def test_out_of_dbc_range_decodes_nan_and_counts():
    msg = Message(0x50, "R", 2, [make_signal("V", 0, 14, scale=0.01, minimum=0.0, maximum=163.82)])
    for check in (True, False):
        dec = InputDecoder(Config(signals={"yaw_rate": SignalConfig("R", "V", range_check=check)}),
                           [mem_dbc(msg)])
        state = InputState()
        dec.decode(0x50, (16382).to_bytes(2, "little"), 1.0, state)
        assert state.value[Slot.YAW_RATE] == pytest.approx(163.82)
        dec.decode(0x50, (16383).to_bytes(2, "little"), 2.0, state)  # all ones: an error marker
        assert state.t_rx_s[Slot.YAW_RATE] == 2.0
        if check:
            assert np.isnan(state.value[Slot.YAW_RATE]) and dec.out_of_range[Slot.YAW_RATE] == 1
            assert dec.values_out_of_range == 1  # what the loop's summary line reports
        else:
            assert state.value[Slot.YAW_RATE] == pytest.approx(163.83) and dec.values_out_of_range == 0


# ------------------------------------------------------------------ signal maps shipped in config/


def _encode(db_or_msg, values: dict) -> bytes:
    """cantools encoding with every unnamed signal at 0 (or its minimum when 0 is out of range)."""
    msg = db_or_msg
    full = {}
    for s in msg.signals:
        lo = s.minimum if s.minimum is not None else 0
        full[s.name] = values.get(s.name, 0 if (s.minimum is None or s.minimum <= 0) else lo)
    return msg.encode(full, strict=False)


def _check_map(cfg: Config, frames: dict[str, dict], expected: dict[str, float]):
    dbcs = load_dbcs(cfg.dbc)
    dec = InputDecoder(cfg, dbcs)
    state = InputState()
    for t, (name, values) in enumerate(frames.items()):
        msg = next(d.db.get_message_by_name(name) for d in dbcs
                   if name in {m.name for m in d.db.messages})
        assert dec.decode(msg.frame_id, _encode(msg, values), float(t), state,
                          is_extended=msg.is_extended_frame), name
    for key, want in expected.items():
        assert state.value[SLOT_KEYS[key]] == pytest.approx(want, rel=1e-9, abs=1e-12), key
    assert dec.mapped.sum() == len(expected) == len(cfg.signals)
    assert np.isinf(dec.timeouts_s[~dec.mapped]).all()
    return dec


def test_default_yaml_map_decodes_reference_frames():
    cfg = load_config(ROOT / "config" / "default.yaml")
    frames = {
        "IMU_Data": {"YawRate": -12.5, "AccelY": 3.25, "AccelX": -1.5},
        "SteeringAngle": {"SteeringWheelAngle": 90.5},
        "RearSteer": {"RearWheelAngle": -2.5},
        "WheelSpeeds": {"WheelSpeedFL": 36.0, "WheelSpeedFR": 36.5, "WheelSpeedRL": 35.5,
                        "WheelSpeedRR": 0.0},
        "BrakeTorques": {"BrakeTorqueFL": 1200, "BrakeTorqueFR": 1100, "BrakeTorqueRL": 400,
                         "BrakeTorqueRR": 0},
        "DriveTorques": {"DriveTorqueFL": -300, "DriveTorqueFR": 250, "DriveTorqueRL": 0,
                         "DriveTorqueRR": 4094},
        "VehicleSpeed": {"ReferenceSpeed": 123.45},
    }
    expected = {
        "yaw_rate": -12.5 * DEG, "accel_y": 3.25, "accel_x": -1.5,
        "steering_wheel_angle": 90.5 * DEG, "rear_wheel_angle": -2.5 * DEG,
        "wheel_speed_fl": 10.0, "wheel_speed_fr": 36.5 * KMH, "wheel_speed_rl": 35.5 * KMH,
        "wheel_speed_rr": 0.0,
        "brake_torque_fl": 1200.0, "brake_torque_fr": 1100.0, "brake_torque_rl": 400.0,
        "brake_torque_rr": 0.0,
        "drive_torque_fl": -300.0, "drive_torque_fr": 250.0, "drive_torque_rl": 0.0,
        "drive_torque_rr": 4094.0,
        "reference_speed": 123.45 * KMH,
    }
    dec = _check_map(cfg, frames, expected)
    assert set(dec.frame_ids) == {194, 196, 304, 416, 432, 436, 448}
    assert dec.timeouts_s[Slot.YAW_RATE] == 0.05 and dec.timeouts_s[Slot.REAR_WHEEL_ANGLE] == 0.1


@pytest.mark.parametrize("left", [True, False])
def test_hyundai_ccan_map(left):
    cfg = load_config(ROOT / "config" / "vehicles" / "hyundai_ccan.yaml")
    s = 1.0 if left else -1.0
    frames = {
        "ESP12": {"YAW_RATE": s * 20.5, "LAT_ACCEL": s * 4.2, "LONG_ACCEL": -3.1, "CYL_PRES": 45.5},
        "SAS11": {"SAS_Angle": s * 123.4},
        "WHL_SPD11": {"WHL_SPD_FL": 50.0, "WHL_SPD_FR": 50.5, "WHL_SPD_RL": 49.75, "WHL_SPD_RR": 49.5},
        "EMS11": {"VS": 50},
    }
    expected = {
        "yaw_rate": s * 20.5 * DEG, "accel_y": s * 4.2, "accel_x": -3.1,
        "steering_wheel_angle": s * 123.4 * DEG,
        "wheel_speed_fl": 50.0 * KMH, "wheel_speed_fr": 50.5 * KMH, "wheel_speed_rl": 49.75 * KMH,
        "wheel_speed_rr": 49.5 * KMH,
        "brake_torque_fl": 27.6 * 45.5, "brake_torque_fr": 27.6 * 45.5,
        "brake_torque_rl": 11.3 * 45.5, "brake_torque_rr": 11.3 * 45.5,
        "reference_speed": 50 * KMH,
    }
    _check_map(cfg, frames, expected)


@pytest.mark.parametrize("left", [True, False])
def test_vw_mqb_map_magnitude_and_sign_bits(left, caplog):
    cfg = load_config(ROOT / "config" / "vehicles" / "vw_mqb.yaml")
    vz = 0 if left else 1  # VZ = 1: negative (openpilot: value * (1, -1)[VZ])
    s = 1.0 if left else -1.0
    frames = {
        "ESP_02": {"ESP_Gierrate": 25.5, "ESP_VZ_Gierrate": vz, "ESP_Querbeschleunigung": s * 0.45,
                   "ESP_Laengsbeschl": 2.0},
        "LWI_01": {"LWI_Lenkradwinkel": 250.3, "LWI_VZ_Lenkradwinkel": vz},
        "ESP_19": {"ESP_VL_Radgeschw_02": 75.0, "ESP_VR_Radgeschw_02": 81.0,
                   "ESP_HL_Radgeschw_02": 79.5, "ESP_HR_Radgeschw_02": 80.25},
        "ESP_05": {"ESP_Bremsdruck": 60.0},
        "ESP_21": {"ESP_v_Signal": 80.12},
    }
    expected = {
        "yaw_rate": s * 25.5 * DEG, "accel_y": s * 0.45 * G, "accel_x": 2.0,
        "steering_wheel_angle": s * 250.3 * DEG,
        "wheel_speed_fl": 75.0 * KMH, "wheel_speed_fr": 81.0 * KMH, "wheel_speed_rl": 79.5 * KMH,
        "wheel_speed_rr": 80.25 * KMH,
        "brake_torque_fl": 27.6 * 60.0, "brake_torque_fr": 27.6 * 60.0,
        "brake_torque_rl": 11.3 * 60.0, "brake_torque_rr": 11.3 * 60.0,
        "reference_speed": 80.12 * KMH,
    }
    with caplog.at_level(logging.WARNING):
        _check_map(cfg, frames, expected)
    assert any("vw_mqb.dbc: loaded with strict=False" in r.getMessage() for r in caplog.records)


def test_opendbc_copies_carry_source_and_licence():
    lic = (ROOT / "dbc" / "LICENSE.opendbc").read_text()
    assert "Copyright (c) 2020, Comma.ai, Inc." in lic and "Permission is hereby granted" in lic
    for name in ("hyundai_2015_ccan.dbc", "vw_mqb.dbc"):
        first = (ROOT / "dbc" / name).read_text(encoding="cp1252").splitlines()[0]
        assert first.startswith("// Source: commaai/opendbc 0.3.1") and "MIT" in first
    assert load_dbc(ROOT / "dbc" / "hyundai_2015_ccan.dbc").strict
    assert not load_dbc(ROOT / "dbc" / "vw_mqb.dbc").strict


# ------------------------------------------------------------------ configuration errors


def _two_dbcs(tmp_path: Path) -> tuple[Path, Path]:
    a = Database(messages=[Message(0x10, "Same", 2, [make_signal("V", 0, 16)])])
    b = Database(messages=[Message(0x11, "Same", 2, [make_signal("V", 0, 8, scale=2)])])
    pa, pb = tmp_path / "a.dbc", tmp_path / "b.dbc"
    pa.write_text(a.as_dbc_string())
    pb.write_text(b.as_dbc_string())
    return pa, pb


def test_config_errors_name_key_and_file(tmp_path):
    pa, pb = _two_dbcs(tmp_path)
    src = tmp_path / "car.yaml"
    base = Config(dbc=(pa, pb), source=src)

    def err(signals) -> ConfigError:
        with pytest.raises(ConfigError) as ei:
            InputDecoder(dataclasses.replace(base, signals=signals))
        return ei.value

    e = err({"yaw_rate": SignalConfig("Nope", "V")})
    assert (e.file, e.key) == (str(src), "signals.yaw_rate.message") and "Nope" in e.why
    e = err({"yaw_rate": SignalConfig("Same", "V")})
    assert e.key == "signals.yaw_rate.dbc" and "a.dbc" in e.why and "b.dbc" in e.why
    e = err({"yaw_rate": SignalConfig("Same", "W", dbc="a.dbc")})
    assert e.key == "signals.yaw_rate.signal" and "'W'" in e.why
    e = err({"yaw_rate": SignalConfig("Same", "V", dbc="c.dbc")})
    assert e.key == "signals.yaw_rate.dbc"
    e = err({"yaw_rate": SignalConfig("Same", "V", dbc="a.dbc", sign_signal="S")})
    assert e.key == "signals.yaw_rate.sign_signal"

    cfg = dataclasses.replace(base, signals={"yaw_rate": SignalConfig("Same", "V", dbc="b.dbc")})
    dec = InputDecoder(cfg)
    state = InputState()
    assert dec.decode(0x11, b"\x05\x00", 0.0, state) and state.value[Slot.YAW_RATE] == 10.0


def test_codec_errors(tmp_path):
    bad = tmp_path / "bad.dbc"
    bad.write_text("this is not a DBC file\n")
    with pytest.raises(CodecError, match="bad.dbc"):
        load_dbc(bad)
    # Two mapped messages from different files on one frame ID.
    a = mem_dbc(Message(0x10, "A", 1, [make_signal("V", 0, 8)]), name="a.dbc")
    b = mem_dbc(Message(0x10, "B", 1, [make_signal("V", 0, 8)]), name="b.dbc")
    cfg = Config(signals={"yaw_rate": SignalConfig("A", "V"), "accel_x": SignalConfig("B", "V")})
    with pytest.raises(CodecError, match="0x10"):
        InputDecoder(cfg, [a, b])
    # Unsupported signal kinds are refused at start-up, not decoded wrong.
    flt = Signal("F", 0, 32, conversion=BaseConversion.factory(is_float=True))
    with pytest.raises(ConfigError, match="float"):
        InputDecoder(Config(signals={"yaw_rate": SignalConfig("M", "F")}),
                     [mem_dbc(Message(0x20, "M", 4, [flt]))])


def test_encoder_refuses_unknown_layouts():
    db = cantools.database.load_file(REF_DBC)
    signals = db.get_message_by_name("EST_Sideslip").signals
    others = [db.get_message_by_name(n) for n in ("EST_Friction", "EST_FrictionState", "EST_Status",
                                                  "EST_Health")]
    extra = Message(0x300, "EST_Sideslip", 9, [*signals, make_signal("Extra", 64, 1)])
    with pytest.raises(CodecError, match="Extra: the encoder has no source"):
        OutputEncoder(Config(), [mem_dbc(extra, *others)])
    short = Message(0x300, "EST_Sideslip", 8, [s for s in signals if s.name != "SideslipSigma"])
    with pytest.raises(CodecError, match="missing signal.*SideslipSigma"):
        OutputEncoder(Config(), [mem_dbc(short, *others)])
    no_e2e = Message(0x300, "EST_Sideslip", 8, [s for s in signals if s.name != "ES_Counter"])
    with pytest.raises(CodecError, match="4-bit counter"):
        OutputEncoder(Config(), [mem_dbc(no_e2e, *others)])
    with pytest.raises(ConfigError) as ei:
        OutputEncoder(Config(outputs=OutputsConfig(friction_message="Nope")), [LoadedDbc("r", None, db)])
    assert ei.value.key == "outputs.friction_message"
    with pytest.raises(ConfigError) as ei:
        OutputEncoder(Config(outputs=OutputsConfig(friction_state_message="Nope")),
                      [LoadedDbc("r", None, db)])
    assert ei.value.key == "outputs.friction_state_message"


# ------------------------------------------------------------------ encoder


def _ref_encoder(**sideslip):
    db = cantools.database.load_file(REF_DBC)
    cfg = Config(sideslip=SideslipConfig(**sideslip))
    return OutputEncoder(cfg, [LoadedDbc("estimator_rt.dbc", REF_DBC, db)]), db


def twin_frames(outputs, status, db, counter):
    """Expected payloads of the three frames by plain Python + cantools packing (no kernels)."""

    def raw_of(sig, x, unit=1.0):
        lo, hi = (-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1) if sig.is_signed \
            else (0, (1 << sig.length) - 1)
        lo = max(lo, math.ceil((sig.minimum - sig.offset) / sig.scale - 1e-9))
        hi = min(hi, math.floor((sig.maximum - sig.offset) / sig.scale + 1e-9))
        if not math.isfinite(x):
            return None
        q = min(max((x * unit - sig.offset) / sig.scale, lo), hi)
        return int(np.rint(q))

    def bit(x, i):
        return (int(x) >> i) & 1 if math.isfinite(x) and x >= 0 else 0

    frames = []
    m = db.get_message_by_name("EST_Sideslip")
    vals = {n: raw_of(m.get_signal_by_name(n), outputs[o], u) for n, o, u in (
        ("SideslipAngle", Out.BETA, 180 / math.pi), ("LateralVelocity", Out.V_Y, 1.0),
        ("YawRateEst", Out.YAW_RATE, 180 / math.pi), ("SideslipSigma", Out.SIGMA_BETA, 180 / math.pi))}
    ok = all(v is not None for v in vals.values())
    vals = {n: (0 if v is None else v) for n, v in vals.items()}
    vals["SideslipValid"] = bit(outputs[Out.SIDESLIP_VALID], 0) if ok else 0
    vals["FixedMuUsed"] = bit(outputs[Out.FIXED_MU_USED], 0)
    frames.append((m, vals))

    m = db.get_message_by_name("EST_Friction")
    vals = {}
    for i, w in enumerate(("FL", "FR", "RL", "RR")):
        mu = raw_of(m.get_signal_by_name(f"Mu{w}"), outputs[Out.MU_FL + i])
        conf = raw_of(m.get_signal_by_name(f"MuConf{w}"), outputs[Out.MU_CONF_FL + i])
        vals[f"Mu{w}"], vals[f"MuConf{w}"] = mu or 0, conf or 0
        valid = bit(outputs[Out.FRICTION_VALID], i)
        vals[f"FrictionValid{w}"] = valid if mu is not None and conf is not None else 0
    frames.append((m, vals))

    m = db.get_message_by_name("EST_FrictionState")
    vals = {}
    for i, w in enumerate(("FL", "FR", "RL", "RR")):
        vals[f"MuState{w}"] = raw_of(m.get_signal_by_name(f"MuState{w}"), outputs[Out.MU_STATE_FL + i]) or 0
        vals[f"MuLower{w}"] = raw_of(m.get_signal_by_name(f"MuLower{w}"), outputs[Out.MU_LOWER_FL + i]) or 0
    for axle, o in (("Front", Out.MU_LOWER_AXLE_FRONT), ("Rear", Out.MU_LOWER_AXLE_REAR)):
        vals[f"MuLowerAxle{axle}"] = raw_of(m.get_signal_by_name(f"MuLowerAxle{axle}"), outputs[o]) or 0
    frames.append((m, vals))

    m = db.get_message_by_name("EST_Status")
    cyc = status[Status.CYCLE_COUNTER]
    mask = int(outputs[Out.INPUT_VALID]) if math.isfinite(outputs[Out.INPUT_VALID]) else 0
    healthy = math.isfinite(status[Status.BUS_HEALTHY]) and status[Status.BUS_HEALTHY] != 0
    sig = m.get_signal_by_name
    vals = {
        "CycleCounter": int(cyc) % 65536 if math.isfinite(cyc) and cyc >= 0 else 0,
        "MissedDeadlines": raw_of(sig("MissedDeadlines"), status[Status.MISSED_DEADLINES]) or 0,
        "CpuTimeMax": raw_of(sig("CpuTimeMax"), status[Status.CPU_TIME_MAX_S], 1e6) or 0,
        "CpuTimeP99": raw_of(sig("CpuTimeP99"), status[Status.CPU_TIME_P99_S], 1e6) or 0,
        "InputsValid": inputs_valid_groups(mask, healthy),
    }
    frames.append((m, vals))

    m = db.get_message_by_name("EST_Health")
    sig = m.get_signal_by_name
    vals = {
        "BusFault": raw_of(sig("BusFault"), status[Status.BUS_FAULT]) or 0,
        "StaleInputs": raw_of(sig("StaleInputs"), status[Status.STALE_INPUTS]) or 0,
        "BusErrors": raw_of(sig("BusErrors"), status[Status.BUS_ERRORS]) or 0,
        "FilterReinits": raw_of(sig("FilterReinits"), status[Status.FILTER_REINITS]) or 0,
        "LatenessMax": raw_of(sig("LatenessMax"), status[Status.LATENESS_MAX_S], 1e3) or 0,
    }
    frames.append((m, vals))

    out = []
    for m, vals in frames:
        names = [s.name for s in m.signals]
        vals[names[0]], vals[names[1]] = 0, 0  # checksum, counter: sealed below
        data = bytearray(m.encode(vals, scaling=False))
        data[1] = (data[1] & 0xF0) | (counter & 0x0F)
        data[0] = crc8_sae_j1850(data[1:])
        out.append(bytes(data))
    return out


FINITE_OR_NOT = st.one_of(st.floats(-1e3, 1e3), st.sampled_from([np.nan, np.inf, -np.inf, 0.0, 1e300]))


@st.composite
def cycle_vectors(draw):
    outputs = np.array([draw(FINITE_OR_NOT) for _ in range(N_OUT)])
    outputs[Out.BETA] = draw(st.one_of(st.floats(-0.6, 0.6), FINITE_OR_NOT))
    for i in range(4):
        outputs[Out.MU_FL + i] = draw(st.one_of(st.floats(0.0, 1.5), FINITE_OR_NOT))
        outputs[Out.MU_CONF_FL + i] = draw(st.one_of(st.floats(0.0, 1.0), FINITE_OR_NOT))
        outputs[Out.MU_STATE_FL + i] = draw(st.one_of(st.sampled_from([0.0, 1.0, 2.0]), FINITE_OR_NOT))
        outputs[Out.MU_LOWER_FL + i] = draw(st.one_of(st.floats(0.0, 1.5), FINITE_OR_NOT))
    for o in (Out.MU_LOWER_AXLE_FRONT, Out.MU_LOWER_AXLE_REAR):
        outputs[o] = draw(st.one_of(st.floats(0.0, 3.0), FINITE_OR_NOT))
    outputs[Out.SIDESLIP_VALID] = draw(st.sampled_from([0.0, 1.0]))
    outputs[Out.FRICTION_VALID] = float(draw(st.integers(0, 15)))
    outputs[Out.INPUT_VALID] = float(draw(st.integers(0, (1 << N_SLOTS) - 1)))
    status = np.array([
        float(draw(st.integers(0, 200000))), float(draw(st.integers(0, 5000))),
        draw(st.floats(0.0, 0.01)), draw(st.floats(0.0, 0.01)), draw(st.sampled_from([0.0, 1.0])),
        float(draw(st.integers(0, 6))), float(draw(st.integers(0, (1 << N_SLOTS) - 1))),
        float(draw(st.integers(0, 5000))), float(draw(st.integers(0, 500))), draw(st.floats(0.0, 0.5)),
    ])
    assert status.size == N_STATUS
    if draw(st.booleans()):
        status[draw(st.integers(0, N_STATUS - 1))] = np.nan
    return outputs, status


@SETTINGS
@given(vectors=st.lists(cycle_vectors(), min_size=1, max_size=3))
def test_twin_encode_frames(vectors):
    enc, db = _ref_encoder()
    for counter, (outputs, status) in enumerate(vectors):
        enc.encode(outputs, status)
        got = [bytes(f[1]) for f in enc.frames]
        assert got == twin_frames(outputs, status, db, counter)


@SETTINGS
@given(beta=st.floats(-0.5, 0.5), v_y=st.floats(-20, 20), r=st.floats(-1.4, 1.4), sigma=st.floats(0, 0.04),
       mu=st.lists(st.floats(0, 1.27), min_size=4, max_size=4),
       conf=st.lists(st.floats(0, 1), min_size=4, max_size=4),
       state=st.lists(st.sampled_from([0, 1, 2]), min_size=4, max_size=4),
       lower=st.lists(st.floats(0, 3.0), min_size=4, max_size=4),
       axle=st.lists(st.floats(0, 3.0), min_size=2, max_size=2),
       cycle=st.integers(0, 10**6), missed=st.integers(0, 10**4), cpu=st.floats(0, 0.006),
       stale=st.integers(0, (1 << N_SLOTS) - 1), errors=st.integers(0, 10**4), late=st.floats(0, 1.0))
def test_encode_round_trip_through_cantools(beta, v_y, r, sigma, mu, conf, state, lower, axle, cycle,
                                            missed, cpu, stale, errors, late):
    enc, db = _ref_encoder()
    out = new_outputs()
    out[[Out.BETA, Out.V_Y, Out.YAW_RATE, Out.SIGMA_BETA]] = beta, v_y, r, sigma
    out[Out.MU_FL : Out.MU_RR + 1] = mu
    out[Out.MU_CONF_FL : Out.MU_CONF_RR + 1] = conf
    out[Out.MU_STATE_FL : Out.MU_STATE_RR + 1] = state
    out[Out.MU_LOWER_FL : Out.MU_LOWER_RR + 1] = lower
    out[Out.MU_LOWER_AXLE_FRONT], out[Out.MU_LOWER_AXLE_REAR] = axle
    out[Out.SIDESLIP_VALID], out[Out.FRICTION_VALID], out[Out.INPUT_VALID] = 1.0, 0b1011, 0b111
    status = new_status()
    status[:] = cycle, missed, cpu, cpu / 2, 1.0, 3.0, stale, errors, errors // 7, late
    enc.encode(out, status)

    def dec(frame):
        assert is_sealed(bytes(frame[1]))
        return db.decode_message(frame[0], bytes(frame[1]), decode_choices=False)

    sd, fd, td = dec(enc.sideslip_frame), dec(enc.friction_frame), dec(enc.status_frame)
    hd, sf = dec(enc.health_frame), dec(enc.friction_state_frame)
    names = db.decode_message(enc.friction_state_frame[0], bytes(enc.friction_state_frame[1]))
    half = 0.5 + 1e-9  # half a step, in steps
    assert abs(sd["SideslipAngle"] - math.degrees(beta)) <= half * 0.001
    assert abs(sd["LateralVelocity"] - min(max(v_y, -20.48), 20.47)) <= half * 0.01
    assert abs(sd["YawRateEst"] - math.degrees(r)) <= half * 0.01
    assert abs(sd["SideslipSigma"] - min(math.degrees(sigma), 2.55)) <= half * 0.01
    assert (sd["SideslipValid"], sd["FixedMuUsed"]) == (1, 0)
    for i, w in enumerate(("FL", "FR", "RL", "RR")):
        assert abs(fd[f"Mu{w}"] - mu[i]) <= half * 0.01
        assert abs(fd[f"MuConf{w}"] - conf[i]) <= half * 0.05
        assert fd[f"FrictionValid{w}"] == (0b1011 >> i) & 1
        assert sf[f"MuState{w}"] == state[i]
        assert names[f"MuState{w}"] == ("NotObservable", "LowerBound", "Estimated")[state[i]]
        # 7 bits, 0..1.27: a bound clamped at the top is still a lower bound.
        assert abs(sf[f"MuLower{w}"] - min(lower[i], 1.27)) <= half * 0.01
    assert abs(sf["MuLowerAxleFront"] - min(axle[0], 2.55)) <= half * 0.01
    assert abs(sf["MuLowerAxleRear"] - min(axle[1], 2.55)) <= half * 0.01
    assert td["CycleCounter"] == cycle % 65536 and td["MissedDeadlines"] == min(missed, 4095)
    assert abs(td["CpuTimeMax"] - min(cpu * 1e6, 5100)) <= half * 20
    assert td["InputsValid"] == 0x81  # IMU group (slots 0-2) and bus healthy
    assert hd["BusFault"] == 3 and hd["StaleInputs"] == stale
    assert hd["BusErrors"] == min(errors, 1023) and hd["FilterReinits"] == min(errors // 7, 255)
    assert abs(hd["LatenessMax"] - min(late * 1e3, 409.5)) <= half * 0.1


def test_encode_nan_clears_validity_and_sends_zero():
    enc, db = _ref_encoder()
    out = new_outputs()
    out[:] = 0.3
    out[Out.SIDESLIP_VALID], out[Out.FRICTION_VALID], out[Out.INPUT_VALID] = 1.0, 15.0, 0.0
    out[Out.V_Y] = np.nan
    out[Out.MU_RL] = np.nan
    out[Out.MU_CONF_FR] = np.inf
    enc.encode(out, new_status())
    sd = db.decode_message(*enc.sideslip_frame[:1], bytes(enc.sideslip_frame[1]))
    fd = db.decode_message(enc.friction_frame[0], bytes(enc.friction_frame[1]))
    assert sd["SideslipValid"] == 0 and sd["LateralVelocity"] == 0
    assert sd["SideslipAngle"] == pytest.approx(math.degrees(0.3), abs=0.0005)  # sent, but flagged
    assert (fd["FrictionValidFL"], fd["FrictionValidFR"], fd["FrictionValidRL"], fd["FrictionValidRR"]) \
        == (1, 0, 0, 1)
    assert fd["MuRL"] == 0 and fd["MuConfFR"] == 0 and fd["MuFL"] == pytest.approx(0.3)
    # Everything NaN: all zero but counter and checksum, never an exception.
    out[:] = np.nan
    status = np.full(N_STATUS, np.nan)
    enc.encode(out, status)
    assert len(enc.frames) == 5
    sf = db.decode_message(enc.friction_state_frame[0], bytes(enc.friction_state_frame[1]),
                           decode_choices=False)
    assert all(sf[f"MuState{w}"] == 0 for w in ("FL", "FR", "RL", "RR"))  # NaN state: not observable
    for _fid, payload in enc.frames:
        assert is_sealed(bytes(payload)) and not payload[2:].any()


def test_encode_counters_buffers_and_status_rate():
    enc, db = _ref_encoder()
    payloads = [f[1] for f in enc.frames]
    out, status = new_outputs(), new_status()
    out[Out.FIXED_MU_USED] = 1.0  # the estimator's run-time flag, sent as it is
    for i in range(20):
        enc.encode(out, status, with_status=(i % 5 == 0))
        assert enc.sideslip_frame[1] is payloads[0]  # preallocated, rewritten in place
        assert db.decode_message(*(enc.sideslip_frame[0], bytes(payloads[0])))["ES_Counter"] == i % 16
        # EST_FrictionState is an every-cycle frame: rewritten and counted without the status.
        assert db.decode_message(enc.friction_state_frame[0], bytes(payloads[2]))["EFS_Counter"] == i % 16
    assert db.decode_message(enc.sideslip_frame[0], bytes(payloads[0]))["FixedMuUsed"] == 1
    assert db.decode_message(enc.status_frame[0], bytes(payloads[3]))["ST_Counter"] == 3  # 4 sends
    assert db.decode_message(enc.health_frame[0], bytes(payloads[4]))["EH_Counter"] == 3
    assert [f[0] for f in enc.frames] == [768, 769, 772, 770, 771] and enc.n_every_cycle == 3
    assert enc.friction_state_frame[1] is payloads[2] and enc.health_frame[1] is payloads[4]
    assert enc.extended == (False,) * 5
    with pytest.raises(ValueError):
        enc.encode(np.zeros(3), status)


def test_load_codec_shipped_configs_have_outputs():
    for name in ("default.yaml", "vehicles/hyundai_ccan.yaml", "vehicles/vw_mqb.yaml"):
        dec, enc = load_codec(load_config(ROOT / "config" / name))
        assert dec.mapped.any() and enc.status_frame[0] == 770 and enc.health_frame[0] == 771
        assert enc.friction_state_frame[0] == 772


# ------------------------------------------------------------------ bench, no-JIT run


@pytest.mark.parametrize("name, messages", [("default.yaml", 7), ("vehicles/hyundai_ccan.yaml", 4)])
def test_bench_decode_reports_both_decoders(name, messages):
    res = bench_decode(load_config(ROOT / "config" / name), n=300, runs=3)
    assert res["messages"] == messages and res["frames_per_run"] == 300 and res["runs"] == 3
    assert res["codec_ns_per_frame"] > 0 and res["cantools_ns_per_frame"] > 0
    assert res["speedup"] == pytest.approx(res["cantools_ns_per_frame"] / res["codec_ns_per_frame"])


@pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT") == "1", reason="already running without JIT")
def test_twins_pass_without_jit():
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(Path(__file__)),
         "-k", "twin or decode_equals or sign_signal", "-x"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
