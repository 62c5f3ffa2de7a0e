"""Axle-level lower bound on μ_max from the combined force the axle's tyres deliver (issue #9 item 4).

The per-wheel bound of ``friction_pf`` reads the longitudinal force only, so in cornering, where
the tyres carry their force laterally, it says almost nothing. Per axle the measurements give the
force vector the two tyres deliver together: its longitudinal part F_x,axle = F_x,L + F_x,R (the
bound force of friction-particle-filter eq. 4, ``M_FX_BOUND``) and its lateral part F_y,axle from
the measured a_y* (``models.mu_floor._axle_lateral_force``: m a_y* split over the axles with the
yaw moment M_x of the left / right F_x, moved into the wheel plane). Every tyre's force is inside
its friction circle, |F_i| ≤ μ_i F_z,i, so

    |(F_x,axle, F_y,axle)| ≤ |F_L| + |F_R| ≤ μ_L F_z,L + μ_R F_z,R ≤ max(μ_L, μ_R) F_z,axle,

and with the measurement noise the sample bound that holds at k = ``lower_bound_sigma`` standard
deviations is

    b = max(|F_axle| − k σ, 0) / F_z,axle.

It bounds the higher-friction wheel of the axle, and both on a uniform road; on a μ-split it says
nothing about the low wheel, so it is published beside, never folded into, the per-wheel bound
(README, "Friction output: what is known"). F_z,axle is the sum of the two wheel loads (thesis
eq. 49): the lateral load transfer cancels in it, so the roll model does not enter.

Transient split. The split of m a_y* over the axles holds the yaw moment: J_z ṙ = a1 F_y1 − a2 F_y2
+ M_x (sideslip-particle-filter-4ws eq. 1b with M_x), i.e. F_y1 = (m a_y* a2 − M_x + J_z ṙ) / l and
F_y2 = (m a_y* a1 + M_x − J_z ṙ) / l. The steady-state split (ṙ = 0, the μ floor's) puts J_z ṙ / l
on the wrong axle: on the simulator's truth of ``fast_lane_change`` that overstates an axle's
|F| by up to 3.6 kN. So ṙ is taken from the prefiltered r, differenced per step and low-passed at
``axle_bound_yaw_accel_cutoff_hz`` (0: the steady-state split); README, "Friction output". The r
prefilter holds its value through a gap in r and then catches up, which the difference quotient
would read as yaw acceleration (3 rad/s² after a 0.5 s gap in which r moved by 0.2 rad/s): after a
gap ṙ starts afresh and the lateral part stays unknown for three time constants of the two
low-passes (``settle_time``, 0.14 s at 10 / 5 Hz). M_x is the whole moment of the four wheel
forces, not the sideslip filter's dead-banded one (``conditioning.S_MZ``), and unknown when a
wheel's force is: leaving an axle out of M_x would move its share to the other axle.

``_axle_lateral_step`` computes F_y,axle once per step, before the friction step, whose
combined-slip condition reads it as g F_y,axle / F_z,axle (``friction_pf.M_AY``); the bound then
uses the same value.

Noise. σ is the standard deviation of |F_axle| along the force's direction, from the stated
sensor noise: σ_F = ``force_noise_n`` per wheel F_x (the wheel bound's), σ_ay =
``lateral_accel_noise_m_s2`` and σ_r = ``yaw_rate_noise_rad_s`` white at the IMU period T
(``imu_period_s``):

    σ_x² = 2 σ_F²,
    σ_y² = ((m a_o σ_ay / l)² + σ_M² / l² + (J_z σ_ṙ / l)² + 2 σ_F² sin²δ) / cos²δ,
    σ²   = (F_x² σ_x² + F_y² σ_y²) / |F|²     (σ_x² + σ_y² at |F| = 0),

a_o the other axle's CG distance, σ_M² = σ_F² (t_f² + t_r²) / 2 the M_x of four noisy wheel forces,
and σ_ṙ² = 4π³ σ_r² T f_1² f_2² / (f_1 + f_2) the variance of white noise (two-sided PSD σ_r² T)
through the r prefilter's first-order low-pass f_1, a differentiator and the ṙ low-pass f_2
(∫ (2πf)² / ((1 + f²/f_1²)(1 + f²/f_2²)) df = 4π³ f_1² f_2² / (f_1 + f_2)); at 10 / 5 Hz it gives
0.249 rad/s² where the sampled chain (10 ms samples held over 4 ms ticks) measures 0.220: it does not
understate (``tests/test_axle_bound.py``).

Hold. Like the wheel bound, the published bound holds the largest b and decays towards 0 with
τ = ``lower_bound_decay_s``; the held value is dropped when both wheels of the axle disprove it as
they disprove their own held bound: the wheel's observability gate is open (the tyre is at its
limit now, so its force is what the road gives) or it slips more than a tyre with that μ would for
the force it transmits (``friction_pf._slips_too_much``). Both, because on a μ-split the low wheel
does so while the high one still carries the held μ. Without the gate test the held bound stayed
above the new road for 76 ms (front) after the 1.0 → 0.3 step of ``braking_mu_step_strong``, where
the wheels' own bounds had restarted (README, "Friction output").

With a_y* invalid (or, with the ṙ term, r invalid) the sample is the longitudinal part alone,
b = max(|F_x,axle| − k √2 σ_F, 0) / F_z,axle, which the same chain bounds; with either wheel's F_x
invalid the sample is 0 and the held value decays.

Faults. A yaw-rate sample that is sealed and wrong (one IMU frame of 150 °/s) steps the
prefiltered r, and J_z ṙ of that step lifted the axle bounds to 2.7 / 1.8. No car yaws faster
than its tyres turn it: with every tyre at μ = ``mu_max`` (``AC_MU_MAX``), laterally on both
axles' lever arms and longitudinally on the wider half track,

    |ṙ| ≤ μ_max g m (2 a1 a2 / l + max(t_f, t_r) / 2) / J_z      (20.9 rad/s², reference car),

so a step of r beyond that is a fault: ṙ restarts and settles as after a gap, and
``AB_R_IMPLAUSIBLE`` counts the steps. A wheel whose force ``friction_pf`` distrusts (its
"Implausible forces") gives its axle no sample, and since its force is in M_x, both axles only
their longitudinal part; in the step the fault is seen, both held bounds restart, as the wheel's
own does, because the fault's first step got into them below the ceiling.
"""

import math

import numpy as np
from numba import njit

from ..models.mu_floor import _axle_lateral_force
from ..models.params import A1, A2, GRAVITY, J_Z, MASS, TRACK_F, TRACK_R, WHEELBASE
from . import friction_pf as fpf
from . import sideslip_pf as spf

# Tuning vector ``ac``.
AC_K = 0  #: [-] k, ``lower_bound_sigma``
AC_SIGMA_F = 1  #: [N] σ_F per wheel F_x
AC_DECAY = 2  #: [s] τ of the held bound
AC_SIGMA_AY = 3  #: [m/s²] σ_ay
AC_SIGMA_RDOT = 4  #: [rad/s²] σ_ṙ of the low-passed ṙ (0 without the ṙ term)
AC_RDOT_CUTOFF = 5  #: [Hz] ṙ low-pass; 0: steady-state split
AC_SETTLE = 6  #: [s] after a gap in r, how long ṙ is not trusted (both low-passes settling)
AC_MU_MAX = 7  #: [-] the friction prior's highest μ, behind the most yaw acceleration the tyres give
N_AC = 8

# State ``ab``.
AB_HELD = 0  #: [-] (2) held bound, front and rear
AB_R_PREV = 2  #: [rad/s] prefiltered r of the previous step
AB_RDOT = 3  #: [rad/s²] low-passed ṙ
AB_R_SEEN = 4  #: 1 once AB_R_PREV holds a valid r
AB_FY = 5  #: [N] (2) this step's F_y,axle, front and rear (NaN: no lateral part)
AB_R_AGE = 7  #: [s] how long r has been valid without a gap
AB_R_IMPLAUSIBLE = 8  #: number of steps whose change of r no car can make (yaw-rate fault)
N_AB = 9


def yaw_accel_sigma(sigma_r: float, period_s: float, prefilter_hz: float, cutoff_hz: float) -> float:
    """σ_ṙ [rad/s²] of white yaw-rate noise σ_r [rad/s] sampled every ``period_s`` [s] through the
    r prefilter (``prefilter_hz``), a differentiator and the ṙ low-pass (``cutoff_hz``); module
    docstring. 0 when the ṙ term is off."""
    if cutoff_hz <= 0.0:
        return 0.0
    # Without the prefilter the samples themselves end the band, at the Nyquist frequency.
    f1 = prefilter_hz if prefilter_hz > 0.0 else 0.5 / period_s
    f2 = cutoff_hz
    return math.sqrt(4.0 * math.pi**3 * sigma_r**2 * period_s * f1**2 * f2**2 / (f1 + f2))


@njit(cache=True)
def _sample(axle, fx, fz, fy, delta, ac, p):
    """b of the module docstring for one axle: forces [N] (``fy`` NaN: the longitudinal part
    alone), road-wheel angle ``delta`` [rad]."""
    if not (fz > 0.0 and math.isfinite(fx)):
        return 0.0
    var_x = 2.0 * ac[AC_SIGMA_F] ** 2
    if not math.isfinite(fy):
        return max(abs(fx) - ac[AC_K] * math.sqrt(var_x), 0.0) / fz
    l = p[WHEELBASE]
    a_o = p[A2] if axle == 0 else p[A1]
    c = math.cos(delta)
    s = math.sin(delta)
    var_m = ac[AC_SIGMA_F] ** 2 * (p[TRACK_F] ** 2 + p[TRACK_R] ** 2) / 2.0
    var_y = ((p[MASS] * a_o * ac[AC_SIGMA_AY] / l) ** 2 + var_m / l**2
             + (p[J_Z] * ac[AC_SIGMA_RDOT] / l) ** 2 + var_x * s * s) / (c * c)
    f2 = fx * fx + fy * fy
    var = (fx * fx * var_x + fy * fy * var_y) / f2 if f2 > 0.0 else var_x + var_y
    return max(math.sqrt(f2) - ac[AC_K] * math.sqrt(var), 0.0) / fz


@njit(cache=True)
def _most_yaw_accel(ac, p):
    """[rad/s²] The largest |ṙ| the tyres can give the car (module docstring, "Faults"): every
    tyre at μ = ``AC_MU_MAX``, laterally on both axles' lever arms and longitudinally on the
    wider half track, all at once."""
    l = p[WHEELBASE]
    arm = 2.0 * p[A1] * p[A2] / l + 0.5 * max(p[TRACK_F], p[TRACK_R])
    return ac[AC_MU_MAX] * p[GRAVITY] * p[MASS] * arm / p[J_Z]


@njit(cache=True)
def _axle_lateral_step(ac, p, ss_q, meas, mz, dt, ab):
    """Both axles' lateral forces F_y,axle of this step into ``ab[AB_FY:]`` [N], from the sideslip
    input ``q`` (a_y*, r, δ), the yaw moment ``mz`` [N·m] of the four wheel forces (M_x, NaN when
    one is unknown) and the bound forces of ``meas`` (4, N_M); and, for the friction filter's
    combined-slip condition, each wheel's ``meas[k, M_AY]`` = g F_y,axle / F_z,axle [m/s²] of its
    axle, signed (module docstring). NaN without a_y* or M_x, and, with the ṙ term on, without r
    or within ``AC_SETTLE`` of r coming back after a gap. Runs before the friction step and
    ``_axle_bound_step``; step length ``dt`` [s]."""
    rdot_on = ac[AC_RDOT_CUTOFF] > 0.0
    r_ok = ss_q[spf.Q_R_OK] > 0.5
    if rdot_on and r_ok:
        if ab[AB_R_SEEN] > 0.5 and dt > 0.0:
            rdot = (ss_q[spf.Q_R] - ab[AB_R_PREV]) / dt
            if abs(rdot) > _most_yaw_accel(ac, p):
                # A faulty yaw-rate sample: ṙ starts afresh and settles, as after a gap.
                ab[AB_RDOT] = 0.0
                ab[AB_R_AGE] = 0.0
                ab[AB_R_IMPLAUSIBLE] += 1.0
            else:
                g = 1.0 - math.exp(-2.0 * math.pi * ac[AC_RDOT_CUTOFF] * dt)
                ab[AB_RDOT] += g * (rdot - ab[AB_RDOT])
                ab[AB_R_AGE] += dt
        ab[AB_R_PREV] = ss_q[spf.Q_R]
        ab[AB_R_SEEN] = 1.0
    elif rdot_on:
        # The r prefilter holds its value through a gap and then catches up, which a difference
        # quotient reads as yaw acceleration: start ṙ afresh and wait until both low-passes settle.
        ab[AB_R_SEEN] = 0.0
        ab[AB_RDOT] = 0.0
        ab[AB_R_AGE] = 0.0
    lateral = (ss_q[spf.Q_AY_OK] > 0.5 and math.isfinite(mz)
               and (not rdot_on or (r_ok and ab[AB_R_AGE] >= ac[AC_SETTLE])))
    jr = p[J_Z] * ab[AB_RDOT] if rdot_on else 0.0
    for axle in range(2):
        kl = 2 * axle
        kr = kl + 1
        fx = meas[kl, fpf.M_FX_BOUND] + meas[kr, fpf.M_FX_BOUND]
        fz = meas[kl, fpf.M_FZ] + meas[kr, fpf.M_FZ]
        fy = (_axle_lateral_force(axle, ss_q[spf.Q_AY], mz - jr, fx, ss_q[spf.Q_DELTA1 + axle], p)
              if lateral else math.nan)
        ab[AB_FY + axle] = fy
        a = p[GRAVITY] * fy / fz if fz > 0.0 else math.nan
        meas[kl, fpf.M_AY] = a
        meas[kr, fpf.M_AY] = a


@njit(cache=True)
def _axle_bound_step(ac, fc, p, ss_q, meas, fr_est, dt, ab, bound):
    """One step of both axles' bounds: ``bound`` (2,) [-] from this step's lateral forces
    (``_axle_lateral_step``, in ``ab``), the road-wheel angles of the sideslip input ``q``, the
    friction measurements ``meas`` (4, N_M), the friction filter's tuning ``fc`` (its slip test)
    and this step's estimate ``fr_est`` (4, N_EF; its gate state ``EF_OPEN``), and the state ``ab`` (N_AB,);
    step length ``dt`` [s]."""
    decay = 1.0 - min(dt / ac[AC_DECAY], 1.0)
    # A distrusted wheel force (friction_pf, implausible) is also in M_x, and so in both axles' F_y.
    any_distrusted = False
    fault_now = False  # and the first samples of a fault got in below the ceiling: held bounds go
    for k in range(4):
        if fr_est[k, fpf.EF_DISTRUST] > 0.0:
            any_distrusted = True
        if fr_est[k, fpf.EF_DISTRUST] >= fc[fpf.F_IMPLAUSIBLE_HOLD]:
            fault_now = True
    for axle in range(2):
        kl = 2 * axle
        kr = kl + 1
        ok = (meas[kl, fpf.M_OK] > 0.5 and meas[kr, fpf.M_OK] > 0.5
              and not (fr_est[kl, fpf.EF_DISTRUST] > 0.0 or fr_est[kr, fpf.EF_DISTRUST] > 0.0))
        fx = meas[kl, fpf.M_FX_BOUND] + meas[kr, fpf.M_FX_BOUND]
        fz = meas[kl, fpf.M_FZ] + meas[kr, fpf.M_FZ]
        fy = math.nan if any_distrusted else ab[AB_FY + axle]
        b = _sample(axle, fx, fz, fy, ss_q[spf.Q_DELTA1 + axle], ac, p) if ok else 0.0
        held = 0.0 if fault_now else ab[AB_HELD + axle] * decay
        if ok and held > 0.0:
            disproved = True
            for k in (kl, kr):
                slip_err = fpf._slip_error(meas[k, fpf.M_SPEED], fc)
                if not (fr_est[k, fpf.EF_OPEN] > 0.5
                        or fpf._slips_too_much(meas[k, fpf.M_FX], meas[k, fpf.M_SLIP], meas[k, fpf.M_FZ],
                                               slip_err, held, p, fc)):
                    disproved = False
            if disproved:
                held = 0.0
        ab[AB_HELD + axle] = max(b, held)
        bound[axle] = ab[AB_HELD + axle]


def tuning_vector(friction_cfg, prefilter_cutoff_hz: float) -> np.ndarray:
    """The kernel's tuning vector (layout ``AC_*``) from the friction section and the r prefilter's
    cut-off (``sideslip.prefilter_cutoff_hz``)."""
    ac = np.zeros(N_AC)
    ac[AC_K] = friction_cfg.lower_bound_sigma
    ac[AC_SIGMA_F] = friction_cfg.force_noise_n
    ac[AC_DECAY] = friction_cfg.lower_bound_decay_s
    ac[AC_SIGMA_AY] = friction_cfg.lateral_accel_noise_m_s2
    ac[AC_RDOT_CUTOFF] = friction_cfg.axle_bound_yaw_accel_cutoff_hz
    ac[AC_SIGMA_RDOT] = yaw_accel_sigma(friction_cfg.yaw_rate_noise_rad_s, friction_cfg.imu_period_s,
                                        prefilter_cutoff_hz, friction_cfg.axle_bound_yaw_accel_cutoff_hz)
    ac[AC_SETTLE] = settle_time(prefilter_cutoff_hz, friction_cfg.axle_bound_yaw_accel_cutoff_hz)
    ac[AC_MU_MAX] = friction_cfg.mu_max
    return ac


def most_yaw_accel(friction_cfg, params: np.ndarray) -> float:
    """[rad/s²] ``_most_yaw_accel`` for the friction section's ``mu_max`` and vehicle ``params``."""
    return float(_most_yaw_accel(tuning_vector(friction_cfg, 0.0), params))


def settle_time(prefilter_hz: float, cutoff_hz: float) -> float:
    """[s] Three time constants of the r prefilter and of the ṙ low-pass together: after a gap in r
    the prefilter's catch-up has left ṙ to within a few per cent of its size (0.14 s at 10 / 5 Hz)."""
    if cutoff_hz <= 0.0:
        return 0.0
    tau = 1.0 / (2.0 * math.pi * cutoff_hz)
    if prefilter_hz > 0.0:
        tau += 1.0 / (2.0 * math.pi * prefilter_hz)
    return 3.0 * tau


def new_state() -> np.ndarray:
    """State ``ab`` before the first step: nothing held, no r seen, no lateral force."""
    ab = np.zeros(N_AB)
    ab[AB_FY:AB_FY + 2] = math.nan
    return ab
