"""The least μ at which the sideslip filter's peaked axle tyre carries the measured forces.

A μ below what the tyres are demonstrably delivering cannot produce the lateral force the car
measurably generates: the filter's tyre saturates below the measured a_y and β̂ runs away
(README, "Sideslip near the handling limit"). The measured accelerations bound μ from below.

Axle lateral forces from the measured a_y* (steady-state yaw moment balance about the CG,
sideslip-particle-filter-4ws eq. 1 with ṙ = 0), in body axes,

    F_y1,body = (m a_y* a2 − M_x) / l,   F_y2,body = (m a_y* a1 + M_x) / l,

M_x the yaw moment of unequal left / right longitudinal wheel forces (``single_track``,
``_track_yaw_moment``; the caller, ``estimator._axle_mu``, adds it),

and in the wheel plane of a steered axle F_yi = (F_yi,body − F_xi sin δ_i) / cos δ_i (the filter's
f writes the body force as F_x sin δ + F_y cos δ). The filter's peaked axle tyre
(``tyre_peaked._axle_grip``) delivers at most μ D1 √(1 − (F_x / (μ F_z))²) with D1 the sum of the
axle's two wheel peaks at μ = 1 (thesis eq. 48, D ∝ μ) and F_z the axle load. Carrying F_y with F_x
needs μ² D1² − D1² F_x² / F_z² ≥ F_y², i.e.

    μ ≥ √(F_y² + D1² F_x² / F_z²) / D1,

which is also ≥ |F_x| / F_z, so the ellipse factor is real at that μ.
"""

import math

from numba import njit

from .params import A1, A2, MASS, WHEELBASE
from .tyre_peaked import _wheel_grip, _wheel_peak

# Halvings of the bracket: 2^-48 of it, below float64 noise on s ~ 1.
_BISECTIONS = 48


@njit(cache=True)
def _axle_lateral_force(axle, a_y, mz, fx, delta, p):
    """Lateral force [N] of axle 0 (front) or 1 (rear) in its wheel plane (module docstring).

    ``a_y`` [m/s²] is the roll-corrected a_y*, ``mz`` [N·m] the yaw moment the axles' lateral
    forces hold besides m a_y* (M_x; with −J_z ṙ added by a caller that takes the transient
    split, ``filters.axle_bound``), ``fx`` [N] the axle's longitudinal force in the wheel plane and
    ``delta`` [rad] its road-wheel angle. Shared by the μ floor (``estimator._axle_mu``) and the
    axle lower bound so both read the same split.
    """
    m_ay_l = p[MASS] * a_y / p[WHEELBASE]
    mz_l = mz / p[WHEELBASE]
    fy_body = m_ay_l * p[A2] - mz_l if axle == 0 else m_ay_l * p[A1] + mz_l
    return (fy_body - fx * math.sin(delta)) / math.cos(delta)


@njit(cache=True, error_model="numpy")
def _axle_mu_floor(fy, fx, fz_left, fz_right, p):
    """Least μ [-] with which the peaked axle carries ``fy`` and ``fx`` [N] on the wheel loads [N].

    0 (no floor) when the axle has no load or a force is not finite.
    """
    d1 = _wheel_peak(fz_left, 1.0, p) + _wheel_peak(fz_right, 1.0, p)
    fz = fz_left + fz_right
    if not (d1 > 0.0 and fz > 0.0 and math.isfinite(fy) and math.isfinite(fx)):
        return 0.0
    lon = d1 * fx / fz
    return math.sqrt(fy * fy + lon * lon) / d1


def axle_mu_floor(fy_n: float, fx_n: float, fz_left_n: float, fz_right_n: float, params) -> float:
    """Least μ of the peaked axle tyre that carries F_y together with F_x (module docstring).

    Parameters
    ----------
    fy_n : float
        Axle lateral force in the wheel plane [N] (sign irrelevant).
    fx_n : float
        Axle longitudinal force [N].
    fz_left_n, fz_right_n : float
        Wheel loads [N], eq. (49), sideslip-kalman-thesis §7.2.
    params : ndarray, shape (N_PARAMS,)
        From ``params.vehicle_params``.

    Returns
    -------
    float
        μ floor [-]; 0 for an unloaded axle or a non-finite force.
    """
    return _axle_mu_floor(float(fy_n), float(fx_n), float(fz_left_n), float(fz_right_n), params)


@njit(cache=True, error_model="numpy")
def _wheel_mu_scale(fy, fz_l, fz_r, fx_l, fx_r, mu_l, mu_r, raise_l, raise_r, p):
    """Least factor s [-] on the μ of the raised wheels with which the axle's per-wheel grip
    (``tyre_peaked._axle_grip``) carries ``fy`` [N]; 0 (no floor) where it cannot be found.

    The grip is continuous and non-decreasing in s, and Σ D1_i √((s μ_i)² − c_i²) ≥ Σ D1_i (s μ_i − |c_i|)
    (c_i = F_x,i / F_z,i) bounds the root from above, so a fixed bisection finds it (same steps,
    same result: deterministic).
    """
    if not (math.isfinite(fy) and math.isfinite(fx_l) and math.isfinite(fx_r)):
        return 0.0
    target = abs(fy)
    fixed = 0.0 if raise_l else _wheel_grip(fz_l, fx_l, mu_l, p)
    fixed += 0.0 if raise_r else _wheel_grip(fz_r, fx_r, mu_r, p)
    slope = 0.0
    slack = 0.0
    if raise_l and fz_l > 0.0 and mu_l > 0.0:
        d = _wheel_peak(fz_l, 1.0, p)
        slope += d * mu_l
        slack += d * abs(fx_l) / fz_l
    if raise_r and fz_r > 0.0 and mu_r > 0.0:
        d = _wheel_peak(fz_r, 1.0, p)
        slope += d * mu_r
        slack += d * abs(fx_r) / fz_r
    if not slope > 0.0:
        return 0.0
    lo = 0.0
    hi = (target + slack) / slope
    for _ in range(_BISECTIONS):
        s = 0.5 * (lo + hi)
        g = fixed
        g += _wheel_grip(fz_l, fx_l, s * mu_l, p) if raise_l else 0.0
        g += _wheel_grip(fz_r, fx_r, s * mu_r, p) if raise_r else 0.0
        if g >= target:
            hi = s
        else:
            lo = s
    return hi
