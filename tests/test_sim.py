"""Drive simulator: kernels against plain-numpy twins, physics sanity, CAN log and truth file."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import can
import cantools
import naive
import numpy as np
import pytest

from estimator_rt.config import G, VehicleConfig
from estimator_rt.io.e2e import is_sealed
from estimator_rt.sim import MANOEUVRES, simulate
from estimator_rt.sim import actuators as act
from estimator_rt.sim import driver as drv
from estimator_rt.sim.drive import RECORD_COLUMNS, WHEELS, _run, run_drive
from estimator_rt.sim.manoeuvres import CIRCLE_R_M, MANOEUVRE_TABLE, driver_params, initial_state
from estimator_rt.sim.options import ChassisOptions
from estimator_rt.sim.road import Road, _mu_at, mu_at
from estimator_rt.sim.sensors import SensorSpec, _reference_speed, measure
from estimator_rt.sim.simulate import DEFAULT_DBC, DT_S, _ou
from estimator_rt.sim.tyre import (
    BURCKHARDT_MU_SLIP_EXPONENT,
    N_TYRE,
    T_P,
    _combined,
    combined_forces,
    peak_slip,
    tyre_params,
)
from estimator_rt.sim.vehicle import (
    N_AUX,
    N_INPUT,
    N_STATE,
    N_WHEEL_OUT,
    P_TYRE,
    U_DR,
    U_DSW,
    U_FDY,
    U_MDZ,
    U_TB,
    U_TD,
    W_ALPHA,
    W_FX,
    W_FY,
    W_FZ,
    W_KAPPA,
    X_AXF,
    X_AYF,
    X_PHI,
    X_PHID,
    X_PSI,
    X_R,
    X_VX,
    X_VY,
    X_W,
    _step,
    derivatives,
    vehicle_params,
)

VEH = VehicleConfig()
CH = ChassisOptions()
P = vehicle_params(VEH, CH)
TP = tyre_params(VEH.pacejka_lateral, VEH.pacejka_longitudinal, VEH.mass_kg * G / 4.0,
                 CH.tyre_mu_slip_exponent)
#: The thesis fit's peak friction at the nominal tyre load m·g/4: the fit is μ = 1 there.
MU_N = VEH.pacejka_lateral.a1 * VEH.mass_kg * G / 4.0 + VEH.pacejka_lateral.a2
DB = cantools.database.load_file(str(DEFAULT_DBC))


def _read_truth(path: Path) -> dict[str, np.ndarray]:
    names = path.read_text().splitlines()[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}


def _drive(name: str, chassis: ChassisOptions = CH) -> dict[str, np.ndarray]:
    m = MANOEUVRE_TABLE[name]
    n = int(round(m.duration_s / DT_S)) + 1
    rec = run_drive(vehicle_params(VEH, chassis), driver_params(m, chassis), act.actuator_params(chassis),
                    m.road.params(), initial_state(m, VEH, chassis), np.zeros((n, 2)), DT_S, n)
    return {c: rec[:, i] for i, c in enumerate(RECORD_COLUMNS)}


@pytest.fixture(scope="module")
def drives():
    return {name: _drive(name) for name in
            ("straight", "steady_cornering", "braking_mu_step_strong", "braking_mu_split")}


@pytest.fixture(scope="module")
def sim_files(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    clean = simulate("sine_steer", VEH, out / "clean", seed=3, noise=False)
    noisy = simulate("sine_steer", VEH, out / "noisy", seed=3, noise=True)
    return clean, noisy


# --------------------------------------------------------------------------- twins: tyre


def _magic(x, B, C, D, E):
    bx = B * x
    return D * np.sin(C * np.arctan(bx - E * (bx - np.arctan(bx))))


def _combined_twin(kappa, alpha, fz, mu):
    """Normalised combined slip (Pacejka 2012 §4.3.2) with the slip axes scaled by μ^p, vectorised."""
    lat, lon = VEH.pacejka_lateral, VEH.pacejka_longitudinal
    k_pk = peak_slip(lon.B, lon.C, lon.E)
    a_pk = peak_slip(lat.B, lat.C, lat.E)
    scale = mu ** CH.tyre_mu_slip_exponent
    sx, sy = kappa / (scale * k_pk), alpha / (scale * a_pk)
    s = np.hypot(sx, sy)
    dx = mu * fz
    dy = np.maximum(mu / MU_N * (lat.a1 * fz + lat.a2) * fz, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        fx = np.where(s > 1e-12, sx / s * _magic(s * k_pk, lon.B, lon.C, dx, lon.E), 0.0)
        fy = np.where(s > 1e-12, sy / s * _magic(s * a_pk, lat.B, lat.C, dy, lat.E), 0.0)
    return fx, fy


def test_peak_slip_is_the_maximum_of_the_magic_formula():
    for B, C, E in ((11.0, 1.65, 0.3), (9.81376, 1.57817, 0.0), (8.0, 1.9, -0.5)):
        x = np.linspace(0.0, 1.0, 200001)
        y = _magic(x, B, C, 1.0, E)
        assert peak_slip(B, C, E) == pytest.approx(x[np.argmax(y)], abs=1e-5)
    with pytest.raises(ValueError):
        peak_slip(10.0, 0.9, 0.0)


def test_combined_tyre_matches_numpy_twin_and_pure_slip():
    rng = np.random.default_rng(0)
    kappa = rng.uniform(-1.0, 1.0, 300)
    alpha = rng.uniform(-0.4, 0.4, 300)
    fz = rng.uniform(0.0, 9000.0, 300)
    mu = rng.uniform(0.1, 1.2, 300)
    fx_t, fy_t = _combined_twin(kappa, alpha, fz, mu)
    out = np.zeros(2)
    for j in range(300):
        _combined(kappa[j], alpha[j], fz[j], mu[j], TP, out)
        assert out[0] == pytest.approx(fx_t[j], rel=1e-12, abs=1e-9)
        assert out[1] == pytest.approx(fy_t[j], rel=1e-12, abs=1e-9)
    # Pure slip at μ = 1 is the reference curve: the thesis' eq. (48), D normalised to a peak of
    # F_z at F_z,N, and the longitudinal fit with D = F_z.
    lat, lon = VEH.pacejka_lateral, VEH.pacejka_longitudinal
    _combined(0.0, 0.05, 5000.0, 1.0, TP, out)
    peak = (lat.a1 * 5000 + lat.a2) / MU_N * 5000
    assert out[1] == pytest.approx(_magic(0.05, lat.B, lat.C, peak, lat.E), rel=1e-12)
    assert out[0] == 0.0
    _combined(-0.08, 0.0, 5000.0, 1.0, TP, out)
    assert out[0] == pytest.approx(_magic(-0.08, lon.B, lon.C, 5000.0, lon.E), rel=1e-12)
    # Combined forces stay inside the friction ellipse with semi-axes D_x, D_y.
    d_x, d_y = mu * fz, mu / MU_N * (lat.a1 * fz + lat.a2) * fz
    inside = fz > 1.0
    assert np.all((fx_t[inside] / d_x[inside]) ** 2 + (fy_t[inside] / d_y[inside]) ** 2 <= 1.0 + 1e-9)
    assert N_TYRE == TP.size


@pytest.mark.parametrize("p", [0.0, BURCKHARDT_MU_SLIP_EXPONENT, 1.0])
def test_road_friction_scales_stiffness_peak_and_peak_slip_as_powers_of_mu(p):
    # F(s; μ) = μ·F_ref(s/μ^p): stiffness ∝ μ^(1−p), peak force ∝ μ, peak slip ∝ μ^p, at every load,
    # both directions. p = 0 is the former simulator (D alone scaled), p = 1 pure similarity.
    tp = tyre_params(VEH.pacejka_lateral, VEH.pacejka_longitudinal, VEH.mass_kg * G / 4.0, p)
    lat, lon = VEH.pacejka_lateral, VEH.pacejka_longitudinal
    k_pk, a_pk = peak_slip(lon.B, lon.C, lon.E), peak_slip(lat.B, lat.C, lat.E)
    out = np.zeros(2)
    h = 1e-7
    for fz in (2500.0, 5616.0, 8000.0):
        d_y_ref = (lat.a1 * fz + lat.a2) / MU_N * fz
        for mu in (0.2, 0.3, 0.6, 1.0, 1.2):
            scale = mu ** p
            _combined(h, 0.0, fz, mu, tp, out)
            assert out[0] / h == pytest.approx(mu ** (1.0 - p) * lon.B * lon.C * fz, rel=1e-5)
            _combined(0.0, h, fz, mu, tp, out)
            assert out[1] / h == pytest.approx(mu ** (1.0 - p) * lat.B * lat.C * d_y_ref, rel=1e-5)
            for sign in (1.0, -1.0):
                kappa = sign * np.linspace(0.0, 3.0 * k_pk * scale, 30001)
                fx = np.array([_combined(k, 0.0, fz, mu, tp, out) or out[0] for k in kappa])
                j = np.argmax(np.abs(fx))
                assert abs(fx[j]) == pytest.approx(mu * fz, rel=1e-9)
                assert kappa[j] == pytest.approx(sign * scale * k_pk, rel=1e-3)
                alpha = sign * np.linspace(0.0, 3.0 * a_pk * scale, 30001)
                fy = np.array([_combined(0.0, a, fz, mu, tp, out) or out[1] for a in alpha])
                j = np.argmax(np.abs(fy))
                assert abs(fy[j]) == pytest.approx(mu * d_y_ref, rel=1e-9)
                assert alpha[j] == pytest.approx(sign * scale * a_pk, rel=1e-3)
    # At μ = 1 the curve is the reference whatever p.
    ref = tyre_params(VEH.pacejka_lateral, VEH.pacejka_longitudinal, VEH.mass_kg * G / 4.0, 0.0)
    out_ref = np.zeros(2)
    for kappa, alpha in ((-0.3, 0.0), (0.05, 0.0), (0.0, 0.12), (-0.1, -0.06)):
        _combined(kappa, alpha, 5616.0, 1.0, tp, out)
        _combined(kappa, alpha, 5616.0, 1.0, ref, out_ref)
        np.testing.assert_array_equal(out, out_ref)


# --------------------------------------------------------------------------- twins: vehicle


def _derivs_twin(x, u, mu):
    """Two-track derivatives in numpy from the dataclasses (sim/vehicle.py docstring equations)."""
    m, l, h, d = VEH.mass_kg, VEH.wheelbase_m, VEH.cg_height_m, VEH.roll_axis_height_m
    a1, a2, rw = VEH.a1_m, VEH.a2_m, VEH.wheel_radius_m
    kf, kr = VEH.roll_stiffness_front_n_m_rad, VEH.roll_stiffness_rear_n_m_rad
    k_net = kf + kr - m * G * (h - d)
    c_tot = 2 * CH.roll_damping_ratio * math.sqrt(k_net * CH.roll_inertia_kg_m2)
    cf, cr = c_tot * kf / (kf + kr), c_tot * kr / (kf + kr)
    xi = np.array([a1, a1, -a2, -a2])
    yi = 0.5 * np.array([VEH.track_front_m, -VEH.track_front_m, VEH.track_rear_m, -VEH.track_rear_m])
    delta = np.array([u[U_DSW] / VEH.steering_ratio] * 2 + [u[U_DR]] * 2)
    phi, phid = x[X_PHI], x[X_PHID]
    fz0 = 0.5 * m * G * np.array([a2, a2, a1, a1]) / l
    dfx = 0.5 * m * x[X_AXF] * h / l * np.array([-1, -1, 1, 1])
    dfy_f = (m * x[X_AYF] * d * a2 / l + kf * phi + cf * phid) / VEH.track_front_m
    dfy_r = (m * x[X_AYF] * d * a1 / l + kr * phi + cr * phid) / VEH.track_rear_m
    fz = np.maximum(fz0 + dfx + np.array([-dfy_f, dfy_f, -dfy_r, dfy_r]), 0.0)
    vxi = x[X_VX] - x[X_R] * yi
    vyi = x[X_VY] + x[X_R] * xi
    v_long = vxi * np.cos(delta) + vyi * np.sin(delta)
    v_lat = -vxi * np.sin(delta) + vyi * np.cos(delta)
    den = np.maximum(np.abs(v_long), 1.0)
    kappa = (x[X_W:X_W + 4] * rw - v_long) / den
    alpha = -np.arctan2(v_lat, den)
    fxw, fyw = _combined_twin(kappa, alpha, fz, mu)
    fxb = fxw * np.cos(delta) - fyw * np.sin(delta)
    fyb = fxw * np.sin(delta) + fyw * np.cos(delta)
    drag = 0.5 * VEH.air_density_kg_m3 * VEH.drag_coefficient * VEH.frontal_area_m2 * x[X_VX] * abs(x[X_VX])
    ax = (fxb.sum() - drag) / m
    ay = (fyb.sum() + u[U_FDY]) / m
    dx = np.zeros(N_STATE)
    dx[0] = x[X_VX] * math.cos(x[X_PSI]) - x[X_VY] * math.sin(x[X_PSI])
    dx[1] = x[X_VX] * math.sin(x[X_PSI]) + x[X_VY] * math.cos(x[X_PSI])
    dx[X_PSI] = x[X_R]
    dx[X_VX] = ax + x[X_VY] * x[X_R]
    dx[X_VY] = ay - x[X_VX] * x[X_R]
    dx[X_R] = ((xi * fyb - yi * fxb).sum() + u[U_MDZ]) / VEH.yaw_inertia_kg_m2
    dx[X_PHI] = phid
    dx[X_PHID] = (m * (h - d) * (ay * math.cos(phi) + G * math.sin(phi)) - (kf + kr) * phi
                  - (cf + cr) * phid) / CH.roll_inertia_kg_m2
    m_roll = np.where(x[X_W:X_W + 4] > 0, VEH.rolling_resistance * fz * rw, 0.0)
    dx[X_W:X_W + 4] = (u[U_TD:U_TD + 4] - u[U_TB:U_TB + 4] - m_roll - rw * fxw) / VEH.wheel_inertia_kg_m2
    dx[X_AXF] = (ax - x[X_AXF]) / CH.load_transfer_lag_s
    dx[X_AYF] = (ay - x[X_AYF]) / CH.load_transfer_lag_s
    return dx, np.vstack([fz, kappa, alpha, fxw, fyw, den]), (ax, ay)


def _random_state(rng):
    x = np.zeros(N_STATE)
    x[X_PSI] = rng.uniform(-3, 3)
    x[X_VX] = rng.uniform(0.5, 30.0)
    x[X_VY] = rng.uniform(-1.0, 1.0)
    x[X_R] = rng.uniform(-0.6, 0.6)
    x[X_PHI] = rng.uniform(-0.05, 0.05)
    x[X_PHID] = rng.uniform(-0.2, 0.2)
    x[X_W:X_W + 4] = x[X_VX] / VEH.wheel_radius_m * rng.uniform(0.0, 1.3, 4)
    x[X_AXF] = rng.uniform(-9, 4)
    x[X_AYF] = rng.uniform(-9, 9)
    u = np.zeros(N_INPUT)
    u[U_DSW] = rng.uniform(-3, 3)
    u[U_DR] = rng.uniform(-0.05, 0.05)
    u[U_TD:U_TD + 4] = rng.uniform(0, 1500, 4)
    u[U_TB:U_TB + 4] = rng.uniform(0, 2500, 4)
    u[U_FDY] = rng.uniform(-200, 200)
    u[U_MDZ] = rng.uniform(-200, 200)
    return x, u, rng.uniform(0.2, 1.1, 4)


def test_vehicle_derivatives_match_numpy_twin():
    rng = np.random.default_rng(1)
    for _ in range(200):
        x, u, mu = _random_state(rng)
        dx, wh, aux = derivatives(x, u, mu, P)
        dx_t, wh_t, aux_t = _derivs_twin(x, u, mu)
        np.testing.assert_allclose(dx, dx_t, rtol=1e-10, atol=1e-8)
        for row, j in ((W_FZ, 0), (W_KAPPA, 1), (W_ALPHA, 2), (W_FX, 3), (W_FY, 4)):
            np.testing.assert_allclose(wh[row], wh_t[j], rtol=1e-10, atol=1e-8)
        np.testing.assert_allclose(aux, aux_t, rtol=1e-10, atol=1e-10)


def test_step_matches_twin_midpoint_and_implicit_wheels():
    rng = np.random.default_rng(2)
    for _ in range(50):
        x, u, mu = _random_state(rng)
        dt = 1e-3
        k1, _, _ = _derivs_twin(x, u, mu)
        xm = x + 0.5 * dt * k1
        xm[X_W:X_W + 4] = x[X_W:X_W + 4]
        k2, wh2, _ = _derivs_twin(xm, u, mu)
        expect = x + dt * k2
        # ∂F_x/∂ω by the same one-sided difference in κ, then the linearly implicit wheel step.
        fz, kappa, alpha, den = wh2[0], wh2[1], wh2[2], wh2[5]
        fx_hi, _ = _combined_twin(kappa + 1e-5, alpha, fz, mu)
        dfx_dw = (fx_hi - wh2[3]) / 1e-5 * VEH.wheel_radius_m / den
        stiff = np.maximum(dfx_dw, 0.0) * VEH.wheel_radius_m / VEH.wheel_inertia_kg_m2
        expect[X_W:X_W + 4] = np.maximum(x[X_W:X_W + 4] + dt * k2[X_W:X_W + 4] / (1 + dt * stiff), 0.0)
        got = x.copy()
        _step(got, u, mu, P, dt, np.zeros(N_STATE), np.zeros(N_STATE), np.zeros(N_STATE),
              np.zeros((N_WHEEL_OUT, 4)), np.zeros((N_WHEEL_OUT, 4)), np.zeros(N_AUX), np.zeros(N_AUX),
              np.zeros(2))
        np.testing.assert_allclose(got, expect, rtol=1e-9, atol=1e-9)


def test_wheel_step_is_stable_at_low_speed():
    # At 1.2 m/s the wheel mode is ~10 000 1/s: an explicit 1 ms step would blow up.
    x = np.zeros(N_STATE)
    x[X_VX] = 1.2
    x[X_W:X_W + 4] = 1.5 / VEH.wheel_radius_m
    u = np.zeros(N_INPUT)
    scratch = [np.zeros(N_STATE) for _ in range(3)] + [np.zeros((N_WHEEL_OUT, 4)) for _ in range(2)]
    scratch += [np.zeros(N_AUX), np.zeros(N_AUX), np.zeros(2)]
    for _ in range(200):
        _step(x, u, np.ones(4), P, 1e-3, *scratch)
    assert np.all(np.isfinite(x))
    assert np.allclose(x[X_W:X_W + 4] * VEH.wheel_radius_m, x[X_VX], atol=0.01)


# --------------------------------------------------------------------------- twins: road, ESC


def test_road_mu_matches_twin():
    road = Road(mu_left=0.3, mu_right=1.0, step_x_m=10.0, mu_left_after=0.5, mu_right_after=0.8).params()
    rng = np.random.default_rng(3)
    xs, ys = rng.uniform(-20, 40, 500), rng.uniform(-3, 3, 500)
    twin = np.where(xs >= 10.0, np.where(ys > 0, 0.5, 0.8), np.where(ys > 0, 0.3, 1.0))
    got = np.array([_mu_at(a, b, road) for a, b in zip(xs, ys, strict=True)])
    np.testing.assert_array_equal(got, twin)


def _reference_speed_twin(ws, braking, ax, front_driven, rear_driven, dt, tau, margin):
    v = filt = ws[0].mean()
    out = []
    for k in range(ws.shape[0]):
        if braking[k]:
            cand = ws[k].max()
        elif not rear_driven:
            cand = ws[k, 2:].mean()
        elif not front_driven:
            cand = ws[k, :2].mean()
        else:
            cand = ws[k].min()
        filt += dt / (tau + dt) * (cand - filt)
        lim = (abs(ax[k]) + margin) * dt
        v += float(np.clip(filt - v, -lim, lim))
        out.append(v)
    return np.array(out)


@pytest.mark.parametrize("front,rear", [(True, False), (False, True), (True, True)])
def test_reference_speed_matches_twin(front, rear):
    rng = np.random.default_rng(4)
    n = 400
    ws = 10 + np.cumsum(rng.normal(0, 0.05, (n, 4)), axis=0)
    braking = rng.uniform(size=n) < 0.3
    ax = rng.normal(0, 3, n)
    out = np.zeros(n)
    _reference_speed(ws, braking, ax, front, rear, 0.01, 0.05, 1.0, out)
    np.testing.assert_allclose(out, _reference_speed_twin(ws, braking, ax, front, rear, 0.01, 0.05, 1.0),
                               rtol=1e-12)


def test_ou_matches_twin_and_has_its_variance():
    rng = np.random.default_rng(5)
    w = rng.standard_normal(200000)
    a, b = math.exp(-1e-3 / 0.5), math.sqrt(1 - math.exp(-2e-3 / 0.5))
    out = np.zeros(w.size)
    _ou(w, a, b, out)
    twin = np.zeros(w.size)
    prev = 0.0
    for k in range(2000):
        prev = a * prev + b * w[k]
        twin[k] = prev
    np.testing.assert_allclose(out[:2000], twin[:2000], rtol=1e-12)
    assert np.std(out) == pytest.approx(1.0, rel=0.15)


@pytest.mark.parametrize("abs_mode", ["slip_window", "wheel_decel"])
def test_actuators_match_python_twin(abs_mode):
    ch = ChassisOptions(abs_mode=abs_mode)
    rng = np.random.default_rng(6)
    twin = naive.ActuatorTwin(ch, VEH.wheel_radius_m)
    st = act.actuator_state()
    ap = act.actuator_params(ch)
    u = np.zeros(N_INPUT)
    cmd = np.zeros(drv.N_CMD)
    x = np.zeros(N_STATE)
    wh = np.zeros((8, 4))
    seen_modes = set()
    for _ in range(3000):
        cmd[drv.C_DRIVE] = rng.choice([0.0, rng.uniform(0, 3000)])
        cmd[drv.C_BRAKE] = rng.choice([0.0, rng.uniform(0, 8000)])
        x[X_VX] = rng.uniform(0, 20)
        wh[W_KAPPA] = rng.uniform(-0.3, 0.2, 4)
        # Wheel speed steps of ±0.15 rad/s in 1 ms: ±50 m/s² at the rim, either side of the trigger.
        x[X_W:X_W + 4] = np.maximum(x[X_W:X_W + 4] + rng.uniform(-0.15, 0.15, 4), 0.0)
        x[X_AXF] = rng.uniform(-10.0, 2.0)
        act._actuate(cmd, x, wh, P, ap, st, u, 1e-3)
        td, tb = twin.step(cmd[drv.C_DRIVE], cmd[drv.C_BRAKE], x[X_VX], wh[W_KAPPA], x[X_W:X_W + 4],
                           x[X_AXF], 1e-3)
        np.testing.assert_allclose(u[U_TD:U_TD + 4], td, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(u[U_TB:U_TB + 4], tb, rtol=1e-12, atol=1e-9)
        seen_modes.update(int(m) for m in st[act.AS_MODE:act.AS_MODE + 4])
    assert seen_modes == {0, 1, 2}


# --------------------------------------------------------------------------- twins: driver


def _driver_series(dp, t, x=None):
    ds = drv.driver_state()
    cmd = np.zeros(drv.N_CMD)
    x = np.zeros(N_STATE) if x is None else x
    out = []
    for tk in t:
        drv._driver(tk, x, P, dp, ds, cmd, 1e-3)
        out.append(cmd.copy())
    return np.array(out)


def test_driver_open_loop_steering_matches_formulas():
    t = np.arange(0, 20, 1e-3)
    for name in ("sine_steer", "sine_sweep"):
        m = MANOEUVRE_TABLE[name]
        dp = driver_params(m, CH)
        d = m.driver
        tau = np.clip(t - d["T0"], 0, None)
        if name == "sine_steer":
            twin = d["AMP"] * np.sin(2 * np.pi * d["F0"] * tau)
        else:
            span = d["T1"] - d["T0"]
            twin = d["AMP"] * np.sin(2 * np.pi * (d["F0"] * tau + 0.5 * (d["F1"] - d["F0"]) * tau**2 / span))
        twin[t < d["T0"]] = 0.0
        got = _driver_series(dp, t)
        np.testing.assert_allclose(got[:, drv.C_SW], twin, atol=1e-12)
        np.testing.assert_allclose(got[:, drv.C_REAR], d.get("REAR_GAIN", 0.0) * twin / VEH.steering_ratio,
                                   atol=1e-12)
    dp = driver_params(MANOEUVRE_TABLE["steering_pad_ramp"], CH)
    dp[drv.D_SAT_DETECT] = 0.0
    got = _driver_series(dp, t)
    np.testing.assert_allclose(got[:, drv.C_SW], np.radians(2.0) * np.clip(t - 3.0, 0, None), atol=1e-12)


def test_driver_pure_pursuit_and_speed_pi_match_twin():
    m = MANOEUVRE_TABLE["steady_cornering"]
    dp = driver_params(m, CH)
    rng = np.random.default_rng(7)
    for _ in range(100):
        x = np.zeros(N_STATE)
        x[0], x[1] = rng.uniform(-5, 5), rng.uniform(-5, 5)
        x[X_PSI] = rng.uniform(-0.3, 0.3)
        x[X_VX] = rng.uniform(3, 15)
        ds = drv.driver_state()
        cmd = np.zeros(drv.N_CMD)
        drv._driver(0.0, x, P, dp, ds, cmd, 1e-3)
        cx, cy, r = 0.0, CIRCLE_R_M, CIRCLE_R_M
        look = max(6.0, 0.8 * x[X_VX])
        th = math.atan2(x[1] - cy, x[0] - cx) + look / r
        tx, ty = cx + r * math.cos(th), cy + r * math.sin(th)
        err = math.hypot(x[0] - cx, x[1] - cy) - r
        a = (math.atan2(ty - x[1], tx - x[0]) - x[X_PSI] + math.pi) % (2 * math.pi) - math.pi
        delta = math.atan(2 * VEH.wheelbase_m * math.sin(a) / math.hypot(tx - x[0], ty - x[1]))
        delta += 0.01 * float(np.clip(err * 1e-3, -5.0, 5.0))
        assert cmd[drv.C_SW] == pytest.approx(delta * VEH.steering_ratio, abs=1e-12)
        # PI with feed-forward (first step: integral = error·dt).
        v_t, slope = 5.0, 0.0
        e = v_t - x[X_VX]
        drag = 0.5 * VEH.air_density_kg_m3 * VEH.drag_coefficient * VEH.frontal_area_m2 * x[X_VX] ** 2
        rolling = VEH.rolling_resistance * VEH.mass_kg * G
        force = VEH.mass_kg * (1.0 * e + 0.3 * e * 1e-3 + slope) + drag + rolling
        if force >= 0:
            assert cmd[drv.C_DRIVE] == pytest.approx(min(force * VEH.wheel_radius_m, CH.max_drive_torque_n_m))
            assert cmd[drv.C_BRAKE] == 0.0
        else:
            assert cmd[drv.C_BRAKE] == pytest.approx(-force * VEH.wheel_radius_m)
            assert cmd[drv.C_DRIVE] == 0.0


def test_driver_events_match_twin():
    # Braking: demand ramps to m·decel·r_s over the rise time, released (for good) below v_release.
    m = MANOEUVRE_TABLE["braking_mu_step_strong"]
    dp = driver_params(m, CH)
    ds = drv.driver_state()
    cmd = np.zeros(drv.N_CMD)
    x = np.zeros(N_STATE)
    full = VEH.mass_kg * 10.0 * VEH.wheel_radius_m
    for t, v, expect in ((0.5, 13.0, None), (1.0, 13.0, 0.0), (1.075, 12.0, 0.5 * full), (1.5, 8.0, full),
                         (2.0, 1.4, 0.0), (2.1, 1.6, 0.0)):
        x[X_VX] = v
        drv._driver(t, x, P, dp, ds, cmd, 1e-3)
        if expect is None:
            assert cmd[drv.C_BRAKE] == 0.0 and cmd[drv.C_DRIVE] > 0.0
        else:
            assert cmd[drv.C_BRAKE] == pytest.approx(expect, rel=1e-12, abs=1e-9)
            assert cmd[drv.C_DRIVE] == 0.0
    # Throttle: min(torque limit, power limit · r_s / v) between the event times, then coasting.
    dp = driver_params(MANOEUVRE_TABLE["acceleration"], CH)
    ds = drv.driver_state()
    for t, v in ((2.0, 6.0), (4.0, 25.0), (7.0, 25.0)):
        x[X_VX] = v
        drv._driver(t, x, P, dp, ds, cmd, 1e-3)
        expect = min(CH.max_drive_torque_n_m, CH.max_power_w * VEH.wheel_radius_m / v) if t < 6.0 else 0.0
        assert cmd[drv.C_DRIVE] == pytest.approx(expect, rel=1e-12)
        assert cmd[drv.C_BRAKE] == 0.0


def test_public_wrappers_agree_with_kernels():
    out = np.zeros(2)
    _combined(-0.08, 0.03, 6000.0, 0.8, TP, out)
    assert combined_forces(-0.08, 0.03, 6000.0, 0.8, TP) == (out[0], out[1])
    road = Road(step_x_m=5.0, mu_left_after=0.3, mu_right_after=0.4).params()
    assert (mu_at(4.9, 1.0, road), mu_at(5.0, 1.0, road), mu_at(5.0, -1.0, road)) == (1.0, 0.3, 0.4)


def test_run_kernel_matches_its_python_twin():
    # The orchestration loop, compiled and as plain python over the same arrays.
    m = MANOEUVRE_TABLE["cornering_braking"]
    n = 300
    args = (P, driver_params(m, CH), act.actuator_params(CH), m.road.params())
    outs = []
    for fn in (_run, getattr(_run, "py_func", _run)):
        rec = np.zeros((n, len(RECORD_COLUMNS)))
        rows = fn(*args, initial_state(m, VEH, CH), drv.driver_state(), act.actuator_state(),
                  np.zeros((n, 2)), DT_S, rec)
        outs.append(rec[:rows])
    np.testing.assert_allclose(outs[0], outs[1], rtol=1e-9, atol=1e-9)


# --------------------------------------------------------------------------- physics


def test_straight_driving_keeps_beta_zero_and_speed_steady(drives):
    d = drives["straight"]
    late = d["t_s"] > 2.0
    assert np.max(np.abs(d["beta_rad"][late])) < math.radians(0.05)
    assert np.max(np.abs(d["v_x_m_s"][late] - 20.0)) < 0.05
    assert np.max(np.abs(d["y_m"])) < 0.05


def test_steady_cornering_kinematics_roll_and_understeer(drives):
    d = drives["steady_cornering"]
    ay, vx = d["a_y_m_s2"], d["v_x_m_s"]
    radius = np.hypot(d["x_m"], d["y_m"] - CIRCLE_R_M)
    quasi = (d["t_s"] > 3.0) & (ay > 1.0) & (ay < 7.0)
    # a_y = V² cos β / R: the centripetal acceleration seen in body axes; the path follower
    # holds the 30 m radius, so a_y ≈ v²/R with the nominal radius too.
    speed2 = vx**2 + d["v_y_m_s"] ** 2
    np.testing.assert_allclose(ay[quasi], (speed2 * np.cos(d["beta_rad"]) / radius)[quasi], rtol=0.01)
    assert np.max(np.abs(radius[quasi] - CIRCLE_R_M)) < 0.2
    np.testing.assert_allclose(ay[quasi], vx[quasi] ** 2 / CIRCLE_R_M, rtol=0.02)
    # β: the kinematic a2/R at low speed, falling with a_y, a few degrees at most.
    low = quasi & (ay < 1.5)
    assert np.mean(d["beta_rad"][low]) == pytest.approx(VEH.a2_m / CIRCLE_R_M, rel=0.3)
    assert np.all(np.abs(d["beta_rad"]) < math.radians(5.0))
    assert np.all(np.diff(d["beta_rad"][quasi][::500]) < 0)
    # Roll: a left turn (a_y > 0) rolls the body to the right (φ > 0, ISO 8855), at the
    # steady-state roll gradient of the vehicle.
    assert np.all(d["roll_rad"][quasi] > 0)
    np.testing.assert_allclose(d["roll_rad"][quasi] / ay[quasi], VEH.roll_gradient_rad_per_m_s2, rtol=0.02)
    # Understeer gradient K = d(δ − l/R)/d(a_y) > 0, growing with a_y (load transfer).
    excess = d["steering_wheel_angle_rad"] / VEH.steering_ratio - VEH.wheelbase_m / radius

    def gradient(lo, hi):
        s = (d["t_s"] > 3.0) & (ay > lo) & (ay < hi)
        return np.polyfit(ay[s], excess[s], 1)[0]

    assert gradient(2.0, 7.0) > 0.0
    assert gradient(5.0, 7.0) > gradient(2.0, 4.0)
    assert np.max(ay) > 7.5


def test_pitch_mode_is_off_by_default_and_tilts_only_the_body(drives):
    off = drives["braking_mu_step_strong"]
    for d in drives.values():
        assert not np.any(d["pitch_rad"]) and not np.any(d["pitch_rate_rad_s"])
    on = _drive("braking_mu_step_strong", ChassisOptions(pitch_mode=True))
    # Pitch feeds nothing back into the plane motion: every other column is bit-identical.
    for c in RECORD_COLUMNS:
        if c not in ("pitch_rad", "pitch_rate_rad_s"):
            assert np.array_equal(on[c], off[c]), c
    # Braking dives the nose (θ > 0, ISO 8855); on the low-μ part (ABS braking at ~2 m/s², from
    # 1 s after the brakes came on) the ≈ 1.3 Hz pitch mode averages to the steady state
    # K_θ θ = −m h a_x,meas, while it overshoots the brake onset (ζ = 0.5).
    theta, ax = on["pitch_rad"], on["a_x_m_s2"]
    ax_meas = ax * np.cos(theta) - G * np.sin(theta)
    steady = -VEH.pitch_gradient_rad_per_m_s2 * ax_meas
    braking = on["brake_torque_fl_n_m"] > 100.0
    t_on = on["t_s"][np.argmax(braking)]
    settled = braking & (on["t_s"] > t_on + 1.0) & (on["v_x_m_s"] > 2.0)
    assert settled.sum() > 1000 and np.all(theta[settled] > 0)
    assert np.mean(theta[settled]) == pytest.approx(np.mean(steady[settled]), rel=0.05)
    onset = (on["t_s"] > t_on) & (on["t_s"] < t_on + 0.5)
    assert np.max(theta[onset]) > 1.05 * np.max(steady[onset])
    # The IMU reads the tilted specific force (noise off): a_x cos θ − g sin θ.
    messages = ("IMU_Data", "SteeringAngle", "RearSteer", "WheelSpeeds", "BrakeTorques", "DriveTorques",
                "VehicleSpeed")
    steps = {m: np.arange(0, theta.size, 10) for m in messages}
    rec = np.column_stack([on[c] for c in RECORD_COLUMNS])
    imu = measure(rec, steps, SensorSpec(), np.random.default_rng(0), False, 1.0, DT_S)["IMU_Data"]
    k = steps["IMU_Data"]
    np.testing.assert_allclose(imu["AccelX"], ax_meas[k], rtol=0, atol=1e-12)
    imu_off = measure(np.column_stack([off[c] for c in RECORD_COLUMNS]), steps, SensorSpec(),
                      np.random.default_rng(0), False, 1.0, DT_S)["IMU_Data"]
    assert np.array_equal(imu_off["AccelX"], off["a_x_m_s2"][k])
    assert np.max(np.abs(imu["AccelX"] - imu_off["AccelX"])) > 0.2


#: The tyre sensitivity's simulator (README, *Sensitivity: the tyre's μ scaling*): the μ^p tyre
#: fitted to Burckhardt's curves and the ABS that regulates on it.
CH_BURCKHARDT = ChassisOptions(tyre_mu_slip_exponent=BURCKHARDT_MU_SLIP_EXPONENT, abs_mode="wheel_decel")


@pytest.fixture(scope="module")
def burckhardt_braking():
    return _drive("braking_mu_step_strong", CH_BURCKHARDT)


def _low_mu_braking(d):
    """Samples braking with both left wheels on μ = 0.3 above 2 m/s."""
    braking = d["brake_torque_fl_n_m"] > 100.0
    return braking & (d["mu_max_fl"] < 0.5) & (d["mu_max_rl"] < 0.5) & (d["v_x_m_s"] > 2.0)


def _low_mu_peak_slip(chassis: ChassisOptions) -> float:
    """The longitudinal peak slip on μ = 0.3, 0.3^p·κ_pk, negative (braking)."""
    lon = VEH.pacejka_longitudinal
    return -(0.3 ** chassis.tyre_mu_slip_exponent) * peak_slip(lon.B, lon.C, lon.E)


@pytest.mark.parametrize("tyre", ["default", "burckhardt"])
def test_braking_deceleration_limited_by_mu_and_abs_bounds_slip(drives, burckhardt_braking, tyre):
    d = drives["braking_mu_step_strong"] if tyre == "default" else burckhardt_braking
    braking = d["brake_torque_fl_n_m"] > 100.0
    high = braking & (d["mu_max_rl"] > 0.9) & (d["mu_max_fl"] > 0.9)
    low = _low_mu_braking(d)
    drag = 0.5 * VEH.air_density_kg_m3 * VEH.drag_coefficient * VEH.frontal_area_m2 * d["v_x_m_s"] ** 2
    limit = 1.0 * G + drag / VEH.mass_kg + 0.05
    assert np.all(-d["a_x_m_s2"][high] <= limit[high])
    assert np.max(-d["a_x_m_s2"][high]) > 0.85 * G
    assert np.all(-d["a_x_m_s2"][low] <= 0.3 * G + drag[low] / VEH.mass_kg + 0.05)
    assert np.mean(-d["a_x_m_s2"][low]) > 0.6 * 0.3 * G
    # ABS: slips stay near the peak, wheels lock only for moments at the μ step.
    active = braking & (d["v_x_m_s"] > CH.abs_min_speed_m_s)
    for w in WHEELS:
        slip = d[f"slip_{w}"][active]
        assert np.mean(slip < -0.3) < 0.05
        locked = np.concatenate([[0], (slip < -0.9).astype(int), [0]])
        runs = np.flatnonzero(np.diff(locked) == -1) - np.flatnonzero(np.diff(locked) == 1)
        assert runs.size == 0 or runs.max() * DT_S < 0.1


def test_wheel_decel_abs_regulates_around_the_low_mu_peak_of_the_burckhardt_tyre(burckhardt_braking):
    # On μ = 0.3 the μ^p tyre peaks at 0.3^p·κ_pk ≈ −0.076: the wheel-deceleration trigger keeps the
    # wheels cycling around it, using most of the grip (measured: 2.4–2.5 % of samples beyond twice
    # the peak slip, F_x/(μF_z) 0.76–0.78).
    d = burckhardt_braking
    kappa_pk = _low_mu_peak_slip(CH_BURCKHARDT)
    low = _low_mu_braking(d)
    for w in WHEELS:
        sel = low & (d[f"mu_max_{w}"] < 0.5)
        slip = d[f"slip_{w}"][sel]
        assert abs(np.median(slip)) < abs(kappa_pk)
        assert np.mean(slip < 2.0 * kappa_pk) < 0.08
        use = -d[f"f_x_{w}_n"][sel] / (0.3 * d[f"f_z_{w}_n"][sel])
        assert np.mean(use) > 0.73


def test_slip_window_abs_overruns_the_low_mu_peak_of_the_burckhardt_tyre():
    # Why the μ^p tyre needs the other ABS: the window −0.16 / −0.06, set around the dry peak,
    # lets the wheels run past twice the μ = 0.3 peak slip far more often (measured 16–17 %).
    chassis = dataclasses.replace(CH_BURCKHARDT, abs_mode="slip_window")
    d = _drive("braking_mu_step_strong", chassis)
    kappa_pk = _low_mu_peak_slip(chassis)
    low = _low_mu_braking(d)
    for w in WHEELS:
        slip = d[f"slip_{w}"][low & (d[f"mu_max_{w}"] < 0.5)]
        assert np.mean(slip < 2.0 * kappa_pk) > 0.10


def test_defaults_are_the_old_tyre_and_the_slip_window_abs():
    # Default p = 0: D alone scales with μ (the whole curve is μ times the μ = 1 curve, peak slip
    # fixed), and the ABS is the fixed slip window; both are what the accuracy tables are built on.
    assert CH.tyre_mu_slip_exponent == 0.0 and CH.abs_mode == "slip_window"
    assert P[P_TYRE + T_P] == 0.0 and act.actuator_params(CH)[act.AP_ABS_MODE] == act.ABS_SLIP_WINDOW
    out, ref = np.zeros(2), np.zeros(2)
    for kappa, alpha in ((-0.3, 0.0), (-0.05, 0.02), (0.0, 0.12), (-0.14, -0.06)):
        for fz in (2500.0, 5616.0):
            _combined(kappa, alpha, fz, 1.0, TP, ref)
            for mu in (0.3, 0.6):
                _combined(kappa, alpha, fz, mu, TP, out)
                np.testing.assert_allclose(out, mu * ref, rtol=1e-12)


def test_without_abs_the_wheels_lock():
    d = _drive("braking_mu_step_strong", ChassisOptions(abs_enabled=False))
    braking = (d["brake_torque_fl_n_m"] > 100.0) & (d["v_x_m_s"] > 2.0)
    assert np.mean(d["slip_fl"][braking] < -0.9) > 0.3


def test_mu_split_braking_yaws_towards_high_mu(drives):
    d = drives["braking_mu_split"]
    braking = (d["brake_torque_fr_n_m"] > 100.0) & (d["v_x_m_s"] > 2.0)
    assert np.all(d["mu_max_fl"][:100] == 0.3) and np.all(d["mu_max_fr"][:100] == 1.0)
    assert np.mean(d["yaw_rate_rad_s"][braking]) < -0.05  # right side (high μ) is y < 0
    assert d["psi_rad"][-1] < -0.05
    assert np.sum(d["f_x_fr_n"][braking]) < np.sum(d["f_x_fl_n"][braking])  # more brake force right


def test_acceleration_is_traction_limited():
    d = _drive("acceleration")
    full = (d["t_s"] > 1.5) & (d["t_s"] < 3.0)
    fz_front = d["f_z_fl_n"][full] + d["f_z_fr_n"][full]
    assert np.all(d["a_x_m_s2"][full] * VEH.mass_kg < 1.02 * fz_front)  # FWD: ≤ μ·F_z,front
    assert np.mean(d["a_x_m_s2"][full]) > 3.0
    assert np.max(d["slip_fl"]) < 0.3  # traction control


# --------------------------------------------------------------------------- log and truth


def _read_log(path):
    frames = {}
    for msg in can.LogReader(str(path)):
        m = DB.get_message_by_frame_id(msg.arbitration_id)
        frames.setdefault(m.name, []).append((msg.timestamp, bytes(msg.data), m.decode(msg.data)))
    return frames


def test_log_decodes_at_cycle_times_with_valid_counters_and_crc(sim_files):
    _, noisy = sim_files
    frames = _read_log(noisy.log_path)
    assert set(frames) == {"IMU_Data", "SteeringAngle", "RearSteer", "WheelSpeeds", "BrakeTorques",
                           "DriveTorques", "VehicleSpeed"}
    assert noisy.frames == sum(len(v) for v in frames.values())
    all_t = []
    for name, rows in frames.items():
        t = np.array([r[0] for r in rows])
        all_t.append(t)
        cycle = DB.get_message_by_name(name).cycle_time / 1000.0
        periods = np.diff(t)
        assert np.mean(periods) == pytest.approx(cycle, rel=1e-3)
        assert np.all(np.abs(periods - cycle) < 0.0005)
        assert t[0] < cycle + 0.0005
        assert len(t) == pytest.approx(noisy.duration_s / cycle, abs=1.5)
        counter = next(s for s in rows[0][2] if s.endswith("_Counter"))
        c = np.array([r[2][counter] for r in rows])
        assert np.all(np.diff(c) % 16 == 1)
        assert all(is_sealed(r[1]) for r in rows)
    merged = np.concatenate(all_t)
    assert np.all(np.diff(np.sort(merged)) >= 0)


def test_noise_free_log_carries_quantised_truth(sim_files):
    clean, _ = sim_files
    truth = _read_truth(clean.truth_path)
    frames = _read_log(clean.log_path)
    t_truth = truth["t_s"]

    def at(t_frames, col):  # truth sampled every 4 ms; frames sampled on the 1 ms grid
        return np.interp(t_frames, t_truth, truth[col])

    sas = frames["SteeringAngle"]
    t = np.array([r[0] for r in sas])
    angle = np.array([r[2]["SteeringWheelAngle"] for r in sas])
    np.testing.assert_allclose(angle, np.degrees(at(t, "steering_wheel_angle_rad")), atol=0.2)
    ws = frames["WheelSpeeds"]
    t = np.array([r[0] for r in ws])
    for w in WHEELS:
        got = np.array([r[2][f"WheelSpeed{w.upper()}"] for r in ws]) / 3.6
        np.testing.assert_allclose(got, at(t, f"wheel_speed_{w}_m_s"), atol=0.05)
    imu = frames["IMU_Data"]
    t = np.array([r[0] for r in imu])
    phi = at(t, "roll_rad")
    ay_meas = np.array([r[2]["AccelY"] for r in imu])
    expect = at(t, "a_y_m_s2") * np.cos(phi) + G * np.sin(phi)
    np.testing.assert_allclose(ay_meas, expect, atol=0.05)
    # The roll's gravity term is there: eq. (6) of the sideslip paper recovers a_y.
    assert np.max(np.abs(G * np.sin(phi))) > 0.2
    corrected = ay_meas / np.cos(phi) - G * np.tan(phi)
    np.testing.assert_allclose(corrected, at(t, "a_y_m_s2"), atol=0.05)
    vs = frames["VehicleSpeed"]
    t = np.array([r[0] for r in vs])
    ref = np.array([r[2]["ReferenceSpeed"] for r in vs]) / 3.6
    assert np.max(np.abs(ref - at(t, "v_x_m_s"))[t > 1.0]) < 0.2


def test_noise_makes_measurements_differ_and_is_plausible(sim_files):
    clean, noisy = sim_files
    a = np.array([r[2]["YawRate"] for r in _read_log(clean.log_path)["IMU_Data"]])
    b = np.array([r[2]["YawRate"] for r in _read_log(noisy.log_path)["IMU_Data"]])
    diff = np.radians(b - a)
    assert np.std(diff) == pytest.approx(math.sqrt(2.99e-4), rel=0.15)
    beta_clean, beta_noisy = (_read_truth(r.truth_path)["beta_rad"] for r in (clean, noisy))
    assert np.array_equal(beta_clean, beta_noisy)


def test_truth_file_columns_finite_and_4ms(sim_files):
    clean, _ = sim_files
    truth = _read_truth(clean.truth_path)
    required = ["t_s", "v_x_m_s", "v_y_m_s", "beta_rad", "yaw_rate_rad_s", "a_x_m_s2", "a_y_m_s2",
                "roll_rad", "steering_wheel_angle_rad"]
    required += [f"{k}_{w}" for k in ("mu_max", "slip") for w in WHEELS]
    required += [f"{k}_{w}_n" for k in ("f_x", "f_z") for w in WHEELS]
    assert all(c in truth for c in required)
    assert all(np.all(np.isfinite(v)) for v in truth.values())
    np.testing.assert_allclose(np.diff(truth["t_s"]), 0.004, atol=1e-9)
    assert truth["t_s"][-1] == pytest.approx(34.0)
    np.testing.assert_allclose(truth["beta_rad"], np.arctan2(truth["v_y_m_s"], truth["v_x_m_s"]), atol=1e-9)


def test_same_seed_gives_identical_files_other_seed_not(tmp_path):
    runs = [simulate("braking_mu_split", VEH, tmp_path / str(k), seed=s) for k, s in enumerate((5, 5, 6))]
    assert runs[0].log_path.read_bytes() == runs[1].log_path.read_bytes()
    assert runs[0].truth_path.read_bytes() == runs[1].truth_path.read_bytes()
    assert runs[0].log_path.read_bytes() != runs[2].log_path.read_bytes()


def test_every_manoeuvre_is_listed_and_unknown_names_fail(tmp_path):
    assert set(MANOEUVRES) == {
        "sine_steer", "sine_sweep", "steady_cornering", "cornering_braking", "steering_pad_ramp",
        "steering_pad_ramp_medium_mu", "fast_lane_change",
        "acceleration", "braking_mu_step_strong", "braking_mu_step_gentle", "braking_mu_step_low_high",
        "braking_mu_split", "straight"}
    with pytest.raises(ValueError, match="unknown manoeuvre"):
        simulate("donut", VEH, tmp_path)


@pytest.mark.parametrize("name", sorted(MANOEUVRE_TABLE))
def test_every_manoeuvre_simulates_finite(name, tmp_path):
    res = simulate(name, VEH, tmp_path, seed=1)
    truth = _read_truth(res.truth_path)
    assert all(np.all(np.isfinite(v)) for v in truth.values())
    assert res.frames > 0 and res.duration_s > 3.0
    assert np.max(np.abs(truth["beta_rad"])) < math.radians(10.0)


def test_the_command_line_names_the_manoeuvres_without_importing_the_simulator():
    """The CLI's help lists the manoeuvres from ``manoeuvre_names``; importing the simulator for it
    decorated numba kernels before the service chose its cache folder ("comes too late" on every
    start with NUMBA_CACHE_DIR set, a reviewing helper's run)."""
    import subprocess
    import sys

    from estimator_rt.manoeuvre_names import MANOEUVRE_NAMES
    from estimator_rt.sim.manoeuvres import MANOEUVRES

    assert MANOEUVRE_NAMES == tuple(MANOEUVRES)
    code = ("import sys; from estimator_rt import cli, realtime; cli.build_parser(); "
            "print([m for m in sys.modules if m.startswith('estimator_rt.sim') "
            "or m in realtime._KERNEL_MODULES])")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 0 and proc.stdout.strip() == "[]", proc.stdout + proc.stderr
