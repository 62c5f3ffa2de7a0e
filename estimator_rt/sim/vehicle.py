"""Two-track vehicle with roll, load transfer and wheel dynamics: the simulator's plant.

Body (ISO 8855, horizontal plane at the CG; sideslip-kalman-thesis §7.1, eqs. (37)–(38)):

    m (v̇_x − v_y r) = Σ F_x,i − F_D,          F_D = ½ ρ C_x S v_x |v_x|   (eq. (35))
    m (v̇_y + v_x r) = Σ F_y,i + F_dist
    J_z ṙ           = Σ (x_i F_y,i − y_i F_x,i) + M_dist

with F_x,i, F_y,i the tyre forces of wheel i rotated by its steer angle into body axes. Wheel
slip angles and hub speeds follow the two-track congruence (thesis eq. (43)). Roll about the
roll axis (height d) of the whole mass, as the thesis' load-transfer formula assumes:

    I_φ φ̈ = m (h − d)(a_y cos φ + g sin φ) − K_φ φ − C_φ φ̇,

positive φ (left side up) in a left turn. With ``ChassisOptions.pitch_mode`` the body also
pitches, about a transverse axis at ground level (no anti-dive or anti-squat geometry):

    I_θ θ̈ = −m h (a_x cos θ − g sin θ) − K_θ θ − C_θ θ̇,

positive θ (nose down, ISO 8855) under braking; the bracket is the specific force along the
body x axis, the same form as the roll equation. Pitch feeds nothing back into the plane
motion (the lagged load transfer below stands in for the pitch and heave dynamics); it only
tilts the IMU (``sensors``). Without the pitch mode θ stays 0. Vertical loads (thesis eq. (49),
with the elastic part taken from the roll state instead of its steady state):

    F_z = F_z,0 ∓ ½ m a_x h / l ∓ (m a_y d l_other / l + K_φj φ + C_φj φ̇) / t_j,

with a_x, a_y lagged by ``load_transfer_lag_s``. Wheels (friction-particle-filter eq. (4)):

    I_w ω̇_i = M_D,i − M_B,i − M_R,i − r_s F_x,i,    M_R,i = f_r F_z,i r_s.

Integration: the body by the explicit midpoint rule (RK2); the wheels, stiff at low speed
(time constant I_w v_x / (C_κ r_s²) ≈ 0.1 ms at 1 m/s), by a linearly implicit Euler step on
the tyre force, so one fixed step of 1 ms is stable at any speed. Wheels never turn backwards:
the brake and rolling resistance hold a stopped wheel (forward driving only).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..config import G, VehicleConfig
from .options import DRIVE_FRONT_SHARE, ChassisOptions
from .tyre import N_TYRE, _combined, tyre_params

# ---------------------------------------------------------------------- parameter layout
P_M, P_IZ, P_A1, P_A2, P_TF, P_TR, P_H, P_D = 0, 1, 2, 3, 4, 5, 6, 7   # [kg] [kg·m²] [m]…
P_KF, P_KR, P_CF, P_CR, P_IPHI = 8, 9, 10, 11, 12  # roll stiffness [N·m/rad], damping [N·m·s/rad]
P_RW, P_IW, P_FR, P_DRAG, P_TAU = 13, 14, 15, 16, 17  # r_s [m], I_w, f_r, ½ρC_xS [kg/m], lag [s]
P_RATIO, P_DRIVE_FRONT = 18, 19
P_PITCH_ON, P_KTHETA, P_CTHETA, P_ITHETA = 20, 21, 22, 23  # 1: pitch mode; [N·m/rad] [N·m·s/rad] [kg·m²]
P_TYRE = 24  # the tyre vector (tyre.T_*) starts here
N_PARAMS = P_TYRE + N_TYRE

# ---------------------------------------------------------------------- state layout
X_X, X_Y, X_PSI = 0, 1, 2          # [m] [m] [rad] CG position and heading, earth axes
X_VX, X_VY, X_R = 3, 4, 5          # [m/s] [m/s] [rad/s] body-axis velocities, yaw rate
X_PHI, X_PHID = 6, 7               # [rad] [rad/s] roll angle (left side up > 0) and rate
X_W = 8                            # [rad/s] wheel spin rates ω_FL..ω_RR at 8..11
X_AXF, X_AYF = 12, 13              # [m/s²] lagged accelerations for the load transfer
X_THETA, X_THETAD = 14, 15         # [rad] [rad/s] pitch angle (nose down > 0) and rate
N_STATE = 16

# ---------------------------------------------------------------------- input layout
U_DSW, U_DR = 0, 1                 # [rad] hand-wheel angle, rear road-wheel angle
U_TD = 2                           # [N·m] drive torque per wheel at 2..5 (positive forward)
U_TB = 6                           # [N·m] brake torque magnitude per wheel at 6..9 (≥ 0)
U_FDY, U_MDZ = 10, 11              # [N] [N·m] road disturbance lateral force, yaw moment
N_INPUT = 12

# ---------------------------------------------------------------------- per-wheel outputs
W_FZ, W_KAPPA, W_ALPHA, W_FX, W_FY = 0, 1, 2, 3, 4   # [N] [-] [rad] [N] [N] (wheel frame)
W_VLONG, W_DFX_DW, W_DELTA = 5, 6, 7                 # [m/s] [N·s/rad] [rad]
N_WHEEL_OUT = 8
A_AX, A_AY = 0, 1                                    # [m/s²] CG accelerations, horizontal
N_AUX = 2

#: Speed floor of the slip denominators [m/s]; slips are meaningless below it.
V_MIN_SLIP = 1.0


def vehicle_params(vehicle: VehicleConfig, chassis: ChassisOptions) -> np.ndarray:
    """Parameter vector (layout ``P_*``) from the vehicle and the simulator's chassis options."""
    p = np.zeros(N_PARAMS)
    p[P_M], p[P_IZ] = vehicle.mass_kg, vehicle.yaw_inertia_kg_m2
    p[P_A1], p[P_A2] = vehicle.a1_m, vehicle.a2_m
    p[P_TF], p[P_TR] = vehicle.track_front_m, vehicle.track_rear_m
    p[P_H], p[P_D] = vehicle.cg_height_m, vehicle.roll_axis_height_m
    kf, kr = vehicle.roll_stiffness_front_n_m_rad, vehicle.roll_stiffness_rear_n_m_rad
    p[P_KF], p[P_KR] = kf, kr
    p[P_IPHI] = chassis.roll_inertia_kg_m2
    # Critical damping of the roll mode uses the stiffness net of the gravity (pendulum) term.
    k_net = kf + kr - vehicle.mass_kg * G * (vehicle.cg_height_m - vehicle.roll_axis_height_m)
    c_total = 2.0 * chassis.roll_damping_ratio * math.sqrt(k_net * chassis.roll_inertia_kg_m2)
    p[P_CF], p[P_CR] = c_total * kf / (kf + kr), c_total * kr / (kf + kr)
    p[P_RW], p[P_IW] = vehicle.wheel_radius_m, vehicle.wheel_inertia_kg_m2
    p[P_FR] = vehicle.rolling_resistance
    p[P_DRAG] = 0.5 * vehicle.air_density_kg_m3 * vehicle.drag_coefficient * vehicle.frontal_area_m2
    p[P_TAU] = chassis.load_transfer_lag_s
    p[P_RATIO] = vehicle.steering_ratio
    p[P_DRIVE_FRONT] = DRIVE_FRONT_SHARE[chassis.drivetrain]
    p[P_PITCH_ON] = 1.0 if chassis.pitch_mode else 0.0
    p[P_KTHETA] = vehicle.pitch_stiffness_n_m_rad
    p[P_ITHETA] = chassis.pitch_inertia_kg_m2
    # As for roll: critical damping from the stiffness net of the gravity term m·g·h.
    k_net_pitch = vehicle.pitch_stiffness_n_m_rad - vehicle.mass_kg * G * vehicle.cg_height_m
    p[P_CTHETA] = 2.0 * chassis.pitch_damping_ratio * math.sqrt(k_net_pitch * chassis.pitch_inertia_kg_m2)
    p[P_TYRE:] = tyre_params(vehicle.pacejka_lateral, vehicle.pacejka_longitudinal,
                             vehicle.mass_kg * G / 4.0, chassis.tyre_mu_slip_exponent)
    return p


@njit(cache=True)
def _wheel_geometry(i, p):
    """Position (x_i, y_i) [m] of wheel i from the CG, body axes."""
    if i < 2:
        x = p[P_A1]
        half = 0.5 * p[P_TF]
    else:
        x = -p[P_A2]
        half = 0.5 * p[P_TR]
    y = half if i % 2 == 0 else -half
    return x, y


@njit(cache=True)
def _derivs(x, u, mu, p, dx, wh, aux, f2):
    """Time derivative of the state; fills the per-wheel outputs ``wh`` and ``aux``.

    Parameters
    ----------
    x : (N_STATE,) state; u : (N_INPUT,) inputs; mu : (4,) road μ under each wheel;
    p : (N_PARAMS,) from ``vehicle_params``; dx : (N_STATE,) out; wh : (N_WHEEL_OUT, 4) out;
    aux : (N_AUX,) out; f2 : (2,) scratch for the tyre kernel.
    """
    m = p[P_M]
    l = p[P_A1] + p[P_A2]
    h = p[P_H]
    d = p[P_D]
    rw = p[P_RW]
    tp = p[P_TYRE:]
    vx, vy, r = x[X_VX], x[X_VY], x[X_R]
    phi, phid = x[X_PHI], x[X_PHID]
    delta_f = u[U_DSW] / p[P_RATIO]
    delta_r = u[U_DR]

    # Vertical loads, thesis eq. (49) with the elastic roll moment from the roll state.
    fz_front0 = 0.5 * m * G * p[P_A2] / l
    fz_rear0 = 0.5 * m * G * p[P_A1] / l
    dfz_x = 0.5 * m * x[X_AXF] * h / l
    dfz_yf = (m * x[X_AYF] * d * p[P_A2] / l + p[P_KF] * phi + p[P_CF] * phid) / p[P_TF]
    dfz_yr = (m * x[X_AYF] * d * p[P_A1] / l + p[P_KR] * phi + p[P_CR] * phid) / p[P_TR]

    sum_fx = 0.0
    sum_fy = 0.0
    sum_mz = 0.0
    for i in range(4):
        xi, yi = _wheel_geometry(i, p)
        left = i % 2 == 0
        if i < 2:
            fz = fz_front0 - dfz_x + (-dfz_yf if left else dfz_yf)
            delta = delta_f
        else:
            fz = fz_rear0 + dfz_x + (-dfz_yr if left else dfz_yr)
            delta = delta_r
        if fz < 0.0:
            fz = 0.0
        c, s = math.cos(delta), math.sin(delta)
        vxi = vx - r * yi
        vyi = vy + r * xi
        v_long = vxi * c + vyi * s
        v_lat = -vxi * s + vyi * c
        den = max(abs(v_long), V_MIN_SLIP)
        omega = x[X_W + i]
        kappa = (omega * rw - v_long) / den
        alpha = -math.atan2(v_lat, den)
        _combined(kappa, alpha, fz, mu[i], tp, f2)
        fxw, fyw = f2[0], f2[1]
        # ∂F_x/∂ω for the implicit wheel step, by a one-sided difference in κ.
        dk = 1e-5
        _combined(kappa + dk, alpha, fz, mu[i], tp, f2)
        dfx_dw = (f2[0] - fxw) / dk * rw / den
        fxb = fxw * c - fyw * s
        fyb = fxw * s + fyw * c
        sum_fx += fxb
        sum_fy += fyb
        sum_mz += xi * fyb - yi * fxb
        wh[W_FZ, i] = fz
        wh[W_KAPPA, i] = kappa
        wh[W_ALPHA, i] = alpha
        wh[W_FX, i] = fxw
        wh[W_FY, i] = fyw
        wh[W_VLONG, i] = v_long
        wh[W_DFX_DW, i] = dfx_dw
        wh[W_DELTA, i] = delta
        m_roll = p[P_FR] * fz * rw if omega > 0.0 else 0.0
        dx[X_W + i] = (u[U_TD + i] - u[U_TB + i] - m_roll - rw * fxw) / p[P_IW]

    drag = p[P_DRAG] * vx * abs(vx)
    ax = (sum_fx - drag) / m
    ay = (sum_fy + u[U_FDY]) / m
    aux[A_AX] = ax
    aux[A_AY] = ay
    cpsi, spsi = math.cos(x[X_PSI]), math.sin(x[X_PSI])
    dx[X_X] = vx * cpsi - vy * spsi
    dx[X_Y] = vx * spsi + vy * cpsi
    dx[X_PSI] = r
    dx[X_VX] = ax + vy * r
    dx[X_VY] = ay - vx * r
    dx[X_R] = (sum_mz + u[U_MDZ]) / p[P_IZ]
    arm = h - d
    dx[X_PHI] = phid
    dx[X_PHID] = (m * arm * (ay * math.cos(phi) + G * math.sin(phi))
                  - (p[P_KF] + p[P_KR]) * phi - (p[P_CF] + p[P_CR]) * phid) / p[P_IPHI]
    dx[X_AXF] = (ax - x[X_AXF]) / p[P_TAU]
    dx[X_AYF] = (ay - x[X_AYF]) / p[P_TAU]
    if p[P_PITCH_ON] > 0.5:
        theta, thetad = x[X_THETA], x[X_THETAD]
        dx[X_THETA] = thetad
        dx[X_THETAD] = (-m * h * (ax * math.cos(theta) - G * math.sin(theta))
                        - p[P_KTHETA] * theta - p[P_CTHETA] * thetad) / p[P_ITHETA]
    else:
        dx[X_THETA] = 0.0
        dx[X_THETAD] = 0.0


@njit(cache=True)
def _step(x, u, mu, p, dt, k1, k2, xm, wh1, wh2, aux1, aux2, f2):
    """Advance ``x`` in place by dt; ``wh1``/``aux1`` hold the wheel outputs at the old state."""
    _derivs(x, u, mu, p, k1, wh1, aux1, f2)
    for j in range(N_STATE):
        xm[j] = x[j] + 0.5 * dt * k1[j]
    for i in range(4):
        xm[X_W + i] = x[X_W + i]
    _derivs(xm, u, mu, p, k2, wh2, aux2, f2)
    for j in range(N_STATE):
        if j < X_W or j >= X_W + 4:
            x[j] += dt * k2[j]
    rw = p[P_RW]
    iw = p[P_IW]
    for i in range(4):
        omega = x[X_W + i]
        stiff = max(wh2[W_DFX_DW, i], 0.0) * rw / iw
        new = omega + dt * k2[X_W + i] / (1.0 + dt * stiff)
        x[X_W + i] = new if new > 0.0 else 0.0


def derivatives(x: np.ndarray, u: np.ndarray, mu: np.ndarray, p: np.ndarray):
    """State derivative, per-wheel outputs (N_WHEEL_OUT, 4) and (a_x, a_y) at one state."""
    dx = np.zeros(N_STATE)
    wh = np.zeros((N_WHEEL_OUT, 4))
    aux = np.zeros(N_AUX)
    _derivs(np.asarray(x, float), np.asarray(u, float), np.asarray(mu, float), p, dx, wh, aux, np.zeros(2))
    return dx, wh, aux
