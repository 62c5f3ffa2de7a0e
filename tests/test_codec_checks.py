"""E2E checks of input frames (issue 6): config, the check kernel and its plain-Python twin.

The twin is written from the description in ``config.MessageCheckConfig`` (CRC over the other
bytes in order, XOR, counter repeat/skip, minimum interval), not from the kernel's tables.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from estimator_rt.config import MessageCheckConfig, load_config
from estimator_rt.errors import ConfigError
from estimator_rt.io import _codec_kernels as k
from estimator_rt.io.codec import InputDecoder
from estimator_rt.io.e2e import CRC8_SAE_J1850_TABLE, crc8_sae_j1850, seal
from estimator_rt.reliability import reference_checks, with_reference_checks
from estimator_rt.slots import InputState, Slot

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "config" / "default.yaml")
CHECKED = with_reference_checks(CFG)
IMU = 0x130
SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def naive_check(data: bytes, kind: int, cs_byte: int, counter: tuple | None, min_len: int,
                state: dict, t_s: float, min_interval: float) -> tuple[bool, list[int]]:
    """(accepted, [checksum, repeat, skip, too_fast] increments); ``state`` updated in place."""
    counts = [0, 0, 0, 0]
    others = bytes(b for i, b in enumerate(data[:min_len]) if i != cs_byte)
    if kind == k.CS_CRC8_J1850 and crc8_sae_j1850(others) != data[cs_byte]:
        return False, [1, 0, 0, 0]
    if kind == k.CS_XOR:
        x = 0
        for b in others:
            x ^= b
        if x != data[cs_byte]:
            return False, [1, 0, 0, 0]
    if counter is not None:
        start, length = counter
        c = (int.from_bytes(data, "little") >> start) & ((1 << length) - 1)
        if state["last"] is not None:
            if c == state["last"]:
                return False, [0, 1, 0, 0]
            if c != (state["last"] + 1) % (1 << length):
                counts[2] = 1
        state["last"] = c
    if t_s - state["t"] < min_interval:
        counts[3] = 1
    state["t"] = t_s
    return True, counts


@SETTINGS
@given(
    frames=st.lists(st.tuples(st.binary(min_size=8, max_size=8), st.floats(0.0, 0.05)),
                    min_size=1, max_size=30),
    kind=st.sampled_from([k.CS_NONE, k.CS_CRC8_J1850, k.CS_XOR]),
    cs_byte=st.integers(0, 7),
    counter=st.one_of(st.none(), st.tuples(st.integers(8, 48), st.integers(2, 16))),
    seal_some=st.booleans(),
)
def test_twin_check_frame(frames, kind, cs_byte, counter, seal_some):
    mtab = np.zeros((1, k.M_NCOLS), dtype=np.int64)
    mtab[0, k.M_CHECKSUM], mtab[0, k.M_CS_BYTE] = kind, cs_byte
    if counter is not None:
        start, length = counter
        mtab[0, k.M_HAS_COUNTER] = 1
        mtab[0, k.M_C_BYTE], mtab[0, k.M_C_SHIFT], mtab[0, k.M_C_STEP] = start // 8, start % 8, 1
        mtab[0, k.M_C_NBYTES], mtab[0, k.M_C_LEN] = (start % 8 + length + 7) // 8, length
    mf = np.array([[0.01, -1.0, -math.inf]])
    counts = np.zeros((1, k.N_CHECK_COUNTERS), dtype=np.int64)
    state = {"last": None, "t": -math.inf}
    expect = np.zeros(4, dtype=np.int64)
    t = 0.0
    for i, (raw, dt) in enumerate(frames):
        data = bytearray(raw)
        if seal_some and i % 2 == 0 and kind == k.CS_CRC8_J1850:
            data[cs_byte] = crc8_sae_j1850(bytes(b for j, b in enumerate(data) if j != cs_byte))
        t += dt
        ok, inc = naive_check(bytes(data), kind, cs_byte, counter, 8, state, t, 0.01)
        got = k._check_frame(np.frombuffer(bytes(data), dtype=np.uint8), 0, 8, mtab, mf,
                             CRC8_SAE_J1850_TABLE, t, counts)
        expect += inc
        assert got == ok
        assert (counts[0] == expect).all()


def test_reference_checks_cover_every_mapped_message():
    checks = reference_checks(CFG)
    assert set(checks) == {"IMU_Data", "SteeringAngle", "RearSteer", "WheelSpeeds", "BrakeTorques",
                           "DriveTorques", "VehicleSpeed"}
    assert checks["IMU_Data"] == MessageCheckConfig("crc8_j1850", "IMU_Checksum", "IMU_Counter", 0.005)
    assert checks["VehicleSpeed"].min_interval_s == 0.01  # GenMsgCycleTime 20 ms
    dec = InputDecoder(CHECKED)
    assert dec.checked_messages == tuple(checks) and dec.check_counts.shape == (7, 4)


def _imu(counter: int, yaw: int = 0x1234) -> bytearray:
    data = bytearray(8)
    data[2], data[3] = yaw & 0xFF, yaw >> 8
    seal(data, counter)
    return data


def test_decoder_drops_bad_checksum_and_repeated_counter_counts_skips_and_bursts():
    dec = InputDecoder(CHECKED)
    state = InputState()
    m = dec.checked_messages.index("IMU_Data")
    assert dec.decode(IMU, _imu(1), 0.00, state)
    before = state.value.copy()
    bad = _imu(2, yaw=0x4321)
    bad[0] ^= 0x01
    assert not dec.decode(IMU, bad, 0.01, state)
    assert np.array_equal(state.value, before, equal_nan=True)  # a dropped frame leaves no trace
    assert state.t_rx_s[Slot.YAW_RATE] == 0.0
    assert not dec.decode(IMU, _imu(1, yaw=0x4321), 0.02, state)  # counter repeated: stuck sender
    assert dec.decode(IMU, _imu(2), 0.03, state)
    assert dec.decode(IMU, _imu(5), 0.04, state)  # two frames lost: accepted, counted
    assert dec.decode(IMU, _imu(6), 0.041, state)  # 1 ms after the previous: too fast, counted
    assert dec.check_counts[m].tolist() == [1, 1, 1, 1]
    assert (dec.rejected_checksum, dec.rejected_counter, dec.accepted) == (1, 1, 4)
    assert (dec.counter_skips, dec.too_fast) == (1, 1)  # what the loop's summary line reports
    assert not dec.decode(IMU, _imu(6), 0.05, state)
    dec.reset_checks()  # after a bus loss the sender may resume with any counter
    assert dec.decode(IMU, _imu(6), 0.06, state)
    dec.reset_counters()
    assert not dec.check_counts.any()
    # A short frame is counted as short, not as a checksum failure.
    assert not dec.decode(IMU, _imu(7)[:4], 0.07, state)
    assert dec.rejected_short == 1 and not dec.check_counts.any()


def test_xor_checksum_and_unchecked_messages():
    cfg = dataclasses.replace(CFG, checks={"IMU_Data": MessageCheckConfig("xor", "IMU_Checksum")})
    dec = InputDecoder(cfg)
    state = InputState()
    data = bytearray(b"\x00\x17\x34\x12\x00\x00\x00\x00")
    x = 0
    for b in data[1:]:
        x ^= b
    data[0] = x
    assert dec.decode(IMU, data, 0.0, state)
    assert dec.decode(IMU, data, 0.1, state)  # no counter check: a repeat is fine
    data[0] ^= 0xFF
    assert not dec.decode(IMU, data, 0.2, state)
    # Messages without checks decode unsealed frames as before.
    assert dec.decode(0x1A0, bytes(8), 0.3, state)
    assert dec.check_counts.tolist() == [[1, 0, 0, 0]]


@pytest.mark.parametrize(("checks", "key", "why"), [
    ({"NoSuch": MessageCheckConfig()}, "checks.NoSuch", "not a message the signal map reads"),
    ({"IMU_Data": MessageCheckConfig("crc8_j1850", "Nope")}, "checks.IMU_Data.checksum_signal",
     "has no signal 'Nope'"),
    ({"IMU_Data": MessageCheckConfig("crc8_j1850", "YawRate")}, "checks.IMU_Data.checksum_signal",
     "not an unsigned byte-aligned 8-bit field"),
    ({"IMU_Data": MessageCheckConfig(counter_signal="YawRate")}, "checks.IMU_Data.counter_signal",
     "not an unsigned counter"),
])
def test_bad_checks_are_config_errors_naming_the_key(checks, key, why):
    with pytest.raises(ConfigError, match=why) as info:
        InputDecoder(dataclasses.replace(CFG, checks=checks))
    assert key in str(info.value)


def test_checks_section_loads_and_validates(tmp_path):
    base = (ROOT / "config" / "default.yaml").read_text(encoding="utf-8")
    base = base.replace("vehicles/evoque.yaml", str(ROOT / "config" / "vehicles" / "evoque.yaml"))
    base = base.replace("../dbc/", str(ROOT / "dbc") + "/")
    good = tmp_path / "good.yaml"
    good.write_text(base.replace("checks: {}", "checks:\n  IMU_Data: {checksum: xor, checksum_signal: "
                                 "IMU_Checksum, counter_signal: IMU_Counter, min_interval_s: 0.005}"),
                    encoding="utf-8")
    cfg = load_config(good)
    assert cfg.checks == {"IMU_Data": MessageCheckConfig("xor", "IMU_Checksum", "IMU_Counter", 0.005)}
    for text, key in (("{checksum: crc8}", "checks.IMU_Data.checksum"),
                      ("{checksum: xor}", "checks.IMU_Data.checksum_signal"),
                      ("{min_interval_s: -1}", "checks.IMU_Data.min_interval_s")):
        bad = tmp_path / "bad.yaml"
        bad.write_text(base.replace("checks: {}", f"checks:\n  IMU_Data: {text}"), encoding="utf-8")
        with pytest.raises(ConfigError) as info:
            load_config(bad)
        assert key in str(info.value)


@pytest.mark.parametrize("cfg", [CFG, CHECKED], ids=["unchecked", "checked"])
def test_decoder_warm_up_decodes_every_message_and_leaves_no_trace(cfg):
    """The loop's warm-up decodes one zero payload per mapped message (numba's first-call type
    resolution stays out of the first cycle); afterwards every array of the decoder — counters,
    check counts, last counters and times — is as constructed."""
    fresh, warmed = InputDecoder(cfg), InputDecoder(cfg)
    calls = []
    decode = warmed.decode
    warmed.decode = lambda *a: calls.append(a[0]) or decode(*a)
    warmed.warm_up()
    assert sorted(calls) == sorted(fresh.frame_ids)
    arrays = [name for name, v in vars(fresh).items() if isinstance(v, np.ndarray)]
    assert "check_counts" in arrays and "_mf" in arrays
    for name in arrays:
        np.testing.assert_array_equal(getattr(warmed, name), getattr(fresh, name), err_msg=name)
