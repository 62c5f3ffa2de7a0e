"""The estimator core: one cycle from ``InputState`` to the ``Outputs`` vector.

``Estimator.step`` is the only thing the service, the offline runner and the tests call per
tick. It does no I/O and reads no clock: the tick time comes in as ``t_s``. Each step runs

1. ``conditioning._condition``: validity, prefilters, loads, F_x, u, slips;
2. the axles' lateral forces (``filters.axle_bound._axle_lateral_step``: the friction gate's
   combined-slip condition), the μ_max filter per wheel (``filters.friction_pf``) and the axle
   lower bounds from the combined force (``filters.axle_bound``);
3. ``_axle_mu``: μ per axle for the sideslip filter's tyre saturation;
4. the sideslip estimator ``sideslip.estimator`` selects (``sideslip_estimators``): the
   particle filter (``filters.sideslip_pf``) or one of the literature's baselines;
5. ``_fill_outputs``: the ``Out`` vector and its validity bits,

all as numba kernels over arrays allocated in ``__init__``; nothing is allocated per step.
"""

import math

import numpy as np
from numba import njit

from . import conditioning as cond
from .config import Config
from .filters import axle_bound as abd
from .filters import friction_pf as fpf
from .filters import sideslip_pf as spf
from .filters.friction_pf import FrictionPF
from .models.mu_floor import _axle_lateral_force, _axle_mu_floor, _wheel_mu_scale
from .models.params import vehicle_params
from .outputs import Out, new_outputs
from .sideslip_estimators import _baseline_inputs, make_sideslip
from .slots import N_SLOTS, InputState


@njit(cache=True)
def _wheel_mu(conf, mu_hat, mu_lo, fx, fz, conf_track, mu_track, conf_other, mu_other, mu_fixed, margin):
    """μ [-] of one wheel for the peaked grip.

    Its own μ̂ where confident. Else, for a rear wheel, the μ̂ of the front wheel on its side
    where that is confident (``conf_track``; False for a front wheel), unless this wheel's lower
    bound μ_lo exceeds it by ``margin``: the rear wheel runs in that wheel's track (inside it by
    l²/2R in a curve, 0.24 m at R = 15 m), so on a μ-split it is on that road. The front wheel's μ̂
    is taken as it is now, not delayed by the wheelbase, and it is as stale as any held claim
    (confidence decays with ``friction.confidence_decay_s``). Else its axle neighbour's μ̂ where that
    is confident (a uniform road), unless this wheel's own evidence, μ_lo or its use |F_x| / F_z,
    exceeds that μ̂ by ``margin``: then the wheel is on higher friction than its neighbour (a
    μ-split) and takes the fixed μ, as it does with no confident neighbour. ``fx`` is the wheel's
    share of the axle F_x (split by load, as the grip gets it), so the use test sees the axle's
    average use: an axle using more than its confident wheel's μ̂ allows has its other wheel on
    higher friction; only μ_lo tells the two wheels apart within an axle, and so it alone tests the
    track.
    """
    if conf:
        return mu_hat
    if conf_track and not mu_lo > mu_track + margin:
        return mu_track
    if not conf_other:
        return mu_fixed
    use = abs(fx) / fz if fz > 0.0 else 0.0
    if mu_lo > mu_other + margin or use > mu_other + margin:
        return mu_fixed
    return mu_other


@njit(cache=True)
def _axle_mu(ec, p, fr_est, ss_q, out):
    """μ per axle and per wheel. Axle: mean μ̂ of the axle's confident wheels, else the fixed μ; at
    least the margin times the least μ that carries the measured forces (``models.mu_floor``), while
    a_y is valid. Wheel (the peaked grip): ``_wheel_mu``, a rear wheel's track (the front wheel on
    its side) or the neighbour's μ̂ unless this wheel's own evidence puts it on a μ-split; the
    floor scales the wheels that are not confident (both if both are) until the per-wheel grip
    carries the same force, times the margin. The axle μ (``Q_MU1``/``Q_MU2``, the paper model's
    saturation and the peaked shape factor B/μ^p) takes only the axle's own confident wheels.
    ``Out.FIXED_MU_USED`` says whether any μ the sideslip model reads is the fixed μ (before the
    floor raises it): the wheels' and the axles' for the peaked model, the axles' for the paper one,
    none for the baselines (``conditioning.EC_MU_READ``)."""
    margin = ec[cond.EC_MU_FLOOR_MARGIN]
    floor_on = margin > 0.0 and ss_q[spf.Q_AY_OK] > 0.5
    from_friction = ec[cond.EC_MU_FROM_FRICTION] > 0.5
    mu_fixed = ec[cond.EC_MU_FIXED]
    split_margin = ec[cond.EC_MU_SPLIT_MARGIN]
    conf_min = ec[cond.EC_CONF_MIN]
    confident = (from_friction and fr_est[0, fpf.EF_CONF] >= conf_min,
                 from_friction and fr_est[1, fpf.EF_CONF] >= conf_min,
                 from_friction and fr_est[2, fpf.EF_CONF] >= conf_min,
                 from_friction and fr_est[3, fpf.EF_CONF] >= conf_min)
    fixed_used = False
    mu_read = ec[cond.EC_MU_READ]
    wheel_grip = mu_read == cond.MU_READ_WHEELS
    for axle in range(2):
        kl = 2 * axle
        kr = kl + 1
        conf_l = confident[kl]
        conf_r = confident[kr]
        mu_hat_l = fr_est[kl, fpf.EF_MU]
        mu_hat_r = fr_est[kr, fpf.EF_MU]
        if conf_l and conf_r:
            mu = (mu_hat_l + mu_hat_r) / 2
        elif conf_l:
            mu = mu_hat_l
        elif conf_r:
            mu = mu_hat_r
        else:
            mu = mu_fixed
        fx_l = ss_q[spf.Q_FX_FL + kl]
        fx_r = ss_q[spf.Q_FX_FL + kr]
        fz_l = ss_q[spf.Q_FZ_FL + kl]
        fz_r = ss_q[spf.Q_FZ_FL + kr]
        # A rear wheel's track: the front wheel on its side (none ahead of a front wheel).
        track_l = axle == 1 and confident[0]
        track_r = axle == 1 and confident[1]
        mu_l = _wheel_mu(conf_l, mu_hat_l, fr_est[kl, fpf.EF_LOWER], fx_l, fz_l,
                         track_l, fr_est[0, fpf.EF_MU], conf_r, mu_hat_r, mu_fixed, split_margin)
        mu_r = _wheel_mu(conf_r, mu_hat_r, fr_est[kr, fpf.EF_LOWER], fx_r, fz_r,
                         track_r, fr_est[1, fpf.EF_MU], conf_l, mu_hat_l, mu_fixed, split_margin)
        # A borrowed μ̂ equal to the fixed μ to the last bit would read as fixed: not a real case.
        axle_fixed = not (conf_l or conf_r)
        wheel_fixed = (not conf_l and mu_l == mu_fixed) or (not conf_r and mu_r == mu_fixed)
        if (mu_read != cond.MU_READ_NONE and axle_fixed) or (wheel_grip and wheel_fixed):
            fixed_used = True
        if floor_on:
            # Steady-state split of m a_y* over the axles, with the axles' lateral forces also
            # holding the left / right F_x yaw moment (ṙ = 0 in eq. 1b with M_x), then into the
            # wheel plane (module docstring of ``models.mu_floor``).
            fx = ss_q[spf.Q_FX1 + axle]
            fy = _axle_lateral_force(axle, ss_q[spf.Q_AY], ss_q[spf.Q_MZ], fx, ss_q[spf.Q_DELTA1 + axle], p)
            floor = margin * _axle_mu_floor(fy, fx, fz_l, fz_r, p)
            if floor > mu:
                mu = floor
            raise_l = not conf_l or conf_r
            raise_r = not conf_r or conf_l
            scale = margin * _wheel_mu_scale(fy, fz_l, fz_r, fx_l, fx_r, mu_l, mu_r, raise_l, raise_r, p)
            if scale > 1.0:
                mu_l = mu_l * scale if raise_l else mu_l
                mu_r = mu_r * scale if raise_r else mu_r
        ss_q[spf.Q_MU_FL + kl] = mu_l
        ss_q[spf.Q_MU_FL + kr] = mu_r
        if axle == 0:
            ss_q[spf.Q_MU1] = mu
            out[Out.MU_FRONT_USED] = mu
        else:
            ss_q[spf.Q_MU2] = mu
            out[Out.MU_REAR_USED] = mu
    out[Out.FIXED_MU_USED] = 1.0 if fixed_used else 0.0


@njit(cache=True)
def _fill_outputs(ec, st, ss_est, fr_est, axle_lower, out):
    out[Out.BETA] = ss_est[spf.E_BETA]
    out[Out.V_Y] = ss_est[spf.E_V_Y]
    out[Out.YAW_RATE] = ss_est[spf.E_R]
    out[Out.SIGMA_BETA] = ss_est[spf.E_SIGMA_BETA]
    reinit = ss_est[spf.E_REINIT] != st[cond.S_SS_REINIT_SEEN]
    st[cond.S_SS_REINIT_SEEN] = ss_est[spf.E_REINIT]
    u = out[Out.V_X]
    ok = (
        st[cond.S_SS_INPUTS_OK] > 0.5
        and ss_est[spf.E_ACTIVE] > 0.5
        and not reinit
        and math.isfinite(u)
        and u >= ec[cond.EC_MIN_SPEED_SS]
    )
    out[Out.SIDESLIP_VALID] = 1.0 if ok else 0.0
    bits = 0.0
    for k in range(4):
        out[Out.MU_FL + k] = fr_est[k, fpf.EF_MU]
        out[Out.MU_CONF_FL + k] = fr_est[k, fpf.EF_CONF]
        out[Out.MU_STATE_FL + k] = fr_est[k, fpf.EF_STATE]
        out[Out.MU_LOWER_FL + k] = fr_est[k, fpf.EF_LOWER]
        if fr_est[k, fpf.EF_OPEN] > 0.5:
            bits += 2.0**k
    out[Out.FRICTION_VALID] = bits
    out[Out.MU_LOWER_AXLE_FRONT] = axle_lower[0]
    out[Out.MU_LOWER_AXLE_REAR] = axle_lower[1]


class Estimator:
    """Sideslip and per-wheel μ_max estimator, one ``step`` per loop tick.

    Parameters
    ----------
    cfg : Config
        Vehicle, filter tuning and loop period.
    timeouts_s : ndarray, shape (N_SLOTS,)
        Per input slot, the age [s] beyond which a value is stale (from the codec's InputDecoder).
    mapped : ndarray of bool, shape (N_SLOTS,)
        Per input slot, whether the signal map provides it. An unmapped rear-wheel angle is
        δ2 = 0 and an unmapped drive torque is 0 (known defaults), not invalid inputs.
    quanta_si : ndarray, shape (N_SLOTS,), optional
        Per input slot, its signal's resolution in SI (the codec's ``InputDecoder.quanta_si``):
        with it, the IMU slots are tested for a frozen sensor (``conditioning._step_check``).

    Attributes
    ----------
    out : ndarray, shape (N_OUT,)
        The outputs vector (``outputs.Out`` layout), overwritten by every ``step``.
    sideslip : SideslipPF or a baseline (``sideslip_estimators.ESTIMATORS``)
    friction : FrictionPF
    """

    def __init__(self, cfg: Config, timeouts_s: np.ndarray, mapped: np.ndarray,
                 quanta_si: np.ndarray | None = None):
        self.cfg = cfg
        self.params = vehicle_params(cfg.vehicle)
        self.sideslip = make_sideslip(cfg, self.params)
        #: The Kalman baselines read per-wheel inputs beyond q (None for the others).
        self._aux = getattr(self.sideslip, "aux", None)
        #: Draws the sideslip filter's next normals (None for estimators without a buffer).
        self.refill_normals = getattr(self.sideslip, "refill_normals", None)
        self._w_cg = np.zeros(4)
        self.friction = FrictionPF(cfg.friction, self.params)
        self._ac = abd.tuning_vector(cfg.friction, cfg.sideslip.prefilter_cutoff_hz)
        self._ab = abd.new_state()
        self._axle_lower = np.zeros(2)
        self._inp = cond.input_table(timeouts_s, mapped)
        self._ec = cond.estimator_constants(cfg, self.params, quanta_si)
        self._st = cond.new_state()
        self._valid = np.zeros(N_SLOTS)
        self.out = new_outputs()
        self.reset()

    def warm_up(self) -> None:
        """Compile or load every kernel of a step before the first real one, then start clean.

        One step on empty inputs runs all its numba kernels (compiled on first call, or loaded
        from the numba cache), and so does a refill of the sideslip normals; ``reset`` then
        restores the filters' seeded initial state (and an empty normal buffer), so the first real
        step is the same as without the warm-up. The live loop and the offline replay call it."""
        self.step(InputState(), 0.0)
        if self.refill_normals is not None:
            self.refill_normals()
        self.reset()

    def reset(self) -> None:
        """Back to the state after construction: filters re-seeded, no history."""
        self.sideslip.reset()
        self.friction.reset()
        self._st[:] = cond.new_state()
        self._ab[:] = abd.new_state()
        self._axle_lower[:] = 0.0
        self._valid[:] = 0.0
        self.out[:] = new_outputs()

    @property
    def conditioning_state(self) -> np.ndarray:
        """The conditioning state (layout ``conditioning.S_*``), for reasons and counts; read only."""
        return self._st

    @property
    def conditioning_constants(self) -> np.ndarray:
        """The conditioning constants (layout ``conditioning.EC_*``); read only."""
        return self._ec

    @property
    def speed_source(self) -> int:
        """Where this step's u came from (``models.longitudinal_speed.SOURCE_*``)."""
        return int(self._st[cond.S_SPEED_SOURCE])

    def step(self, inputs: InputState, t_s: float) -> np.ndarray:
        """Run one cycle on the newest inputs at tick time ``t_s`` [s]; returns ``out``."""
        ss = self.sideslip
        fr = self.friction
        cond._condition(inputs.value, inputs.t_rx_s, t_s, self._inp, self.params, self._ec,
                        self._st, self._valid, ss.q, ss.est, fr.meas, self.out)
        abd._axle_lateral_step(self._ac, self.params, ss.q, fr.meas, self._st[cond.S_MZ], self._st[cond.S_DT],
                                self._ab)
        fpf._friction_step(fr.mu, fr.w, fr.tmp, fr.idx, fr.log_l, fr.rng, self.params, fr.c,
                           fr.meas, self._st[cond.S_DT], fr.est)
        abd._axle_bound_step(self._ac, fr.c, self.params, ss.q, fr.meas, fr.est, self._st[cond.S_DT],
                             self._ab, self._axle_lower)
        _axle_mu(self._ec, self.params, fr.est, ss.q, self.out)
        if self._aux is not None:
            _baseline_inputs(self._st, self.params, self._w_cg, self._aux)
        ss.step_q()
        _fill_outputs(self._ec, self._st, ss.est, fr.est, self._axle_lower, self.out)
        return self.out
