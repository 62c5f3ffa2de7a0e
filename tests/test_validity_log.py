"""Tests of estimator_rt.validity_log: the log says why an input or an output became invalid.

The loop runs on test_loop's fake clock and bus, so every tick, and with it every line, is exact.
"""

from __future__ import annotations

import logging
import math
import re

import can
import numpy as np
import pytest
from test_loop import CFG, DB, P_NS, FailingEstimator, FakeBus, FakeClock, make_loop

from estimator_rt import conditioning as cond
from estimator_rt.io.bus import BusLink
from estimator_rt.io.codec import load_codec
from estimator_rt.loop import Loop
from estimator_rt.outputs import Out
from estimator_rt.slots import Slot
from estimator_rt.validity_log import BURST, WINDOW_S, slot_reason

LOGGER = "estimator_rt.validity_log"
IMU = DB.get_message_by_name("IMU_Data")
IMU_BITS = (1 << Slot.YAW_RATE) | (1 << Slot.ACCEL_X) | (1 << Slot.ACCEL_Y)


def imu_frame(t_ns: int, accel_y: float = 0.0, stamp_ns: int | None = None) -> tuple[int, can.Message]:
    data = IMU.encode({s.name: 0 for s in IMU.signals} | {"YawRate": 1.0, "AccelY": accel_y})
    stamp = t_ns if stamp_ns is None else stamp_ns
    return t_ns, can.Message(timestamp=stamp * 1e-9, arbitration_id=IMU.frame_id, data=data,
                             is_extended_id=False)


def lines(caplog, word: str, level: int | None = None) -> list[logging.LogRecord]:
    return [r for r in caplog.records if r.name == LOGGER and word in r.getMessage()
            and (level is None or r.levelno == level)]


def test_timeout_is_one_warning_naming_slot_message_and_signal_and_recovery_one_info(caplog):
    clock = FakeClock()
    t0 = clock.t
    # IMU every 10 ms for 0.4 s, a 0.3 s gap, then again.
    frames = [imu_frame(t0 + 5_000_000 + i * 10_000_000) for i in range(40)]
    frames += [imu_frame(t0 + 700_000_000 + i * 10_000_000) for i in range(30)]
    loop, _est, _ = make_loop(clock, [FakeBus(clock, frames, record=False)], record=False)
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        loop.run(max_cycles=250)  # 1.0 s: before the start-up report of the slots never seen
    yaw = lines(caplog, "input yaw_rate")
    warnings = [r.getMessage() for r in yaw if r.levelno == logging.WARNING]
    assert len(warnings) == 1, warnings
    assert warnings[0].startswith("input yaw_rate (IMU_Data.YawRate) invalid: timed out: last frame")
    assert "timeout 50 ms" in warnings[0]
    infos = [r.getMessage() for r in yaw if r.levelno == logging.INFO]
    assert len(infos) == 1, infos
    assert re.fullmatch(r"input yaw_rate \(IMU_Data\.YawRate\) valid after 0\.2\d* s invalid", infos[0])
    # The first valid of a slot never said invalid is not news above DEBUG.
    assert [r.levelno for r in yaw] == [logging.DEBUG, logging.WARNING, logging.INFO]


def test_a_timeout_counts_the_frames_of_its_message_that_were_dropped(caplog):
    clock = FakeClock()
    t0 = clock.t
    frames = [imu_frame(t0 + 5_000_000 + i * 10_000_000) for i in range(40)]
    for i in range(40, 60):  # then only frames shorter than the DLC
        t, msg = imu_frame(t0 + 5_000_000 + i * 10_000_000)
        msg.data, msg.dlc = msg.data[:4], 4
        frames.append((t, msg))
    loop, _est, _ = make_loop(clock, [FakeBus(clock, frames, record=False)], record=False)
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        loop.run(max_cycles=150)
    warning = [r.getMessage() for r in lines(caplog, "input yaw_rate")]
    assert len(warning) == 1, warning
    assert warning[0].endswith("timeout 50 ms; IMU_Data frames dropped since it was valid: checksum 0, "
                               "counter 0, too short 5"), warning
    assert loop.decoder.short_counts.tolist() == [20 if m == "IMU_Data" else 0 for m in loop.decoder.messages]


def test_slots_never_valid_are_reported_once_after_the_start(caplog):
    clock = FakeClock()
    frames = [imu_frame(clock.t + 5_000_000 + i * 10_000_000) for i in range(150)]
    loop, _est, _ = make_loop(clock, [FakeBus(clock, frames, record=False)], record=False)
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        loop.run(max_cycles=400)
    never = lines(caplog, "no frame yet", logging.WARNING)
    mapped = {Slot(int(s)) for s in np.flatnonzero(loop.decoder.mapped)}
    assert sorted(r.getMessage().split()[1] for r in never) == sorted(
        s.name.lower() for s in mapped - {Slot.YAW_RATE, Slot.ACCEL_X, Slot.ACCEL_Y})
    assert ("input wheel_speed_fl (WheelSpeeds.WheelSpeedFL) invalid: no frame yet (since start or a bus "
            "reopen)") in [r.getMessage() for r in never]


def test_an_implausible_value_names_the_range(caplog):
    clock = FakeClock()
    t0 = clock.t
    frames = [imu_frame(t0 + 5_000_000 + i * 10_000_000, accel_y=31.0 if 20 <= i < 23 else 0.0)
              for i in range(60)]
    loop, _est, _ = make_loop(clock, [FakeBus(clock, frames, record=False)], record=False)
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        loop.run(max_cycles=150)
    ay = [r.getMessage() for r in lines(caplog, "input accel_y", logging.WARNING)]
    assert ay == ["input accel_y (IMU_Data.AccelY) invalid: implausible: 31 m/s² outside [-30, 30]"]
    # Invalid from the tick after the first bad frame (205 ms) to the tick after the next good one.
    back = lines(caplog, "input accel_y (IMU_Data.AccelY) valid after 0.028 s invalid", logging.INFO)
    assert len(back) == 1


def test_a_sample_stepping_faster_than_the_car_can_names_the_step(caplog):
    clock = FakeClock()
    t0 = clock.t
    frames = [imu_frame(t0 + 5_000_000 + i * 10_000_000, accel_y=15.0 if i == 20 else 0.0) for i in range(60)]
    loop, _est, _ = make_loop(clock, [FakeBus(clock, frames, record=False)], record=False)
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        loop.run(max_cycles=150)
    ay = [r.getMessage() for r in lines(caplog, "input accel_y", logging.WARNING)]
    assert ay == ["input accel_y (IMU_Data.AccelY) invalid: implausible step: 15 m/s², 10 ms after 0 m/s²; "
                  "the car changes it by at most 500 m/s² per second (sample not used)"]
    assert len(lines(caplog, "input accel_y (IMU_Data.AccelY) valid after", logging.INFO)) == 1


def test_a_frozen_sensor_is_named_and_valid_again_when_it_moves(caplog):
    """AccelY repeats 2.0 m/s² exactly from frame 20 to 49 while yaw rate and a_x keep moving: from
    its 13th identical sample (``conditioning._frozen_samples`` for the reference bus) the slot is
    invalid, and valid again at the first sample that differs."""
    clock = FakeClock()
    t0 = clock.t
    frames = []
    for i in range(80):
        noise = 0.01 * (i % 7)
        ay = 2.0 if 20 <= i < 50 else 2.0 + noise
        moving = {"YawRate": 1.0 + noise, "AccelX": noise, "AccelY": ay}
        data = IMU.encode({s.name: 0 for s in IMU.signals} | moving)
        t = t0 + 5_000_000 + i * 10_000_000
        frames.append((t, can.Message(timestamp=t * 1e-9, arbitration_id=IMU.frame_id, data=data,
                                      is_extended_id=False)))
    loop, _est, _ = make_loop(clock, [FakeBus(clock, frames, record=False)], record=False, frozen_check=True)
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        loop.run(max_cycles=200)
    warnings = [r.getMessage() for r in lines(caplog, "input ", logging.WARNING)]
    assert [w for w in warnings if "frozen" in w] == [
        "input accel_y (IMU_Data.AccelY) invalid: frozen: 13 samples in a row at exactly 2 m/s², which its "
        "stated noise makes a chance below 1e-12 (a stuck sensor; not used until it changes)"]
    # frozen from frame 32 (its 13th 2.0, counting frame 20's) to frame 50
    assert len(lines(caplog, "input accel_y (IMU_Data.AccelY) valid after 0.18", logging.INFO)) == 1


def test_slot_reason_follows_the_tests_of_input_validity():
    decoder, _ = load_codec(CFG)
    inp = cond.input_table(decoder.timeouts_s, decoder.mapped)
    s = int(Slot.WHEEL_SPEED_FL)
    assert slot_reason(10.0, 1.0, 1.01, inp, s) is None
    assert slot_reason(math.nan, -math.inf, 1.0, inp, s).startswith("no frame yet")
    assert slot_reason(10.0, 1.0, 1.2, inp, s) == "timed out: last frame 200 ms ago, timeout 50 ms"
    assert (slot_reason(math.nan, 1.0, 1.01, inp, s, (0.0, 409.55))
            == "outside the DBC range [0|409.55] (decoded as NaN)")
    assert slot_reason(-1.0, 1.0, 1.01, inp, s) == "implausible: -1 m/s outside [0, 100]"
    assert slot_reason(math.inf, 1.0, 1.01, inp, s) == "implausible: inf m/s outside [0, 100]"
    # Each reason where _input_validity says invalid, and none where it says valid.
    values = np.array([10.0, math.nan, -1.0, math.inf, 10.0, 10.0])
    t_rx = np.array([1.0, 1.0, 1.0, 1.0, 0.9, -math.inf])
    for v, t in zip(values, t_rx, strict=True):
        vals = np.full(inp.shape[1], 0.0)
        rx = np.full(inp.shape[1], 1.0)
        vals[s], rx[s] = v, t
        valid = np.zeros(inp.shape[1])
        cond._input_validity(vals, rx, 1.01, inp, valid)
        assert (valid[s] == 1.0) == (slot_reason(v, t, 1.01, inp, s) is None), (v, t)


def test_an_input_flapping_every_cycle_is_rate_limited_and_the_flush_says_how_many(caplog):
    clock = FakeClock()
    t0 = clock.t
    n_flap = int(5.0 / (P_NS * 1e-9))  # one frame per period, a_y implausible every other one
    frames = [imu_frame(t0 + P_NS // 2 + i * P_NS, accel_y=31.0 if i % 2 and i < n_flap else 0.0)
              for i in range(n_flap + 500)]
    loop, est, _ = make_loop(clock, [FakeBus(clock, frames, record=False)], keep_outputs=True)
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        loop.run(max_cycles=n_flap + 500)  # 5 s of flapping, then 2 s steady
    ay_bit = np.array([int(o[Out.INPUT_VALID]) >> Slot.ACCEL_Y & 1 for o in est.outputs])
    changes = int(np.count_nonzero(np.diff(ay_bit))) + 1  # + the first valid
    assert changes > 1000
    ay = lines(caplog, "input accel_y")
    assert len(ay) <= (BURST + 1) * 5 / WINDOW_S + 2, len(ay)
    # Every change is either a line or counted in one: the counts add up.
    counted = re.compile(r"\((\d+) more in [\d.]+ s not logged")
    held = [int(m.group(1)) for r in ay if (m := counted.search(r.getMessage()))]
    assert len(ay) + sum(held) == changes
    last = ay[-1].getMessage()
    assert last.startswith("input accel_y (IMU_Data.AccelY) valid after") and "not logged: rate limit" in last
    assert ay[-1].created > ay[-2].created  # the flush after the flapping stopped
    # The sideslip output, which needs a_y, is limited alike; all keys together stay bounded.
    assert len([r for r in caplog.records if r.name == LOGGER]) < 100


def test_a_stop_logs_what_the_rate_limit_held_back(caplog):
    """The loop stopping within a window used to drop the held changes, so the log could end on a
    state no longer current (a reviewing helper found it): the stop flushes them."""
    clock = FakeClock()
    t0 = clock.t
    n = 100  # 0.4 s of a_y flapping, then the loop stops on the last one, invalid
    frames = [imu_frame(t0 + P_NS // 2 + i * P_NS, accel_y=31.0 if i % 2 else 0.0) for i in range(n)]
    loop, est, _ = make_loop(clock, [FakeBus(clock, frames, record=False)], keep_outputs=True)
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        loop.run(max_cycles=n)
    assert not int(est.outputs[-1][Out.INPUT_VALID]) >> Slot.ACCEL_Y & 1
    last = lines(caplog, "input accel_y")[-1].getMessage()
    assert last.startswith("input accel_y (IMU_Data.AccelY) invalid: implausible") and "not logged" in last


@pytest.fixture(scope="module")
def cornering_frames(tmp_path_factory):
    from estimator_rt.offline import read_log
    from estimator_rt.sim import simulate

    sim = simulate("cornering_braking", CFG.vehicle, tmp_path_factory.mktemp("drive"), seed=3, noise=True)
    return list(read_log(sim.log_path))


def run_drive(frames, clock, cycles, fail_at=(), frozen_check=False):
    bus = FakeBus(clock, [(int(round(m.timestamp * 1e9)), m) for m in frames], record=False)
    decoder, encoder = load_codec(CFG)
    est = FailingEstimator(CFG, decoder, clock, fail_at=fail_at, keep_outputs=True, frozen_check=frozen_check)
    link = BusLink(CFG.bus, decoder.can_filters, opener=lambda _c, _f: bus, clock=clock)
    link.open()
    loop = Loop(CFG, est, decoder, encoder, link, clock=clock)
    loop.warm_up()
    est.ticks.clear()
    est.outputs.clear()
    loop.run(max_cycles=cycles)
    return loop, est


def test_sideslip_invalid_because_an_input_is_names_the_input(cornering_frames, caplog):
    t_first = cornering_frames[0].timestamp
    t_cut = t_first + 3.0
    # The IMU is silent for 0.3 s from 3 s into the drive.
    frames = [m for m in cornering_frames
              if not (m.arbitration_id == IMU.frame_id and t_cut <= m.timestamp < t_cut + 0.3)]
    clock = FakeClock(int(round(t_first * 1e9)) - P_NS)
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        loop, est = run_drive(frames, clock, int(4.0 / (P_NS * 1e-9)))
    valid = np.array([o[Out.SIDESLIP_VALID] for o in est.outputs])
    k_cut = int(3.0 / (P_NS * 1e-9))
    assert valid[k_cut - 10] == 1.0 and valid[k_cut + 30] == 0.0  # valid before, not during
    side = [r for r in lines(caplog, "sideslip output") if r.levelno >= logging.INFO]
    msgs = [r.getMessage() for r in side]
    assert "sideslip output invalid: inputs yaw_rate, accel_y invalid" in msgs
    i = msgs.index("sideslip output invalid: inputs yaw_rate, accel_y invalid")
    assert side[i].levelno == logging.WARNING
    assert re.fullmatch(r"sideslip output valid after 0\.\d+ s invalid", msgs[i + 1])
    # The friction outputs need a_y too: an open gate that closes for it says so.
    for r in lines(caplog, "friction output"):
        if "invalid: inputs" in r.getMessage():
            assert "accel_y" in r.getMessage() and r.levelno == logging.WARNING


def test_a_held_hand_wheel_the_yaw_rate_disagrees_with_is_named(tmp_path, caplog):
    """The hand-wheel angle stuck from 4 s of sine_steer (sealed, counter running): once held for
    0.3 s with the car turning against it, the slot is invalid and the log says why."""
    from estimator_rt.offline import read_log
    from estimator_rt.reliability import with_stuck_signal
    from estimator_rt.sim import simulate

    sim = simulate("sine_steer", CFG.vehicle, tmp_path, seed=0, noise=True)
    frames, _ = with_stuck_signal(CFG, list(read_log(sim.log_path)), "SteeringAngle", "SteeringWheelAngle",
                                  4.0)
    clock = FakeClock(int(round(frames[0].timestamp * 1e9)) - P_NS)
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        run_drive(frames, clock, int(7.0 / (P_NS * 1e-9)), frozen_check=True)
    stuck = [r.getMessage() for r in lines(caplog, "input steering_wheel_angle", logging.WARNING)]
    assert len(stuck) == 1 and re.fullmatch(
        r"input steering_wheel_angle \(SteeringAngle\.SteeringWheelAngle\) invalid: held at exactly "
        r"-?[\d.]+ rad for [\d.]+ s while the yaw rate, -?[\d.]+ °/s, turns the car by more than that "
        r"angle does at [\d.]+ m/s \(a stuck sensor, or a spin; not used until it changes\)", stuck[0]), stuck
    assert any("sideslip output invalid: inputs steering_wheel_angle invalid" in r.getMessage()
               for r in lines(caplog, "sideslip output", logging.WARNING))


def test_a_failed_step_is_said_by_the_outputs_it_invalidates(cornering_frames, caplog):
    t_first = cornering_frames[0].timestamp
    clock = FakeClock(int(round(t_first * 1e9)) - P_NS)
    k_fail = int(3.0 / (P_NS * 1e-9))
    with caplog.at_level(logging.DEBUG, logger="estimator_rt"):
        loop, _ = run_drive(cornering_frames, clock, k_fail + 200, fail_at=(k_fail, k_fail + 1))
    assert loop.step_failures == 2
    errors = [r.getMessage() for r in caplog.records if r.levelno == logging.ERROR]
    assert errors[0].startswith("estimator step failed")  # the loop's one traceback
    assert "sideslip output invalid: the estimator step failed" in errors
    assert not lines(caplog, "input ", logging.WARNING)  # the inputs themselves stayed valid


def test_a_wrong_wheel_force_is_said_by_the_friction_outputs_it_closes(tmp_path, caplog):
    """One sealed BrakeTorqueFL frame of 8190 N·m while both front wheels are estimating
    (``reliability.wrong_sample``): front-left's output names the implausible force, front-right's
    (whose gate reads the axles' lateral force, which holds front-left's F_x) names front-left."""
    from estimator_rt import reliability as rel
    from estimator_rt.offline import read_log
    from estimator_rt.sim import simulate

    sim = simulate("braking_mu_step_strong", CFG.vehicle, tmp_path, seed=3, noise=True)
    frames, t_wrong = rel.with_wrong_sample(CFG, list(read_log(sim.log_path)), "BrakeTorques",
                                            "BrakeTorqueFL", 8190.0, rel.WRONG_SAMPLE_T_S)
    t_first = frames[0].timestamp
    clock = FakeClock(int(round(t_first * 1e9)) - P_NS)
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        _loop, est = run_drive(frames, clock, int((t_wrong - t_first + 0.3) / (P_NS * 1e-9)))
    fl = [r for r in lines(caplog, "friction output FL invalid: wheel force implausible")]
    assert len(fl) == 1 and fl[0].levelno == logging.WARNING, [r.getMessage() for r in fl]
    assert "a wrong torque or wheel-speed sample" in fl[0].getMessage()
    fr = lines(caplog, "friction output FR invalid: wheel force FL implausible", logging.WARNING)
    assert len(fr) == 1
    # Nothing else was wrong: no input said invalid.
    assert not lines(caplog, "input ", logging.WARNING)
