"""μ_max particle filter per wheel, friction-particle-filter §2, with an observability gate.

Per wheel i the state is μ_max,i; the "measurement" z_i = F_x,i comes from the wheel's
rotational equilibrium (eq. 4, ``models.wheel_equilibrium``) and h(μ) is the TMsimple force at
the wheel's longitudinal slip κ_i and load F_z,i (``models.tyre_tmsimple``). The likelihood is
Gaussian, ℓ(μ) = exp(−½ ((z − h(μ)) / σ_F)²) with σ_F = ``force_noise_n``.

Strategies (the paper's Table 1):

* ``fixed``: the particles are a fixed, evenly spaced set on [mu_min, mu_max] that never moves;
  each update the posterior over that set is this step's likelihood alone, and the estimate is
  its weighted mean (the expectation of eq. 3).
* ``sampled``: systematic resampling every update, Gaussian jitter (σ = ``jitter``, reflected
  at the bounds) and re-injection of a fraction ``reinject_fraction`` of fresh uniform particles
  so a μ step has hypotheses to land on; if even the best particle sits more than
  ``collapse_sigma`` σ_F from z for ``collapse_steps`` consecutive updates, all particles are
  re-initialised uniformly (a μ step the re-injected ones did not catch). The estimate is eq. (3),
  the mean of the resampled particles (taken before re-injection).

Observability gate. At small slip TMsimple's initial slope does not depend on μ_max, so every
hypothesis above the force actually used predicts nearly the same force; updating there is what
makes the paper's filter read "low μ" on gentle braking (§3.2). The gate uses only the
measurement and the tyre model, never the filter's particles:

    μ_req = |z| / (F_z (1 + q (F_z − F_zN)))              the least μ that could carry z,
    κ_e   = max(|κ| − δκ, 0)                              the least slip the measurement allows,
    E     = |h(κ_e, F_z, mu_max) − h(κ_e, F_z, μ_req)| / σ_F  how far apart the extreme hypotheses
                                                          "at its limit now" and "far from it" are.

δκ = max(``slip_uncertainty``, ``speed_uncertainty_m_s`` / v) is the error of the measured slip,
v the hub speed in the wheel plane (a v_x error of 0.1 m/s is 1 % slip at 10 m/s but 2.5 % at
4 m/s): gentle braking, or low-speed steering, measured with a slip too large by δκ must not
look excited.

A wheel updates only while |κ| ≥ ``slip_min`` (slip well above the noise of a wheel-speed
difference), |z| ≥ k σ_F with k = ``lower_bound_sigma`` (a force that bounds μ above zero
with the confidence of the lower bound below; large slip at a small force is as likely a wrong
speed as ice: with k = 1 the noisy wheel speeds at the start of ``sine_steer``, 4 m/s, opened
the gate at 400–500 N, and with the hysteresis below the filter claimed μ ≈ 0.12 on dry road),
z and κ have the same sign, E ≥ ``excitation_min`` (with hysteresis, below), and the
combined-slip condition a_y,axle ≤ ``lateral_accel_max_m_s2`` holds. The last one is there because
h(μ) is the pure-longitudinal TMsimple force: a tyre that also carries a lateral force F_y reaches
its limit at F_x,max = √((μ F_z)² − F_y²), so the filter would read √(μ² − (F_y/F_z)²) instead of
μ. At F_y/F_z = 0.1 (1 m/s²) that bias is 0.02 on μ = 0.3 and 0.03 on μ = 0.2 (0.04 on
μ = 0.15: the limit does not scale with μ). a_y,axle = g |F_y,axle| / F_z,axle (``M_AY``, stored
signed) is the lateral force the wheel's axle delivers per its load
(``filters.axle_bound._axle_lateral_step``: m a_y* split over the axles with the yaw moment of the
left / right F_x and J_z ṙ). It is the axle's mean; a wheel at its longitudinal limit carries less
than its share, so the condition errs towards closing. In steady cornering it is a_y; the body's
a_y alone misses the force with which the axles hold a yaw moment: on ``braking_mu_split`` (left
wheels on μ = 0.3) the rear tyres carry 2.4 m/s² (median, simulator truth) at a body |a_y| below
1 m/s², the rear-left wheel F_y/F_z = 0.17, and the filter claimed √(0.3² − 0.17²) = 0.25 for it
(README). An invalid a_y*, an unknown wheel force (M_x incomplete) or, with the ṙ term (the
default), an invalid r or one within 0.14 s of a gap closes the gate.

E ≥ ``excitation_min`` opens the gate; once open it stays open while E ≥ ``excitation_hold``
and the other conditions hold. Without that hysteresis a traction-controlled wheel, whose E
hovers around the opening level, updated only on the samples whose noise made the slip look
larger and the force smaller: on the simulated ``acceleration`` (seed 0) the updated samples
read the slip 0.014–0.016 high and F_x ~50 N lower than the phase as a whole does (slip
0.004–0.007 high), and μ̂ came out 0.05–0.07 low.

Confidence c ∈ [0, 1] rises towards 1 with time constant ``confidence_rise_s`` while the
wheel is excited and decays towards 0 with ``confidence_decay_s`` while it is not; a
re-initialisation sets it to 0.

What is known (issue #9). Whether or not the gate is open, the measured force bounds μ from
below, |F_x| ≤ μ F_z. With the force noise the bound that holds at k = ``lower_bound_sigma``
standard deviations is the sample bound

    b = max(|z_b| − k σ_F, 0) / F_z,

z_b being F_x from the same wheel equilibrium with a shorter low-pass on its wheel speed and
torques (``M_FX_BOUND``, ``friction.bound_force_cutoff_hz``, conditioning.py). z itself keeps
the slip's 5 Hz low-pass so that the likelihood and the gate compare force and slip of the same
instant; b and the step-up test below compare the force only with μ F_z, and the 32 ms of that
low-pass are what kept them behind a μ step up (``braking_mu_step_low_high``, p90 over five
seeds: at 10 Hz the bound passes the midpoint at 0.256 s instead of 0.280 s and a stale claim
goes at 0.132 s instead of 0.148 s; the force's error on ``straight`` rises from 66 to 106 N rms,
a quarter of σ_F; README).

The published lower bound μ_lo holds the largest b and decays towards 0 with time constant
``lower_bound_decay_s`` (the road ahead may be worse than the road behind). It restarts from b
when the held value is contradicted, i.e. when the wheel slips more than a tyre with μ = μ_lo
would for the force it transmits,

    h(κ_e, F_z, μ_lo) − |z| > k σ_F,

and while the gate is open (the tyre is at its limit, so b is what the force says); otherwise a
μ step down would hide behind the bound from the high-μ road. While the gate is closed the same
two tests disprove a held estimate μ̂, and then c drops to 0: the wheel slips more than μ̂ allows
(h(κ_e, F_z, μ̂) − |z| > k σ_F, a step down), or transmits more force than μ̂ allows
(|z_b| − k σ_F > F_z (1 + q (F_z − F_zN)) μ̂, a step up), in ``collapse_steps`` consecutive
steps (one sample off by k σ_F is noise every few hundred steps; a step persists). The
availability state per wheel is

* ``STATE_ESTIMATED`` (2): c ≥ ``claim_confidence``, μ̂ is claimed as the value;
* ``STATE_LOWER_BOUND`` (1): otherwise, when μ_lo > ``mu_min`` (a bound below the prior's
  lower edge says nothing): only μ ≥ μ_lo is claimed;
* ``STATE_NOT_OBSERVABLE`` (0): nothing is known.

Implausible forces. A torque or wheel-speed sample that is sealed, in its DBC range and wrong
(one BrakeTorqueFL frame of 8190 N·m in ``cornering_braking``) gives a force no tyre transmits,
and the held bound kept it: μ_lo = 3.8 for a second before this test. A wheel whose z, z_b or
raw-torque force z_r exceeds the most a tyre on the prior's highest μ carries,
F_z (1 + q (F_z − F_zN)) ``mu_max`` + k σ_F, is distrusted: its measurement is not used (the gate
is shut, no bound is taken) until ``implausible_hold_time`` has passed since the last implausible
step, five time constants of the slower of the two force low-passes (0.16 s), by when the fault
has left both forces. z_r (``M_FX_RAW``, ``conditioning._sample_force``) is the larger of two
forces: eq. (4) on the torques as received with z_b's ω̇, and eq. (4) on the torques and the
wheel-speed samples as received, shrunk by 6 σ of what the wheel-speed noise
(``wheel_speed_noise_m_s``) makes of it. The low-passes spread one wrong sample over several steps
and under the ceiling (one frame of 3000 N·m lifted μ_lo to 1.11 on μ = 1 through z_b, one
WheelSpeedFL of 0 to 1.14), where the sample's own force is far above it, and it shows on the
step the sample arrives. The sample pair is taken to span at least one message cycle
(``wheel_speed_period_s``): over receive stamps bunched by a stalled host (one frame in five
9.5 ms late) a raw ω̇ over the stamps read as forces beyond the ceiling on ``cornering_braking``,
38 false onsets. Taken over that cycle, the raw-sample force stays under the ceiling even
without the shrink on the thirteen simulated manoeuvres (seed 0; closest 0.68 σ below it) and on
twelve drives with bunched stamps (the four braking drives, seeds 0–2; closest 0.30 σ below).
Should a fault still show in z or z_b first, at the onset the held bound and the confidence drop
to 0 (the wheel says nothing rather than what the fault lifted); ``EF_IMPLAUSIBLE`` counts the
onsets. On the thirteen simulated manoeuvres no wheel was distrusted (the largest sample bound is
0.96 against μ = 1.2), nor on 104 drives (the thirteen, seeds 0–3, each also with one wheel-speed
frame in five 9.5 ms late), so the outputs are bit-identical to those without the test. A wrong
sample whose own force, less the shrink, stays under the ceiling is not caught (README, "Wrong
values that pass every check").
"""

import math

import numpy as np
from numba import njit

from ..config import FrictionConfig
from ..models.tyre_tmsimple import _peak_force, _tmsimple_fx
from . import rng as _rng
from .resampling import _systematic
from .rng import _normal, _uniform

# Tuning vector ``c``.
F_MU_MIN = 0
F_MU_MAX = 1
F_NOISE = 2  #: [N] σ_F
F_STRATEGY = 3  #: 0 fixed, 1 sampled
F_SLIP_MIN = 4  #: [-]
F_EXC_MIN = 5  #: [-] in units of σ_F
F_RISE = 6  #: [s]
F_DECAY = 7  #: [s]
F_JITTER = 8  #: [-] std of μ jitter per update
F_REINJECT = 9  #: [-] fraction of particles re-drawn uniformly per update
F_COLLAPSE_SIGMA = 10  #: [-]
F_COLLAPSE_STEPS = 11  #: [-]
F_SLIP_ERR = 12  #: [-] slip uncertainty the gate allows for
F_AY_MAX = 13  #: [m/s²] combined-slip condition of the gate
F_CLAIM = 14  #: [0..1] confidence from which μ̂ is claimed (STATE_ESTIMATED)
F_LB_SIGMA = 15  #: [-] k of the lower bound, in units of σ_F
F_LB_DECAY = 16  #: [s] decay time constant of the held lower bound
F_SPEED_ERR = 17  #: [m/s] speed error behind the slip uncertainty at low speed
F_EXC_HOLD = 18  #: [-] E that keeps an open gate open (hysteresis), in units of σ_F
F_IMPLAUSIBLE_HOLD = 19  #: [s] how long a wheel's force is distrusted after it was implausible
N_CF = 20

# Measurements ``meas`` (4, N_M) of one step.
M_FX = 0  #: [N] z = F_x from eq. (4)
M_SLIP = 1  #: [-] longitudinal slip κ
M_FZ = 2  #: [N] vertical load
M_OK = 3  #: 1 when the three above are valid for this wheel
M_AY = 4  #: [m/s²] g F_y,axle / F_z,axle of the wheel's axle, signed (NaN when invalid; module docstring)
M_SPEED = 5  #: [m/s] hub speed in the wheel plane, the slip's denominator
M_FX_BOUND = 6  #: [N] F_x from eq. (4) on the bound force's low-pass (lower bound, step-up test)
M_FX_RAW = 7  #: [N] F_x from eq. (4) on the torques as received (plausibility only; NaN: none)
N_M = 8

# Estimate ``est`` (4, N_EF).
EF_MU = 0  #: [-] μ̂_max
EF_CONF = 1  #: [0..1] confidence
EF_OPEN = 2  #: 1 while the gate is open, i.e. the wheel was updated this step (the gate's hysteresis state)
EF_EXCITATION = 3  #: [-] E of the gate (0 when the measurement was invalid)
EF_COLLAPSE = 4  #: consecutive collapsed updates (sampled)
EF_REINIT = 5  #: number of re-initialisations (sampled collapse; non-finite particles, both strategies)
EF_STATE = 6  #: availability, ``STATE_*``
EF_LOWER = 7  #: [-] lower bound μ_lo on μ_max
EF_CONTRA = 8  #: consecutive steps in which the measurement disproved μ̂
EF_DISTRUST = 9  #: [s] time left in which the wheel's force is not used (implausible force)
EF_IMPLAUSIBLE = 10  #: number of times the wheel's force became implausible
N_EF = 11

STATE_NOT_OBSERVABLE = 0.0
STATE_LOWER_BOUND = 1.0
STATE_ESTIMATED = 2.0

STRATEGY_CODE = {"fixed": 0.0, "sampled": 1.0}


@njit(cache=True)
def _excitation(z, kappa, fz, slip_err, p, c):
    """E of the observability gate (module docstring) with δκ = slip_err; 0 for non-positive load."""
    if not (fz > 0.0):
        return 0.0
    mu_req = abs(z) / _peak_force(fz, 1.0, p)
    mu_req = min(max(mu_req, c[F_MU_MIN]), c[F_MU_MAX])
    k = max(abs(kappa) - slip_err, 0.0)
    h_hi = _tmsimple_fx(k, fz, c[F_MU_MAX], p)
    h_req = _tmsimple_fx(k, fz, mu_req, p)
    return abs(h_hi - h_req) / c[F_NOISE]


@njit(cache=True)
def _init_wheel(mu, k, rng, c):
    n = mu.shape[1]
    lo = c[F_MU_MIN]
    hi = c[F_MU_MAX]
    if c[F_STRATEGY] < 0.5:
        for j in range(n):
            mu[k, j] = lo + (hi - lo) * (j + 0.5) / n
    else:
        for j in range(n):
            mu[k, j] = lo + (hi - lo) * _uniform(rng)


@njit(cache=True)
def _reinit_if_non_finite(mu, w, k, rng, c, est):
    """Re-initialise wheel ``k`` when a particle or weight is non-finite; returns True if so.

    A NaN particle would make every weight NaN at the next update and, through μ̂ with its
    confidence, the sideslip filter's μ; starting the wheel afresh (confidence 0) is counted in
    ``EF_REINIT`` like a collapse.
    """
    n = mu.shape[1]
    for j in range(n):
        if not (math.isfinite(mu[k, j]) and math.isfinite(w[k, j])):
            _init_wheel(mu, k, rng, c)
            m = 0.0
            for i in range(n):
                w[k, i] = 1.0 / n
                m += mu[k, i]
            est[k, EF_MU] = m / n
            est[k, EF_CONF] = 0.0
            est[k, EF_COLLAPSE] = 0.0
            est[k, EF_REINIT] += 1.0
            return True
    return False


@njit(cache=True)
def _log_likelihood(mu, k, z, kappa, fz, p, c, log_l):
    """Fill log_l (n,) with −½((z − h(μ_j))/σ)²; returns its maximum."""
    inv = 1.0 / c[F_NOISE]
    best = -math.inf
    for j in range(mu.shape[1]):
        e = (z - _tmsimple_fx(kappa, fz, mu[k, j], p)) * inv
        log_l[j] = -0.5 * e * e
        if log_l[j] > best:
            best = log_l[j]
    return best


@njit(cache=True)
def _normalise(log_l, w_row, best):
    total = 0.0
    for j in range(log_l.size):
        w_row[j] = math.exp(log_l[j] - best)
        total += w_row[j]
    for j in range(log_l.size):
        w_row[j] /= total


@njit(cache=True)
def _update_fixed(mu, w, k, log_l, best, est):
    _normalise(log_l, w[k], best)
    m = 0.0
    for j in range(mu.shape[1]):
        m += w[k, j] * mu[k, j]
    est[k, EF_MU] = m


@njit(cache=True)
def _update_sampled(mu, w, tmp, idx, k, log_l, best, z, kappa, fz, rng, p, c, est):
    n = mu.shape[1]
    lo = c[F_MU_MIN]
    hi = c[F_MU_MAX]
    if best < -0.5 * c[F_COLLAPSE_SIGMA] ** 2:
        est[k, EF_COLLAPSE] += 1.0
    else:
        est[k, EF_COLLAPSE] = 0.0
    if est[k, EF_COLLAPSE] >= c[F_COLLAPSE_STEPS]:
        _init_wheel(mu, k, rng, c)
        est[k, EF_COLLAPSE] = 0.0
        est[k, EF_REINIT] += 1.0
        est[k, EF_CONF] = 0.0
        best = _log_likelihood(mu, k, z, kappa, fz, p, c, log_l)
    _normalise(log_l, w[k], best)
    _systematic(w[k], _uniform(rng), idx)
    m = 0.0
    for j in range(n):
        tmp[j] = mu[k, idx[j]]
        m += tmp[j]
    est[k, EF_MU] = m / n
    for j in range(n):
        x = tmp[j] + c[F_JITTER] * _normal(rng)
        if x < lo:
            x = 2.0 * lo - x
        if x > hi:
            x = 2.0 * hi - x
        mu[k, j] = min(max(x, lo), hi)
    n_new = int(c[F_REINJECT] * n + 0.5)
    for _ in range(n_new):
        j = min(int(_uniform(rng) * n), n - 1)
        mu[k, j] = lo + (hi - lo) * _uniform(rng)


@njit(cache=True)
def _sample_bound(z, fz, c):
    """b = max(|z| − k σ_F, 0) / F_z (module docstring); 0 for non-positive load."""
    if not (fz > 0.0):
        return 0.0
    return max(abs(z) - c[F_LB_SIGMA] * c[F_NOISE], 0.0) / fz


@njit(cache=True)
def _slip_error(v, c):
    """δκ of the gate and the slip tests at hub speed ``v`` [m/s]: the slip error, or the speed
    error's share of the slip where it is larger (module docstring)."""
    return max(c[F_SLIP_ERR], c[F_SPEED_ERR] / v) if v > 0.0 else c[F_SLIP_ERR]


@njit(cache=True)
def _slips_too_much(z, kappa, fz, slip_err, mu, p, c):
    """Whether the wheel slips more than a tyre with friction ``mu`` would for force z."""
    if not (z * kappa > 0.0):
        return False
    k = max(abs(kappa) - slip_err, 0.0)
    return _tmsimple_fx(k, fz, mu, p) - abs(z) > c[F_LB_SIGMA] * c[F_NOISE]


@njit(cache=True)
def _implausible(z, z_b, z_r, fz, p, c):
    """Whether any of the three forces [N] exceeds, by k σ_F, the most a tyre on the prior's
    highest μ transmits (module docstring, "Implausible forces")."""
    most = _peak_force(fz, c[F_MU_MAX], p) + c[F_LB_SIGMA] * c[F_NOISE]
    return (abs(z) > most or (math.isfinite(z_b) and abs(z_b) > most)
            or (math.isfinite(z_r) and abs(z_r) > most))


@njit(cache=True)
def _availability(est, k, c):
    if est[k, EF_CONF] >= c[F_CLAIM]:
        est[k, EF_STATE] = STATE_ESTIMATED
    elif est[k, EF_LOWER] > c[F_MU_MIN]:
        est[k, EF_STATE] = STATE_LOWER_BOUND
    else:
        est[k, EF_STATE] = STATE_NOT_OBSERVABLE


@njit(cache=True)
def _friction_step(mu, w, tmp, idx, log_l, rng, p, c, meas, dt, est):
    for k in range(4):
        _reinit_if_non_finite(mu, w, k, rng, c, est)
        z = meas[k, M_FX]
        kappa = meas[k, M_SLIP]
        fz = meas[k, M_FZ]
        v = meas[k, M_SPEED]
        ok = (meas[k, M_OK] > 0.5 and math.isfinite(z) and math.isfinite(kappa) and math.isfinite(fz)
              and v > 0.0)
        if ok and _implausible(z, meas[k, M_FX_BOUND], meas[k, M_FX_RAW], fz, p, c):
            if not (est[k, EF_DISTRUST] > 0.0):
                est[k, EF_IMPLAUSIBLE] += 1.0
                # The low-passes let the fault's first samples through below the ceiling.
                est[k, EF_LOWER] = 0.0
                est[k, EF_CONF] = 0.0
            est[k, EF_DISTRUST] = c[F_IMPLAUSIBLE_HOLD]
        elif est[k, EF_DISTRUST] > 0.0:
            est[k, EF_DISTRUST] = max(est[k, EF_DISTRUST] - dt, 0.0)
        if est[k, EF_DISTRUST] > 0.0:
            ok = False
        slip_err = _slip_error(v, c)
        e = _excitation(z, kappa, fz, slip_err, p, c) if ok else 0.0
        est[k, EF_EXCITATION] = e
        e_min = c[F_EXC_HOLD] if est[k, EF_OPEN] > 0.5 else c[F_EXC_MIN]
        excited = (
            ok
            and abs(kappa) >= c[F_SLIP_MIN]
            and abs(z) >= c[F_LB_SIGMA] * c[F_NOISE]
            and z * kappa > 0.0
            and e >= e_min
            and abs(meas[k, M_AY]) <= c[F_AY_MAX]
        )
        est[k, EF_OPEN] = 1.0 if excited else 0.0
        z_b = meas[k, M_FX_BOUND]
        ok_b = ok and math.isfinite(z_b)
        b = _sample_bound(z_b, fz, c) if ok_b else 0.0
        if not excited and ok and (
                _slips_too_much(z, kappa, fz, slip_err, est[k, EF_MU], p, c)
                or (ok_b and abs(z_b) - c[F_LB_SIGMA] * c[F_NOISE] > _peak_force(fz, est[k, EF_MU], p))):
            est[k, EF_CONTRA] += 1.0
        else:
            est[k, EF_CONTRA] = 0.0
        if est[k, EF_CONTRA] >= c[F_COLLAPSE_STEPS]:
            est[k, EF_CONF] = 0.0
        if not excited:
            est[k, EF_CONF] -= est[k, EF_CONF] * min(dt / c[F_DECAY], 1.0)
            held = est[k, EF_LOWER] * (1.0 - min(dt / c[F_LB_DECAY], 1.0))
            if ok and _slips_too_much(z, kappa, fz, slip_err, held, p, c):
                held = 0.0
            est[k, EF_LOWER] = max(b, held)
        else:
            best = _log_likelihood(mu, k, z, kappa, fz, p, c, log_l)
            if c[F_STRATEGY] < 0.5:
                _update_fixed(mu, w, k, log_l, best, est)
            else:
                _update_sampled(mu, w, tmp, idx, k, log_l, best, z, kappa, fz, rng, p, c, est)
            est[k, EF_CONF] += (1.0 - est[k, EF_CONF]) * min(dt / c[F_RISE], 1.0)
            est[k, EF_LOWER] = b
        _availability(est, k, c)


def tuning_vector(cfg: FrictionConfig) -> np.ndarray:
    """The kernel's tuning vector (layout ``F_*``) from the config section."""
    c = np.zeros(N_CF)
    c[F_MU_MIN] = cfg.mu_min
    c[F_MU_MAX] = cfg.mu_max
    c[F_NOISE] = cfg.force_noise_n
    c[F_STRATEGY] = STRATEGY_CODE[cfg.strategy]
    c[F_SLIP_MIN] = cfg.slip_min
    c[F_EXC_MIN] = cfg.excitation_min
    c[F_RISE] = cfg.confidence_rise_s
    c[F_DECAY] = cfg.confidence_decay_s
    c[F_JITTER] = cfg.jitter
    c[F_REINJECT] = cfg.reinject_fraction
    c[F_COLLAPSE_SIGMA] = cfg.collapse_sigma
    c[F_COLLAPSE_STEPS] = cfg.collapse_steps
    c[F_SLIP_ERR] = cfg.slip_uncertainty
    c[F_AY_MAX] = cfg.lateral_accel_max_m_s2
    c[F_CLAIM] = cfg.claim_confidence
    c[F_LB_SIGMA] = cfg.lower_bound_sigma
    c[F_LB_DECAY] = cfg.lower_bound_decay_s
    c[F_SPEED_ERR] = cfg.speed_uncertainty_m_s
    c[F_EXC_HOLD] = cfg.excitation_hold
    c[F_IMPLAUSIBLE_HOLD] = implausible_hold_time(cfg)
    return c


def implausible_hold_time(cfg: FrictionConfig) -> float:
    """[s] Five time constants of the slower of the two force low-passes (wheel speed and bound
    force): an implausible sample has left both forces to within 1 % of its size (0.16 s at 5 Hz)."""
    cutoffs = (cfg.wheel_speed_cutoff_hz, cfg.bound_force_cutoff_hz)
    taus = [1.0 / (2.0 * math.pi * f) for f in cutoffs if f > 0.0]
    return 5.0 * max(taus, default=0.0)


class FrictionPF:
    """Owner of the four per-wheel μ_max particle sets, scratch, RNG and tuning.

    Parameters
    ----------
    cfg : FrictionConfig
    params : ndarray, shape (N_PARAMS,)
        Vehicle parameter vector from ``models.params.vehicle_params``.

    Attributes
    ----------
    mu : ndarray, shape (4, n)
        Particles μ_max per wheel (FL, FR, RL, RR).
    meas : ndarray, shape (4, N_M)
        Measurements of the next step (layout ``M_*``).
    est : ndarray, shape (4, N_EF)
        Estimate per wheel after the last step (layout ``EF_*``).
    """

    def __init__(self, cfg: FrictionConfig, params: np.ndarray):
        n = cfg.particles
        self.seed = cfg.seed
        self.params = params
        self.c = tuning_vector(cfg)
        self.mu = np.zeros((4, n))
        self.w = np.zeros((4, n))
        self.tmp = np.zeros(n)
        self.idx = np.zeros(n, dtype=np.int64)
        self.log_l = np.zeros(n)
        self.rng = _rng.new_state(cfg.seed)
        self.meas = np.zeros((4, N_M))
        self.est = np.zeros((4, N_EF))
        self.reset()

    def reset(self) -> None:
        """Uniform prior on [mu_min, mu_max] for every wheel, zero confidence, same seed."""
        _rng.seed_into(self.rng, self.seed)
        self.est[:] = 0.0
        self.w[:] = 1.0 / self.w.shape[1]
        for k in range(4):
            _init_wheel(self.mu, k, self.rng, self.c)
        self.est[:, EF_MU] = 0.5 * (self.c[F_MU_MIN] + self.c[F_MU_MAX])

    def step_meas(self, dt_s: float) -> np.ndarray:
        """One step with the measurements already in ``meas``; returns ``est``."""
        _friction_step(self.mu, self.w, self.tmp, self.idx, self.log_l, self.rng, self.params,
                       self.c, self.meas, float(dt_s), self.est)
        return self.est

    def step(self, fx_n, slip, fz_n, valid, dt_s: float, a_y_m_s2: float = 0.0,
             speed_m_s: float = math.inf, fx_bound_n=None, fx_raw_n=None) -> np.ndarray:
        """One step for all wheels; each of the first four arguments has shape (4,) (``valid``
        boolean), ``a_y_m_s2`` the axles' lateral force per load, g |F_y,axle| / F_z,axle
        (``M_AY``; the body's a_y in steady cornering; NaN: invalid), ``speed_m_s``
        the wheels' hub speed (scalar or (4,); inf: δκ = slip_uncertainty) and ``fx_bound_n``
        the force of the lower bound and the step-up test (None: ``fx_n``), ``fx_raw_n`` the
        raw-torque force of the plausibility test (None: ``fx_n``)."""
        self.meas[:, M_FX] = fx_n
        self.meas[:, M_FX_BOUND] = fx_n if fx_bound_n is None else fx_bound_n
        self.meas[:, M_FX_RAW] = fx_n if fx_raw_n is None else fx_raw_n
        self.meas[:, M_SLIP] = slip
        self.meas[:, M_FZ] = fz_n
        self.meas[:, M_OK] = valid
        self.meas[:, M_AY] = a_y_m_s2
        self.meas[:, M_SPEED] = speed_m_s
        return self.step_meas(dt_s)
