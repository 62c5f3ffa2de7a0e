"""The axle lower bound from the combined force (filters.axle_bound) against its twin and its derivation."""

import dataclasses
import math
from pathlib import Path

import naive
import numpy as np
import pytest

from estimator_rt.config import Config, FrictionConfig, VehicleConfig, load_config
from estimator_rt.filters import axle_bound as A
from estimator_rt.filters import friction_pf as F
from estimator_rt.filters import sideslip_pf as S
from estimator_rt.models import params as P
from estimator_rt.models.mu_floor import _axle_lateral_force

ROOT = Path(__file__).resolve().parents[1]
PV = P.vehicle_params(VehicleConfig())
FC = F.tuning_vector(FrictionConfig())
AC = A.tuning_vector(FrictionConfig(), Config().sideslip.prefilter_cutoff_hz)


def _inputs(rng, a_y=None, ay_ok=True, r_ok=True, ok=(1, 1, 1, 1)):
    q = np.zeros(S.N_Q)
    q[S.Q_AY] = rng.uniform(-9.0, 9.0) if a_y is None else a_y
    q[S.Q_R] = rng.uniform(-0.6, 0.6)
    q[S.Q_MZ] = rng.uniform(-800.0, 800.0)
    q[S.Q_DELTA1] = rng.uniform(-0.15, 0.15)
    q[S.Q_DELTA2] = rng.uniform(-0.02, 0.02)
    q[S.Q_AY_OK] = float(ay_ok)
    q[S.Q_R_OK] = float(r_ok)
    meas = np.zeros((4, F.N_M))
    meas[:, F.M_FX] = rng.uniform(-4000.0, 2000.0, 4)
    meas[:, F.M_FX_BOUND] = meas[:, F.M_FX] + rng.normal(0.0, 100.0, 4)
    meas[:, F.M_SLIP] = rng.uniform(-0.2, 0.05, 4)
    meas[:, F.M_FZ] = rng.uniform(2500.0, 7500.0, 4)
    meas[:, F.M_SPEED] = rng.uniform(3.0, 30.0, 4)
    meas[:, F.M_OK] = ok
    return q, meas


def _settled():
    """A state whose r has been valid long enough for ṙ to be trusted."""
    ab = A.new_state()
    ab[A.AB_R_AGE] = 1.0
    return ab


def _step(ac, q, meas, dt, ab, fr_est=None):
    bound = np.zeros(2)
    fr_est = np.zeros((4, F.N_EF)) if fr_est is None else fr_est
    A._axle_lateral_step(ac, PV, q, meas, q[S.Q_MZ], dt, ab)
    A._axle_bound_step(ac, FC, PV, q, meas, fr_est, dt, ab, bound)
    return bound


def _sample(axle, fx, fz, a_y, mz, delta, lateral, ac):
    fy = _axle_lateral_force(axle, a_y, mz, fx, delta, PV) if lateral else math.nan
    return A._sample(axle, fx, fz, fy, delta, ac, PV)


@pytest.mark.parametrize("cutoff", [0.0, 5.0])
def test_kernel_matches_twin_over_a_drive(cutoff):
    # Random steps with every branch: a_y or r invalid, a wheel invalid, zero load, NaN force, the
    # slip test dropping a held bound; state carried over 400 steps in both.
    ac = AC.copy()
    ac[A.AC_RDOT_CUTOFF] = cutoff
    ac[A.AC_SIGMA_RDOT] = A.yaw_accel_sigma(0.0173, 0.01, 10.0, cutoff)
    ac[A.AC_SETTLE] = 0.012  # three steps: both the settling and the settled branches come up
    rng = np.random.default_rng(3)
    ab, ab_twin = A.new_state(), A.new_state()
    held_dropped = 0
    r = 0.0
    for i in range(400):
        q, meas = _inputs(rng, ay_ok=rng.random() > 0.1, r_ok=rng.random() > 0.1,
                          ok=(rng.random() > 0.05, 1, 1, rng.random() > 0.05))
        r += rng.normal(0.0, 0.02) + (1.0 if i % 61 == 13 else 0.0)  # ṙ ~ 5 rad/s², now and then a fault
        q[S.Q_R] = r
        if i % 97 == 5:
            meas[1, F.M_FZ] = 0.0
            meas[0, F.M_FZ] = 0.0
        if i % 89 == 7:
            meas[2, F.M_FX_BOUND] = math.nan
        if i % 83 == 11:
            q[S.Q_MZ] = math.nan  # a wheel force unknown: no M_x
        fr_est = np.zeros((4, F.N_EF))
        fr_est[:, F.EF_OPEN] = rng.random(4) > 0.7
        if i % 71 in (3, 4):  # a wheel's force implausible this step, then still distrusted
            fr_est[i % 4, F.EF_DISTRUST] = FC[F.F_IMPLAUSIBLE_HOLD] - 0.004 * (i % 71 - 3)
        before = ab[A.AB_HELD:A.AB_HELD + 2].copy()
        got = _step(ac, q, meas, 0.004, ab, fr_est)
        fy, m_ay, ab_twin = naive.axle_lateral_step(ac, PV, q, meas, q[S.Q_MZ], 0.004, ab_twin)
        want, ab_twin = naive.axle_bound_step(ac, FC, PV, q, meas, fr_est, 0.004, ab_twin)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(meas[:, F.M_AY], m_ay, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ab, ab_twin, rtol=1e-12, atol=1e-12)
        held_dropped += int(np.any((before > 0.05) & (got < 0.5 * before)))
    assert held_dropped > 0  # the held value was disproved at least once
    assert ab[A.AB_R_IMPLAUSIBLE] >= 5 if cutoff > 0 else ab[A.AB_R_IMPLAUSIBLE] == 0  # no ṙ, no ṙ test


def test_noise_free_bound_is_the_force_over_the_load():
    # σ = 0: b = |F_axle| / F_z,axle exactly; pure cornering at δ = 0 with no moment gives the
    # steady-state share m a_y a2 / l of the front axle.
    ac = np.zeros(A.N_AC)
    ac[A.AC_K], ac[A.AC_DECAY] = 2.0, 1.0
    fx, fz, a_y = -1500.0, 10000.0, 7.0
    fy = PV[P.MASS] * a_y * PV[P.A2] / PV[P.WHEELBASE]

    def b(axle, fx, mz):
        return _sample(axle, fx, fz, a_y, mz, 0.0, True, ac)

    assert b(0, fx, 0.0) == pytest.approx(math.hypot(fx, fy) / fz, rel=1e-14)
    fy_rear = PV[P.MASS] * a_y * PV[P.A1] / PV[P.WHEELBASE]
    assert b(1, 0.0, 0.0) == pytest.approx(fy_rear / fz, rel=1e-14)
    # The moment the lateral forces hold moves force between the axles, as eq. (1b) says.
    assert b(0, 0.0, 500.0) < b(0, 0.0, 0.0)
    assert b(1, 0.0, 500.0) > b(1, 0.0, 0.0)


def test_without_a_y_only_the_longitudinal_part():
    fx, fz = -6000.0, 10000.0
    want = (abs(fx) - AC[A.AC_K] * math.sqrt(2.0) * AC[A.AC_SIGMA_F]) / fz
    assert _sample(0, fx, fz, 8.0, 0.0, 0.05, False, AC) == pytest.approx(want, rel=1e-14)
    rng = np.random.default_rng(0)
    q, meas = _inputs(rng, a_y=9.0, ay_ok=False)
    meas[:, F.M_FX_BOUND] = fx / 2
    meas[:, F.M_FZ] = fz / 2
    assert _step(AC, q, meas, 0.004, _settled()) == pytest.approx([want, want], rel=1e-14)
    # With the ṙ term on, an invalid r takes the lateral part away too; a valid one gives it back.
    q[S.Q_AY_OK], q[S.Q_R_OK] = 1.0, 0.0
    assert _step(AC, q, meas, 0.004, _settled()) == pytest.approx([want, want], rel=1e-14)
    q[S.Q_R_OK] = 1.0
    assert np.all(_step(AC, q, meas, 0.004, _settled()) > want + 0.3)


def test_sigma_grows_with_the_noise_and_holds_no_bound_for_small_forces():
    quiet = dataclasses.replace(FrictionConfig(), lateral_accel_noise_m_s2=0.0, yaw_rate_noise_rad_s=0.0)
    loud = dataclasses.replace(FrictionConfig(), lateral_accel_noise_m_s2=0.5, yaw_rate_noise_rad_s=0.1)
    ac_q, ac_l = A.tuning_vector(quiet, 10.0), A.tuning_vector(loud, 10.0)
    b_q = _sample(0, -800.0, 10000.0, 6.0, 0.0, 0.02, True, ac_q)
    b_l = _sample(0, -800.0, 10000.0, 6.0, 0.0, 0.02, True, ac_l)
    assert 0.0 < b_l < b_q
    # A force within k σ of zero bounds nothing (no lateral part: σ = √2 σ_F = 566 N).
    assert _sample(0, 1100.0, 10000.0, 0.0, 0.0, 0.0, False, AC) == 0.0
    assert _sample(0, 2000.0, 0.0, 6.0, 0.0, 0.0, True, AC) == 0.0
    assert _sample(0, math.nan, 10000.0, 6.0, 0.0, 0.0, True, AC) == 0.0


def test_held_bound_decays_with_its_time_constant():
    rng = np.random.default_rng(1)
    q, meas = _inputs(rng, a_y=8.0)
    meas[:, F.M_SLIP] = 0.0  # no slip: the held value is never contradicted
    ab = _settled()
    first = _step(AC, q, meas, 0.004, ab).copy()
    assert np.all(first > 0.3)
    q[S.Q_AY] = 0.0
    meas[:, F.M_FX_BOUND] = 0.0
    for _ in range(250):
        last = _step(AC, q, meas, 0.004, ab)
    np.testing.assert_allclose(last, first * (1.0 - 0.004 / AC[A.AC_DECAY]) ** 250, rtol=1e-12)


def test_yaw_accel_sigma_matches_the_sampled_chain():
    # White r noise at the IMU's 10 ms, held over 4 ms ticks, through the 10 Hz prefilter, a
    # difference quotient and the 5 Hz ṙ low-pass (as conditioning and the kernel run it): the
    # continuous-time formula never understates the spread (measured: 0.220 against 0.249 rad/s²;
    # the hold and the discrete filters take some noise out) and is within 20 % of it.
    rng = np.random.default_rng(7)
    sigma_r, dt, n = 0.0173, 0.004, 200_000
    x = np.repeat(rng.normal(0.0, sigma_r, n * 4 // 10 + 1), 10)[::4][:n]  # sample and hold
    g1 = 1.0 - math.exp(-dt * 2 * math.pi * 10.0)
    g2 = 1.0 - math.exp(-dt * 2 * math.pi * 5.0)
    y = prev = rdot = 0.0
    out = np.empty(n)
    for i in range(n):
        y += g1 * (x[i] - y)
        rdot += g2 * ((y - prev) / dt - rdot)
        prev = y
        out[i] = rdot
    want = A.yaw_accel_sigma(sigma_r, 0.01, 10.0, 5.0)
    assert 0.8 * want <= np.std(out[1000:]) <= want
    assert A.yaw_accel_sigma(sigma_r, 0.01, 10.0, 0.0) == 0.0


def test_held_bound_dropped_only_when_both_wheels_disprove_it():
    rng = np.random.default_rng(2)
    q, meas = _inputs(rng, a_y=8.0)
    meas[:, F.M_SLIP] = 0.0
    ab = _settled()
    first = _step(AC, q, meas, 0.004, ab).copy()
    q[S.Q_AY] = 0.0
    meas[:, F.M_FX_BOUND] = 0.0
    fr_est = np.zeros((4, F.N_EF))
    fr_est[[0, 2], F.EF_OPEN] = 1.0  # one wheel per axle at its limit: a μ-split, the other holds
    kept = _step(AC, q, meas, 0.004, ab, fr_est).copy()
    np.testing.assert_allclose(kept, first * (1.0 - 0.004 / AC[A.AC_DECAY]), rtol=1e-12)
    fr_est[1, F.EF_OPEN] = 1.0  # both front wheels at their limit now: the front's held μ is gone
    assert list(_step(AC, q, meas, 0.004, ab, fr_est)) == pytest.approx([0.0, kept[1] * (1 - 0.004)])


@pytest.mark.parametrize("model", ["peaked", "paper"])
def test_a_mu_split_loads_the_rear_axle_laterally_where_a_y_does_not(tmp_path, model):
    """μ-split braking (left wheels on μ = 0.3, noise on): the axles' lateral forces hold the brakes'
    yaw moment at a_y ≈ 0, so the combined-slip condition must read the axle's lateral force, not
    a_y. The g F_y,axle / F_z,axle the friction filter gets follows the simulator's truth, and the
    rear wheels, whose tyres carry that force, are never claimed, whichever the sideslip model (the
    paper's has no yaw moment of its own)."""
    from estimator_rt.offline import read_csv, read_log, replay
    from estimator_rt.sim import simulate

    sim = simulate("braking_mu_split", VehicleConfig(), tmp_path, seed=0)
    t = read_csv(sim.truth_path)
    got, state = [], []

    def on_step(est, t_tick):
        got.append((t_tick, est.friction.meas[2, F.M_AY]))
        state.append(est.friction.est[2:, F.EF_STATE].copy())

    cfg = load_config(ROOT / "config" / "default.yaml")
    cfg = dataclasses.replace(cfg, sideslip=dataclasses.replace(cfg.sideslip, model=model))
    replay(read_log(sim.log_path), cfg, on_step=on_step)
    got = np.array(got)
    k = np.clip(np.searchsorted(t["t_s"], got[:, 0]), 0, t["t_s"].size - 1)
    truth = PV[P.GRAVITY] * np.abs(t["f_y_rl_n"] + t["f_y_rr_n"]) / (t["f_z_rl_n"] + t["f_z_rr_n"])
    braking = (t["brake_torque_fr_n_m"][k] > 500.0) & (t["v_x_m_s"][k] > 3.0)
    assert braking.sum() > 200
    limit = FrictionConfig().lateral_accel_max_m_s2
    # The body's a_y would open the gate on most of the braking, the rear axle's force on little.
    assert np.median(np.abs(t["a_y_m_s2"][k][braking])) < limit < np.median(truth[k][braking])
    err = np.abs(got[braking, 1]) - truth[k][braking]
    assert np.median(np.abs(err)) < 0.3 * np.median(truth[k][braking])
    assert not np.any(np.array(state) == F.STATE_ESTIMATED)


def test_a_gap_in_r_is_not_read_as_yaw_acceleration():
    """Straight road, no force at all; r is lost for 0.5 s while the car starts to yaw at 0.2 rad/s.
    The r prefilter holds its value through the gap and then catches up with a 16 ms time
    constant (as conditioning's does): ṙ restarts, and the axles' lateral forces stay unknown until
    both low-passes have settled, so neither the gate quantity nor the bound reads the catch-up
    (a difference quotient of it is 3 rad/s², 0.3 of the axle loads). An unknown M_x (a wheel's
    force missing) leaves the lateral part unknown as well."""
    ab = A.new_state()
    q = np.zeros(S.N_Q)
    q[S.Q_AY_OK] = 1.0
    meas = np.zeros((4, F.N_M))
    meas[:, F.M_FZ] = 4000.0
    meas[:, F.M_OK] = 1.0
    dt, tau = 0.004, 1.0 / (2 * math.pi * Config().sideslip.prefilter_cutoff_hz)
    settle = AC[A.AC_SETTLE]
    assert 0.1 < settle < 0.2
    r_f, bounds, m_ay = 0.0, [], []
    for i in range(int(2.5 / dt)):
        t = i * dt
        q[S.Q_R_OK] = float(not 1.0 <= t < 1.5)
        if q[S.Q_R_OK]:
            r_f += (1 - math.exp(-dt / tau)) * ((0.2 if t >= 1.5 else 0.0) - r_f)
        q[S.Q_R] = r_f
        bound = np.zeros(2)
        A._axle_lateral_step(AC, PV, q, meas, 0.0, dt, ab)
        A._axle_bound_step(AC, FC, PV, q, meas, np.zeros((4, F.N_EF)), dt, ab, bound)
        bounds.append(bound.copy())
        m_ay.append(meas[0, F.M_AY])
    t = np.arange(len(m_ay)) * dt
    m_ay = np.array(m_ay)
    assert np.all(np.isnan(m_ay[(t >= 1.0) & (t < 1.5 + settle - dt)]))
    after = t >= 1.5 + settle + dt
    # Three time constants leave e^-3 (5 %) of the catch-up's 3 m/s²; the gate's limit is 1 m/s².
    assert np.all(np.isfinite(m_ay[after])) and np.max(np.abs(m_ay[after])) < 0.16
    assert np.max(bounds) < 0.01
    A._axle_lateral_step(AC, PV, q, meas, math.nan, dt, ab)
    assert np.all(np.isnan(meas[:, F.M_AY])) and np.all(np.isnan(ab[A.AB_FY:A.AB_FY + 2]))


def test_a_yaw_rate_fault_is_not_read_as_yaw_acceleration():
    """One IMU sample of r = 150 °/s in steady braking (a sealed but wrong frame, issue #9 audit):
    its step in the prefiltered r is a yaw acceleration no tyres can give the car (every tyre at
    μ = mu_max: 20.9 rad/s² for the reference car), so ṙ restarts and the lateral part stays
    unknown while it settles, as after a gap; J_z ṙ of the fault would have lifted the axle
    bounds to 2.7 / 1.8 (measured before the check). Real yaw accelerations pass."""
    most = AC[A.AC_MU_MAX] * PV[P.GRAVITY] * PV[P.MASS] / PV[P.J_Z] * (
        2 * PV[P.A1] * PV[P.A2] / PV[P.WHEELBASE] + max(PV[P.TRACK_F], PV[P.TRACK_R]) / 2)
    assert 15.0 < most < 30.0
    dt, tau = 0.004, 1.0 / (2 * math.pi * Config().sideslip.prefilter_cutoff_hz)
    for peak, faults in ((math.radians(150.0), 1), (0.02, 0)):  # 0.02 rad/s for 4 ms: ṙ ≈ 1.5 rad/s²
        ab = _settled()
        q = np.zeros(S.N_Q)
        q[S.Q_AY_OK] = q[S.Q_R_OK] = 1.0
        meas = np.zeros((4, F.N_M))
        meas[:, F.M_FZ] = 4000.0
        meas[:, F.M_FX_BOUND] = meas[:, F.M_FX] = -1500.0
        meas[:, F.M_OK] = 1.0
        r_f, bounds, lateral = 0.0, [], []
        for i in range(int(1.0 / dt)):
            r_raw = peak if 100 <= i < 101 else 0.0
            r_f += (1 - math.exp(-dt / tau)) * (r_raw - r_f)
            q[S.Q_R] = r_f
            bound = np.zeros(2)
            A._axle_lateral_step(AC, PV, q, meas, 0.0, dt, ab)
            A._axle_bound_step(AC, FC, PV, q, meas, np.zeros((4, F.N_EF)), dt, ab, bound)
            bounds.append(bound.copy())
            lateral.append(math.isfinite(ab[A.AB_FY]))
        assert (ab[A.AB_R_IMPLAUSIBLE] > 0) == (faults > 0)  # counts the steps: rise and fall of the spike
        # 1.5 kN per wheel on 4 kN, and nothing else: the bound is that force's, before and after.
        assert np.max(bounds) < 0.45 and np.max(bounds[150:]) == pytest.approx(np.max(bounds[:100]), abs=0.01)
        assert all(lateral) == (faults == 0)
