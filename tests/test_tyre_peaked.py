"""The peaked axle tyre of the sideslip filter (issue #8) against its twin and its physics."""

import dataclasses
import math

import naive
import numpy as np
import pytest
from numba import njit

from estimator_rt.config import G, PacejkaLateral, VehicleConfig
from estimator_rt.models import params as P
from estimator_rt.models.single_track import euler_step_peaked, lateral_acceleration_peaked
from estimator_rt.models.tyre_peaked import _axle_shape_b, _mf_shape_f32, axle_lateral_fy, mf_lateral_fy
from estimator_rt.sim.options import ChassisOptions
from estimator_rt.sim.tyre import peak_slip

VEH = VehicleConfig()
PV = P.vehicle_params(VEH)
FZ_N = VEH.mass_kg * G / 4.0


def test_kernels_match_twins_over_a_grid():
    for alpha in np.linspace(-0.4, 0.4, 17):
        for fz in (0.0, 1500.0, FZ_N, 9000.0):
            for mu in (0.0, 0.3, 1.0, 1.2):
                assert mf_lateral_fy(alpha, fz, mu, PV) == pytest.approx(naive.mf_lateral(alpha, fz, mu, PV),
                                                                         rel=1e-12, abs=1e-9)
                for fx in (-9000.0, -3000.0, 0.0, 2000.0):
                    got = axle_lateral_fy(alpha, fz, 0.7 * fz, fx, mu, PV)
                    want = naive.axle_lateral(alpha, fz, 0.7 * fz, fx, mu, PV)
                    assert got == pytest.approx(want, rel=1e-12, abs=1e-9)


@njit(cache=True)
def _shapes_f32(alpha, b, c, e, out):
    for i in range(alpha.size):
        out[i] = _mf_shape_f32(alpha[i], b, c, e)


@pytest.mark.parametrize("e", [0.0, -2.0, 0.8])
def test_float32_shape_is_within_1e6_of_the_peak_and_matches_its_twin(e):
    # The filter's shape factor, float32 from the float64 slip angle on: its error against the
    # float64 eq. (48) over every slip angle a particle can have, |α| < π/2 + δ (measured 2.4e-7),
    # is about the rounding of the fit's published six-figure coefficients (thesis §7.2).
    alpha = np.random.default_rng(5).uniform(-1.7, 1.7, 200000)
    b, c = PV[P.PL_B], PV[P.PL_C]
    out = np.empty(alpha.size, dtype=np.float32)
    _shapes_f32(alpha.astype(np.float32), np.float32(b), np.float32(c), np.float32(e), out)
    bx = b * alpha
    assert np.max(np.abs(out - np.sin(c * np.arctan(bx - e * (bx - np.arctan(bx)))))) <= 1e-6
    pe = PV.copy()
    pe[P.PL_E] = e
    twin = np.array([naive.mf_shape_f32(a, pe) for a in alpha[:2000]], dtype=np.float32)
    assert np.array_equal(out[:2000], twin)


def test_single_track_peaked_matches_twin():
    fz = np.array([3000.0, 7000.0, 2500.0, 6000.0])
    for v, r, d1 in ((0.1, 0.2, 0.03), (-0.4, 0.5, 0.08), (0.0, -0.3, -0.05)):
        vd, rd, ay = naive.single_track_peaked(v, r, 15.0, d1, 0.01, -800.0, -400.0, 1.0, 0.9, fz, PV)
        assert lateral_acceleration_peaked(v, r, 15.0, d1, 0.01, -800.0, -400.0, 1.0, 0.9, fz, PV) == \
            pytest.approx(ay, rel=1e-12)
        v1, r1 = euler_step_peaked(v, r, 15.0, d1, 0.01, -800.0, -400.0, 1.0, 0.9, fz, 0.004, PV)
        assert v1 == pytest.approx(v + 0.004 * vd, rel=1e-12)
        assert r1 == pytest.approx(r + 0.004 * rd, rel=1e-12)


def test_peak_is_mu_at_nominal_load_and_falls_beyond_it():
    pl = VEH.pacejka_lateral
    for mu in (0.6, 1.0):
        a_pk = peak_slip(pl.B, pl.C, pl.E) * mu ** pl.mu_slip_exponent
        peak = mf_lateral_fy(a_pk, FZ_N, mu, PV)
        assert peak == pytest.approx(mu * FZ_N, rel=1e-9)
        assert mf_lateral_fy(0.98 * a_pk, FZ_N, mu, PV) < peak
        assert mf_lateral_fy(1.02 * a_pk, FZ_N, mu, PV) < peak
        # Full slide: sin(C·π/2) of the peak (thesis eq. 48, E = 0).
        slide = peak * math.sin(0.5 * math.pi * pl.C)
        assert mf_lateral_fy(1e6, FZ_N, mu, PV) == pytest.approx(slide, rel=1e-5)
        assert mf_lateral_fy(-a_pk, FZ_N, mu, PV) == -peak
    # Slope at α = 0 is B·C·D (thesis eq. 48).
    h = 1e-6
    assert mf_lateral_fy(h, FZ_N, 1.0, PV) / h == pytest.approx(pl.B * pl.C * FZ_N, rel=1e-5)


@pytest.mark.parametrize("p", [0.0, 0.53, 1.0])
def test_mu_scales_peak_by_mu_peak_slip_by_mu_p_and_stiffness_by_mu_1_minus_p(p):
    # Generalised similarity F(α; μ) = μ·F_ref(α/μ^p), at every load; μ = 1 is the reference curve.
    pl = dataclasses.replace(VEH.pacejka_lateral, mu_slip_exponent=p)
    pv = P.vehicle_params(dataclasses.replace(VEH, pacejka_lateral=pl))
    a_ref = peak_slip(pl.B, pl.C, pl.E)
    h = 1e-7
    for fz in (2500.0, FZ_N, 8000.0):
        d_ref = (pl.a1 * fz + pl.a2) / PV[P.PL_MU_N] * fz
        for mu in (0.2, 0.3, 0.6, 1.0, 1.2):
            stiffness = mu ** (1 - p) * pl.B * pl.C * d_ref
            assert mf_lateral_fy(h, fz, mu, pv) / h == pytest.approx(stiffness, rel=1e-5)
            alpha = np.linspace(0.0, 3.0 * a_ref * mu ** p, 30001)
            fy = np.array([mf_lateral_fy(a, fz, mu, pv) for a in alpha])
            j = np.argmax(fy)
            assert fy[j] == pytest.approx(mu * d_ref, rel=1e-9)
            assert alpha[j] == pytest.approx(a_ref * mu ** p, rel=1e-3)
        for a in (-0.2, 0.01, 0.05, 0.3):
            assert mf_lateral_fy(a, fz, 1.0, pv) == mf_lateral_fy(a, fz, 1.0, PV)


def test_filter_tyre_mu_scaling_defaults_to_the_old_tyre():
    # Default p = 0, as the simulator's default tyre: B stays put (bit for bit, so the default
    # filter computes what it did before the μ^p option) and the whole curve scales with μ.
    assert PacejkaLateral().mu_slip_exponent == ChassisOptions().tyre_mu_slip_exponent == 0.0
    assert PV[P.PL_MU_P] == 0.0
    for mu in (0.0, 0.2, 0.3, 0.6, 1.0, 1.2, math.nan):
        assert _axle_shape_b(mu, PV) == PV[P.PL_B]
    for a in (-0.2, 0.01, 0.05, 0.3):
        for mu in (0.3, 0.6):
            ref = mf_lateral_fy(a, FZ_N, 1.0, PV)
            assert mf_lateral_fy(a, FZ_N, mu, PV) == pytest.approx(mu * ref, rel=1e-12)


def test_load_transfer_costs_axle_grip_and_longitudinal_force_uses_it_up():
    pl = VEH.pacejka_lateral
    a_pk = peak_slip(pl.B, pl.C, pl.E)
    even = axle_lateral_fy(a_pk, FZ_N, FZ_N, 0.0, 1.0, PV)
    shifted = axle_lateral_fy(a_pk, 0.5 * FZ_N, 1.5 * FZ_N, 0.0, 1.0, PV)
    a1 = VEH.pacejka_lateral.a1
    # D(F_z) is quadratic in F_z: moving ΔF_z = F_zN/2 costs 2·a1·ΔF_z²/μ_N exactly.
    assert even - shifted == pytest.approx(-2.0 * a1 * (0.5 * FZ_N) ** 2 / PV[P.PL_MU_N], rel=1e-9)
    assert shifted < even
    fx_max = 2.0 * FZ_N
    assert axle_lateral_fy(a_pk, FZ_N, FZ_N, 0.6 * fx_max, 1.0, PV) == pytest.approx(0.8 * even, rel=1e-12)
    assert axle_lateral_fy(a_pk, FZ_N, FZ_N, -0.6 * fx_max, 1.0, PV) == pytest.approx(0.8 * even, rel=1e-12)
    assert axle_lateral_fy(a_pk, FZ_N, FZ_N, -1.1 * fx_max, 1.0, PV) == 0.0


@pytest.mark.parametrize("fz,mu", [(0.0, 1.0), (-100.0, 1.0), (math.nan, 1.0), (FZ_N, 0.0), (FZ_N, math.nan)])
def test_lifted_wheel_or_bad_input_gives_no_force(fz, mu):
    assert mf_lateral_fy(0.05, fz, mu, PV) == 0.0
    assert axle_lateral_fy(0.05, fz, fz, 0.0, mu, PV) == 0.0


def test_per_wheel_grip_on_a_mu_split_is_below_the_axle_ellipse():
    from estimator_rt.models.tyre_peaked import _axle_grip
    fz_l, fz_r = 3800.0, 4200.0
    # Load-split F_x on one μ: the axle's friction ellipse exactly.
    fx = -3000.0
    share = fz_l / (fz_l + fz_r)
    assert _axle_grip(fz_l, fz_r, fx * share, fx * (1 - share), 0.8, 0.8, PV) == pytest.approx(
        naive.axle_grip(fz_l, fz_r, fx, 0.8, PV), rel=1e-12)
    # μ-split braking: the right wheel near its limit has little lateral grip left; one axle μ
    # on the total F_x would hide that.
    fxl, fxr = -0.28 * fz_l, -0.85 * fz_r
    per_wheel = _axle_grip(fz_l, fz_r, fxl, fxr, 0.3, 1.0, PV)
    want = naive.wheel_grip(fz_l, fxl, 0.3, PV) + naive.wheel_grip(fz_r, fxr, 1.0, PV)
    assert per_wheel == pytest.approx(want, rel=1e-12)
    assert per_wheel < 0.6 * naive.axle_grip(fz_l, fz_r, fxl + fxr, 1.0, PV)
    one = _axle_grip(fz_l, fz_r, fxl, fxr, 0.3, math.nan, PV)
    assert one == pytest.approx(naive.wheel_grip(fz_l, fxl, 0.3, PV), rel=1e-12)
