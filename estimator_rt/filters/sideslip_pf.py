"""Sideslip particle filter, sideslip-particle-filter-4ws §3 (steps 1–7).

State per particle χ_i = (v, r) (``single_track`` layout), model eqs. (1)–(4), likelihood
eq. (5) MLF(e) = exp(−eᵀ W_e e) with W_e = diag(W_ay, W_r) on e = (a_y* − φ_ay, r − φ_r).

One ``step``:

1. initialise (first step above the minimum speed, or after a failure): χ_i ~ N((0, r_meas), Σ0);
2. predict: χ_i ← f(χ_i, c, q) + n_x (Euler, eq. 4a, Gaussian process noise per step);
3. predicted measurements φ_i = h(χ_i) = (a_y*(χ_i), r_i) (eq. 4b);
4. errors e_i = y − φ_i (a missing measurement drops its term: the filter coasts on the model);
5. log MLF_i = −eᵀ W_e e, kept on the log scale and shifted by its maximum before
   exponentiation, so the weights never all underflow to zero;
6. estimate x̂ = Σ W_i χ_i with W_i = MLF_i / Σ MLF_j; β̂ = atan2(v̂, u) and σ_β the weighted std
   of the per-particle β_i = atan2(v_i, u);
7. resample: ``paper`` draws every particle anew from N(x̂, diag(spread²)), "around the recent
   best estimate"; ``systematic`` keeps the weights across steps and resamples systematically
   when the ESS falls below n/2.

``model`` picks the tyre in f and h: ``paper`` is eq. (3) (optionally load-scaled by k1, k2);
``peaked`` is ``models.tyre_peaked`` on the wheel loads ``Q_FZ_FL``..``Q_FZ_RR`` (issue #8), and
adds to eq. (1b) the yaw moment ``Q_MZ`` of unequal left / right longitudinal wheel forces
(``single_track._track_yaw_moment``), one number per step for all particles. ``paper`` keeps
eq. (1b) as published, without it.

Speed (issue #5): the particles are stored as rows (``x[V_Y]``, ``x[R]``), every per-particle loop
is free of calls LLVM cannot see through (the atan / sin / exp of ``models.vecmath``, no random
draws inside), and what is common to all particles (sin/cos δ, the peaked tyre's axle grip) is
computed once per step, so the loops vectorise. The peaked tyre's slip angles and shape factors,
most of a step, are float32 loops of their own (8 lanes to an AVX2 register, Cephes' shorter
float32 polynomials; error below 1e-6 of the peak, ``tyre_peaked._mf_shape_f32``); the state,
forces and weights stay float64. The normals come in blocks from the filter's buffer
(``rng._reserve``: the v normals of all particles, then the r normals); the live loop refills it
in slack time (``refill_normals``), offline the step refills it itself, with the same numbers
either way.

Non-finite weights or states re-initialise the particles (step 1) and are counted.
Below ``min_speed_m_s`` β is undefined: the particles are held at (0, r_meas) and the step is
flagged inactive.
"""

import math

import numpy as np
from numba import njit

from ..config import SideslipConfig
from ..models.params import A1, A2, C_Y1, C_Y2, FZ1_0, FZ2_0, J_Z, MASS, PL_C, PL_E
from ..models.single_track import N_STATE, V_Y, R, _slip_angles
from ..models.tyre_linear import _saturating_linear
from ..models.tyre_peaked import _axle_grip, _axle_shape_b, _mf_shape_f32
from ..models.vecmath import _atan, _atan_f32, _exp_nonpositive, _sin_f32
from . import rng as _rng
from .resampling import _effective_sample_size, _systematic
from .rng import _reserve

_SQRT_HALF = math.sqrt(0.5)

# Tuning vector ``c`` (from SideslipConfig).
C_PROC_V = 0  #: [m/s] process noise std of v per step
C_PROC_R = 1  #: [rad/s] process noise std of r per step
C_W_AY = 2  #: [(m/s²)⁻²] W_ay
C_W_R = 3  #: [(rad/s)⁻²] W_r
C_SPREAD_V = 4  #: [m/s] paper resampling spread of v
C_SPREAD_R = 5  #: [rad/s] paper resampling spread of r
C_INIT_V = 6  #: [m/s] initial spread of v
C_INIT_R = 7  #: [rad/s] initial spread of r
C_RESAMPLING = 8  #: 0 paper, 1 systematic
C_MIN_SPEED = 9  #: [m/s]
C_MODEL = 10  #: 0 paper (eq. 3), 1 peaked (``tyre_peaked``)
N_C = 11

# Inputs ``q`` of one step.
Q_U = 0  #: [m/s] longitudinal speed u
Q_DELTA1 = 1  #: [rad] front road-wheel angle
Q_DELTA2 = 2  #: [rad] rear road-wheel angle
Q_FX1 = 3  #: [N] front axle longitudinal force
Q_FX2 = 4  #: [N] rear axle longitudinal force
Q_MU1 = 5  #: [-] front axle μ for the tyre saturation
Q_MU2 = 6  #: [-] rear axle μ
Q_AY = 7  #: [m/s²] measured roll-corrected a_y* (prefiltered)
Q_R = 8  #: [rad/s] measured yaw rate (prefiltered)
Q_AY_OK = 9  #: 1 when Q_AY is valid
Q_R_OK = 10  #: 1 when Q_R is valid
Q_DT = 11  #: [s] step length
Q_K1 = 12  #: [-] front axle load ratio F_z1 / F_z1,0 scaling its tyre (1: the paper's static load)
Q_K2 = 13  #: [-] rear axle load ratio
Q_FZ_FL = 14  #: [N] wheel loads FL, FR, RL, RR (4 entries) for the peaked tyre
Q_MZ = 18  #: [N·m] yaw moment of the wheels' F_x beyond the axle sums (peaked model only)
Q_FX_FL = 19  #: [N] wheel longitudinal forces FL, FR, RL, RR (4 entries) for the peaked grip
Q_MU_FL = 23  #: [-] wheel μ FL, FR, RL, RR (4 entries) for the peaked grip
N_Q = 27

# Estimate ``est`` (written by the step).
E_V_Y = 0  #: [m/s] v̂
E_R = 1  #: [rad/s] r̂
E_BETA = 2  #: [rad] β̂
E_SIGMA_BETA = 3  #: [rad] σ_β
E_ACTIVE = 4  #: 1 when this step ran above the minimum speed with at least one measurement
E_REINIT = 5  #: number of re-initialisations after non-finite weights or states
E_INITIALISED = 6  #: 1 once the particles were initialised (step 1)
N_E = 7

RESAMPLING_CODE = {"paper": 0.0, "systematic": 1.0}
MODEL_CODE = {"paper": 0.0, "peaked": 1.0}


@njit(cache=True)
def _hold(est, r_meas):
    """Below the minimum speed β is undefined: report 0, inactive, not initialised."""
    est[E_V_Y] = 0.0
    est[E_R] = r_meas
    est[E_BETA] = 0.0
    est[E_SIGMA_BETA] = 0.0
    est[E_ACTIVE] = 0.0
    est[E_INITIALISED] = 0.0


@njit(cache=True)
def _initialise(x, log_w, nz, nz_ptr, nz_bits, rng, c, r0):
    n = x.shape[1]
    k = _reserve(rng, nz, nz_ptr, nz_bits, 2 * n)
    for i in range(n):
        x[V_Y, i] = c[C_INIT_V] * nz[k + i]
        x[R, i] = r0 + c[C_INIT_R] * nz[k + n + i]
        log_w[i] = 0.0


@njit(cache=True, error_model="numpy")
def _predict_weigh_paper(x, log_w, nz, k, u, inv_u, d1, d2, s1, c1, s2, c2, fx1, fx2, cy1, cy2, fmax1, fmax2,
                         k1, k2, a1, a2, inv_mass, inv_jz, dt, pv, pr, ay, r_meas, w_ay, w_r):
    """Steps 2–5 with eq. (3) for every particle; no calls the vectoriser cannot see through."""
    n = x.shape[1]
    for i in range(n):
        v = x[V_Y, i]
        r = x[R, i]
        al1, al2 = _slip_angles(v, r, inv_u, d1, d2, a1, a2)
        f1 = fx1 * s1 + k1 * _saturating_linear(al1, cy1, fmax1) * c1
        f2 = fx2 * s2 + k2 * _saturating_linear(al2, cy2, fmax2) * c2
        v = v + dt * ((f1 + f2) * inv_mass - u * r) + pv * nz[k + i]
        r = r + dt * ((f1 * a1 - f2 * a2) * inv_jz) + pr * nz[k + n + i]
        x[V_Y, i] = v
        x[R, i] = r
        al1, al2 = _slip_angles(v, r, inv_u, d1, d2, a1, a2)
        f1 = fx1 * s1 + k1 * _saturating_linear(al1, cy1, fmax1) * c1
        f2 = fx2 * s2 + k2 * _saturating_linear(al2, cy2, fmax2) * c2
        e_ay = ay - (f1 + f2) * inv_mass if w_ay > 0.0 else 0.0
        e_r = r_meas - r if w_r > 0.0 else 0.0
        log_w[i] += -(w_ay * e_ay * e_ay + w_r * e_r * e_r)


@njit(cache=True, error_model="numpy")
def _axle_shapes_f32(s32, d1, d2, b1, b2, c, e):
    """In place: the slip-angle atan arguments (v ± a r)/u in ``s32[0]``, ``s32[1]`` become the
    axles' shape factors sin(C atan(B_iα − E(B_iα − atan B_iα))) of α_i = δ_i − atan(arg), eqs. (2),
    (48), with each axle's B_i = B/μ_i^p (``tyre_peaked._axle_shape_b``).

    All float32 (``d1``, ``d2``, ``b1``, ``b2``, ``c``, ``e`` too), so the loop runs 8 lanes wide.
    With E = 0 (this car's fit, sideslip-kalman-thesis §7.2) Bα − 0·(Bα − atan Bα) is Bα exactly for
    a finite α, so that loop leaves out the inner atan: the same values, a third fewer atans.
    """
    if e == 0.0:
        for i in range(s32.shape[1]):
            s32[0, i] = _sin_f32(c * _atan_f32(b1 * (d1 - _atan_f32(s32[0, i]))))
            s32[1, i] = _sin_f32(c * _atan_f32(b2 * (d2 - _atan_f32(s32[1, i]))))
    else:
        for i in range(s32.shape[1]):
            s32[0, i] = _mf_shape_f32(d1 - _atan_f32(s32[0, i]), b1, c, e)
            s32[1, i] = _mf_shape_f32(d2 - _atan_f32(s32[1, i]), b2, c, e)


@njit(cache=True, error_model="numpy")
def _predict_weigh_peaked(x, log_w, s32, nz, k, u, inv_u, d1, d2, s1, c1, s2, c2, fx1, fx2, g1, g2, b1, b2,
                          cc, e, a1, a2, inv_mass, inv_jz, dt, pv, pr, ay, r_meas, w_ay, w_r, mz):
    """Steps 2–5 with the peaked tyre; the axle grips ``g1``, ``g2`` (``tyre_peaked._axle_grip``), the
    shape factors ``b1``, ``b2`` = B/μ_i^p (``tyre_peaked._axle_shape_b``) and the yaw moment ``mz``
    [N·m] of unequal left / right F_x (``Q_MZ``) are the step's. The slip angles and shape factors
    (per particle two for f, two for h) are float32 loops of their own
    (``_axle_shapes_f32``, scratch ``s32``); the state, forces and weights stay float64."""
    n = x.shape[1]
    d1f = np.float32(d1)
    d2f = np.float32(d2)
    b1f = np.float32(b1)
    b2f = np.float32(b2)
    cf = np.float32(cc)
    ef = np.float32(e)
    for i in range(n):
        s32[0, i] = np.float32((x[V_Y, i] + a1 * x[R, i]) * inv_u)
        s32[1, i] = np.float32((x[V_Y, i] - a2 * x[R, i]) * inv_u)
    _axle_shapes_f32(s32, d1f, d2f, b1f, b2f, cf, ef)
    for i in range(n):
        v = x[V_Y, i]
        r = x[R, i]
        f1 = fx1 * s1 + g1 * np.float64(s32[0, i]) * c1
        f2 = fx2 * s2 + g2 * np.float64(s32[1, i]) * c2
        v = v + dt * ((f1 + f2) * inv_mass - u * r) + pv * nz[k + i]
        r = r + dt * ((f1 * a1 - f2 * a2 + mz) * inv_jz) + pr * nz[k + n + i]
        x[V_Y, i] = v
        x[R, i] = r
        s32[0, i] = np.float32((v + a1 * r) * inv_u)
        s32[1, i] = np.float32((v - a2 * r) * inv_u)
    _axle_shapes_f32(s32, d1f, d2f, b1f, b2f, cf, ef)
    for i in range(n):
        f1 = fx1 * s1 + g1 * np.float64(s32[0, i]) * c1
        f2 = fx2 * s2 + g2 * np.float64(s32[1, i]) * c2
        e_ay = ay - (f1 + f2) * inv_mass if w_ay > 0.0 else 0.0
        e_r = r_meas - x[R, i] if w_r > 0.0 else 0.0
        log_w[i] += -(w_ay * e_ay * e_ay + w_r * e_r * e_r)


@njit(cache=True, error_model="numpy")
def _sideslip_step(x, log_w, w, x_tmp, s32, idx, nz, nz_ptr, nz_bits, rng, p, c, q, est):
    n = x.shape[1]
    u = q[Q_U]
    ay_ok = q[Q_AY_OK] > 0.5
    r_ok = q[Q_R_OK] > 0.5
    r_meas = q[Q_R] if r_ok else 0.0
    if not (u >= c[C_MIN_SPEED]):
        for i in range(n):
            x[V_Y, i] = 0.0
            x[R, i] = r_meas
            log_w[i] = 0.0
        _hold(est, r_meas)
        return
    if est[E_INITIALISED] < 0.5:
        _initialise(x, log_w, nz, nz_ptr, nz_bits, rng, c, r_meas)
        est[E_INITIALISED] = 1.0
    d1 = q[Q_DELTA1]
    d2 = q[Q_DELTA2]
    fx1 = q[Q_FX1]
    fx2 = q[Q_FX2]
    mu1 = q[Q_MU1]
    mu2 = q[Q_MU2]
    # Everything that is the same for all particles, once per step.
    s1 = math.sin(d1)
    c1 = math.cos(d1)
    s2 = math.sin(d2)
    c2 = math.cos(d2)
    inv_u = 1.0 / u
    inv_mass = 1.0 / p[MASS]
    inv_jz = 1.0 / p[J_Z]
    w_ay = c[C_W_AY] if ay_ok else 0.0
    w_r = c[C_W_R] if r_ok else 0.0
    # Steps 2–5: predict, predicted measurement, error, log-likelihood.
    k = _reserve(rng, nz, nz_ptr, nz_bits, 2 * n)
    if c[C_MODEL] > 0.5:
        g1 = _axle_grip(q[Q_FZ_FL], q[Q_FZ_FL + 1], q[Q_FX_FL], q[Q_FX_FL + 1], q[Q_MU_FL], q[Q_MU_FL + 1], p)
        g2 = _axle_grip(q[Q_FZ_FL + 2], q[Q_FZ_FL + 3], q[Q_FX_FL + 2], q[Q_FX_FL + 3], q[Q_MU_FL + 2],
                        q[Q_MU_FL + 3], p)
        _predict_weigh_peaked(x, log_w, s32, nz, k, u, inv_u, d1, d2, s1, c1, s2, c2, fx1, fx2, g1, g2,
                              _axle_shape_b(mu1, p), _axle_shape_b(mu2, p), p[PL_C], p[PL_E], p[A1],
                              p[A2], inv_mass, inv_jz, q[Q_DT],
                              c[C_PROC_V], c[C_PROC_R], q[Q_AY], q[Q_R], w_ay, w_r, q[Q_MZ])
    else:
        _predict_weigh_paper(x, log_w, nz, k, u, inv_u, d1, d2, s1, c1, s2, c2, fx1, fx2, p[C_Y1], p[C_Y2],
                             mu1 * p[FZ1_0], mu2 * p[FZ2_0], q[Q_K1], q[Q_K2], p[A1], p[A2], inv_mass,
                             inv_jz, q[Q_DT], c[C_PROC_V], c[C_PROC_R], q[Q_AY], q[Q_R], w_ay, w_r)
    log_max = -math.inf
    for i in range(n):
        if log_w[i] > log_max:
            log_max = log_w[i]
    if not math.isfinite(log_max):
        _initialise(x, log_w, nz, nz_ptr, nz_bits, rng, c, r_meas)
        est[E_REINIT] += 1.0
        log_max = 0.0
    # Step 6: normalised weights and the weighted estimate. The exp and atan loops hold no sum, so
    # they vectorise; the sums (sequential, for bit-identical results) follow in their own loops.
    for i in range(n):
        w[i] = _exp_nonpositive(log_w[i] - log_max)
    # β_i = atan2(v_i, u) = atan(v_i / u) for u > 0 goes into x_tmp[V_Y] (free until step 7).
    for i in range(n):
        x_tmp[V_Y, i] = _atan(x[V_Y, i] * inv_u)
    total = 0.0
    for i in range(n):
        total += w[i]
    v_hat = 0.0
    r_hat = 0.0
    beta_mean = 0.0
    for i in range(n):
        w[i] /= total
        v_hat += w[i] * x[V_Y, i]
        r_hat += w[i] * x[R, i]
        beta_mean += w[i] * x_tmp[V_Y, i]
    var = 0.0
    for i in range(n):
        d = x_tmp[V_Y, i] - beta_mean
        var += w[i] * d * d
    if not (math.isfinite(v_hat) and math.isfinite(r_hat)):
        _initialise(x, log_w, nz, nz_ptr, nz_bits, rng, c, r_meas)
        est[E_REINIT] += 1.0
        v_hat = 0.0
        r_hat = r_meas
        var = 0.0
    est[E_V_Y] = v_hat
    est[E_R] = r_hat
    est[E_BETA] = math.atan2(v_hat, u)
    est[E_SIGMA_BETA] = math.sqrt(var)
    est[E_ACTIVE] = 1.0 if (ay_ok or r_ok) else 0.0
    # Step 7: resampling.
    if c[C_RESAMPLING] < 0.5:
        k = _reserve(rng, nz, nz_ptr, nz_bits, 2 * n)
        sv = c[C_SPREAD_V]
        sr = c[C_SPREAD_R]
        for i in range(n):
            x[V_Y, i] = v_hat + sv * nz[k + i]
            x[R, i] = r_hat + sr * nz[k + n + i]
            log_w[i] = 0.0
    else:
        for i in range(n):
            log_w[i] -= log_max
        if _effective_sample_size(w) < 0.5 * n:
            # The pointer offset u0 = Φ(z) of the stream's next normal keeps one stream per filter.
            k = _reserve(rng, nz, nz_ptr, nz_bits, 1)
            _systematic(w, 0.5 * math.erfc(-nz[k] * _SQRT_HALF), idx)
            for i in range(n):
                x_tmp[V_Y, i] = x[V_Y, idx[i]]
                x_tmp[R, i] = x[R, idx[i]]
            for i in range(n):
                x[V_Y, i] = x_tmp[V_Y, i]
                x[R, i] = x_tmp[R, i]
                log_w[i] = 0.0


def tuning_vector(cfg: SideslipConfig) -> np.ndarray:
    """The kernel's tuning vector (layout ``C_*``) from the config section."""
    c = np.zeros(N_C)
    c[C_PROC_V] = cfg.process_noise_v_y_m_s
    c[C_PROC_R] = cfg.process_noise_r_rad_s
    c[C_W_AY] = cfg.weight_a_y
    c[C_W_R] = cfg.weight_r
    c[C_SPREAD_V] = cfg.resample_spread_v_y_m_s
    c[C_SPREAD_R] = cfg.resample_spread_r_rad_s
    c[C_INIT_V] = cfg.initial_spread_v_y_m_s
    c[C_INIT_R] = cfg.initial_spread_r_rad_s
    c[C_RESAMPLING] = RESAMPLING_CODE[cfg.resampling]
    c[C_MIN_SPEED] = cfg.min_speed_m_s
    c[C_MODEL] = MODEL_CODE[cfg.model]
    if cfg.model == "peaked":
        c[C_PROC_R] = c[C_SPREAD_R] = cfg.peaked_noise_r_rad_s
        c[C_W_AY] = cfg.peaked_weight_a_y
    return c


class SideslipPF:
    """Owner of the sideslip filter's particles, weights, scratch, RNG and tuning.

    Parameters
    ----------
    cfg : SideslipConfig
        Particle count, noise, weights, resampling scheme, seed.
    params : ndarray, shape (N_PARAMS,)
        Vehicle parameter vector from ``models.params.vehicle_params``.

    Attributes
    ----------
    x : ndarray, shape (2, n)
        Particles, one row per state (``V_Y`` [m/s], ``R`` [rad/s]): rows, so that the particle
        loops read contiguous memory and vectorise.
    q : ndarray, shape (N_Q,)
        Inputs of the next step (layout ``Q_*``); ``step`` fills it.
    est : ndarray, shape (N_E,)
        Estimate after the last step (layout ``E_*``).
    """

    def __init__(self, cfg: SideslipConfig, params: np.ndarray):
        n = cfg.particles
        self.seed = cfg.seed
        self.params = params
        self.c = tuning_vector(cfg)
        self.x = np.zeros((N_STATE, n))
        self.log_w = np.zeros(n)
        self.w = np.full(n, 1.0 / n)
        self.x_tmp = np.zeros((N_STATE, n))
        self.s32 = np.zeros((2, n), dtype=np.float32)  # the peaked tyre's float32 slip angles / shapes
        self.idx = np.zeros(n, dtype=np.int64)
        self.rng = _rng.new_state(cfg.seed)
        # One step's normals: 2n for the prediction, 2n for the paper resampling (v block, then r).
        self.nz, self.nz_ptr, self.nz_bits = _rng.new_buffer(4 * n)
        self.q = np.zeros(N_Q)
        self.q[Q_K1] = self.q[Q_K2] = 1.0
        self._static_fz = np.array([0.5 * params[FZ1_0], 0.5 * params[FZ1_0],
                                    0.5 * params[FZ2_0], 0.5 * params[FZ2_0]])
        self.q[Q_FZ_FL:Q_FZ_FL + 4] = self._static_fz
        self.est = np.zeros(N_E)

    def reset(self) -> None:
        """Forget all state; the next step re-initialises (step 1) from the same seed."""
        self.x[:] = 0.0
        self.log_w[:] = 0.0
        self.w[:] = 1.0 / self.w.size
        _rng.seed_into(self.rng, self.seed)
        self.nz_ptr[:] = 0
        self.est[:] = 0.0

    def refill_normals(self) -> None:
        """Draw the next step's normals now (slack time); the stream stays the same (``rng``)."""
        _rng.refill(self.rng, self.nz, self.nz_ptr, self.nz_bits)

    def step_q(self) -> np.ndarray:
        """One step with the inputs already in ``q``; returns ``est``."""
        _sideslip_step(self.x, self.log_w, self.w, self.x_tmp, self.s32, self.idx, self.nz, self.nz_ptr,
                       self.nz_bits, self.rng, self.params, self.c, self.q, self.est)
        return self.est

    def step(self, u_m_s, delta1_rad, delta2_rad, fx1_n, fx2_n, mu1, mu2, a_y_star_m_s2,
             yaw_rate_rad_s, dt_s, a_y_valid=True, yaw_rate_valid=True, k1=1.0, k2=1.0,
             fz_n=None, mz_n_m=0.0) -> np.ndarray:
        """One filter step (steps 2–7, sideslip-particle-filter-4ws §3); returns ``est``.

        ``fz_n`` (FL FR RL RR [N]) feeds the peaked tyre; None: the static wheel loads.
        ``mz_n_m`` [N·m] is the peaked model's yaw moment of unequal left / right F_x (``Q_MZ``).
        """
        q = self.q
        q[Q_U] = u_m_s
        q[Q_DELTA1] = delta1_rad
        q[Q_DELTA2] = delta2_rad
        q[Q_FX1] = fx1_n
        q[Q_FX2] = fx2_n
        q[Q_MU1] = mu1
        q[Q_MU2] = mu2
        q[Q_MU_FL:Q_MU_FL + 4] = (mu1, mu1, mu2, mu2)
        q[Q_AY] = a_y_star_m_s2
        q[Q_R] = yaw_rate_rad_s
        q[Q_AY_OK] = 1.0 if a_y_valid else 0.0
        q[Q_R_OK] = 1.0 if yaw_rate_valid else 0.0
        q[Q_DT] = dt_s
        q[Q_K1] = k1
        q[Q_K2] = k2
        q[Q_FZ_FL:Q_FZ_FL + 4] = self._static_fz if fz_n is None else fz_n
        # The axle F_x split by load: each wheel on the same share of its μ F_z (the axle ellipse).
        for axle, fx in ((0, fx1_n), (1, fx2_n)):
            fz = q[Q_FZ_FL + 2 * axle:Q_FZ_FL + 2 * axle + 2]
            share = fz[0] / (fz[0] + fz[1]) if fz[0] + fz[1] > 0.0 else 0.5
            q[Q_FX_FL + 2 * axle] = fx * share
            q[Q_FX_FL + 2 * axle + 1] = fx * (1.0 - share)
        q[Q_MZ] = mz_n_m
        return self.step_q()
