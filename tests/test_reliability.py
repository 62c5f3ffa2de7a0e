"""Reliability (issue 6): fuzzing, degraded modes and recovery, filter re-initialisation, bus
flood, SIGHUP and config changes, numba cache faults, and a soak (short in CI, 5 min slow)."""

from __future__ import annotations

import dataclasses
import math
import resource
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from estimator_rt import reliability as rel
from estimator_rt.config import load_config
from estimator_rt.estimator import Estimator
from estimator_rt.filters import friction_pf as fpf
from estimator_rt.filters.sideslip_pf import E_REINIT
from estimator_rt.io.codec import InputDecoder
from estimator_rt.io.dbc import load_dbcs
from estimator_rt.offline import read_csv, read_log
from estimator_rt.outputs import Out, new_outputs
from estimator_rt.sim import simulate
from estimator_rt.slots import InputState

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "config" / "default.yaml")
CHECKED = rel.with_reference_checks(CFG)
DBCS = load_dbcs(CFG.dbc)
MAPPED = [(0x130, 8), (0xC2, 8), (0xC4, 4), (0x1A0, 8), (0x1B0, 8), (0x1B4, 8), (0x1C0, 4)]


@pytest.fixture(scope="module")
def braking_drive(tmp_path_factory):
    return simulate("braking_mu_step_strong", CFG.vehicle, tmp_path_factory.mktemp("sim"), seed=3)


@pytest.fixture(scope="module")
def braking_frames(braking_drive):
    return list(read_log(braking_drive.log_path))


# ------------------------------------------------------------------ output invariants


def test_output_violations_catches_unflagged_non_finite_outputs():
    out = new_outputs()
    assert rel.output_violations(out) == 0  # NaN estimates, nothing flagged valid
    out[Out.SIDESLIP_VALID] = 1.0
    assert rel.output_violations(out) == len(rel._SIDESLIP_FIELDS)
    out = new_outputs()
    out[Out.FRICTION_VALID] = 2.0  # FR live, its μ̂ NaN
    assert rel.output_violations(out) == 1
    out[Out.FRICTION_VALID] = math.nan
    out[Out.MU_STATE_RL] = 3.0
    assert rel.output_violations(out) == 2


# ------------------------------------------------------------------ fuzzing

_frame = st.one_of(
    st.tuples(st.sampled_from(MAPPED), st.binary(max_size=8), st.booleans()).map(
        lambda t: (t[0][0], t[1] if not t[2] else t[1].ljust(t[0][1], b"\xff")[: t[0][1]], False)),
    st.tuples(st.integers(0, 0x7FF), st.binary(max_size=8), st.just(False)),
    st.tuples(st.integers(0, 0x1FFFFFFF), st.binary(max_size=8), st.just(True)),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frames=st.lists(st.tuples(_frame, st.sampled_from([0, 0, 0, 1, 2])), min_size=1, max_size=120),
       checked=st.booleans())
def test_fuzz_frames_through_decode_estimate_encode(frames, checked):
    rig = rel.FuzzRig(CHECKED if checked else CFG, DBCS)
    for (fid, data, ext), flag in frames:
        rig.feed(fid, data, ext, is_remote=flag == 1, is_error=flag == 2)
        rig.tick()
    assert rig.cycles == len(frames) and rig.violations == 0 and rig.unsealed == 0


def test_fuzz_many_thousand_cycles_no_crash_every_output_finite_or_flagged():
    for cfg, seed in ((CFG, 1), (CHECKED, 2)):
        res = rel.fuzz(cfg, 64_000, seed=seed)
        assert res["crashes"] == 0 and res["violations"] == 0 and res["unsealed"] == 0, res
        assert res["cycles"] == 4000 and res["frames"] == 64_000
        assert 0 < res["accepted"] < res["frames"]  # random values reached the filters
    assert res["checksum_drops"] > 0


# ------------------------------------------------------------------ degraded modes


def test_missing_brake_torque_friction_unobservable_sideslip_on_fixed_mu_recovers(braking_frames):
    r = rel.dropout_recovery(CFG, braking_frames, "BrakeTorques", 2.0, 3.5)
    assert r["sideslip_valid_during"] == 1.0  # sideslip keeps running ...
    assert r["friction_updates_during"] == 0  # ... friction is not observable, and says so
    assert 0.3 < r["fixed_mu_during"] < 1.0  # μ̂ held while its confidence lasts, then the fixed μ
    assert r["input_valid_restored_s"] <= 0.05
    assert r["recovery_s"] < 1.0 and r["mu_recovery_s"] < 1.0, r
    assert r["violations"] == 0


@pytest.mark.parametrize("message", ["DriveTorques", "IMU_Data", "WheelSpeeds", "SteeringAngle"])
def test_each_input_dropout_recovers_within_one_second(braking_frames, message):
    r = rel.dropout_recovery(CFG, braking_frames, message, 1.0, 2.0)
    assert r["recovery_s"] < 1.0 and r["mu_recovery_s"] < 1.0 and r["violations"] == 0, r
    if message in ("IMU_Data", "WheelSpeeds", "SteeringAngle"):
        assert r["sideslip_valid_during"] == 0.0  # needed by the sideslip estimate: flagged invalid


@pytest.mark.parametrize("message, signal, value", [("BrakeTorques", "BrakeTorqueFL", 8190.0),
                                                    ("IMU_Data", "YawRate", 150.0),
                                                    ("WheelSpeeds", "WheelSpeedFL", 0.0),
                                                    ("WheelSpeeds", "WheelSpeedRL", 20.0)])
def test_one_wrong_sample_past_every_check_claims_no_more_friction(braking_drive, braking_frames,
                                                                   message, signal, value):
    """A sealed, in-range, wrong sample while braking on μ = 1: before the plausibility tests the
    brake torque lifted the front-left bound to 2.2 and the yaw rate an axle bound to 5.3 on this
    drive, and before the raw-sample force a wheel speed of 0 (FL) or 20 km/h (RL) the wheel's
    bound to 1.08 / 1.03. Now no bound rises past the undisturbed replay's, and no bound claims more than
    the true μ for longer than it does anyway (the μ step's 0.09 s)."""
    w = rel.wrong_sample(CFG, braking_frames, read_csv(braking_drive.truth_path), message, signal, value,
                         rel.WRONG_SAMPLE_T_S)
    assert max(w["wheel_clean"]) > 0.8  # the brakes are on
    assert max(w["wheel_wrong"]) <= max(w["wheel_clean"]) + 0.02
    assert max(w["axle_wrong"]) <= max(w["axle_clean"]) + 0.02
    assert w["false_wrong_s"] <= w["false_clean_s"] < 0.15
    assert w["violations_wrong"] == 0


@pytest.mark.parametrize("message, signal, value", [("IMU_Data", "AccelY", -15.0),
                                                    ("IMU_Data", "YawRate", 150.0),
                                                    ("SteeringAngle", "SteeringWheelAngle", 300.0),
                                                    ("RearSteer", "RearWheelAngle", 10.0)])
def test_one_wrong_sample_past_every_check_leaves_the_sideslip_estimate(braking_drive, braking_frames,
                                                                       message, signal, value):
    """Before the step test, one AccelY of −15 m/s² on this drive moved β̂ by 1.5° with the output
    valid. Now the sample is refused (the sideslip output invalid while it is the newest) and β̂
    stays with the undisturbed replay's."""
    w = rel.wrong_sample(CFG, braking_frames, read_csv(braking_drive.truth_path), message, signal, value,
                         rel.WRONG_SAMPLE_T_S)
    # invalid while the refused sample is its slot's newest: 2-3 ticks of 4 ms at a 10 ms cycle,
    # 5 at RearSteer's 20 ms
    assert w["faults_wrong"][2] == 1 and 1 <= w["sideslip_invalid_ticks"] <= 5
    assert w["beta_off_deg"] < 0.1
    assert w["violations_wrong"] == 0


@pytest.mark.parametrize("signal", ["AccelY", "YawRate"])
def test_a_stuck_imu_signal_makes_the_sideslip_output_invalid(braking_drive, braking_frames, signal):
    """A sensor that holds its value behind a live sender (sealed, counter running, in range) passed
    every check: stuck a_y or r put β̂ 1–2.9° off with the output valid on the cornering drives
    (README, "Frozen sensors"). Now the slot is invalid from its 13th (a_y) or 10th (r) identical
    sample, and with it the sideslip output."""
    w = rel.stuck_sensor(CFG, braking_frames, read_csv(braking_drive.truth_path), "IMU_Data", signal,
                         rel.WRONG_SAMPLE_T_S)
    assert w["faults"][3] == 1 and w["detected_s"] <= 0.14
    assert w["sideslip_valid_stuck"] < 0.05 < w["sideslip_valid_clean"]
    assert w["violations"] == 0


def test_a_stuck_hand_wheel_the_car_turns_against_makes_the_sideslip_output_invalid(tmp_path):
    """The hand-wheel angle held from 4 s of sine_steer put β̂ 2.86° (RMSE) off with the output
    valid; now the held angle is taken for stuck once the yaw rate turns against it, and the
    output is invalid on all but the first ~5 % of the ticks after the freeze."""
    from estimator_rt.sim import simulate

    sim = simulate("sine_steer", CFG.vehicle, tmp_path, seed=0, noise=True)
    w = rel.stuck_sensor(CFG, list(read_log(sim.log_path)), read_csv(sim.truth_path), "SteeringAngle",
                         "SteeringWheelAngle", 4.0)
    assert w["faults"][3] == 1 and w["detected_s"] < 2.0  # 1.33 s: the car must turn against the held angle
    assert w["sideslip_valid_stuck"] < 0.06 and w["sideslip_valid_clean"] > 0.99
    assert w["violations"] == 0


def test_non_finite_filters_reinitialise_count_and_recover(braking_frames):
    dec = InputDecoder(CFG, DBCS)
    est = Estimator(CFG, dec.timeouts_s, dec.mapped)
    state = InputState()
    t0 = braking_frames[0].timestamp
    i = 0
    bad = 0
    valid_after = []
    for k in range(int(4.0 / 0.004)):
        t = k * 0.004
        while i < len(braking_frames) and braking_frames[i].timestamp - t0 < t:
            m = braking_frames[i]
            dec.decode(m.arbitration_id, m.data, m.timestamp - t0, state)
            i += 1
        if k == 625:  # 2.5 s, while braking: both filters live
            est.sideslip.x[:] = np.nan
            est.friction.mu[:] = np.nan
        out = est.step(state, t)
        bad += rel.output_violations(out)
        if k >= 625:
            valid_after.append(out[Out.SIDESLIP_VALID])
    assert est.sideslip.est[E_REINIT] == 1.0
    assert est.friction.est[:, fpf.EF_REINIT].tolist() == [1.0, 1.0, 1.0, 1.0]
    assert bad == 0 and np.isfinite(est.friction.mu).all()
    assert valid_after[0] == 0.0 and all(v == 1.0 for v in valid_after[5:300])


@pytest.mark.parametrize("strategy", ["fixed", "sampled"])
def test_twin_reinit_if_non_finite(strategy):
    """The guard against the plain-numpy rule: re-init exactly the rows with a non-finite entry."""
    cfg = dataclasses.replace(CFG.friction, strategy=strategy)
    pf = fpf.FrictionPF(cfg, Estimator(CFG, np.full(18, 0.1), np.ones(18, bool)).params)
    rng = np.random.default_rng(0)
    for _ in range(20):
        pf.mu[:] = rng.uniform(0.1, 1.2, pf.mu.shape)
        pf.w[:] = rng.random(pf.w.shape)
        for row, col in rng.integers(0, [4, pf.mu.shape[1]], (int(rng.integers(0, 3)), 2)):
            (pf.mu if rng.random() < 0.5 else pf.w)[row, col] = rng.choice([np.nan, np.inf])
        expect = ~(np.isfinite(pf.mu).all(axis=1) & np.isfinite(pf.w).all(axis=1))
        before = pf.est[:, fpf.EF_REINIT].copy()
        got = [fpf._reinit_if_non_finite(pf.mu, pf.w, k, pf.rng, pf.c, pf.est) for k in range(4)]
        assert got == expect.tolist()
        assert (pf.est[:, fpf.EF_REINIT] - before == expect).all()
        assert np.isfinite(pf.mu).all() and np.isfinite(pf.w).all()
        assert ((pf.mu >= cfg.mu_min) & (pf.mu <= cfg.mu_max)).all()
        assert (pf.est[expect, fpf.EF_CONF] == 0.0).all()


# ------------------------------------------------------------------ flood


def test_flood_of_irrelevant_frames_every_cycle_still_sends():
    r = rel.flood(CFG, 1.0, rate_hz=4000.0, channel="test-flood")
    assert r["flood_rate_hz"] > 3000.0, r  # the sender kept up: a saturated 500 kbit/s bus
    assert r["sideslip_frames"] == r["cycles"] == 250 and r["send_failures"] == 0, r
    assert r["frames_seen_by_loop"] == 0, r  # can_filters kept all of it out of the loop


# ------------------------------------------------------------------ faults: SIGHUP, numba cache


def test_sighup_is_ignored_and_a_config_change_on_disk_waits_for_restart(tmp_path, monkeypatch):
    # A relative work directory (bench reliability --out br) once hung the bench: the service runs
    # in the checkout and could not find the config it was given.
    monkeypatch.chdir(tmp_path)
    r = rel.service_fault(Path("faults"), "sighup", "test-sighup")
    assert r["ready"] and r["alive_after_fault"] and r["returncode"] == 0, r["stderr"]
    assert "SIGHUP ignored: the config is read at start-up only" in r["stderr"]
    assert "stopped: cycles" in r["stderr"].strip().splitlines()[-1]


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["cache_missing", "cache_unwritable", "cache_env_unwritable"])
def test_missing_or_unwritable_numba_cache_dir_still_runs(tmp_path, fault):
    """A missing cache compiles every kernel from scratch (22-40 s here): marked slow.

    "unwritable" is a path below a regular file, which not even root can create (a chmod 555
    directory would not stop a root test run).
    """
    r = rel.service_fault(tmp_path, fault, f"test-{fault}", ready_timeout_s=540.0)
    assert r["ready"] and r["alive_after_fault"] and r["returncode"] == 0, r["stderr"]


# ------------------------------------------------------------------ soak


def _soak(frames, seconds: float) -> dict:
    """Replay one drive in a loop through decode → estimator → encode for ``seconds`` wall time."""
    rig = rel.FuzzRig(CHECKED, DBCS)
    t0 = frames[0].timestamp
    span = frames[-1].timestamp - t0 + 0.1
    rounds, rss_kb, step_us = 0, [], []
    t_end = time.perf_counter() + seconds
    while time.perf_counter() < t_end:
        base = rounds * span
        i = 0
        t_round = time.thread_time()
        n0 = rig.cycles
        while i < len(frames):
            while i < len(frames) and frames[i].timestamp - t0 + base < rig.t_s:
                m = frames[i]
                rig.feed(m.arbitration_id, m.data)
                i += 1
            rig.tick()
        rig.decoder.reset_checks()  # the drive starts over with its first counters
        step_us.append((time.thread_time() - t_round) / (rig.cycles - n0) * 1e6)
        rss_kb.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
        rounds += 1
    return {"rounds": rounds, "rss_kb": rss_kb, "step_us": step_us, "violations": rig.violations,
            "rejected": rig.rejected, "cycles": rig.cycles}


def _check_soak(res: dict) -> None:
    assert res["rounds"] >= 3 and res["violations"] == 0, res
    assert res["rejected"] == 0  # sealed drive: every frame passes its checks every round
    # Memory flat: the peak RSS after the first round grows by less than 2 MiB.
    assert res["rss_kb"][-1] - res["rss_kb"][0] < 2048, res["rss_kb"]
    # Timing flat: the last rounds are not slower than the first ones (medians, 1.5x for noise).
    k = max(1, res["rounds"] // 4)
    assert np.median(res["step_us"][-k:]) < 1.5 * np.median(res["step_us"][:k]), res["step_us"]


# Time per tick is the thread's CPU time, as the timing budget's: on this VM the host's speed can
# step for seconds in wall time (a run here went from 40 to 65 µs per tick after 7 rounds and
# stayed there, the same code run again was flat at 39 µs; a CI dry run of 2026-12-24 failed the
# five-minute soak on 45 → 79 µs, which passed alone right after). A growth this test is for
# shows in CPU time, and in the rerun as well.
@pytest.mark.flaky(reruns=1)
def test_soak_short(braking_frames):
    _check_soak(_soak(braking_frames, 8.0))


@pytest.mark.slow
@pytest.mark.soak
def test_soak_five_minutes(braking_frames):
    _check_soak(_soak(braking_frames, 300.0))
