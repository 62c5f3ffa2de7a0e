"""Peaked, load-dependent lateral tyre of an axle for the sideslip filter (issue #8).

Each wheel follows the vehicle's lateral magic formula (sideslip-kalman-thesis §7.2, eq. 48)

    F_y0(α, F_z) = D sin(C atan(B α − E (B α − atan(B α)))),
    D = μ · (a1·F_z + a2) / (a1·F_zN + a2) · F_z,

normalised so that the peak friction at the nominal wheel load F_zN = m·g/4 is μ (the friction
filter's μ̂ or the fixed μ): the fit is this car's tyre on a dry track, taken as μ = 1 there. The
degressive load term makes an axle lose grip under lateral load transfer (two wheels on
F_z ± ΔF_z give less than twice one on F_z) and gain it under longitudinal transfer.

Off μ = 1 the curve scales by the generalised similarity method (Pacejka, Tire and Vehicle
Dynamics, 3rd ed., §4.3.2, slip axis scaled by μ^p): F_y0(α; μ) = μ·F_y0,ref(α/μ^p), i.e. D ∝ μ
and B → B/μ^p, so the peak slip angle scales with μ^p and the cornering stiffness with μ^(1−p).
p = ``PacejkaLateral.mu_slip_exponent`` (params ``PL_MU_P``), the fitted tyre's μ scaling. Its
default 0 multiplies the whole curve by μ (stiffness ∝ μ), as the simulator's default tyre does;
0.53 is the fit to Burckhardt's μ-slip curves (``sim.tyre``), the tyre sensitivity case.

The axle's longitudinal force F_x (braking, driving) uses up grip: the lateral force is scaled
by the friction ellipse √(1 − (F_x / (μ F_z,axle))²), with the longitudinal peak μ·F_z.

An axle's force is (D_left + D_right) · ellipse · shape(α; B/μ^p): the first two factors and the
axle's shape factor B/μ^p are the same for every particle of a step (``_axle_grip``,
``_axle_shape_b``), the shape is the per-particle work (``_mf_shape``; the sideslip filter
evaluates it in float32, ``_mf_shape_f32``, issue #5).
"""

import math

from numba import njit

from .params import PL_A1, PL_A2, PL_B, PL_C, PL_E, PL_MU_N, PL_MU_P
from .vecmath import _atan, _atan_f32, _sin, _sin_f32


@njit(cache=True, error_model="numpy")
def _wheel_peak(fz, mu, p):
    """D(F_z) = μ (a1 F_z + a2) / (a1 F_zN + a2) · F_z [N], eq. (48); 0 for a lifted wheel."""
    # Written so that a NaN load or μ fails the test too: no force rather than a NaN one.
    if not (fz > 0.0 and mu > 0.0):
        return 0.0
    d = mu * (p[PL_A1] * fz + p[PL_A2]) / p[PL_MU_N] * fz
    return d if d > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def _axle_shape_b(mu, p):
    """The shape factor B/μ^p of an axle on friction μ [1/rad] (module docstring).

    A μ that is not > 0 (NaN too) gives B: that axle's grip is 0 (``_wheel_peak``), and B keeps
    its shape finite, where B/0 would make 0·shape a NaN at α = 0.
    """
    if not mu > 0.0:
        return p[PL_B]
    return p[PL_B] / mu ** p[PL_MU_P]


@njit(cache=True, error_model="numpy", inline="always")
def _mf_shape(alpha, b, c, e):
    """sin(C atan(Bα − E(Bα − atan Bα))), eq. (48) over its peak D; branch-free (``vecmath``).

    B, C, E do not depend on the load, so both wheels of an axle share this factor and a filter
    step evaluates it once per axle and particle, not once per wheel.
    """
    bx = b * alpha
    return _sin(c * _atan(bx - e * (bx - _atan(bx))))


@njit(cache=True, error_model="numpy", inline="always")
def _mf_shape_f32(alpha, b, c, e):
    """``_mf_shape`` with every argument and operation in float32 (the sideslip filter's loop).

    Its error against the float64 shape, below 1e-6 of the peak (``tests/test_tyre_peaked.py``), is
    about the rounding of the fit's published coefficients (six figures, C = 1.57817 ± 5e-6,
    sideslip-kalman-thesis §7.2); the filter's β moves by ~1e-6° with it (README, Performance).
    """
    bx = b * alpha
    return _sin_f32(c * _atan_f32(bx - e * (bx - _atan_f32(bx))))


@njit(cache=True, error_model="numpy")
def _wheel_grip(fz, fx, mu, p):
    """One wheel's lateral force over its shape factor [N]: D(F_z, μ) · √(1 − (F_x / (μ F_z))²)."""
    d = _wheel_peak(fz, mu, p)
    if not d > 0.0:
        return 0.0
    use = fx / (mu * fz)
    rest = 1.0 - use * use
    if not rest > 0.0:
        return 0.0
    return d * math.sqrt(rest)


@njit(cache=True, error_model="numpy")
def _axle_grip(fz_left, fz_right, fx_left, fx_right, mu_left, mu_right, p):
    """The axle's lateral force over its shape factor [N]: Σ over its wheels of D_i · ellipse_i.

    Each wheel's friction ellipse holds its own F_x on its own μ (a μ-split brakes one wheel at
    its limit while the other has grip to spare). Depends on the loads, F_x and μ only, so a
    filter step computes it once for all particles.
    """
    return _wheel_grip(fz_left, fx_left, mu_left, p) + _wheel_grip(fz_right, fx_right, mu_right, p)


@njit(cache=True, error_model="numpy")
def _mf_lateral(alpha, fz, mu, p):
    return _wheel_peak(fz, mu, p) * _mf_shape(alpha, _axle_shape_b(mu, p), p[PL_C], p[PL_E])


@njit(cache=True, error_model="numpy")
def _axle_lateral(alpha, fz_left, fz_right, fx, mu, p):
    # F_x split by load: both wheels use the same share of μ F_z, i.e. the axle's friction ellipse.
    fz = fz_left + fz_right
    share = fz_left / fz if fz > 0.0 else 0.5
    g = _axle_grip(fz_left, fz_right, fx * share, fx * (1.0 - share), mu, mu, p)
    return g * _mf_shape(alpha, _axle_shape_b(mu, p), p[PL_C], p[PL_E])


def mf_lateral_fy(alpha_rad: float, fz_n: float, mu: float, params) -> float:
    """One wheel's lateral force F_y0 [N], eq. (48), sideslip-kalman-thesis §7.2, peak μ at F_zN,
    peak slip angle scaled by μ^p (module docstring).

    Parameters
    ----------
    alpha_rad : float
        Slip angle α [rad].
    fz_n : float
        Vertical wheel load F_z [N]; ≤ 0 (a lifted wheel) or NaN gives 0.
    mu : float
        Peak friction at the nominal load [-]; ≤ 0 or NaN gives 0. Also scales the slip angle
        axis by μ^p, p = ``params[PL_MU_P]``.
    params : ndarray, shape (N_PARAMS,)
        From ``params.vehicle_params``.
    """
    return _mf_lateral(float(alpha_rad), float(fz_n), float(mu), params)


def axle_lateral_fy(alpha_rad: float, fz_left_n: float, fz_right_n: float, fx_n: float, mu: float,
                    params) -> float:
    """Axle lateral force [N]: both wheels' eq. (48) forces times the friction-ellipse factor.

    Parameters
    ----------
    alpha_rad : float
        Axle slip angle α_i [rad], eq. (2), sideslip-particle-filter-4ws.
    fz_left_n, fz_right_n : float
        Wheel loads [N], eq. (49), sideslip-kalman-thesis §7.2.
    fx_n : float
        Axle longitudinal force [N].
    mu : float
        Peak friction at the nominal load [-].
    params : ndarray, shape (N_PARAMS,)
    """
    return _axle_lateral(float(alpha_rad), float(fz_left_n), float(fz_right_n), float(fx_n), float(mu),
                         params)
