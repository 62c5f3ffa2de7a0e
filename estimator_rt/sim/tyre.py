"""Pacejka magic-formula tyre with combined slip, for the simulator only.

Pure slip follows the magic formula (sideslip-kalman-thesis §7.2, eq. (48)):

    y(x) = D sin(C atan(B x − E (B x − atan(B x))))

lateral with D_y,ref = (a1·F_z + a2)/(a1·F_z,N + a2)·F_z: the thesis fit is this car's tyre on its
dry test track, so it is taken as the reference curve of μ = 1 at the nominal load
F_z,N = m·g/4, with the fit's degressive load dependence; longitudinally D_x,ref = F_z
(``PacejkaLongitudinal``).

Road friction scales the reference curves by a generalised similarity method (Pacejka, Tire and
Vehicle Dynamics, 3rd ed., §4.3.2, with the slip axis scaled by μ^p instead of μ):

    F_x(κ; μ) = μ·F_x0,ref(κ/μ^p),   F_y(α; μ) = μ·F_y0,ref(α/μ^p),

i.e. D = μ·D_ref and B = B_ref/μ^p: the peak force scales with μ, the slip at the peak with μ^p
and the slip and cornering stiffnesses B·C·D with μ^(1−p), p = ``ChassisOptions.tyre_mu_slip_exponent``.
p = 0, the default, scales D alone (stiffness ∝ μ, peak slip fixed): the tyre the filters' tables
and acceptance tests are built on. p = 1 is the pure similarity method (stiffness independent of μ,
peak slip ∝ μ). Measured tyres lie between: ``BURCKHARDT_MU_SLIP_EXPONENT`` = 0.53, the sensitivity
case of ``bench accuracy``, is the least-squares slope of log peak slip against log peak friction
over Burckhardt's μ-slip curves μ(s) = c1(1 − e^(−c2 s)) − c3 s (Burckhardt 1993; the ABS
literature's standard set) for dry asphalt, wet asphalt, snow and ice, whose peaks lie at s = 0.170,
0.131, 0.060, 0.031 with μ = 1.170, 0.801, 0.190, 0.050 (fit residuals ≤ 0.04 in log slip,
R² = 0.998). The same curves' initial slopes c1·c2 fall as μ^0.23, less than the μ^0.47 the fitted p
implies: one exponent cannot match both, and the peak slip is what an ABS and a friction estimator
see. The load dependence stays the reference curve's.

Combined slip uses the normalised-slip method of the same section (after Bakker, Nyborg and
Pacejka 1987): each slip is normalised by the slip at which its pure-slip force peaks on this
road, σ_x = κ/(μ^p κ_pk), σ_y = α/(μ^p α_pk), σ = √(σ_x² + σ_y²), and

    F_x = (σ_x/σ)·μ·F_x0,ref(σ·κ_pk),   F_y = (σ_y/σ)·μ·F_y0,ref(σ·α_pk),

with κ_pk, α_pk the reference curves' peak slips. Small slips keep the pure-slip stiffnesses; at
large combined slip the resultant lies on the friction ellipse with semi-axes μ·D_x,ref,
μ·D_y,ref. The filters never see this module (docs/DESIGN.md, ``sim/``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..config import PacejkaLateral, PacejkaLongitudinal

# Layout of the tyre parameter vector (one per vehicle, all wheels alike).
T_BX, T_CX, T_EX, T_KPK = 0, 1, 2, 3          # longitudinal shape and peak slip κ_pk [-]
T_BY, T_CY, T_EY, T_A1, T_A2, T_APK = 4, 5, 6, 7, 8, 9  # lateral shape, load terms, α_pk [rad]
T_MU_N = 10  # the fit's peak friction a1·F_z,N + a2 at nominal load [-]
T_P = 11  # exponent p of the road friction's slip scaling, peak slip ∝ μ^p [-]
N_TYRE = 12

#: p fitted to Burckhardt's dry/wet/snow/ice peak slips (module docstring); not the default.
BURCKHARDT_MU_SLIP_EXPONENT = 0.53


def peak_slip(B: float, C: float, E: float) -> float:
    """Slip x at which the magic formula peaks: B x − E(B x − atan B x) = tan(π / (2C)).

    Needs C > 1 (a peaked curve); solved by Newton's method on u = B x, monotone for E < 1.
    """
    if C <= 1.0:
        raise ValueError(f"magic formula with C = {C} ≤ 1 has no peak")
    target = math.tan(math.pi / (2.0 * C))
    u = target
    for _ in range(50):
        f = u - E * (u - math.atan(u)) - target
        df = 1.0 - E * (1.0 - 1.0 / (1.0 + u * u))
        step = f / df
        u -= step
        if abs(step) < 1e-14:
            break
    return u / B


def tyre_params(lat: PacejkaLateral, lon: PacejkaLongitudinal, f_z_nominal_n: float,
                mu_slip_exponent: float) -> np.ndarray:
    """Tyre parameter vector (layout ``T_*``) from the vehicle's Pacejka coefficients and the
    exponent p of the road friction's slip scaling (module docstring)."""
    p = np.zeros(N_TYRE)
    p[T_BX], p[T_CX], p[T_EX] = lon.B, lon.C, lon.E
    p[T_KPK] = peak_slip(lon.B, lon.C, lon.E)
    p[T_BY], p[T_CY], p[T_EY] = lat.B, lat.C, lat.E
    p[T_A1], p[T_A2] = lat.a1, lat.a2
    p[T_APK] = peak_slip(lat.B, lat.C, lat.E)
    p[T_MU_N] = lat.a1 * f_z_nominal_n + lat.a2
    p[T_P] = mu_slip_exponent
    return p


@njit(cache=True)
def _magic(x, B, C, D, E):
    bx = B * x
    return D * math.sin(C * math.atan(bx - E * (bx - math.atan(bx))))


@njit(cache=True)
def _combined(kappa, alpha, fz, mu, tp, out):
    """Combined-slip tyre forces in the wheel frame; writes out[0] = F_x, out[1] = F_y [N]."""
    if fz <= 0.0 or mu <= 0.0:
        out[0] = 0.0
        out[1] = 0.0
        return
    d_x = mu * fz
    d_y = mu / tp[T_MU_N] * (tp[T_A1] * fz + tp[T_A2]) * fz
    if d_y < 0.0:
        d_y = 0.0
    # Generalised similarity: the peak slips scale with μ^p, the reference curves are evaluated at σ.
    slip_scale = mu ** tp[T_P]
    s_x = kappa / (slip_scale * tp[T_KPK])
    s_y = alpha / (slip_scale * tp[T_APK])
    s = math.sqrt(s_x * s_x + s_y * s_y)
    if s < 1e-12:
        out[0] = 0.0
        out[1] = 0.0
        return
    out[0] = s_x / s * _magic(s * tp[T_KPK], tp[T_BX], tp[T_CX], d_x, tp[T_EX])
    out[1] = s_y / s * _magic(s * tp[T_APK], tp[T_BY], tp[T_CY], d_y, tp[T_EY])


def combined_forces(kappa: float, alpha_rad: float, f_z_n: float, mu: float,
                    tp: np.ndarray) -> tuple[float, float]:
    """Tyre forces (F_x, F_y) [N] in the wheel frame for longitudinal slip κ and slip angle α.

    Parameters
    ----------
    kappa : float
        Longitudinal slip (ωr − v_x)/v_x [-], negative when braking.
    alpha_rad : float
        Slip angle [rad], positive for a positive (leftward) lateral force.
    f_z_n : float
        Vertical load [N].
    mu : float
        Road friction coefficient under the wheel [-]: scales the peak force by μ, the peak slip
        by μ^p and the slip stiffness by μ^(1−p) (module docstring).
    tp : ndarray, shape (N_TYRE,)
        From ``tyre_params``.
    """
    out = np.zeros(2)
    _combined(float(kappa), float(alpha_rad), float(f_z_n), float(mu), tp, out)
    return float(out[0]), float(out[1])
