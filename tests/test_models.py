"""Model kernels against their plain-Python twins (tests/naive.py) and against physics."""

import math

import naive
import numpy as np
import pytest

from estimator_rt.config import G, VehicleConfig
from estimator_rt.models import longitudinal_speed as ls
from estimator_rt.models import params as P
from estimator_rt.models.pitch import pitch_corrected_ax
from estimator_rt.models.roll import _body_mode_step, _roll_gain_measured, roll_corrected_ay
from estimator_rt.models.single_track import derivatives, euler_step, track_yaw_moment
from estimator_rt.models.tyre_linear import saturating_linear_fy
from estimator_rt.models.tyre_tmsimple import peak_force_n, tmsimple_fx
from estimator_rt.models.wheel_equilibrium import wheel_force_n
from estimator_rt.models.wheel_loads import wheel_loads

VEH = VehicleConfig()
PV = P.vehicle_params(VEH)
RNG = np.random.default_rng(7)


def test_params_cornering_stiffness_is_the_least_squares_fit_of_eq3_to_pacejka():
    """C_y minimises the eq. (3) force error against the Pacejka curve over 0..α_peak (brute force)."""
    fz1, fz2 = VEH.static_axle_load_n
    pl = VEH.pacejka_lateral
    alpha = np.linspace(0.0, np.tan(np.pi / (2 * pl.C)) / pl.B, 2001)
    for idx, fz_axle in ((P.C_Y1, fz1), (P.C_Y2, fz2)):
        fz = fz_axle / 2
        d = (pl.a1 * fz + pl.a2) * fz
        target = d * np.sin(pl.C * np.arctan(pl.B * alpha))
        grid = np.linspace(0.5, 1.0, 5001) * pl.B * pl.C * d
        cost = [np.sum((np.minimum(c * alpha, fz) - target) ** 2) for c in grid]
        assert PV[idx] / 2 == pytest.approx(grid[int(np.argmin(cost))], rel=2e-4)
        # a secant below the tangent B·C·D: eq. (3) is linear up to saturation, the tyre bends
        assert 0.7 < PV[idx] / (2 * pl.B * pl.C * d) < 0.9
    assert PV[P.FZ1_0] + PV[P.FZ2_0] == pytest.approx(VEH.mass_kg * G)
    assert 1.2e5 < PV[P.C_Y1] < 2.0e5  # plausible SUV axle stiffness [N/rad]


def test_saturating_linear_matches_twin_and_saturates():
    for alpha in RNG.uniform(-0.3, 0.3, 200):
        assert saturating_linear_fy(alpha, 1.6e5, 9000.0) == naive.saturating_linear(alpha, 1.6e5, 9000.0)
    assert saturating_linear_fy(0.5, 1.6e5, 9000.0) == 9000.0
    assert saturating_linear_fy(-0.5, 1.6e5, 9000.0) == -9000.0


def test_tmsimple_matches_twin():
    for _ in range(500):
        kappa, fz, mu = RNG.uniform(-1, 1), RNG.uniform(500, 9000), RNG.uniform(0.05, 1.3)
        ref = naive.tmsimple_fx(kappa, fz, mu, PV)
        assert tmsimple_fx(kappa, fz, mu, PV) == pytest.approx(ref, rel=1e-12, abs=1e-9)


def test_tmsimple_characteristic_values():
    fz = PV[P.FZ_NOM]
    kappa = np.linspace(0, 1, 20001)
    for mu in (0.3, 1.0):
        f = np.array([tmsimple_fx(k, fz, mu, PV) for k in kappa])
        # Peak is μ F_z at nominal load, sliding value s·peak at κ → ∞.
        assert f.max() == pytest.approx(mu * fz, rel=1e-6)
        assert tmsimple_fx(50.0, fz, mu, PV) == pytest.approx(PV[P.TM_SLIDE_RATIO] * mu * fz, rel=1e-6)
        # Initial slope is the vehicle's B·C·F_z whatever μ.
        assert tmsimple_fx(1e-7, fz, mu, PV) / 1e-7 == pytest.approx(PV[P.TM_SLOPE] * fz, rel=1e-4)
        assert tmsimple_fx(-0.05, fz, mu, PV) == -tmsimple_fx(0.05, fz, mu, PV)
    # Degressive: the peak per unit load falls with load.
    assert peak_force_n(8000, 1.0, PV) / 8000 < peak_force_n(4000, 1.0, PV) / 4000
    assert tmsimple_fx(0.1, 0.0, 1.0, PV) == 0.0


def test_single_track_matches_twin():
    for _ in range(300):
        args = (RNG.uniform(-2, 2), RNG.uniform(-1, 1), RNG.uniform(2, 40), RNG.uniform(-0.3, 0.3),
                RNG.uniform(-0.1, 0.1), RNG.uniform(-5e3, 5e3), RNG.uniform(-5e3, 5e3), RNG.uniform(0.1, 1.2),
                RNG.uniform(0.1, 1.2))
        k = (RNG.uniform(0.6, 1.4), RNG.uniform(0.6, 1.4))
        np.testing.assert_allclose(derivatives(*args, PV, *k), naive.single_track(*args, PV, *k),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(euler_step(*args, 0.004, PV, *k), naive.euler_step(*args, 0.004, PV, *k),
                                   rtol=1e-12)


def test_track_yaw_moment_matches_twin_and_drops_an_axle_with_an_unknown_force():
    for _ in range(200):
        fx = RNG.uniform(-8e3, 3e3, 4)
        d1, d2 = RNG.uniform(-0.5, 0.5), RNG.uniform(-0.1, 0.1)
        assert track_yaw_moment(fx, d1, d2, PV) == pytest.approx(naive.track_yaw_moment(fx, d1, d2, PV),
                                                                 rel=1e-12, abs=1e-9)
    fx = np.array([math.nan, -3000.0, -1000.0, -2000.0])
    assert track_yaw_moment(fx, 0.0, 0.0, PV) == pytest.approx(-0.5 * PV[P.TRACK_R] * 1000.0, rel=1e-12)
    assert track_yaw_moment(np.array([-500.0, -500.0, -800.0, -800.0]), 0.1, 0.0, PV) == 0.0


def test_track_yaw_moment_is_what_the_simulated_car_yaws_by_on_a_mu_split(tmp_path):
    """On the simulator's truth (μ-split braking, left wheels on μ = 0.3), J_z ṙ minus the axle
    sums of eq. (1b) is the track moment: the right wheels brake harder and the car yaws right."""
    from estimator_rt.offline import read_csv
    from estimator_rt.sim import simulate

    sim = simulate("braking_mu_split", VehicleConfig(), tmp_path, seed=0, noise=False)
    t = read_csv(sim.truth_path)
    fx = np.stack([t[f"f_x_{w}_n"] for w in ("fl", "fr", "rl", "rr")])
    fy = np.stack([t[f"f_y_{w}_n"] for w in ("fl", "fr", "rl", "rr")])
    d1 = t["steering_wheel_angle_rad"] / PV[P.STEERING_RATIO]
    d2 = t["rear_wheel_angle_rad"]
    body1 = (fx[0] + fx[1]) * np.sin(d1) + (fy[0] + fy[1]) * np.cos(d1)
    body2 = (fx[2] + fx[3]) * np.sin(d2) + (fy[2] + fy[3]) * np.cos(d2)
    yaw_rest = PV[P.J_Z] * np.gradient(t["yaw_rate_rad_s"], t["t_s"]) - (PV[P.A1] * body1 - PV[P.A2] * body2)
    mz = np.array([track_yaw_moment(fx[:, k], d1[k], d2[k], PV) for k in range(t["t_s"].size)])
    braking = (t["brake_torque_fr_n_m"] > 500.0) & (t["v_x_m_s"] > 2.0)
    assert braking.sum() > 200
    # The right wheels brake harder: a right-yawing (negative) moment, and the car yaws right.
    assert np.all(mz[braking] < 0.0) and np.median(mz[braking]) < -3000.0
    assert np.mean(t["yaw_rate_rad_s"][braking]) < -0.05
    slope = np.dot(mz[braking], yaw_rest[braking]) / np.dot(mz[braking], mz[braking])
    assert slope == pytest.approx(1.0, abs=0.03)
    assert np.sqrt(np.mean((yaw_rest - mz)[braking] ** 2)) < 0.05 * np.sqrt(np.mean(mz[braking] ** 2))


def test_single_track_steady_state_matches_linear_bicycle():
    u, delta = 15.0, 0.01
    v = r = 0.0
    for _ in range(20000):
        v, r = euler_step(v, r, u, delta, 0.0, 0.0, 0.0, 1.0, 1.0, 0.002, PV)
    m, jz, a1, a2, c1, c2 = PV[P.MASS], PV[P.J_Z], PV[P.A1], PV[P.A2], PV[P.C_Y1], PV[P.C_Y2]
    A = np.array([[-(c1 + c2) / (m * u), -(c1 * a1 - c2 * a2) / (m * u) - u],
                  [-(c1 * a1 - c2 * a2) / (jz * u), -(c1 * a1**2 + c2 * a2**2) / (jz * u)]])
    b = np.array([c1 / m, c1 * a1 / jz]) * delta
    v_lin, r_lin = np.linalg.solve(A, -b)
    assert v == pytest.approx(v_lin, rel=2e-3, abs=1e-5)
    assert r == pytest.approx(r_lin, rel=2e-3)
    # Rear steering in phase with the front reduces the yaw rate (4WS).
    v2 = r2 = 0.0
    for _ in range(20000):
        v2, r2 = euler_step(v2, r2, u, delta, 0.3 * delta, 0.0, 0.0, 1.0, 1.0, 0.002, PV)
    assert 0 < r2 < r


def test_roll_correction_matches_twin_and_sign():
    for ay in RNG.uniform(-10, 10, 100):
        assert roll_corrected_ay(ay, PV) == pytest.approx(naive.roll_corrected_ay(ay, PV), rel=1e-14)
    assert roll_corrected_ay(0.0, PV) == 0.0
    # Outward roll adds g·sin φ to the reading: the corrected value is smaller in magnitude.
    assert 0 < roll_corrected_ay(6.0, PV) < 6.0


def test_pitch_correction_matches_twin_and_undoes_the_tilted_reading():
    for ax in RNG.uniform(-10, 10, 100):
        assert pitch_corrected_ax(ax, PV) == pytest.approx(naive.pitch_corrected_ax(ax, PV), rel=1e-14)
    assert pitch_corrected_ax(0.0, PV) == 0.0
    # Braking pitches the nose down (θ > 0), accelerating up: the sensor reads a_x cos θ − g sin θ,
    # more than a_x either way; the correction recovers a_x where θ is that reading's steady state.
    k = VEH.pitch_gradient_rad_per_m_s2
    for a_x in (-8.0, -3.0, 2.0):
        theta = -k * a_x
        for _ in range(50):  # fixed point of θ = −k (a_x cos θ − g sin θ)
            theta = -k * (a_x * math.cos(theta) - G * math.sin(theta))
        a_x_meas = a_x * math.cos(theta) - G * math.sin(theta)
        assert abs(a_x_meas) > abs(a_x)
        assert pitch_corrected_ax(a_x_meas, PV) == pytest.approx(a_x, abs=1e-9)


def test_pitch_gradient_is_the_suspension_equilibrium():
    # 2.6°/g for the Evoque's 272 kN·m/rad: within the 1–3°/g of passenger cars without anti-dive.
    assert math.degrees(VEH.pitch_gradient_rad_per_m_s2 * G) == pytest.approx(2.60, abs=0.01)
    assert PV[P.PITCH_GRADIENT] == VEH.pitch_gradient_rad_per_m_s2


def test_body_mode_matches_twin_starts_steady_and_settles_to_the_gain():
    dt, omega, zeta = 0.004, 2 * math.pi * 2.12, 0.49
    drive = np.concatenate([np.full(10, 3.0), RNG.uniform(-8, 8, 300), np.full(1500, 5.0)])
    gain = _roll_gain_measured(PV)
    st = np.zeros(3)
    got = np.array([_body_mode_step(st, 0, 1, 2, a, gain, omega, zeta, dt) for a in drive])
    np.testing.assert_allclose(got, naive.body_mode(drive, gain, omega, zeta, dt), rtol=1e-12, atol=1e-15)
    assert got[0] == gain * 3.0 and st[2] == 1.0
    assert got[-1] == pytest.approx(gain * 5.0, rel=1e-6)
    # The steady state in the *measured* a_y: m(h − d)/K_φ, below the gradient in the true a_y.
    arm = VEH.cg_height_m - VEH.roll_axis_height_m
    k_phi = VEH.roll_stiffness_front_n_m_rad + VEH.roll_stiffness_rear_n_m_rad
    assert gain == pytest.approx(VEH.mass_kg * arm / k_phi) and gain < VEH.roll_gradient_rad_per_m_s2


def test_wheel_loads_match_twin_and_balance():
    out = np.zeros(4)
    for _ in range(100):
        ax, ay = RNG.uniform(-8, 4), RNG.uniform(-8, 8)
        wheel_loads(ax, ay, PV, out)
        np.testing.assert_allclose(out, naive.wheel_loads(ax, ay, PV), rtol=1e-12)
        if out.min() > 0:
            assert out.sum() == pytest.approx(VEH.mass_kg * G, rel=1e-12)
    wheel_loads(-5.0, 0.0, PV, out)
    assert out[0] + out[1] > PV[P.FZ1_0]  # braking loads the front
    wheel_loads(0.0, 5.0, PV, out)
    assert out[1] > out[0] and out[3] > out[2]  # a left turn loads the right wheels


def test_wheel_force_matches_twin_and_statics():
    for _ in range(200):
        args = (RNG.uniform(0, 2000), RNG.uniform(0, 3000), RNG.uniform(0, 80), RNG.uniform(0, 80),
                RNG.uniform(0.005, 0.02), RNG.uniform(2000, 8000))
        assert wheel_force_n(*args, PV) == pytest.approx(naive.wheel_force(*args, PV), rel=1e-12, abs=1e-9)
    fz = 5000.0
    # Constant wheel speed, pure brake torque: F_x = −T_b / r_s − f_r F_z.
    f = wheel_force_n(0.0, 1000.0, 40.0, 40.0, 0.01, fz, PV)
    assert f == pytest.approx(-1000.0 / PV[P.R_S] - PV[P.F_R] * fz)
    # A decelerating wheel under no torque pushes forward (its inertia).
    assert wheel_force_n(0.0, 0.0, 39.0, 40.0, 0.01, fz, PV) > 0


def test_corrected_wheel_speeds_recover_rigid_body_speed():
    out = np.zeros(4)
    for _ in range(100):
        u, v, r = RNG.uniform(3, 40), RNG.uniform(-1, 1), RNG.uniform(-0.6, 0.6)
        d1, d2 = RNG.uniform(-0.2, 0.2), RNG.uniform(-0.05, 0.05)
        # Free-rolling wheels: circumferential speed = hub velocity in the wheel plane.
        w = np.zeros(4)
        for i in range(4):
            x_off = PV[P.A1] if i < 2 else -PV[P.A2]
            y_off = (0.5 if i % 2 == 0 else -0.5) * (PV[P.TRACK_F] if i < 2 else PV[P.TRACK_R])
            hx, hy = u - r * y_off, v + r * x_off
            d = d1 if i < 2 else d2
            w[i] = hx * math.cos(d) + hy * math.sin(d)
        h1, h2 = v + PV[P.A1] * r, v - PV[P.A2] * r
        ls.corrected_wheel_speeds(w, r, d1, d2, h1, h2, PV, out)
        np.testing.assert_allclose(out, u, rtol=1e-9)
        np.testing.assert_allclose(out, naive.corrected_wheel_speeds(w, r, d1, d2, h1, h2, PV), rtol=1e-13)
    # Without v̂ the thesis form w cos δ ± r t/2.
    w = np.array([10.0, 10.5, 10.1, 10.4])
    ls.corrected_wheel_speeds(w, 0.2, 0.1, 0.0, math.nan, math.nan, PV, out)
    assert out[0] == pytest.approx(10.0 * math.cos(0.1) + 0.2 * PV[P.TRACK_F] / 2)
    assert out[3] == pytest.approx(10.4 - 0.2 * PV[P.TRACK_R] / 2)


def test_wheel_candidate_matches_twin():
    seen = set()
    for _ in range(300):
        uw = RNG.uniform(5, 20, 4)
        valid = RNG.random(4) < 0.8
        driven = RNG.random(4) < 0.5
        braking = bool(RNG.random() < 0.5)
        a, a_biased = ls.wheel_candidate(uw, valid.astype(float), driven.astype(float), braking)
        b, b_biased = naive.wheel_candidate(uw, valid, driven, braking)
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-12)
        assert a_biased == b_biased
        seen.add((braking, a_biased))
    assert {(False, False), (False, True), (True, True)} <= seen  # every branch of the flag


def test_speed_compares_low_passed_wheels_with_u_at_their_instant():
    """Accelerating at 4 m/s² with exact wheels seen through a 5 Hz low-pass: without the lag term
    u settles a·τ (0.13 m/s) behind the car; with it, on the car."""
    dt, a, tau = 0.004, 4.0, 1.0 / (2.0 * math.pi * 5.0)
    k = 1.0 - math.exp(-dt / tau)
    errors = []
    for with_lag in (False, True):
        u_true, u, w_lp, u_lp = 10.0, 10.0, 10.0, 10.0
        for _ in range(1000):
            u_true += a * dt
            w_lp += k * (u_true - w_lp)
            lag = u - u_lp if with_lag else 0.0
            u, _ = ls.speed_update(u, w_lp, False, False, a, True, dt, math.nan, False, lag)
            u_lp += k * (u - u_lp)
        errors.append(u - u_true)
    assert errors[0] == pytest.approx(-a * tau, rel=0.1)
    assert abs(errors[1]) < 0.01


def test_slip_biased_driven_wheels_pull_the_speed_up_only_at_a_slow():
    """Every wheel driven and reading 5 % fast (slip): flagged, the wheels move u above the a_x
    integral at ``A_SLOW`` at most; the same wheels unflagged (a free wheels' mean) at up to
    ``A_FAST``, so u reaches them."""
    dt = 0.004
    above = []
    for slip_biased in (True, False):
        u_true, u = 10.0, 10.0
        for _ in range(250):  # 1 s at 2 m/s²
            u_true += 2.0 * dt
            u, _ = ls.speed_update(u, 1.05 * u_true, False, slip_biased, 2.0, True, dt, math.nan, False)
        above.append(u - u_true)
    assert 0.0 < above[0] <= ls.A_SLOW * 1.0 + 1e-9
    assert above[1] > 0.9 * 0.05 * u_true


def test_without_a_x_the_braked_wheels_are_followed_not_held_against():
    """a_x invalid (an IMU gap) in a full stop, every wheel braked: no integral to prefer to the
    wheels, so they move u through the TAU_S smoothing alone (a lag of u̇ τ), where A_SLOW would
    hold u near its value and A_FAST trail the car by 7 m/s/s."""
    dt, u_true, u = 0.004, 14.0, 14.0
    for _ in range(250):  # 1 s at −9 m/s², wheels 5 % slow
        u_true -= 9.0 * dt
        u, src = ls.speed_update(u, 0.95 * u_true, True, True, math.nan, False, dt, math.nan, False)
        assert src == ls.SOURCE_WHEELS
    assert abs(u - 0.95 * u_true) < 9.0 * ls.TAU_S + 0.05


def test_speed_follows_a_x_when_all_wheels_slip_under_braking():
    dt, u_true, u = 0.004, 20.0, 20.0
    for _ in range(500):  # 2 s at −8 m/s², wheels 15 % slow (locked-ish)
        u_true -= 8.0 * dt
        cand = 0.85 * u_true
        u, src = ls.speed_update(u, cand, True, True, -8.0, True, dt, math.nan, False)
        assert src == ls.SOURCE_WHEELS
    assert abs(u - u_true) <= ls.A_SLOW * 2.0 + 1e-9
    # Free rolling: wheels pull a biased integral back.
    u = 10.0
    for _ in range(500):
        u, _ = ls.speed_update(u, 10.0, False, False, 0.5, True, dt, math.nan, False)
    assert u == pytest.approx(10.0, abs=0.06)
    none = ls.speed_update(math.nan, math.nan, False, False, 0.0, False, dt, math.nan, False)
    assert none[1] == ls.SOURCE_NONE
    assert ls.speed_update(12.0, 11.0, False, False, 0.0, True, dt, 12.5, True) == (12.5, ls.SOURCE_REFERENCE)
