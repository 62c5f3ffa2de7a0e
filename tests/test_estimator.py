"""Estimator core: validity handling, coasting, determinism and no per-step allocation."""

import dataclasses
import math
import tracemalloc
from pathlib import Path

import naive
import numba
import numpy as np
import pytest

from estimator_rt import conditioning as cond
from estimator_rt.config import load_config
from estimator_rt.estimator import Estimator, _axle_mu, _wheel_mu
from estimator_rt.filters import friction_pf as fpf
from estimator_rt.filters import sideslip_pf as spf
from estimator_rt.models import single_track
from estimator_rt.models.params import R_S, ROLL_GRADIENT, STEERING_RATIO, TRACK_R, WHEELBASE, vehicle_params
from estimator_rt.models.pitch import pitch_corrected_ax
from estimator_rt.models.roll import _ay_star, _roll_gain_measured
from estimator_rt.models.wheel_loads import _wheel_loads
from estimator_rt.outputs import N_OUT, Out, new_outputs
from estimator_rt.slots import N_SLOTS, InputState, Slot

ROOT = Path(__file__).resolve().parent.parent
# The inputs below are the steady state of eq. (3)'s single-track model, so the filter runs it
# (issue #8's peaked default is exercised on the simulator in test_limit_study).
_DEFAULT = load_config(ROOT / "config" / "default.yaml")
CFG = dataclasses.replace(_DEFAULT, sideslip=dataclasses.replace(_DEFAULT.sideslip, model="paper"))
PV = vehicle_params(CFG.vehicle)
#: Issue #8 item 5: roll and pitch from their body modes, a_x corrected for pitch.
ATTITUDE = dataclasses.replace(_DEFAULT, sideslip=dataclasses.replace(
    _DEFAULT.sideslip, attitude_model="dynamic", pitch_correction=True))
TIMEOUTS = np.full(N_SLOTS, 0.1)
ALL = np.ones(N_SLOTS, dtype=bool)
U, DELTA = 15.0, 0.03


def _steady():
    v = r = 0.0
    for _ in range(20000):
        v, r = single_track.euler_step(v, r, U, DELTA, 0.0, 0.0, 0.0, 1.0, 1.0, 0.002, PV)
    return v, r, single_track.derivatives(v, r, U, DELTA, 0.0, 0.0, 0.0, 1.0, 1.0, PV)[2]


V_SS, R_SS, AY_SS = _steady()


def _fill(state: InputState, t: float, k: int) -> None:
    """Steady cornering on the single-track model, frames at 10 ms (every 2nd–3rd tick)."""
    if k % 5 not in (0, 3):
        return
    s = state.value
    s[Slot.YAW_RATE] = R_SS
    s[Slot.ACCEL_X] = 0.0
    s[Slot.ACCEL_Y] = AY_SS
    s[Slot.STEERING_WHEEL_ANGLE] = DELTA * PV[11]
    s[Slot.REAR_WHEEL_ANGLE] = 0.0
    half = 0.5 * 1.616 * R_SS
    s[Slot.WHEEL_SPEED_FL:Slot.WHEEL_SPEED_FL + 4] = [U - half, U + half, U - half, U + half]
    s[Slot.BRAKE_TORQUE_FL:Slot.BRAKE_TORQUE_FL + 4] = 0.0
    s[Slot.DRIVE_TORQUE_FL:Slot.DRIVE_TORQUE_FL + 4] = [30.0, 30.0, 0.0, 0.0]
    s[Slot.REFERENCE_SPEED] = U
    state.t_rx_s[:] = t


def _run(est, n=1500, t0=0.0, mutate=None):
    state = InputState()
    out = np.zeros((n, N_OUT))
    for k in range(n):
        t = t0 + k * 0.004
        _fill(state, t, k)
        if mutate:
            mutate(state, t, k)
        out[k] = est.step(state, t)
    return out


def test_steady_cornering_outputs_are_complete_and_valid():
    est = Estimator(CFG, TIMEOUTS, ALL)
    out = _run(est)
    last = out[-1]
    assert np.all(np.isfinite(out[50:]))
    assert last[Out.SIDESLIP_VALID] == 1.0
    assert last[Out.INPUT_VALID] == 2**N_SLOTS - 1
    assert last[Out.V_X] == pytest.approx(U, abs=0.01)  # from the yaw-corrected wheels
    assert abs(np.mean(out[-250:, Out.BETA]) - math.atan2(V_SS, U)) < math.radians(0.1)
    assert last[Out.YAW_RATE] == pytest.approx(R_SS, abs=0.005)
    # No longitudinal slip: friction never excited, μ used is the fixed one.
    assert last[Out.FRICTION_VALID] == 0 and np.all(last[Out.MU_CONF_FL:Out.MU_CONF_RR + 1] == 0)
    assert last[Out.MU_FRONT_USED] == CFG.sideslip.fixed_mu == last[Out.MU_REAR_USED]


@pytest.mark.parametrize("cutoff_hz", [5.0, 10.0, 0.0])
def test_bound_force_is_eq4_with_its_own_lowpass(cutoff_hz):
    """The lower bound's F_x (issue #9) is eq. (4) like F_x, through friction.bound_force_cutoff_hz:
    at the wheel speeds' cut-off it is F_x bit for bit; faster, it follows a brake step sooner
    and settles on the same force."""
    cfg = dataclasses.replace(_DEFAULT, friction=dataclasses.replace(
        _DEFAULT.friction, bound_force_cutoff_hz=cutoff_hz))
    est = Estimator(cfg, TIMEOUTS, ALL)

    def brake(state, t, k):
        state.value[Slot.BRAKE_TORQUE_FL:Slot.BRAKE_TORQUE_FL + 4] = 1000.0 if k >= 500 else 0.0

    fx, fxb = [], []
    state = InputState()
    for k in range(800):
        t = k * 0.004
        _fill(state, t, k)
        brake(state, t, k)
        est.step(state, t)
        fx.append(est._st[cond.S_FX:cond.S_FX + 4].copy())
        fxb.append(est._st[cond.S_FXB:cond.S_FXB + 4].copy())
    fx, fxb = np.array(fx), np.array(fxb)
    if cutoff_hz == cfg.friction.wheel_speed_cutoff_hz:
        np.testing.assert_array_equal(fxb, fx)
        return
    settled = -1000.0 / PV[cond.R_S]
    np.testing.assert_allclose(fxb[-1], fx[-1], rtol=1e-3)
    np.testing.assert_allclose(fx[-1] - fx[499], settled, rtol=1e-3)  # the brake step alone
    k = 500 + 4  # 16 ms after the step: the 10 Hz low-pass is 1 − e^{−1} of the way, 5 Hz 40 %
    assert np.all(np.abs(fxb[k]) > np.abs(fx[k]) + 0.2 * abs(settled))


def _braked_with_one_wrong_sample(slot: Slot, value: float):
    """Steady cornering braked at 1000 N·m per wheel from tick 500, with ``slot`` = ``value`` in
    the frame of tick 600; returns the estimator and, per tick, F_x, the bound force and the
    plausibility force (4,) and front-left's lower bound."""
    est = Estimator(CFG, TIMEOUTS, ALL)
    state = InputState()
    fx, fxb, fxr, lower = [], [], [], []
    for k in range(700):
        t = k * 0.004
        _fill(state, t, k)
        state.value[Slot.BRAKE_TORQUE_FL:Slot.BRAKE_TORQUE_FL + 4] = 1000.0 if k >= 500 else 0.0
        if k == 600:
            state.value[slot] = value
        est.step(state, t)
        fx.append(est._st[cond.S_FX:cond.S_FX + 4].copy())
        fxb.append(est._st[cond.S_FXB:cond.S_FXB + 4].copy())
        fxr.append(est._st[cond.S_FXR:cond.S_FXR + 4].copy())
        lower.append(est.out[Out.MU_LOWER_FL])
    return est, np.array(fx), np.array(fxb), np.array(fxr), lower


def test_unfiltered_force_shows_one_wrong_sample_the_low_passes_spread():
    """The plausibility test's F_x (friction_pf, "Implausible forces") is eq. (4) on the torques as
    received: a brake step is in it at once and in full, and one brake-torque sample of 6000 N·m
    is a force far beyond any tyre's, where F_x and the bound force see a fraction of it. The
    wheel's measurement is then distrusted, its bound not lifted."""
    est, fx, fxb, fxr, lower = _braked_with_one_wrong_sample(Slot.BRAKE_TORQUE_FL, 6000.0)
    step = -1000.0 / PV[cond.R_S]
    np.testing.assert_allclose(fxr[500] - fxr[499], step, rtol=1e-9)  # in full, at the step
    assert abs(fx[500, 0] - fx[499, 0]) < 0.2 * abs(step)  # 12 %: one 4 ms step of the 5 Hz low-pass
    fz = est.friction.meas[0, fpf.M_FZ]
    assert abs(fxr[600, 0]) > 3 * fz  # μ > 3
    assert max(abs(fx[600, 0]), abs(fxb[600, 0])) < 0.4 * abs(fxr[600, 0])  # the low-passes: a part
    np.testing.assert_array_equal(est.friction.est[:, fpf.EF_IMPLAUSIBLE], [1, 0, 0, 0])
    assert lower[600] == 0.0 and max(lower[600:]) < max(lower[550:600]) + 0.005  # it settles on


def test_a_wheel_speed_sample_of_zero_is_a_force_no_tyre_transmits():
    """One WheelSpeedFL frame of 0 while braking: through the low-passes its ω̇ stays under the
    plausibility ceiling (it lifted μ_lo to 1.14 on μ = 1 in ``cornering_braking``); on the raw
    samples it is tens of kN, so the wheel is distrusted and its bound not lifted."""
    est, _fx, _fxb, fxr, lower = _braked_with_one_wrong_sample(Slot.WHEEL_SPEED_FL, 0.0)
    fz = est.friction.meas[0, fpf.M_FZ]
    assert abs(fxr[600, 0]) > 2 * fz
    np.testing.assert_array_equal(est.friction.est[:, fpf.EF_IMPLAUSIBLE], [1, 0, 0, 0])
    assert max(lower[600:]) < max(lower[550:600]) + 0.005


def test_bunched_wheel_speed_stamps_are_no_wheel_acceleration():
    """Two samples received 0.5 ms apart (the first one 9.5 ms late, as a stalled host delivers
    them) span a message cycle on the wheel: their force is the one of a 10 ms step."""
    ec = cond.estimator_constants(CFG)
    st = cond.new_state()
    st[cond.S_FZ] = 5000.0
    st[cond.S_WB] = st[cond.S_WB_PREV] = 19.5
    st[cond.S_WR_PREV], st[cond.S_WR] = 20.0, 19.0  # -100 m/s² over 10 ms: hard braking
    most = fpf._peak_force(5000.0, CFG.friction.mu_max, PV)
    for dt in (0.0005, CFG.friction.wheel_speed_period_s):
        st[cond.S_W_DT] = dt
        assert abs(cond._sample_force(0.0, 500.0, st, 0, ec, PV)) < most
    st[cond.S_WR] = 0.0
    assert abs(cond._sample_force(0.0, 500.0, st, 0, ec, PV)) > 2 * most


@pytest.mark.parametrize("slot, wrong", [(Slot.ACCEL_Y, -15.0), (Slot.YAW_RATE, 150.0 * math.pi / 180.0),
                                         (Slot.STEERING_WHEEL_ANGLE, math.radians(300.0)),
                                         (Slot.REAR_WHEEL_ANGLE, math.radians(10.0)), (Slot.ACCEL_X, 12.0)])
def test_a_sample_stepping_faster_than_the_car_can_is_invalid_not_used(slot, wrong):
    """One in-range sample far from its neighbours (conditioning._step_check): before, an a_y of
    −15 m/s² in a curve moved β̂ by up to 1.5° on the simulated drives and the output stayed
    valid. Now the slot is invalid while that sample is its newest, the sideslip output says so,
    and the estimate is the undisturbed one after it."""
    clean = _run(Estimator(CFG, TIMEOUTS, ALL), n=800)

    def glitch(state, t, k):
        if k == 600:
            state.value[slot] = wrong

    est = Estimator(CFG, TIMEOUTS, ALL)
    out = _run(est, n=800, mutate=glitch)
    bit = 1 << int(slot)
    bad = [k for k in range(800) if not int(out[k, Out.INPUT_VALID]) & bit]
    assert bad == [600, 601, 602]  # the sample's ticks, until the next one (k = 603)
    assert est._st[cond.S_STEP_FAULTS] == 1
    if slot != Slot.ACCEL_X:  # a_x is not an input of the sideslip output
        assert np.all(out[600:603, Out.SIDESLIP_VALID] == 0)
    assert np.all(out[603:, Out.SIDESLIP_VALID] == clean[603:, Out.SIDESLIP_VALID])
    assert np.abs(out[603:, Out.BETA] - clean[603:, Out.BETA]).max() < math.radians(0.02)


def test_two_samples_that_agree_are_a_level_not_a_fault():
    """A step to a new level the test refuses once: the sample after it agrees with it, so the
    level is taken (a level is never refused for good); before the level, nothing is refused."""
    est = Estimator(CFG, TIMEOUTS, ALL)

    def step(state, t, k):
        if k >= 600:
            state.value[Slot.ACCEL_Y] = AY_SS + 8.0

    out = _run(est, n=700, mutate=step)
    bit = 1 << int(Slot.ACCEL_Y)
    bad = [k for k in range(700) if not int(out[k, Out.INPUT_VALID]) & bit]
    assert bad == [600, 601, 602] and est._st[cond.S_STEP_FAULTS] == 1


def test_bunched_imu_stamps_are_no_step():
    """Two samples received 0.5 ms apart (the first one 9.5 ms late) span an IMU cycle: a change
    the car makes in 10 ms passes, one it cannot make does not."""
    ec = cond.estimator_constants(CFG)
    inp = cond.input_table(TIMEOUTS, ALL)
    st = cond.new_state()
    values = np.zeros(N_SLOTS)
    t_rx = np.zeros(N_SLOTS)
    valid = np.ones(N_SLOTS)
    j = cond.STEP_SLOTS.index(Slot.ACCEL_Y)
    jerk_10ms = cond.JERK_MAX_M_S3 * CFG.friction.imu_period_s
    samples = ((1.0, 3.0, True), (1.0005, 3.0 + 0.9 * jerk_10ms, True), (1.001, 3.0 + 2.5 * jerk_10ms, False))
    for t, ay, ok in samples:
        values[Slot.ACCEL_Y] = ay
        t_rx[:] = t
        valid[:] = 1.0
        cond._step_check(values, t_rx, inp, ec, st, valid, 0.0)
        assert (valid[Slot.ACCEL_Y] == 1.0) == ok and (st[cond.S_STEP_BAD + j] == 0.0) == ok


@pytest.mark.parametrize("sigma, quantum, n", [
    # the reference IMU's a_y: for a sensor 5× quieter than stated P = 0.0815, 0.0815^12 < 1e-12
    (0.0173, 0.001, 13),
    (0.0173, math.radians(0.005), cond.FROZEN_MIN_SAMPLES),  # its yaw rate: 7 by chance, 10 at least
    # Hyundai's 0.01 m/s² LAT_ACCEL: 5× quieter it would repeat with P = 0.82, so no test (a helper's
    # review: with the stated σ alone, n = 17 froze a quieter sensor dozens of times an hour)
    (0.0173, 0.01, 0),
    (0.0, 0.001, 0),  # no stated noise
    (0.0173, math.nan, 0),  # resolution unknown
])
def test_frozen_samples_follow_the_noise_over_the_resolution(sigma, quantum, n):
    assert cond._frozen_samples(sigma, quantum) == n


def test_an_imu_sample_repeated_exactly_is_a_frozen_sensor():
    """With the slots' resolutions given, a_y repeating one value exactly is invalid from its n-th
    sample (``EC_FROZEN_N``) and valid at the next different one; the hand-wheel angle, whose
    noise is below its resolution, may repeat for ever; without resolutions nothing is tested."""
    quanta = np.full(N_SLOTS, 0.001)
    quanta[Slot.YAW_RATE] = math.radians(0.005)
    quanta[Slot.STEERING_WHEEL_ANGLE] = math.radians(0.1)
    inp = cond.input_table(TIMEOUTS, ALL)
    j = cond.STEP_SLOTS.index(Slot.ACCEL_Y)
    for with_quanta in (True, False):
        ec = cond.estimator_constants(CFG, PV, quanta if with_quanta else None)
        st = cond.new_state()
        values, t_rx = np.zeros(N_SLOTS), np.zeros(N_SLOTS)
        ay_ok, wheel_ok = [], []
        for i in range(40):
            values[Slot.ACCEL_Y] = 2.0 if 10 <= i < 30 else 2.0 + 0.01 * (1 + i % 2)
            values[Slot.STEERING_WHEEL_ANGLE] = 0.1
            values[Slot.YAW_RATE] = values[Slot.ACCEL_X] = 0.01 * (i % 3)
            t_rx[:] = 1.0 + 0.01 * i
            valid = np.ones(N_SLOTS)
            cond._step_check(values, t_rx, inp, ec, st, valid, 0.0)
            ay_ok.append(valid[Slot.ACCEL_Y] == 1.0)
            wheel_ok.append(valid[Slot.STEERING_WHEEL_ANGLE] == 1.0)
            if i == 35:  # a repeated tick without a new sample changes nothing
                cond._step_check(values, t_rx, inp, ec, st, valid, 0.0)
        assert all(wheel_ok)
        if with_quanta:
            frozen = [i for i, ok in enumerate(ay_ok) if not ok]
            n = int(ec[cond.EC_FROZEN_N + j])
            assert n == 13 and frozen == list(range(10 + n - 1, 30))
            assert st[cond.S_FROZEN_FAULTS] == 1
        else:
            assert all(ay_ok) and st[cond.S_FROZEN_FAULTS] == 0
    assert st[cond.S_STEP_REPEAT + j] == 0


def _held_wheel(u_m_s, wheel_deg, r_deg_s, seconds=1.0, settled=True, valid_from=0.0, forwards=True):
    """Ticks of 4 ms at which ``_held_steering_check`` finds the hand wheel stuck, with the angle
    held (a new identical sample every 10 ms) at ``u_m_s`` and yaw rate ``r_deg_s``, the slot
    valid from ``valid_from`` s; ``settled``: the lagged kinematic yaw rate has settled before."""
    ec = cond.estimator_constants(CFG, PV, np.full(N_SLOTS, 0.001))
    st = cond.new_state()
    st[cond.S_U], st[cond.S_R], st[cond.S_R_SEEN], st[cond.S_MZ] = u_m_s, math.radians(r_deg_s), 1.0, 0.0
    st[cond.S_AY] = (1.0 if forwards else -1.0) * u_m_s * st[cond.S_R]  # a_y* = u r going forwards
    values = np.zeros(N_SLOTS)
    values[Slot.STEERING_WHEEL_ANGLE] = math.radians(wheel_deg)
    if settled:
        delta = values[Slot.STEERING_WHEEL_ANGLE] / PV[STEERING_RATIO]
        st[cond.S_STEER_R_REF] = u_m_s * delta / PV[WHEELBASE]
    j = cond.STEP_SLOTS.index(Slot.STEERING_WHEEL_ANGLE)
    bad = []
    for k in range(int(seconds / 0.004)):
        st[cond.S_STEP_REPEAT + j] = k * 4 // 10
        valid = np.ones(N_SLOTS)
        if k * 0.004 < valid_from:
            valid[Slot.STEERING_WHEEL_ANGLE] = 0.0
        cond._held_steering_check(values, ec, st, valid, 0.0, PV, 0.004)
        bad.append(valid[Slot.STEERING_WHEEL_ANGLE] == 0.0 and k * 0.004 >= valid_from)
    return bad, ec, st, values, valid


@pytest.mark.parametrize("r_deg_s, forwards, stuck", [(0.0, True, False), (-1.5, True, False),
                                                       (13.0, True, False), (16.0, True, True),
                                                       (-4.0, True, True), (-7.1, False, False)])
def test_a_held_hand_wheel_is_stuck_when_the_car_turns_by_more_or_against_it(r_deg_s, forwards, stuck):
    """At 20 m/s with the hand wheel held at 10° (road wheel 0.95°: 7.1 °/s kinematic): a yaw rate
    short of that (understeer, or none), or within 1.5 × 7.1 + 3 = 13.6 °/s, leaves it valid;
    16 °/s, or 4 °/s against it going forwards, makes it invalid after 0.3 s held + 0.1 s, and a
    new angle makes it valid again. Reversing (a_y* = −u r) turns the car against the wheel: valid
    (a helper's review)."""
    bad, ec, st, values, valid = _held_wheel(20.0, 10.0, r_deg_s, forwards=forwards)
    if not stuck:
        assert not any(bad)
        return
    first = bad.index(True)
    assert 0.4 <= first * 0.004 <= 0.45 and all(bad[first:]) and st[cond.S_STEER_FAULTS] == 1
    st[cond.S_STEP_REPEAT + cond.STEP_SLOTS.index(Slot.STEERING_WHEEL_ANGLE)] = 0  # the angle changed
    valid[:] = 1.0
    cond._held_steering_check(values, ec, st, valid, 0.0, PV, 0.004)
    assert valid[Slot.STEERING_WHEEL_ANGLE] == 1.0


def test_a_held_hand_wheel_starts_afresh_after_a_gap_or_from_rest():
    """A reviewing helper's cases: the hold and the yaw lag used to run on through an invalid slot
    (a late frame) or a stop, so the same angle afterwards read as held long since against a lag
    restarted at 0: a kinematic yaw rate alone, or pulling away at full lock, was 'stuck'. Now both
    start afresh with the car moving and the slot valid."""
    r_kin = math.degrees(20.0 * math.radians(10.0) / PV[STEERING_RATIO] / PV[WHEELBASE])
    assert not any(_held_wheel(20.0, 10.0, r_kin, settled=False, valid_from=0.5)[0])
    full_lock = math.degrees(3.0 * math.tan(math.radians(380.0) / PV[STEERING_RATIO]) / PV[WHEELBASE])
    assert not any(_held_wheel(3.0, 380.0, full_lock, settled=False)[0])


def test_fixed_mu_used_counts_only_the_mu_the_model_reads():
    """A μ-split front axle: FL confident at 0.4, FR's own bound far above it, so FR's wheel grip
    is the fixed μ while the axle μ is FL's 0.4 (a helper's review). The peaked model reads FR's
    wheel μ: flagged; the paper model reads only the axle μ: not."""
    est = np.zeros((4, fpf.N_EF))
    est[[0, 2, 3], fpf.EF_CONF] = 1.0
    est[:, fpf.EF_MU] = 0.4
    est[1, fpf.EF_LOWER] = 0.8
    q = np.zeros(spf.N_Q)
    q[spf.Q_FZ_FL:spf.Q_FZ_FL + 4] = 4000.0
    baseline = dataclasses.replace(_DEFAULT, sideslip=dataclasses.replace(_DEFAULT.sideslip, estimator="ukf"))
    for cfg, flagged in ((_DEFAULT, 1.0), (CFG, 0.0), (baseline, 0.0)):
        ec = cond.estimator_constants(cfg)
        out = new_outputs()
        _axle_mu(ec, PV, est, q, out)
        assert out[Out.FIXED_MU_USED] == flagged and out[Out.MU_FRONT_USED] == 0.4
    # Nothing confident: both particle filter models run on the fixed μ; a baseline reads no μ.
    est[:, fpf.EF_CONF] = 0.0
    for cfg, flagged in ((_DEFAULT, 1.0), (CFG, 1.0), (baseline, 0.0)):
        out = new_outputs()
        _axle_mu(cond.estimator_constants(cfg), PV, est, q, out)
        assert out[Out.FIXED_MU_USED] == flagged


@pytest.mark.parametrize("rate_deg_s, refused", [(2000.0, False), (2600.0, True)])
def test_a_hand_wheel_at_the_most_rate_passes_on_its_resolution(rate_deg_s, refused):
    """A steering ramp at STEERING_RATE_MAX_RAD_S, sampled every 10 ms in 0.1° steps (the DBC's
    resolution), passes; one 30 % faster does not (a helper's review found 2000 °/s refused on
    quantisation alone before the sensor's σ was in the allowance)."""
    ec = cond.estimator_constants(CFG)
    inp = cond.input_table(TIMEOUTS, ALL)
    st = cond.new_state()
    values, t_rx, valid = np.zeros(N_SLOTS), np.zeros(N_SLOTS), np.ones(N_SLOTS)
    seen = []
    for i in range(30):
        values[Slot.STEERING_WHEEL_ANGLE] = math.radians(round(rate_deg_s * 0.01 * i, 1))
        t_rx[:] = 1.0 + 0.01 * i
        valid[:] = 1.0
        cond._step_check(values, t_rx, inp, ec, st, valid, 0.0)
        seen.append(valid[Slot.STEERING_WHEEL_ANGLE] == 0.0)
    assert any(seen) == refused


def test_fixed_mu_used_says_when_the_grip_rests_on_the_configured_mu(tmp_path):
    """EST_Sideslip.FixedMuUsed used to be the config's mu_source only: 0 by default even while
    the filter ran on sideslip.fixed_mu because the friction filter claimed nothing."""
    from estimator_rt.offline import replay_file
    from estimator_rt.sim import simulate

    out = _run(Estimator(CFG, TIMEOUTS, ALL), n=300)  # cornering, no brakes: nothing claimed
    assert np.all(out[1:, Out.FIXED_MU_USED] == 1)
    sim = simulate("braking_mu_step_strong", _DEFAULT.vehicle, tmp_path, seed=3, noise=True)
    o = replay_file(sim.log_path, _DEFAULT).outputs
    conf = o[:, Out.MU_CONF_FL:Out.MU_CONF_FL + 4] >= _DEFAULT.sideslip.friction_confidence_min
    flag = o[:, Out.FIXED_MU_USED]
    assert set(np.unique(flag)) == {0.0, 1.0}
    assert np.all(flag[~conf.any(axis=1)] == 1)
    # 0 only where every μ the peaked model reads has an estimate behind it: each axle's (its own
    # confident wheels'), and each wheel's (its own, its axle neighbour's or, for a rear wheel,
    # the front wheel's on its side; estimator._wheel_mu), which the axles' already implies
    fl, fr, rl, rr = conf.T
    assert np.all(((fl | fr) & (rl | rr))[flag == 0])
    fixed = dataclasses.replace(_DEFAULT, sideslip=dataclasses.replace(_DEFAULT.sideslip, mu_source="fixed"))
    assert np.all(replay_file(sim.log_path, fixed).outputs[1:, Out.FIXED_MU_USED] == 1)


def test_free_wheels_correct_the_speed_at_full_rate_while_driving():
    """Front-wheel drive: the undriven rear wheels are as trustworthy as when coasting, so a low first
    sample is corrected at ``A_FAST``; with every wheel driven, wheels reading high (slip) may pull u
    up only at ``A_SLOW``."""
    from estimator_rt.models.longitudinal_speed import A_SLOW

    def low_start(state, t, k):
        if k < 5:
            state.value[Slot.WHEEL_SPEED_FL:Slot.WHEEL_SPEED_FL + 4] -= 0.4

    out = _run(Estimator(CFG, TIMEOUTS, ALL), n=100, mutate=low_start)
    assert out[75, Out.V_X] == pytest.approx(U, abs=0.05)  # 0.3 s; at A_SLOW 0.31 m/s would be left

    def all_driven_slipping(state, t, k):
        state.value[Slot.DRIVE_TORQUE_FL:Slot.DRIVE_TORQUE_FL + 4] = 30.0
        if k >= 500:
            state.value[Slot.WHEEL_SPEED_FL:Slot.WHEEL_SPEED_FL + 4] += 0.4

    out = _run(Estimator(CFG, TIMEOUTS, ALL), n=600, mutate=all_driven_slipping)
    rise = out[-1, Out.V_X] - out[499, Out.V_X]
    assert 0.0 < rise <= A_SLOW * 100 * 0.004 + 1e-9


def test_reference_speed_source_uses_the_esc_speed():
    cfg = dataclasses.replace(CFG, sideslip=dataclasses.replace(CFG.sideslip, speed_source="reference"))
    est = Estimator(cfg, TIMEOUTS, ALL)
    out = _run(est, n=100, mutate=lambda s, t, k: s.value.__setitem__(Slot.REFERENCE_SPEED, 14.5))
    assert out[-1, Out.V_X] == 14.5


def test_unmapped_rear_angle_is_a_default_not_an_invalid_input():
    mapped = ALL.copy()
    mapped[Slot.REAR_WHEEL_ANGLE] = False
    mapped[Slot.REFERENCE_SPEED] = False
    est = Estimator(CFG, TIMEOUTS, mapped)
    last = _run(est)[-1]
    bits = int(last[Out.INPUT_VALID])
    assert not bits & (1 << Slot.REAR_WHEEL_ANGLE) and bits & (1 << Slot.YAW_RATE)
    assert last[Out.SIDESLIP_VALID] == 1.0
    assert last[Out.V_X] == pytest.approx(U, abs=0.05)  # from the wheels now


def test_stale_and_nan_inputs_flag_invalid_and_coast():
    def mutate(state, t, k):
        if 600 <= k < 700:
            state.t_rx_s[Slot.YAW_RATE] = 0.0  # frozen: stale after its 0.1 s timeout
        if 800 <= k < 900:
            state.value[Slot.ACCEL_Y] = math.nan
        if 1000 <= k < 1100:
            state.value[Slot.STEERING_WHEEL_ANGLE] = 1e9  # out of range

    est = Estimator(CFG, TIMEOUTS, ALL)
    out = _run(est, n=1400, mutate=mutate)
    assert np.all(np.isfinite(out[50:, :Out.SIDESLIP_VALID]))
    for lo, slot in ((630, Slot.YAW_RATE), (800, Slot.ACCEL_Y), (1000, Slot.STEERING_WHEEL_ANGLE)):
        seg = out[lo:lo + 60]
        assert np.all(seg[:, Out.SIDESLIP_VALID] == 0)
        assert not np.any(seg[:, Out.INPUT_VALID].astype(int) & (1 << slot))
    assert out[-1, Out.SIDESLIP_VALID] == 1
    assert abs(out[-1, Out.BETA] - math.atan2(V_SS, U)) < math.radians(0.3)


def test_no_inputs_at_all_never_crashes():
    est = Estimator(CFG, TIMEOUTS, ALL)
    state = InputState()
    for k in range(100):
        out = est.step(state, k * 0.004)
    assert out[Out.INPUT_VALID] == 0 and out[Out.SIDESLIP_VALID] == 0


def test_garbage_inputs_never_crash():
    r = np.random.default_rng(0)
    est = Estimator(CFG, TIMEOUTS, ALL)
    state = InputState()
    choices = np.array([np.nan, np.inf, -np.inf, 1e12, -1e12, 0.0])
    t = 0.0
    for _ in range(3000):
        state.value[:] = r.uniform(-50, 50, N_SLOTS)
        bad = r.random(N_SLOTS) < 0.2
        state.value[bad] = r.choice(choices, bad.sum())
        state.t_rx_s[:] = t - r.uniform(0, 0.2, N_SLOTS)
        t += r.choice([0.004, 0.0, -0.01, 5.0, np.nan])
        out = est.step(state, t)
        assert out.shape == (N_OUT,)
    assert np.all(np.isfinite(out[[Out.MU_FL, Out.MU_CONF_FL, Out.SIDESLIP_VALID, Out.INPUT_VALID]]))


def test_dt_guard_uses_nominal_period():
    est = Estimator(CFG, TIMEOUTS, ALL)
    state = InputState()
    _fill(state, 0.0, 0)
    est.step(state, 0.0)
    est.step(state, 0.006)
    assert est._st[cond.S_DT] == pytest.approx(0.006)  # the actual step, not the period
    for t in (0.006, 0.001, 100.0, math.nan):  # repeat, backwards, a 100 s jump, no clock
        est.step(state, t)
        assert est._st[cond.S_DT] == CFG.loop.period_s


def test_default_peaked_filter_flags_bad_inputs_and_recovers():
    def mutate(state, t, k):
        if 600 <= k < 700:
            state.value[Slot.ACCEL_Y] = math.nan
        if 800 <= k < 900:
            state.value[Slot.ACCEL_X] = math.nan  # the wheel loads of the peaked tyre

    out = _run(Estimator(_DEFAULT, TIMEOUTS, ALL), n=1200, mutate=mutate)
    assert np.all(np.isfinite(out[50:, :Out.SIDESLIP_VALID]))
    assert np.all(out[600:660, Out.SIDESLIP_VALID] == 0)
    assert out[-1, Out.SIDESLIP_VALID] == 1
    # The inputs are eq. (3)'s steady state; the peaked tyre is stiffer at this small slip, so
    # it settles at a smaller |β|, but on the same side and within a degree.
    assert np.sign(out[-1, Out.BETA]) == np.sign(V_SS)
    assert abs(out[-1, Out.BETA] - math.atan2(V_SS, U)) < math.radians(1.0)


@pytest.mark.parametrize("cfg", [CFG, _DEFAULT, ATTITUDE], ids=["paper", "default", "attitude"])
def test_replay_is_bit_identical_and_reset_restarts(cfg):
    a, b = Estimator(cfg, TIMEOUTS, ALL), Estimator(cfg, TIMEOUTS, ALL)
    oa, ob = _run(a, n=600), _run(b, n=600)
    np.testing.assert_array_equal(oa, ob)
    a.reset()
    np.testing.assert_array_equal(_run(a, n=600), oa)


@pytest.mark.parametrize("attitude, pitch", [("gradient", False), ("gradient", True), ("dynamic", True)])
def test_roll_and_pitch_corrections_reach_the_filter_inputs(attitude, pitch):
    """Held a_x, a_y: a_y* of eq. (6) and the wheel loads from a_x* (the steady states agree)."""
    cfg = dataclasses.replace(_DEFAULT, sideslip=dataclasses.replace(
        _DEFAULT.sideslip, attitude_model=attitude, pitch_correction=pitch))
    est = Estimator(cfg, TIMEOUTS, ALL)

    def braking(state, t, k):
        state.value[Slot.ACCEL_X] = -5.0

    _run(est, n=1500, mutate=braking)
    phi = _roll_gain_measured(PV) * AY_SS if attitude == "dynamic" else PV[ROLL_GRADIENT] * AY_SS
    assert est.sideslip.q[spf.Q_AY] == pytest.approx(_ay_star(AY_SS, phi, PV), rel=1e-9)
    a_x = pitch_corrected_ax(-5.0, PV) if pitch else -5.0
    expected = np.zeros(4)
    _wheel_loads(a_x, AY_SS, PV, expected)
    np.testing.assert_allclose(est._st[cond.S_FZ:cond.S_FZ + 4], expected, rtol=1e-9)
    if pitch:
        assert a_x > -5.0  # the dived sensor over-reads the deceleration


def _traced_peak(fn, n_steps=2000):
    """(growth, transient peak) [bytes] of ``n_steps`` calls, after a first pass that creates
    the loop's own objects."""
    tracemalloc.start()
    try:
        for n in (10, n_steps):
            if n == n_steps:
                base, _ = tracemalloc.get_traced_memory()
                tracemalloc.reset_peak()
            for _ in range(n):
                fn()
        current, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return current - base, peak - base


@pytest.mark.skipif(numba.config.DISABLE_JIT, reason="interpreted kernels allocate Python floats")
@pytest.mark.parametrize("cfg", [CFG, _DEFAULT, ATTITUDE], ids=["paper", "default", "attitude"])
def test_step_allocates_nothing(cfg):
    est = Estimator(cfg, TIMEOUTS, ALL)
    _run(est, n=200)  # compile and warm up
    state = InputState()
    _fill(state, 0.8, 0)
    clock = [0.8]

    def one_step():
        clock[0] += 0.004
        state.t_rx_s[:] = clock[0]
        assert est.step(state, clock[0]) is est.out

    # Kernels: numba's allocator counts one record per array argument it wraps on a call
    # (the 7 kernels of a step take 11 + 5 + 10 + 8 + 5 + 14 + 6 = 59 arrays: the axles' lateral
    # forces 5, the axle bound's 8 and _fill_outputs' 6 with the axle bounds; the sideslip step's 14
    # include its normals buffer, pointer and draw scratch and the float32 tyre scratch); any array
    # created inside a kernel would add to that.
    from numba.core.runtime import _nrt_python, rtsys

    _nrt_python.memsys_enable_stats()
    try:
        one_step()
        before = rtsys.get_allocation_stats().alloc
        for _ in range(500):
            one_step()
        assert rtsys.get_allocation_stats().alloc - before == 500 * 59
    finally:
        _nrt_python.memsys_disable_stats()
    # Python side: no growth, and no transient beyond what numba's dispatcher needs to call the
    # widest kernel (its argument handling, ~600–700 bytes for 12 arguments) — an array the size of
    # the outputs vector (~260 bytes) on top of it would show.
    growth, peak = _traced_peak(one_step)
    ss, fr = est.sideslip, est.friction
    _, ref_cond = _traced_peak(lambda: cond._condition(
        state.value, state.t_rx_s, clock[0], est._inp, est.params, est._ec, est._st, est._valid,
        ss.q, ss.est, fr.meas, est.out))
    # The sideslip step's kernel takes 14 arrays (with its normals buffer): the widest call now.
    _, ref_ss = _traced_peak(ss.step_q)
    ref_peak = max(ref_cond, ref_ss)
    assert growth < 64
    assert peak <= ref_peak + 64


def _run_skipping(cfg, frames, skip_prob, seed):
    """Offline ticks, some skipped in bursts as the live loop skips missed deadlines: every frame is
    decoded, the estimator steps only on the ticks kept. Returns {tick: outputs}."""
    from estimator_rt.io.codec import InputDecoder

    decoder = InputDecoder(cfg)
    est = Estimator(cfg, decoder.timeouts_s, decoder.mapped)
    state = InputState()
    rng = np.random.default_rng(seed)
    period, t_first = cfg.loop.period_s, frames[0].timestamp
    out, i, k, skip_left = {}, 0, 0, 0
    while i < len(frames):
        t_tick = t_first + k * period
        while i < len(frames) and frames[i].timestamp <= t_tick:
            m = frames[i]
            decoder.decode(m.arbitration_id, m.data, m.timestamp, state, m.is_extended_id)
            i += 1
        if skip_left > 0:
            skip_left -= 1
        elif rng.random() < skip_prob / 3:
            skip_left = int(rng.integers(1, 6))  # bursts of 1-5 missed ticks, 3 on average
        else:
            out[k] = est.step(state, t_tick).copy()
        k += 1
    return out


def test_missed_ticks_neither_claim_friction_nor_move_beta(tmp_path):
    """A loop that misses ticks (VM stalls, the emulated guest of the vcan tests) estimates what one
    that misses none does: no friction claim appears on the dry road, β̂ stays within twice what
    a change of the filters' seeds moves it (0.05° rms, 0.3° max on this drive; with 5 % of the
    ticks missed 0.052° rms, 0.27° max for both seeds, 2026-12-24). Before the friction
    gate asked for a force 2σ above its noise, 5 % missed ticks on ``sine_steer`` at 4 m/s opened
    it on noise: μ ≈ 0.12 claimed on the front axle, β̂ 1.3° off for 0.4 s."""
    from estimator_rt.offline import read_log
    from estimator_rt.sim.simulate import simulate

    cfg = _DEFAULT
    sim = simulate("sine_steer", cfg.vehicle, tmp_path, seed=0, noise=True)
    frames = [m for m in read_log(sim.log_path) if m.timestamp <= 12.0]
    ref = _run_skipping(cfg, frames, 0.0, 0)
    for seed in (1, 2):
        live = _run_skipping(cfg, frames, 0.05, seed)
        assert len(live) < 0.97 * len(ref)
        ticks = [k for k in live if live[k][Out.SIDESLIP_VALID] == 1 and ref[k][Out.SIDESLIP_VALID] == 1]
        err = np.degrees([live[k][Out.BETA] - ref[k][Out.BETA] for k in ticks])
        assert len(ticks) > 0.9 * len(live)
        assert np.sqrt(np.mean(err ** 2)) < 0.1 and np.abs(err).max() < 0.5, (seed, err.std(), err.max())
        states = np.array([live[k][Out.MU_STATE_FL:Out.MU_STATE_RR + 1] for k in live])
        assert not (states == 2).any(), f"seed {seed}: a friction claim on the dry road"


def test_a_rear_wheel_takes_the_road_of_the_front_wheel_ahead_of_it():
    """μ-split braking, left wheels low: the front-left is confident at 0.25, the rear-left is not
    (its tyre carries the lateral force that holds the yaw moment, so its gate stays closed). It runs
    in the front-left's track and takes that μ̂, although the rear axle's average use (the high
    side's braking) is far above it; the right wheels, with nothing confident on their side, take
    the fixed μ. No floor (a_y invalid), so the rule itself is seen."""
    ec = cond.estimator_constants(_DEFAULT)
    mu_fixed = _DEFAULT.sideslip.fixed_mu
    fr_est = np.zeros((4, fpf.N_EF))
    fr_est[0, fpf.EF_CONF], fr_est[0, fpf.EF_MU] = 1.0, 0.25
    fr_est[:, fpf.EF_LOWER] = (0.2, 0.6, 0.15, 0.6)
    q = np.zeros(spf.N_Q)
    q[spf.Q_FZ_FL:spf.Q_FZ_FL + 4] = (5000.0, 5000.0, 3500.0, 3500.0)
    q[spf.Q_FX_FL:spf.Q_FX_FL + 4] = (-2500.0, -2500.0, -1700.0, -1700.0)  # the axles' F_x split by load
    _axle_mu(ec, PV, fr_est, q, new_outputs())
    assert list(q[spf.Q_MU_FL:spf.Q_MU_FL + 4]) == [0.25, mu_fixed, 0.25, mu_fixed]
    # The rear-left's own bound beyond the track's μ̂ + margin disproves it: then its axle decides.
    fr_est[2, fpf.EF_LOWER] = 0.25 + ec[cond.EC_MU_SPLIT_MARGIN] + 0.01
    _axle_mu(ec, PV, fr_est, q, new_outputs())
    assert q[spf.Q_MU_FL + 2] == mu_fixed
    # A front wheel has no track: with the rear-left confident instead, the front-left is on the fixed μ.
    fr_est[0, fpf.EF_CONF], fr_est[2, fpf.EF_CONF], fr_est[2, fpf.EF_MU] = 0.0, 1.0, 0.25
    _axle_mu(ec, PV, fr_est, q, new_outputs())
    assert list(q[spf.Q_MU_FL:spf.Q_MU_FL + 4]) == [mu_fixed, mu_fixed, 0.25, mu_fixed]


def _floor_cfg(**changes):
    """The peaked default with a fixed μ far below what the steady cornering of ``_fill`` needs."""
    return dataclasses.replace(_DEFAULT, sideslip=dataclasses.replace(
        _DEFAULT.sideslip, mu_source="fixed", fixed_mu=0.1, **changes))


def test_mu_floor_lifts_a_too_low_mu_to_what_the_measured_forces_need():
    cfg = _floor_cfg()
    est = Estimator(cfg, TIMEOUTS, ALL)
    out = _run(est, n=600)
    want = naive.sideslip_mu_used((0.1, 0.1), cfg.sideslip.mu_floor_margin, est.sideslip.q, PV)
    assert want[0] > 0.2 and want[1] > 0.2  # the case exercises the floor
    assert out[-1, Out.MU_FRONT_USED] == pytest.approx(want[0], rel=1e-12)
    assert out[-1, Out.MU_REAR_USED] == pytest.approx(want[1], rel=1e-12)
    assert est.sideslip.q[spf.Q_MU1] == out[-1, Out.MU_FRONT_USED]
    assert est.sideslip.q[spf.Q_MU2] == out[-1, Out.MU_REAR_USED]
    # Per wheel (the peaked grip): no wheel is confident, so both of an axle scale together.
    q, m = est.sideslip.q, cfg.sideslip.mu_floor_margin
    for axle, fy in enumerate(naive.sideslip_axle_fy(q, PV)):
        ks = (2 * axle, 2 * axle + 1)
        s = naive.wheel_mu_scale(fy, [q[spf.Q_FZ_FL + k] for k in ks], [q[spf.Q_FX_FL + k] for k in ks],
                                 (0.1, 0.1), (True, True), PV)
        for k in ks:
            assert q[spf.Q_MU_FL + k] == pytest.approx(0.1 * max(m * s, 1.0), rel=1e-9)


def test_invalid_a_y_gives_no_floor():
    est = Estimator(_floor_cfg(), TIMEOUTS, ALL)

    def bad_ay(state, t, k):
        if k >= 400:
            state.value[Slot.ACCEL_Y] = math.nan

    out = _run(est, n=600, mutate=bad_ay)
    assert out[399, Out.MU_FRONT_USED] > 0.2
    assert np.all(out[400:, Out.MU_FRONT_USED] == 0.1) and np.all(out[400:, Out.MU_REAR_USED] == 0.1)


@pytest.mark.parametrize("changes", [{"mu_floor_margin": 0.0}, {"model": "paper"}])
def test_no_floor_when_off_or_for_the_paper_model(changes):
    est = Estimator(_floor_cfg(**changes), TIMEOUTS, ALL)
    out = _run(est, n=600)
    assert np.all(out[:, Out.MU_FRONT_USED] == 0.1) and np.all(out[:, Out.MU_REAR_USED] == 0.1)


def _brake_right(state, t, k):
    """Right wheels braked (front 600 N·m, rear 300 N·m), left ones free: a right-yawing moment."""
    state.value[Slot.BRAKE_TORQUE_FL:Slot.BRAKE_TORQUE_FL + 4] = [0.0, 600.0, 0.0, 300.0]


def _track_moment_expected(est, deadband):
    st = est._st
    m = naive.track_yaw_moment(st[cond.S_FX:cond.S_FX + 4], st[cond.S_DELTA1], st[cond.S_DELTA2], PV)
    return math.copysign(max(abs(m) - deadband, 0.0), m)


def test_left_right_brake_forces_give_the_sideslip_filter_a_right_yawing_moment():
    est = Estimator(_DEFAULT, TIMEOUTS, ALL)
    _run(est, n=300, mutate=_brake_right)
    mz = est.sideslip.q[spf.Q_MZ]
    deadband = _DEFAULT.sideslip.track_moment_deadband_n_m
    assert mz == pytest.approx(_track_moment_expected(est, deadband), rel=1e-12)
    # F_x ≈ −T_b / r_s on the right (rolling resistance differs by 2 % with the cornering loads):
    # −((t/2)(600 + 300)/r_s − dead band), right-yawing.
    assert mz == pytest.approx(-(0.5 * 1.616 * 900.0 / PV[R_S] - deadband), rel=0.03)


def test_an_axle_with_an_unknown_wheel_force_adds_no_moment():
    est = Estimator(_DEFAULT, TIMEOUTS, ALL)

    def fl_speed_lost(state, t, k):
        _brake_right(state, t, k)
        state.value[Slot.WHEEL_SPEED_FL] = math.nan

    _run(est, n=300, mutate=fl_speed_lost)
    assert math.isnan(est._st[cond.S_FX])
    deadband = _DEFAULT.sideslip.track_moment_deadband_n_m
    rear_only = -0.5 * PV[TRACK_R] * (est._st[cond.S_FX + 3] - est._st[cond.S_FX + 2])
    assert est.sideslip.q[spf.Q_MZ] == pytest.approx(-(abs(rear_only) - deadband), rel=1e-12)


@pytest.mark.parametrize("changes, want", [({"model": "paper"}, 0.0),
                                           ({"track_moment_deadband_n_m": 1e5}, 0.0),
                                           ({"track_moment_deadband_n_m": 0.0}, None)])
def test_track_moment_dead_band_and_paper_model(changes, want):
    cfg = dataclasses.replace(_DEFAULT, sideslip=dataclasses.replace(_DEFAULT.sideslip, **changes))
    est = Estimator(cfg, TIMEOUTS, ALL)
    _run(est, n=300, mutate=_brake_right)
    if want is None:
        want = _track_moment_expected(est, 0.0)
        assert want < -1000.0
    assert est.sideslip.q[spf.Q_MZ] == pytest.approx(want, rel=1e-12, abs=0.0)


def test_wheel_mu_tells_a_mu_split_from_a_uniform_road():
    mu_fixed, margin, fz = 1.0, 0.1, 4000.0
    no_track = (False, 0.8)

    def wheel_mu(conf, mu_hat, mu_lo, fx, conf_other, mu_other, track=no_track):
        return _wheel_mu(conf, mu_hat, mu_lo, fx, fz, *track, conf_other, mu_other, mu_fixed, margin)

    # Uniform road: the neighbour's μ̂ 0.5 holds for a wheel whose evidence stays below it.
    assert wheel_mu(False, 0.3, 0.4, -0.5 * fz, True, 0.5) == 0.5
    # μ-split: this wheel's μ_lo or |F_x| / F_z beyond 0.5 + margin disproves the neighbour's road.
    assert wheel_mu(False, 0.3, 0.7, 0.0, True, 0.5) == mu_fixed
    assert wheel_mu(False, 0.3, 0.0, -0.8 * fz, True, 0.5) == mu_fixed
    # Own μ̂ when confident; the fixed μ with no confident neighbour.
    assert wheel_mu(True, 0.3, 0.7, -0.8 * fz, True, 0.5, (True, 0.2)) == 0.3
    assert wheel_mu(False, 0.3, 0.0, 0.0, False, 0.5) == mu_fixed
    # A rear wheel in a confident front wheel's track takes that road before its axle neighbour's,
    # even where the axle's use (the high side's braking) exceeds it: only its own μ_lo disproves
    # it, and then the axle neighbour's test decides.
    assert wheel_mu(False, 0.3, 0.2, -0.6 * fz, False, 0.5, (True, 0.25)) == 0.25
    assert wheel_mu(False, 0.3, 0.2, -0.6 * fz, True, 1.0, (True, 0.25)) == 0.25
    assert wheel_mu(False, 0.3, 0.4, 0.0, True, 0.5, (True, 0.25)) == 0.5
    assert wheel_mu(False, 0.3, 0.4, 0.0, False, 0.5, (True, 0.25)) == mu_fixed
    # Bad inputs: an unknown bound or an unloaded wheel gives no evidence, no crash.
    assert wheel_mu(False, 0.3, math.nan, 0.0, True, 0.5) == 0.5
    assert wheel_mu(False, 0.3, math.nan, 0.0, False, 0.5, (True, 0.25)) == 0.25
    assert _wheel_mu(False, 0.3, 0.0, -3000.0, 0.0, False, 0.8, True, 0.5, mu_fixed, margin) == 0.5
    assert _wheel_mu(False, 0.3, 0.0, -3000.0, math.nan, False, 0.8, True, 0.5, mu_fixed, margin) == 0.5
    for conf in (False, True):
        for conf_other in (False, True):
            for mu_lo in (math.nan, 0.0, 0.55, 0.65, 1.2):
                for fx in (0.0, -1000.0, -2500.0, 3000.0):
                    for mu_other in (0.2, 0.5, 1.0):
                        for track in ((False, 0.5), (True, 0.3), (True, 0.5), (True, 1.0)):
                            args = (conf, 0.3, mu_lo, fx, fz, *track, conf_other, mu_other, mu_fixed, margin)
                            assert _wheel_mu(*args) == naive.wheel_mu(*args)


def test_mu_floor_takes_the_track_moment_into_the_axle_split():
    """μ-split braking: the axles' lateral forces hold the brakes' yaw moment, F_y1 = (m a_y* a2 −
    M_x)/l, F_y2 = (m a_y* a1 + M_x)/l, and the floor asks μ to carry them."""
    cfg = _floor_cfg()
    est = Estimator(cfg, TIMEOUTS, ALL)
    out = _run(est, n=600, mutate=_brake_right)
    q = est.sideslip.q
    assert q[spf.Q_MZ] < -1000.0
    want = naive.sideslip_mu_used((0.1, 0.1), cfg.sideslip.mu_floor_margin, q, PV)
    without = q.copy()
    without[spf.Q_MZ] = 0.0
    assert want[0] > naive.sideslip_mu_used((0.1, 0.1), cfg.sideslip.mu_floor_margin, without, PV)[0]
    assert out[-1, Out.MU_FRONT_USED] == pytest.approx(want[0], rel=1e-12)
    assert out[-1, Out.MU_REAR_USED] == pytest.approx(want[1], rel=1e-12)


@pytest.mark.parametrize("prefix, size", [("S_", cond.N_ST), ("EC_", cond.N_EC)])
def test_state_and_constant_layouts_do_not_overlap(prefix, size):
    """Each ``S_*`` / ``EC_*`` index owns as many entries as its comment's "(k)" says (1 without a
    count or without a comment):
    numba does not check bounds, so an entry written past the end of ``st`` corrupted memory
    (it happened while the frozen-sensor state was added)."""
    import inspect
    import re

    owned = {}
    for line in inspect.getsource(cond).splitlines():
        m = re.match(rf"^({prefix}[A-Z0-9_]+) = (\d+)(?:\s+#: (?:\[[^\]]*\] )?(?:\((\d+)\))?)?", line)
        if m:
            owned[m.group(1)] = (int(m.group(2)), int(m.group(3) or 1))
    assert len(owned) > 20
    seen = {}
    for name, (start, n) in owned.items():
        for i in range(start, start + n):
            assert i < size, f"{name} reaches {i}, past the layout's size {size}"
            assert i not in seen, f"{name} and {seen[i]} share entry {i}"
            seen[i] = name
