"""Single-track model with front and rear steering, sideslip-particle-filter-4ws eqs. (1)–(4).

State x = (v, r): ``V_Y`` lateral velocity at the CG [m/s], ``R`` yaw rate [rad/s].
Inputs c = (δ1, δ2) road-wheel steering angles [rad]; exogenous q = (u, F_x1, F_x2): longitudinal
speed [m/s] and axle longitudinal forces [N]; μ1, μ2 [-] set the axle tyre saturation; k1, k2 [-]
scale each axle's tyre with its vertical load, k_i = F_zi / F_zi,0 (1 in the paper's eq. 3).

    α1 = δ1 − atan((v + a1 r) / u),  α2 = δ2 − atan((v − a2 r) / u)        eq. (2)
    F_yi = k_i · (C_yi α_i limited to μ_i F_zi,0)                         eq. (3)
    m a_y* = m (v̇ + u r) = F_x1 sin δ1 + F_y1 cos δ1 + F_x2 sin δ2 + F_y2 cos δ2   eq. (1a)
    J_z ṙ  = (F_x1 sin δ1 + F_y1 cos δ1) a1 − (F_x2 sin δ2 + F_y2 cos δ2) a2        eq. (1b)

discretised by explicit Euler, x(k+1) = x(k) + Δt ẋ(k) (eq. 4a without the noise); the
measurement is y = (a_y*, r) (eq. 4b). u must be positive: callers hold the filter below a
minimum speed, where β is undefined.

The ``_peaked`` variants replace eq. (3) by ``tyre_peaked``: per-wheel magic-formula tyres on
the wheel loads F_z,FL..RR (thesis eq. 49) with the friction ellipse on F_xi (issue #8).

The axle sums of eq. (1b) lose the yaw moment of unequal left and right longitudinal forces
(μ-split braking, ABS / TCS, ESC brake interventions). ``_track_yaw_moment`` gives it from the
wheel forces F_x,FL..RR (wheel frame) for the peaked model to add to J_z ṙ (issue #8 item 5):

    M_x = (t1/2) cos δ1 (F_x,FR − F_x,FL) + (t2/2) cos δ2 (F_x,RR − F_x,RL)

the −y_i F_x,i cos δ_i of a wheel at y_i = ±t_i/2 (ISO 8855, y left); the x_i F_x,i sin δ_i part
is in eq. (1b) already.
"""

import math

from numba import njit

from .params import A1, A2, C_Y1, C_Y2, FZ1_0, FZ2_0, J_Z, MASS, TRACK_F, TRACK_R
from .tyre_linear import _saturating_linear
from .tyre_peaked import _axle_lateral
from .vecmath import _atan

V_Y = 0  #: [m/s] lateral velocity at the CG
R = 1  #: [rad/s] yaw rate
N_STATE = 2


@njit(cache=True, error_model="numpy", inline="always")
def _slip_angles(v, r, inv_u, delta1, delta2, a1, a2):
    """Axle slip angles (α1, α2) [rad], eq. (2), given 1/u; branch-free atan so loops vectorise."""
    return delta1 - _atan((v + a1 * r) * inv_u), delta2 - _atan((v - a2 * r) * inv_u)


@njit(cache=True)
def _track_yaw_moment(fx_fl, fx_fr, fx_rl, fx_rr, delta1, delta2, p):
    """Yaw moment [N·m] of the wheels' longitudinal forces about the CG beyond the axle sums.

    Parameters
    ----------
    fx_fl, fx_fr, fx_rl, fx_rr : float
        Longitudinal tyre forces in the wheel frame [N] (friction-particle-filter eq. 4); NaN
        where unknown.
    delta1, delta2 : float
        Front and rear road-wheel angles [rad].
    p : ndarray, shape (N_PARAMS,)
        Vehicle parameters (``TRACK_F``, ``TRACK_R``).

    Returns
    -------
    float
        M_x of the module docstring, positive counter-clockwise from above. An axle with an
        unknown wheel force adds nothing: its other wheel alone would read as a full left/right
        difference.
    """
    m = 0.0
    if math.isfinite(fx_fl) and math.isfinite(fx_fr):
        m += 0.5 * p[TRACK_F] * math.cos(delta1) * (fx_fr - fx_fl)
    if math.isfinite(fx_rl) and math.isfinite(fx_rr):
        m += 0.5 * p[TRACK_R] * math.cos(delta2) * (fx_rr - fx_rl)
    return m


def track_yaw_moment(fx_n, delta1_rad, delta2_rad, params):
    """M_x [N·m] of ``_track_yaw_moment`` for the wheel forces ``fx_n`` (FL FR RL RR [N])."""
    return _track_yaw_moment(float(fx_n[0]), float(fx_n[1]), float(fx_n[2]), float(fx_n[3]),
                             float(delta1_rad), float(delta2_rad), params)


@njit(cache=True, error_model="numpy")
def _axle_forces(v, r, u, delta1, delta2, fx1, fx2, mu1, mu2, k1, k2, p):
    """Lateral forces of the front and rear axle in the body frame (F_1, F_2) [N]."""
    alpha1, alpha2 = _slip_angles(v, r, 1.0 / u, delta1, delta2, p[A1], p[A2])
    # Stiffness and saturation both scale with the load: k·sat(α, C, μF_z0) = sat(α, kC, μkF_z0).
    fy1 = k1 * _saturating_linear(alpha1, p[C_Y1], mu1 * p[FZ1_0])
    fy2 = k2 * _saturating_linear(alpha2, p[C_Y2], mu2 * p[FZ2_0])
    f1 = fx1 * math.sin(delta1) + fy1 * math.cos(delta1)
    f2 = fx2 * math.sin(delta2) + fy2 * math.cos(delta2)
    return f1, f2


@njit(cache=True, error_model="numpy")
def _derivatives(v, r, u, delta1, delta2, fx1, fx2, mu1, mu2, k1, k2, p):
    """(v̇, ṙ, a_y*) from eq. (1a), (1b); a_y* is the measurement h of eq. (4b)."""
    f1, f2 = _axle_forces(v, r, u, delta1, delta2, fx1, fx2, mu1, mu2, k1, k2, p)
    a_y = (f1 + f2) / p[MASS]
    v_dot = a_y - u * r
    r_dot = (f1 * p[A1] - f2 * p[A2]) / p[J_Z]
    return v_dot, r_dot, a_y


@njit(cache=True, error_model="numpy")
def _euler_step(v, r, u, delta1, delta2, fx1, fx2, mu1, mu2, k1, k2, dt, p):
    """x(k+1) = x(k) + Δt f(x(k)), eq. (4a) without process noise."""
    v_dot, r_dot, _ = _derivatives(v, r, u, delta1, delta2, fx1, fx2, mu1, mu2, k1, k2, p)
    return v + dt * v_dot, r + dt * r_dot


@njit(cache=True, error_model="numpy")
def _lateral_acceleration(v, r, u, delta1, delta2, fx1, fx2, mu1, mu2, k1, k2, p):
    """a_y* = (F_1 + F_2) / m, the model's measurement of eq. (4b)."""
    f1, f2 = _axle_forces(v, r, u, delta1, delta2, fx1, fx2, mu1, mu2, k1, k2, p)
    return (f1 + f2) / p[MASS]


@njit(cache=True, error_model="numpy")
def _axle_forces_peaked(v, r, u, delta1, delta2, fx1, fx2, mu1, mu2, fz_fl, fz_fr, fz_rl, fz_rr, p):
    """Body-frame lateral axle forces (F_1, F_2) [N] with the peaked tyre."""
    alpha1, alpha2 = _slip_angles(v, r, 1.0 / u, delta1, delta2, p[A1], p[A2])
    fy1 = _axle_lateral(alpha1, fz_fl, fz_fr, fx1, mu1, p)
    fy2 = _axle_lateral(alpha2, fz_rl, fz_rr, fx2, mu2, p)
    f1 = fx1 * math.sin(delta1) + fy1 * math.cos(delta1)
    f2 = fx2 * math.sin(delta2) + fy2 * math.cos(delta2)
    return f1, f2


@njit(cache=True, error_model="numpy")
def _euler_step_peaked(v, r, u, delta1, delta2, fx1, fx2, mu1, mu2, fz_fl, fz_fr, fz_rl, fz_rr, dt, p):
    """Eq. (4a) without process noise, eq. (1) forces from the peaked tyre."""
    f1, f2 = _axle_forces_peaked(v, r, u, delta1, delta2, fx1, fx2, mu1, mu2, fz_fl, fz_fr, fz_rl, fz_rr, p)
    v_dot = (f1 + f2) / p[MASS] - u * r
    r_dot = (f1 * p[A1] - f2 * p[A2]) / p[J_Z]
    return v + dt * v_dot, r + dt * r_dot


@njit(cache=True, error_model="numpy")
def _lateral_acceleration_peaked(v, r, u, delta1, delta2, fx1, fx2, mu1, mu2, fz_fl, fz_fr, fz_rl, fz_rr, p):
    """a_y* of eq. (4b) with the peaked tyre."""
    f1, f2 = _axle_forces_peaked(v, r, u, delta1, delta2, fx1, fx2, mu1, mu2, fz_fl, fz_fr, fz_rl, fz_rr, p)
    return (f1 + f2) / p[MASS]


def derivatives(v_y_m_s, r_rad_s, u_m_s, delta1_rad, delta2_rad, fx1_n, fx2_n, mu1, mu2, params,
                k1=1.0, k2=1.0):
    """(v̇ [m/s²], ṙ [rad/s²], a_y* [m/s²]), eqs. (1)–(3), sideslip-particle-filter-4ws."""
    return _derivatives(
        float(v_y_m_s), float(r_rad_s), float(u_m_s), float(delta1_rad), float(delta2_rad),
        float(fx1_n), float(fx2_n), float(mu1), float(mu2), float(k1), float(k2), params,
    )


def euler_step(v_y_m_s, r_rad_s, u_m_s, delta1_rad, delta2_rad, fx1_n, fx2_n, mu1, mu2, dt_s, params,
               k1=1.0, k2=1.0):
    """(v(k+1) [m/s], r(k+1) [rad/s]), eq. (4a) without noise, sideslip-particle-filter-4ws."""
    return _euler_step(
        float(v_y_m_s), float(r_rad_s), float(u_m_s), float(delta1_rad), float(delta2_rad),
        float(fx1_n), float(fx2_n), float(mu1), float(mu2), float(k1), float(k2), float(dt_s), params,
    )


def euler_step_peaked(v_y_m_s, r_rad_s, u_m_s, delta1_rad, delta2_rad, fx1_n, fx2_n, mu1, mu2, fz_n, dt_s,
                      params):
    """(v(k+1) [m/s], r(k+1) [rad/s]), eqs. (1), (2), (4a) with the peaked tyre (``tyre_peaked``).

    ``fz_n`` holds the wheel loads FL FR RL RR [N] (sideslip-kalman-thesis eq. 49).
    """
    return _euler_step_peaked(
        float(v_y_m_s), float(r_rad_s), float(u_m_s), float(delta1_rad), float(delta2_rad),
        float(fx1_n), float(fx2_n), float(mu1), float(mu2), float(fz_n[0]), float(fz_n[1]), float(fz_n[2]),
        float(fz_n[3]), float(dt_s), params,
    )


def lateral_acceleration_peaked(v_y_m_s, r_rad_s, u_m_s, delta1_rad, delta2_rad, fx1_n, fx2_n, mu1, mu2,
                                fz_n, params):
    """a_y* [m/s²] of eq. (4b), sideslip-particle-filter-4ws, with the peaked tyre."""
    return _lateral_acceleration_peaked(
        float(v_y_m_s), float(r_rad_s), float(u_m_s), float(delta1_rad), float(delta2_rad),
        float(fx1_n), float(fx2_n), float(mu1), float(mu2), float(fz_n[0]), float(fz_n[1]), float(fz_n[2]),
        float(fz_n[3]), params,
    )
