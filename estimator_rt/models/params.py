"""Vehicle parameter vector: ``VehicleConfig`` → one float64 array, built once at start-up.

Kernels index it with the constants below, so nothing in the 4 ms path looks a parameter up by
name. Every entry is SI.

Layout
------
======================  ===========  ==========================================================
index                   unit         meaning
======================  ===========  ==========================================================
``MASS``                kg           vehicle mass m
``A1``, ``A2``          m            CG to front / rear axle (w1, w2 in sideslip-particle-filter-4ws)
``WHEELBASE``           m            l = a1 + a2
``TRACK_F``, ``TRACK_R``  m          track widths t1, t2
``CG_HEIGHT``           m            h
``ROLL_AXIS_HEIGHT``    m            d (d1 = d2 = d, sideslip-kalman-thesis §7.2)
``K_PHI1``, ``K_PHI2``  N·m/rad      roll stiffness front / rear
``J_Z``                 kg·m²        yaw inertia
``STEERING_RATIO``      -            hand-wheel angle / road-wheel angle
``R_S``                 m            static tyre radius r_s
``I_W``                 kg·m²        wheel rotational inertia I
``F_R``                 -            rolling-resistance coefficient f_r
``FZ1_0``, ``FZ2_0``    N            static axle loads F_z1,0 and F_z2,0
``C_Y1``, ``C_Y2``      N/rad        axle cornering stiffness (see ``axle_cornering_stiffness``)
``ROLL_GRADIENT``       rad/(m/s²)   steady-state roll angle per unit a_y
``FZ_NOM``              N            nominal wheel load: the mean static wheel load
``TM_SLOPE``            1/-          TMsimple initial slope per unit load, dF_x/dκ(0) / F_z
``TM_SLIDE_RATIO``      -            TMsimple sliding / peak force ratio F_∞ / F_max
``TM_DEGRESSION``       1/N          peak-friction load degression, μ(F_z) ∝ (1 + q·(F_z − F_zN))
``GRAVITY``             m/s²         standard gravity
``PL_B``, ``PL_C``,     -            lateral magic formula shape B, C, E (sideslip-kalman-thesis
``PL_E``                             eq. 48), for the ``peaked`` sideslip tyre
``PL_A1``, ``PL_A2``    1/N, -       its peak-friction load terms μ(F_z) = a1·F_z + a2
``PL_MU_N``             -            a1·F_zN + a2: the fit's peak friction at nominal load
``PITCH_GRADIENT``      rad/(m/s²)   steady-state pitch (nose down) per unit of −a_x,meas
``PL_MU_P``             -            exponent p of the peaked tyre's μ scaling, peak slip ∝ μ^p
======================  ===========  ==========================================================
"""

import math

import numpy as np

from ..config import G, VehicleConfig

MASS = 0
A1 = 1
A2 = 2
WHEELBASE = 3
TRACK_F = 4
TRACK_R = 5
CG_HEIGHT = 6
ROLL_AXIS_HEIGHT = 7
K_PHI1 = 8
K_PHI2 = 9
J_Z = 10
STEERING_RATIO = 11
R_S = 12
I_W = 13
F_R = 14
FZ1_0 = 15
FZ2_0 = 16
C_Y1 = 17
C_Y2 = 18
ROLL_GRADIENT = 19
FZ_NOM = 20
TM_SLOPE = 21
TM_SLIDE_RATIO = 22
TM_DEGRESSION = 23
GRAVITY = 24
PL_B = 25
PL_C = 26
PL_E = 27
PL_A1 = 28
PL_A2 = 29
PL_MU_N = 30
PITCH_GRADIENT = 31
PL_MU_P = 32
N_PARAMS = 33


def pacejka_peak_n(vehicle: VehicleConfig, fz_n: float) -> float:
    """Peak lateral force D(F_z) = (a1·F_z + a2)·F_z [N], sideslip-kalman-thesis eq. (48)."""
    pl = vehicle.pacejka_lateral
    return (pl.a1 * fz_n + pl.a2) * fz_n


def axle_cornering_stiffness(vehicle: VehicleConfig) -> tuple[float, float]:
    """Axle cornering stiffness (C_y1, C_y2) [N/rad] for eq. (3), sideslip-particle-filter-4ws.

    The paper gives no values for the Evoque, so they are identified from the vehicle's own
    lateral Pacejka fit (sideslip-kalman-thesis §7.2, eq. 48) at the static load of one tyre: the
    C of eq. (3), F_y = min(C α, F_z0) (μ = 1), that fits F_y = D sin(C_P atan(B α)) best in the
    least-squares sense over 0 ≤ α ≤ α_peak, times two tyres per axle. The tangent at α = 0,
    B·C_P·D, would be the textbook choice, but eq. (3) stays linear up to saturation while the
    real tyre bends early: with the tangent the filter's tyres are ~25 % too stiff at mid lateral
    acceleration and β̂ runs 0.5–2° high on the simulated cornering manoeuvres (measured).
    """
    fz1, fz2 = vehicle.static_axle_load_n
    return (2.0 * _least_squares_stiffness(vehicle, 0.5 * fz1),
            2.0 * _least_squares_stiffness(vehicle, 0.5 * fz2))


def _least_squares_stiffness(vehicle: VehicleConfig, fz_n: float) -> float:
    pl = vehicle.pacejka_lateral
    alpha_peak = math.tan(0.5 * math.pi / pl.C) / pl.B if pl.C > 1.0 else 0.3
    alpha = np.linspace(0.0, alpha_peak, 2001)
    bx = pl.B * alpha
    f_pacejka = pacejka_peak_n(vehicle, fz_n) * np.sin(pl.C * np.arctan(bx - pl.E * (bx - np.arctan(bx))))
    tangent = pl.B * pl.C * pacejka_peak_n(vehicle, fz_n)

    def cost(c: float) -> float:
        return float(np.sum((np.minimum(c * alpha, fz_n) - f_pacejka) ** 2))

    lo, hi = 0.2 * tangent, tangent  # the cost is unimodal in c: golden-section search
    g = 0.5 * (math.sqrt(5.0) - 1.0)
    for _ in range(80):
        c1, c2 = hi - g * (hi - lo), lo + g * (hi - lo)
        if cost(c1) < cost(c2):
            hi = c2
        else:
            lo = c1
    return 0.5 * (lo + hi)


def tmsimple_shape(vehicle: VehicleConfig) -> tuple[float, float, float]:
    """TMsimple longitudinal shape from the vehicle's tyre data: (slope, slide ratio, degression).

    * slope: dF_x/dκ at κ = 0 per unit load and unit μ, the longitudinal Pacejka B·C
      (F_x = μ F_z sin(C atan(B κ − …)) has slope B·C·μ·F_z; at μ = 1 that is B·C·F_z).
    * slide ratio: F_x at full slide (κ = 1, a locked wheel) over the peak of the same Pacejka
      curve, sin(C atan(B − E (B − atan B))).
    * degression: relative change of the peak friction per newton of load, from the lateral
      Pacejka fit μ(F_z) = a1·F_z + a2 (sideslip-kalman-thesis eq. 48) normalised at the
      nominal load: q = a1 / (a1·F_zN + a2). The longitudinal fit has no load term, and the
      lateral one is the only load dependence measured on this vehicle.
    """
    px = vehicle.pacejka_longitudinal
    slope = px.B * px.C
    x = px.B - px.E * (px.B - math.atan(px.B))
    slide = math.sin(px.C * math.atan(x))
    fz_nom = 0.25 * vehicle.mass_kg * G
    pl = vehicle.pacejka_lateral
    degression = pl.a1 / (pl.a1 * fz_nom + pl.a2)
    return slope, slide, degression


def vehicle_params(vehicle: VehicleConfig) -> np.ndarray:
    """Build the parameter vector (shape ``(N_PARAMS,)``, float64) from a ``VehicleConfig``."""
    p = np.zeros(N_PARAMS)
    p[MASS] = vehicle.mass_kg
    p[A1] = vehicle.a1_m
    p[A2] = vehicle.a2_m
    p[WHEELBASE] = vehicle.wheelbase_m
    p[TRACK_F] = vehicle.track_front_m
    p[TRACK_R] = vehicle.track_rear_m
    p[CG_HEIGHT] = vehicle.cg_height_m
    p[ROLL_AXIS_HEIGHT] = vehicle.roll_axis_height_m
    p[K_PHI1] = vehicle.roll_stiffness_front_n_m_rad
    p[K_PHI2] = vehicle.roll_stiffness_rear_n_m_rad
    p[J_Z] = vehicle.yaw_inertia_kg_m2
    p[STEERING_RATIO] = vehicle.steering_ratio
    p[R_S] = vehicle.wheel_radius_m
    p[I_W] = vehicle.wheel_inertia_kg_m2
    p[F_R] = vehicle.rolling_resistance
    p[FZ1_0], p[FZ2_0] = vehicle.static_axle_load_n
    p[C_Y1], p[C_Y2] = axle_cornering_stiffness(vehicle)
    p[ROLL_GRADIENT] = vehicle.roll_gradient_rad_per_m_s2
    p[FZ_NOM] = 0.25 * vehicle.mass_kg * G
    p[TM_SLOPE], p[TM_SLIDE_RATIO], p[TM_DEGRESSION] = tmsimple_shape(vehicle)
    p[GRAVITY] = G
    pl = vehicle.pacejka_lateral
    p[PL_B], p[PL_C], p[PL_E] = pl.B, pl.C, pl.E
    p[PL_A1], p[PL_A2] = pl.a1, pl.a2
    p[PL_MU_N] = pl.a1 * p[FZ_NOM] + pl.a2
    p[PITCH_GRADIENT] = vehicle.pitch_gradient_rad_per_m_s2
    p[PL_MU_P] = pl.mu_slip_exponent
    return p
