"""Filter kernels: RNG, resampling, sideslip PF and μ_max PF, against twins and behaviour."""

import dataclasses
import math

import naive
import numpy as np
import pytest

from estimator_rt.config import FrictionConfig, SideslipConfig, VehicleConfig
from estimator_rt.filters import friction_pf as fpf
from estimator_rt.filters import rng
from estimator_rt.filters import sideslip_pf as spf
from estimator_rt.filters.friction_pf import FrictionPF
from estimator_rt.filters.resampling import effective_sample_size, systematic
from estimator_rt.filters.sideslip_pf import SideslipPF
from estimator_rt.models import params as P
from estimator_rt.models.single_track import (
    derivatives,
    euler_step,
    euler_step_peaked,
    lateral_acceleration_peaked,
)
from estimator_rt.models.tyre_tmsimple import tmsimple_fx

PV = P.vehicle_params(VehicleConfig())
DT = 0.004

# ------------------------------------------------------------------ rng, resampling


def test_rng_matches_python_twin_and_is_seeded():
    s = rng.new_state(123)
    twin = naive.XorShift128(s)
    for _ in range(200):
        assert rng.uniform(s) == twin.uniform()
        assert rng.normal(s) == twin.normal()
    assert not np.array_equal(rng.new_state(1), rng.new_state(2))
    np.testing.assert_array_equal(rng.new_state(5), rng.new_state(5))


def test_rng_moments():
    s = rng.new_state(9)
    u = np.array([rng.uniform(s) for _ in range(20000)])
    z = np.array([rng.normal(s) for _ in range(20000)])
    assert u.min() >= 0.0 and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 0.01 and abs(u.var() - 1 / 12) < 0.003
    assert abs(z.mean()) < 0.03 and abs(z.std() - 1.0) < 0.02


def test_ziggurat_normals_follow_the_normal_cdf():
    z = np.empty(400_000)
    rng.fill_normal(rng.new_state(17), z)
    z.sort()
    cdf = 0.5 * (1.0 + np.array([math.erf(v / math.sqrt(2.0)) for v in z[::50]]))
    emp = (np.arange(0, z.size, 50) + 0.5) / z.size
    assert np.max(np.abs(cdf - emp)) < 1.63 / math.sqrt(z.size)  # Kolmogorov–Smirnov at 1 %
    tail = np.mean(np.abs(z) > rng.ZIG_R)  # the tail branch: 2·(1 − Φ(R)) = 5.76e-4
    assert abs(tail - math.erfc(rng.ZIG_R / math.sqrt(2.0))) < 4 * math.sqrt(5.76e-4 / z.size)
    assert abs(z.mean()) < 4 / math.sqrt(z.size) and abs(z.std() - 1.0) < 0.005


def test_systematic_matches_twin_and_counts():
    r = np.random.default_rng(3)
    idx = np.zeros(50, dtype=np.int64)
    for _ in range(50):
        w = r.random(20) ** 3
        w /= w.sum()
        u0 = r.random()
        systematic(w, u0, idx)
        np.testing.assert_array_equal(idx, naive.systematic(w, u0, 50))
        counts = np.bincount(idx, minlength=20)
        assert np.all(np.abs(counts - 50 * w) < 1.0 + 1e-9)  # systematic: within one copy
    assert effective_sample_size(np.full(10, 0.1)) == pytest.approx(10.0)
    assert effective_sample_size(np.array([0.5, 0.25, 0.25, 0.0])) == pytest.approx(1 / 0.375)  # 1/Σw²


# ------------------------------------------------------------------ sideslip PF


STATIC_FZ = np.array([0.5 * PV[P.FZ1_0], 0.5 * PV[P.FZ1_0], 0.5 * PV[P.FZ2_0], 0.5 * PV[P.FZ2_0]])


def _steady_state(u, d1, mu=1.0, model="paper"):
    v = r = 0.0
    for _ in range(20000):
        if model == "paper":
            v, r = euler_step(v, r, u, d1, 0.0, 0.0, 0.0, mu, mu, 0.002, PV)
        else:
            v, r = euler_step_peaked(v, r, u, d1, 0.0, 0.0, 0.0, mu, mu, STATIC_FZ, 0.002, PV)
    if model == "paper":
        return v, r, derivatives(v, r, u, d1, 0.0, 0.0, 0.0, mu, mu, PV)[2]
    return v, r, lateral_acceleration_peaked(v, r, u, d1, 0.0, 0.0, 0.0, mu, mu, STATIC_FZ, PV)


PV_E = PV.copy()
PV_E[P.PL_E] = 0.4  # a magic-formula curvature E ≠ 0: the filter's general shape loop


@pytest.mark.parametrize("model", ["paper", "peaked", "peaked E 0.4"])
@pytest.mark.parametrize("resampling", ["paper", "systematic"])
def test_sideslip_step_matches_twin(resampling, model):
    pv = PV_E if model == "peaked E 0.4" else PV
    cfg = SideslipConfig(particles=12, resampling=resampling, seed=4, model=model.split()[0])
    pf = SideslipPF(cfg, pv)
    v, r, ay = _steady_state(15.0, 0.03)
    args = dict(u_m_s=15.0, delta1_rad=0.03, delta2_rad=0.0, fx1_n=100.0, fx2_n=-50.0, mu1=1.0, mu2=0.9,
                a_y_star_m_s2=ay + 0.2, yaw_rate_rad_s=r - 0.01, dt_s=DT, k1=1.1, k2=0.9,
                fz_n=np.array([4200.0, 6900.0, 3600.0, 5800.0]), mz_n_m=-2500.0)
    pf.step(**args)  # initialises
    for k in range(6):
        if k % 2:
            pf.refill_normals()  # as the live loop does in its slack time: the stream is the same
        x = [list(row) for row in pf.x.T]
        log_w = list(pf.log_w)
        twin = naive.BufferedStream(pf.nz[pf.nz_ptr[0]:pf.nz_ptr[1]], pf.rng)
        est = pf.step(**args).copy()
        ref = naive.sideslip_step(x, log_w, twin, pv, pf.c, pf.q, None)
        np.testing.assert_allclose(est[[spf.E_V_Y, spf.E_R, spf.E_BETA, spf.E_SIGMA_BETA]], ref, rtol=1e-9,
                                   atol=1e-12)
        np.testing.assert_allclose(pf.x.T, np.array(x), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(pf.log_w, log_w, atol=1e-9)
        # What the filter still holds is what the twin's stream gives next.
        unread = pf.nz[pf.nz_ptr[0]:pf.nz_ptr[1]]
        assert [twin.normal() for _ in range(unread.size)] == list(unread)
        assert not twin.queue and list(pf.rng) == twin.gen.s


@pytest.mark.parametrize("e", [0.0, 0.4])
def test_peaked_shape_loop_gives_the_twins_float32_values_bit_for_bit(e):
    # E = 0 takes the loop without the inner atan: still the general formula's values.
    pe = PV.copy()
    pe[P.PL_E] = e
    pe[P.PL_MU_P] = 0.53  # the tyre sensitivity's μ scaling, so the two axles' B differ
    args = np.random.default_rng(2).normal(0.0, 0.2, (2, 500)).astype(np.float32)
    args[:, :4] = np.array([0.0, -0.0, 0.03, 2.0], dtype=np.float32)  # α = 0 from δ1 = atan(0.03)
    s32 = args.copy()
    f = np.float32
    # Each axle its own B/μ^p (front on μ = 0.4, rear on 1.0), computed in float64 and rounded once.
    b1, b2 = pe[P.PL_B] / 0.4 ** pe[P.PL_MU_P], pe[P.PL_B]
    spf._axle_shapes_f32(s32, f(0.03), f(-0.01), f(b1), f(b2), f(pe[P.PL_C]), f(e))
    for axle, d, mu in ((0, 0.03, 0.4), (1, -0.01, 1.0)):
        twin = [naive.mf_shape_f32(f(d) - naive.atan_f32(a), pe, mu) for a in args[axle]]
        assert np.array_equal(s32[axle], np.array(twin, dtype=np.float32))


@pytest.mark.parametrize("model", ["paper", "peaked"])
@pytest.mark.parametrize("n", [10, 1000])
def test_sideslip_converges_on_model_steady_state(n, model):
    u, d1 = 15.0, 0.04
    v, r, ay = _steady_state(u, d1, model=model)
    pf = SideslipPF(SideslipConfig(particles=n, model=model), PV)
    pf.step(u, d1, 0, 0, 0, 1, 1, ay, r, DT)
    pf.x[spf.V_Y] += 0.3  # start 0.3 m/s off (≈1.1°)
    betas = []
    for _ in range(2500):
        est = pf.step(u, d1, 0, 0, 0, 1, 1, ay, r, DT)
        betas.append(est[spf.E_BETA])
    beta_true = math.atan2(v, u)
    assert abs(np.mean(betas[-500:]) - beta_true) < math.radians(0.1)
    assert est[spf.E_ACTIVE] == 1.0 and est[spf.E_REINIT] == 0.0


def test_sideslip_tuning_vector_keeps_the_paper_tuning_for_the_paper_model():
    cfg = SideslipConfig(model="paper", peaked_noise_r_rad_s=0.5, peaked_weight_a_y=50.0)
    c = spf.tuning_vector(cfg)
    assert c[spf.C_MODEL] == 0.0
    assert c[spf.C_PROC_R] == cfg.process_noise_r_rad_s and c[spf.C_SPREAD_R] == cfg.resample_spread_r_rad_s
    assert c[spf.C_W_AY] == cfg.weight_a_y
    c = spf.tuning_vector(dataclasses.replace(cfg, model="peaked"))
    assert c[spf.C_MODEL] == 1.0
    assert c[spf.C_PROC_R] == c[spf.C_SPREAD_R] == 0.5 and c[spf.C_W_AY] == 50.0


def test_sideslip_peaked_uses_the_wheel_loads():
    # Same inputs, the load moved from the inner to the outer wheels: the degressive tyre has less
    # grip, so at the same a_y and r the filter needs more slip (a larger |β|).
    u, d1 = 15.0, 0.04
    v, r, ay = _steady_state(u, d1, model="peaked")
    betas = {}
    for model in ("paper", "peaked"):
        for shift in (0.0, 2000.0):
            pf = SideslipPF(SideslipConfig(model=model), PV)
            fz = STATIC_FZ + shift * np.array([-1.0, 1.0, -1.0, 1.0])
            b = [pf.step(u, d1, 0, 0, 0, 1, 1, ay, r, DT, fz_n=fz)[spf.E_BETA] for _ in range(3000)]
            betas[model, shift] = np.mean(b[-1000:])
    assert betas["peaked", 0.0] < 0.0
    assert betas["peaked", 2000.0] < betas["peaked", 0.0] - math.radians(0.01)
    assert betas["paper", 2000.0] == betas["paper", 0.0]  # eq. (3) never reads the wheel loads


def test_sideslip_is_deterministic_and_reset_replays():
    cfg = SideslipConfig(seed=11)
    a, b = SideslipPF(cfg, PV), SideslipPF(cfg, PV)
    seq = [(15.0, 0.02 * math.sin(0.01 * k), 0, 0, 0, 1, 1, 1.5 * math.sin(0.01 * k), 0.1, DT)
           for k in range(300)]
    ra = np.array([a.step(*s).copy() for s in seq])
    rb = np.array([b.step(*s).copy() for s in seq])
    np.testing.assert_array_equal(ra, rb)
    a.reset()
    np.testing.assert_array_equal(np.array([a.step(*s).copy() for s in seq]), ra)
    c = SideslipPF(dataclasses.replace(cfg, seed=12), PV)
    assert not np.array_equal(np.array([c.step(*s).copy() for s in seq]), ra)


def test_sideslip_weights_do_not_underflow_and_nan_reinitialises():
    pf = SideslipPF(SideslipConfig(), PV)
    pf.step(15.0, 0.03, 0, 0, 0, 1, 1, 2.0, 0.17, DT)
    # Every particle 200 m/s² off: exp(−2·200²) underflows, the log-shift keeps the weights.
    est = pf.step(15.0, 0.03, 0, 0, 0, 1, 1, 200.0, 0.17, DT)
    assert np.all(np.isfinite(pf.w)) and pf.w.sum() == pytest.approx(1.0)
    assert est[spf.E_REINIT] == 0
    est = pf.step(15.0, 0.03, 0, 0, 0, 1, 1, math.nan, 0.17, DT)
    assert est[spf.E_REINIT] == 1 and np.all(np.isfinite(pf.x))
    assert np.isfinite(pf.step(15.0, 0.03, 0, 0, 0, 1, 1, 2.0, 0.17, DT)[spf.E_BETA])


def test_sideslip_below_min_speed_is_inactive_and_coasts_without_measurements():
    pf = SideslipPF(SideslipConfig(min_speed_m_s=2.0), PV)
    est = pf.step(1.0, 0.1, 0, 0, 0, 1, 1, 0.5, 0.3, DT)
    assert est[spf.E_ACTIVE] == 0 and est[spf.E_BETA] == 0 and est[spf.E_R] == 0.3
    pf.step(15.0, 0.03, 0, 0, 0, 1, 1, 2.0, 0.17, DT)
    est = pf.step(15.0, 0.03, 0, 0, 0, 1, 1, 0.0, 0.0, DT, a_y_valid=False, yaw_rate_valid=False)
    assert est[spf.E_ACTIVE] == 0 and np.isfinite(est[spf.E_BETA])


# ------------------------------------------------------------------ friction PF


def _braking_measurement(mu_true, kappa, fz=5500.0):
    return tmsimple_fx(kappa, fz, mu_true, PV), kappa, fz


def test_friction_excitation_and_fixed_posterior_match_twin():
    cfg = FrictionConfig(strategy="fixed", particles=40)
    pf = FrictionPF(cfg, PV)
    r = np.random.default_rng(1)
    for _ in range(50):
        mu, kappa = r.uniform(0.2, 1.1), -r.uniform(0.02, 0.2)
        z, k, fz = _braking_measurement(mu, kappa)
        z += r.normal(0, 200)
        est = pf.step(np.full(4, z), np.full(4, k), np.full(4, fz), np.ones(4), DT)
        e = naive.friction_excitation(z, k, fz, PV, cfg.mu_min, cfg.mu_max, cfg.force_noise_n,
                                      cfg.slip_uncertainty)
        assert est[0, fpf.EF_EXCITATION] == pytest.approx(e, rel=1e-12)
        if est[0, fpf.EF_OPEN]:
            ref = naive.friction_fixed_posterior(pf.mu[0], z, k, fz, PV, cfg.force_noise_n)
            assert est[0, fpf.EF_MU] == pytest.approx(ref, rel=1e-12)
    np.testing.assert_array_equal(pf.mu[0], pf.mu[3])  # the fixed set never moves


@pytest.mark.parametrize("strategy", ["fixed", "sampled"])
def test_friction_strong_braking_estimates_mu_with_confidence(strategy):
    pf = FrictionPF(FrictionConfig(strategy=strategy), PV)
    r = np.random.default_rng(2)
    for mu_true in (0.3, 0.9):
        mus = []
        for _ in range(500):  # 2 s of ABS-like slip cycling 6–16 %
            kappa = -r.uniform(0.06, 0.16)
            z, k, fz = _braking_measurement(mu_true, kappa)
            est = pf.step(np.full(4, z + r.normal(0, 400)), np.full(4, k), np.full(4, fz), np.ones(4), DT)
            mus.append(est[:, fpf.EF_MU].copy())
        assert np.all(np.abs(np.mean(mus[-200:], axis=0) - mu_true) < 0.06), (strategy, mu_true)
        assert np.all(est[:, fpf.EF_CONF] >= 0.5)  # claimed (friction.claim_confidence)


def test_friction_gentle_braking_is_not_observable():
    pf = FrictionPF(FrictionConfig(), PV)
    pf.est[:, fpf.EF_CONF] = 0.8  # confident from an earlier event
    r = np.random.default_rng(3)
    for _ in range(500):
        kappa = -0.012 + r.normal(0, 0.002)  # 0.2 g braking on μ = 1
        z, k, fz = _braking_measurement(1.0, kappa)
        est = pf.step(np.full(4, z + r.normal(0, 400)), np.full(4, k), np.full(4, fz), np.ones(4), DT)
        assert not np.any(est[:, fpf.EF_OPEN])
    assert np.all(est[:, fpf.EF_CONF] < 0.8 * math.exp(-1.5))  # decayed with τ = 1 s over 2 s
    # The paper's filter would read "low μ" here; ours never moved off its prior.
    assert np.all(est[:, fpf.EF_MU] == pytest.approx(0.65))


def test_friction_sampled_detects_mu_step():
    pf = FrictionPF(FrictionConfig(strategy="sampled"), PV)
    r = np.random.default_rng(4)
    for mu_true in (1.0, 0.3):
        for _ in range(250):
            z, k, fz = _braking_measurement(mu_true, -r.uniform(0.06, 0.16))
            est = pf.step(np.full(4, z + r.normal(0, 400)), np.full(4, k), np.full(4, fz), np.ones(4), DT)
        assert np.all(np.abs(est[:, fpf.EF_MU] - mu_true) < 0.08)


def test_friction_invalid_measurement_holds_and_is_deterministic():
    a, b = FrictionPF(FrictionConfig(seed=5), PV), FrictionPF(FrictionConfig(seed=5), PV)
    z, k, fz = _braking_measurement(0.5, -0.1)
    for pf in (a, b):
        for _ in range(50):
            pf.step(np.full(4, z), np.full(4, k), np.full(4, fz), np.ones(4), DT)
    np.testing.assert_array_equal(a.mu, b.mu)
    np.testing.assert_array_equal(a.est, b.est)
    mu_before = a.est[:, fpf.EF_MU].copy()
    est = a.step(np.full(4, math.nan), np.full(4, k), np.full(4, fz), np.ones(4), DT)
    np.testing.assert_array_equal(est[:, fpf.EF_MU], mu_before)
    assert not np.any(est[:, fpf.EF_OPEN])


def _strong(pf, mu_true, n, r, **kw):
    for _ in range(n):
        z, k, fz = _braking_measurement(mu_true, -r.uniform(0.06, 0.16))
        est = pf.step(np.full(4, z + r.normal(0, 400)), np.full(4, k), np.full(4, fz), np.ones(4), DT, **kw)
    return est


def test_friction_combined_slip_and_invalid_a_y_close_the_gate():
    r = np.random.default_rng(6)
    for a_y in (1.5, -3.0, math.nan):
        pf = FrictionPF(FrictionConfig(), PV)
        est = _strong(pf, 0.5, 100, r, a_y_m_s2=a_y)
        assert not np.any(est[:, fpf.EF_OPEN]) and np.all(est[:, fpf.EF_CONF] == 0.0), a_y
        assert np.all(est[:, fpf.EF_STATE] == fpf.STATE_LOWER_BOUND)  # the force still bounds μ
    est = _strong(FrictionPF(FrictionConfig(), PV), 0.5, 100, r, a_y_m_s2=0.8)
    assert np.all(est[:, fpf.EF_STATE] == fpf.STATE_ESTIMATED)


def _slip_with_excitation(cfg, mu, lo, hi):
    """A braking slip whose noise-free measurement on ``mu`` has lo < E < hi (naive twin)."""
    for kappa in np.linspace(-0.011, -0.3, 600):
        z, k, fz = _braking_measurement(mu, kappa)
        e = naive.friction_excitation(z, k, fz, PV, cfg.mu_min, cfg.mu_max, cfg.force_noise_n,
                                      cfg.slip_uncertainty)
        if lo < e < hi:
            return k
    raise AssertionError(f"no slip with {lo} < E < {hi}")


@pytest.mark.parametrize("hold", [1.0, 2.0])
def test_friction_gate_opens_at_excitation_min_and_stays_open_to_excitation_hold(hold):
    cfg = FrictionConfig(strategy="fixed", excitation_hold=hold)
    between = _slip_with_excitation(cfg, 0.5, 1.2, 1.8)  # above the hold, below the opening level
    above = _slip_with_excitation(cfg, 0.5, 2.5, 1e9)
    below = _slip_with_excitation(cfg, 0.5, 0.0, 0.8)
    pf = FrictionPF(cfg, PV)
    opened = []
    for kappa in (between, above, between, between, below, between):
        z, k, fz = _braking_measurement(0.5, kappa)
        est = pf.step(np.full(4, z), np.full(4, k), np.full(4, fz), np.ones(4), DT)
        opened.append(bool(est[0, fpf.EF_OPEN]))
    # A closed gate never opens between the levels; an open one stays open there only with a
    # hold below excitation_min (hold = excitation_min: no hysteresis, the gate of issue #9).
    assert opened == [False, True, hold < 2.0, hold < 2.0, False, False]


def test_friction_slip_uncertainty_grows_at_low_speed_as_twin():
    cfg = FrictionConfig(strategy="fixed")
    z, k, fz = _braking_measurement(0.3, -0.06)
    for v in (20.0, 1.5):
        pf = FrictionPF(cfg, PV)
        est = pf.step(np.full(4, z), np.full(4, k), np.full(4, fz), np.ones(4), DT, speed_m_s=v)
        err = max(cfg.slip_uncertainty, cfg.speed_uncertainty_m_s / v)
        e = naive.friction_excitation(z, k, fz, PV, cfg.mu_min, cfg.mu_max, cfg.force_noise_n, err)
        assert est[0, fpf.EF_EXCITATION] == pytest.approx(e, rel=1e-12)
        assert bool(est[0, fpf.EF_OPEN]) == (v == 20.0)  # 0.06 − 0.12/1.5 leaves no slip


def test_friction_lower_bound_is_the_sample_bound_then_held_and_decayed():
    cfg = FrictionConfig()
    pf = FrictionPF(cfg, PV)
    r = np.random.default_rng(7)
    est = _strong(pf, 0.9, 200, r)
    z = pf.meas[0, fpf.M_FX]
    bound = max(abs(z) - cfg.lower_bound_sigma * cfg.force_noise_n, 0) / 5500.0
    assert est[0, fpf.EF_LOWER] == pytest.approx(bound)
    assert np.all(est[:, fpf.EF_LOWER] < 0.9)
    held = est[:, fpf.EF_LOWER].copy()
    for _ in range(125):  # 0.5 s rolling free: nothing new, the bound decays with τ = 1 s
        est = pf.step(np.zeros(4), np.zeros(4), np.full(4, 5500.0), np.ones(4), DT)
    np.testing.assert_allclose(est[:, fpf.EF_LOWER], held * (1 - DT / cfg.lower_bound_decay_s) ** 125)
    assert np.all(est[:, fpf.EF_STATE] >= fpf.STATE_LOWER_BOUND)
    for _ in range(2000):
        est = pf.step(np.zeros(4), np.zeros(4), np.full(4, 5500.0), np.ones(4), DT)
    assert np.all(est[:, fpf.EF_STATE] == fpf.STATE_NOT_OBSERVABLE)


def test_friction_held_estimate_disproved_by_more_force_than_it_allows():
    cfg = FrictionConfig()
    pf = FrictionPF(cfg, PV)
    r = np.random.default_rng(8)
    est = _strong(pf, 0.3, 250, r)
    assert np.all(est[:, fpf.EF_STATE] == fpf.STATE_ESTIMATED)
    # μ step up: 0.53 g at 3.5 % slip, below the gate (the tyre far from its limit on μ = 1).
    z, k, fz = _braking_measurement(1.0, -0.035)
    for n in range(cfg.collapse_steps):
        assert np.all(est[:, fpf.EF_CONF] > 0.0), n
        est = pf.step(np.full(4, z), np.full(4, k), np.full(4, fz), np.ones(4), DT)
    assert not np.any(est[:, fpf.EF_OPEN])
    assert np.all(est[:, fpf.EF_CONF] == 0.0) and np.all(est[:, fpf.EF_STATE] == fpf.STATE_LOWER_BOUND)
    assert np.all(est[:, fpf.EF_LOWER] > 0.3)


def test_friction_bound_and_step_up_test_read_the_bound_force_not_the_slip_force():
    """The lower bound and "more force than μ̂ allows" use M_FX_BOUND (the faster low-pass);
    the likelihood, the gate and "slips more than μ̂ allows" keep M_FX, the slip's."""
    cfg = FrictionConfig()
    r = np.random.default_rng(9)
    z_hi, k, fz = _braking_measurement(1.0, -0.035)  # μ step up, below the gate as above
    z_lo = _braking_measurement(0.3, -0.035)[0]  # what the held μ̂ = 0.3 allows at that slip
    for fast, slow, disproved in ((z_hi, z_lo, True), (z_lo, z_hi, False)):
        pf = FrictionPF(cfg, PV)
        est = _strong(pf, 0.3, 250, r)
        assert np.all(est[:, fpf.EF_STATE] == fpf.STATE_ESTIMATED)
        for _ in range(cfg.collapse_steps):
            est = pf.step(np.full(4, slow), np.full(4, k), np.full(4, fz), np.ones(4), DT,
                          fx_bound_n=np.full(4, fast))
        assert not np.any(est[:, fpf.EF_OPEN])
        assert np.all((est[:, fpf.EF_CONF] == 0.0) == disproved), (fast, slow)
        bound = (abs(fast) - cfg.lower_bound_sigma * cfg.force_noise_n) / fz
        if disproved:  # the new sample bound, above the one held from μ = 0.3
            np.testing.assert_allclose(est[:, fpf.EF_LOWER], bound)


def test_friction_implausible_force_is_distrusted_and_lifts_nothing():
    """A force no tyre on the prior's highest μ transmits (a sealed but wrong torque or wheel-speed
    sample, issue #9 audit): the wheel's measurement is distrusted for the hold time, what the
    fault's first samples lifted below the ceiling goes, and it is counted once per fault."""
    cfg = FrictionConfig()
    pf = FrictionPF(cfg, PV)
    r = np.random.default_rng(10)
    est = _strong(pf, 0.9, 250, r)
    assert np.all(est[:, fpf.EF_STATE] == fpf.STATE_ESTIMATED)
    hold = fpf.implausible_hold_time(cfg)
    slowest = min(cfg.wheel_speed_cutoff_hz, cfg.bound_force_cutoff_hz)
    assert hold == pytest.approx(5.0 / (2 * math.pi * slowest))
    z, k, fz = _braking_measurement(0.9, -0.1)
    ceiling = fz * cfg.mu_max * (1 + PV[P.TM_DEGRESSION] * (fz - PV[P.FZ_NOM])) \
        + cfg.lower_bound_sigma * cfg.force_noise_n
    # Wheel 0: its first sample of the fault below the ceiling lifts its bound, as any force would.
    fx = np.full(4, z)
    fx[0] = -0.95 * ceiling
    est = pf.step(fx, np.full(4, k), np.full(4, fz), np.ones(4), DT)
    assert est[0, fpf.EF_LOWER] > 0.95 and est[0, fpf.EF_DISTRUST] == 0.0
    for n in range(3):  # the fault rises above the ceiling and stays there 3 steps
        fx[0] = -(1.5 + n) * ceiling
        est = pf.step(fx, np.full(4, k), np.full(4, fz), np.ones(4), DT)
        assert est[0, fpf.EF_DISTRUST] == hold and est[0, fpf.EF_IMPLAUSIBLE] == 1
        assert est[0, fpf.EF_LOWER] == 0.0 and est[0, fpf.EF_CONF] == 0.0 and not est[0, fpf.EF_OPEN]
        assert est[0, fpf.EF_STATE] == fpf.STATE_NOT_OBSERVABLE
    np.testing.assert_array_equal(est[1:, fpf.EF_IMPLAUSIBLE], 0)  # the other wheels go on
    assert np.all(est[1:, fpf.EF_STATE] == fpf.STATE_ESTIMATED)
    # Back to a plausible force: still distrusted until the hold has run out, then used again.
    fx[0] = z
    steps = 0
    while est[0, fpf.EF_DISTRUST] > 0.0:
        est = pf.step(fx, np.full(4, k), np.full(4, fz), np.ones(4), DT)
        assert est[0, fpf.EF_LOWER] == 0.0 or est[0, fpf.EF_DISTRUST] == 0.0
        steps += 1
    assert steps == math.ceil(hold / DT - 1e-9)
    assert est[0, fpf.EF_LOWER] > 0.0 and est[0, fpf.EF_OPEN] == 1.0
    # The bound force alone can be the implausible one (it low-passes the torques less).
    est = pf.step(np.full(4, z), np.full(4, k), np.full(4, fz), np.ones(4), DT,
                  fx_bound_n=np.full(4, -2 * ceiling))
    assert np.all(est[:, fpf.EF_DISTRUST] == hold)
    np.testing.assert_array_equal(est[:, fpf.EF_IMPLAUSIBLE], [2, 1, 1, 1])
    # And the unfiltered one alone (one wrong sample, which the low-passes spread under the ceiling).
    pf = FrictionPF(cfg, PV)
    est = pf.step(np.full(4, z), np.full(4, k), np.full(4, fz), np.ones(4), DT,
                  fx_raw_n=np.array([z, z, -2 * ceiling, z]))
    np.testing.assert_array_equal(est[:, fpf.EF_IMPLAUSIBLE], [0, 0, 1, 0])


def test_normal_buffer_gives_the_stream_in_order_whenever_it_is_refilled():
    ref = np.empty(5000)
    rng.fill_normal(rng.new_state(11), ref)
    state = rng.new_state(11)
    buf, ptr, bits = rng.new_buffer(64)
    got = []
    draws = np.random.default_rng(0)
    while len(got) < 4000:
        if draws.random() < 0.3:
            rng.refill(state, buf, ptr, bits)
        k = int(draws.integers(1, 65))
        start = rng._reserve(state, buf, ptr, bits, k)
        got.extend(buf[start:start + k])
    assert np.array_equal(np.array(got), ref[:len(got)])


def test_block_refill_is_the_scalar_ziggurat_through_wedges_and_tails():
    # 800 000 normals by 4 000-value refills (a 1 000-particle filter's buffer) against _normal in
    # a row: 22 000 of them fail the first test, 454 are tail values (|z| > R, two or more draws each).
    ref = np.empty(800_000)
    rng.fill_normal(rng.new_state(21), ref)
    state = rng.new_state(21)
    buf, ptr, bits = rng.new_buffer(4000)
    got = np.empty_like(ref)
    for b in range(200):
        ptr[0] = ptr[1]  # all read: the refill draws 4 000 new values
        rng.refill(state, buf, ptr, bits)
        got[4000 * b:4000 * (b + 1)] = buf
    assert np.sum(np.abs(ref) > rng.ZIG_R) > 300
    assert np.array_equal(got, ref)
    ref_state = rng.new_state(21)
    rng.fill_normal(ref_state, np.empty(800_000))
    assert np.array_equal(state, ref_state)  # no draw taken ahead of the stream


def test_sideslip_filter_same_estimates_with_or_without_slack_refills():
    cfg = SideslipConfig(particles=50, seed=8)
    a, b = SideslipPF(cfg, PV), SideslipPF(cfg, PV)
    v, r, ay = _steady_state(15.0, 0.03, model="peaked")
    for k in range(40):
        if k % 3:
            b.refill_normals()
        ea = a.step(15.0, 0.03, 0, 0, 0, 1, 1, ay + 0.1, r, DT).copy()
        eb = b.step(15.0, 0.03, 0, 0, 0, 1, 1, ay + 0.1, r, DT)
        assert np.array_equal(ea, eb) and np.array_equal(a.x, b.x)
