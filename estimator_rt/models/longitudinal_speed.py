"""Longitudinal speed u at the CG from the four wheel speeds, sideslip-kalman-thesis §6.2.

Each wheel speed is first moved to the CG (yaw-corrected, the thesis' u_ij). A free-rolling
wheel turns with the hub-velocity component in its plane, w = h_x cos δ + h_y sin δ, where the
hub of the left front wheel moves with h_x = u − r t1/2, h_y = v + a1 r (ISO signs: a left wheel
in a left turn runs slower). Solved for u:

    u_FL = (w_FL − h_y1 sin δ1) / cos δ1 + r t1/2,   u_FR = (w_FR − h_y1 sin δ1) / cos δ1 − r t1/2
    u_RL = (w_RL − h_y2 sin δ2) / cos δ2 + r t2/2,   u_RR = (w_RR − h_y2 sin δ2) / cos δ2 − r t2/2

with h_y1 = v + a1 r, h_y2 = v − a2 r from the previous v̂. Without a v̂ (NaN h_y) the hub is
taken to move in the wheel plane, h_y = w sin δ, which gives the thesis' u = w cos δ ± r t/2.

The thesis then averages the four. That mean is biased whenever the tyres slip, so the
reference wheel is chosen by what the wheels are doing:

* braking (any brake torque): the fastest corrected wheel, the one slipping least;
* driving, not braking: the mean of the wheels that carry no drive torque, or the slowest
  wheel when all are driven;
* neither: the mean of the corrected wheels without the fastest and the slowest (with ≥ 3).

The result then corrects the integral of u̇ = a_x + v r (thesis eq. 24), with the correction
rate bounded (``A_FAST``, ``A_SLOW``): when every wheel slips the candidate falls away from the
integral faster than ``A_SLOW`` allows, so u follows the measured a_x instead of the wheels.
``A_SLOW`` bounds only a candidate that slip biases, which ``_wheel_candidate`` returns flagged
(``slip_biased``) so that the choice is made once: the fastest braked wheel, bounded down, or the
slowest driven one when no valid wheel is free, bounded up. The free wheels' mean while driving
is bounded by ``A_FAST`` both ways, as when coasting. Without a valid a_x there is no integral:
u would hold while the car brakes, and a bounded correction would trail a 9 m/s² stop by metres
per second, so the wheels then move u through the ``TAU_S`` smoothing alone, slip or not. An
IMU_Data gap of 1.5 s in ABS braking on μ = 0.3 (``braking_mu_step_strong``, seed 3, 2–3.5 s)
left u 2.1–2.2 m/s above the car from the gap's end until 0.7 s later, and the sideslip output
valid below its minimum speed; with the wheels followed, u is 0.2 m/s above it at the gap's end
and β recovers 0.69 s after it (README, "The table").

The wheels reach this module through the estimator's low-pass (``friction.wheel_speed_cutoff_hz``,
conditioning), so the candidate is the speed of the low-pass's instant: at 5 Hz it lags the car
by τ = 32 ms, 0.12 m/s at 3.8 m/s², and a u pulled towards it lagged alike. The correction
therefore compares the candidate with u through the same low-pass, i.e. adds the lag u − LP(u)
to the candidate, and u is the current speed (``acceleration``, seed 0: mean error over the drive
−0.093 → −0.030 m/s). The wheel slip is formed with LP(u), the speed of the filtered wheels'
instant (conditioning).

The ESC reference speed. With ``sideslip.speed_source: reference`` a valid, mapped ESC speed
replaces this estimate outright (``_speed_update``), the wheels being the fallback. The default
is ``wheels``: the simulated ESC takes the fastest *unfiltered* wheel while braking, and the
maximum of four noisy wheels reads ~0.3 m/s high, a 3 % slip error that the friction filter
would take for low μ. The estimator low-passes each wheel before choosing (``conditioning``).
"""

import math

from numba import njit

from .params import TRACK_F, TRACK_R

#: [m/s²] Largest rate at which the wheels may move u away from the a_x integral in the
#: direction they can be trusted. Covers an IMU a_x bias plus road grade (each a few 0.1 m/s²).
A_FAST = 2.0
#: [m/s²] Largest rate in the direction that wheel slip would pull (down while braking, up while
#: every valid wheel is driven): slipping wheels then barely move u, an a_x bias up to this value
#: is still removed.
A_SLOW = 0.3
#: [s] Time constant of the correction: smooths the 0.05 km/h quantisation of ESC wheel speeds.
TAU_S = 0.1

SOURCE_NONE = 0  #: no speed available
SOURCE_WHEELS = 1  #: wheel speeds corrected the a_x integral
SOURCE_REFERENCE = 2  #: the ESC reference speed
SOURCE_INTEGRATED = 3  #: no usable wheel speed: a_x integral only (coasting)


@njit(cache=True)
def _corrected_wheel_speeds(w, r, delta1, delta2, hub_y1, hub_y2, p, out):
    for i in range(4):
        front = i < 2
        delta = delta1 if front else delta2
        hub_y = hub_y1 if front else hub_y2
        if not math.isfinite(hub_y):
            hub_y = w[i] * math.sin(delta)
        half_t = 0.5 * r * (p[TRACK_F] if front else p[TRACK_R])
        side = half_t if i % 2 == 0 else -half_t
        out[i] = (w[i] - hub_y * math.sin(delta)) / math.cos(delta) + side


@njit(cache=True)
def _wheel_candidate(u_wheel, valid, driven, braking):
    """(reference speed [m/s], slip_biased) from the corrected wheels; (NaN, False) without a valid
    wheel. ``slip_biased``: the candidate is one that wheel slip biases (module docstring)."""
    n = 0
    total = 0.0
    lo = math.inf
    hi = -math.inf
    n_free = 0
    free_total = 0.0
    any_driven = False
    for i in range(4):
        if not valid[i]:
            continue
        x = u_wheel[i]
        n += 1
        total += x
        lo = min(lo, x)
        hi = max(hi, x)
        if driven[i]:
            any_driven = True
        else:
            n_free += 1
            free_total += x
    if n == 0:
        return math.nan, False
    if braking:
        return hi, True
    if any_driven:
        if n_free > 0:
            return free_total / n_free, False
        return lo, True
    if n >= 3:
        return (total - lo - hi) / (n - 2), False
    return total / n, False


@njit(cache=True)
def _speed_update(u_prev, candidate, lag, braking, slip_biased, u_dot, u_dot_ok, dt, ref, ref_ok):
    """(u [m/s], source) for this step; ``lag``: u − LP(u) [m/s]; ``slip_biased`` from
    ``_wheel_candidate``, ``braking`` its direction (module docstring)."""
    if ref_ok:
        return ref, SOURCE_REFERENCE
    have_prev = math.isfinite(u_prev)
    pred = u_prev + u_dot * dt if (have_prev and u_dot_ok) else u_prev
    if not math.isfinite(candidate):
        if have_prev:
            return max(pred, 0.0), SOURCE_INTEGRATED
        return math.nan, SOURCE_NONE
    if not have_prev:
        return candidate, SOURCE_WHEELS
    e = (candidate + lag - pred) * min(dt / TAU_S, 1.0)
    if not u_dot_ok:
        # No a_x, so no integral to trust more than the wheels: they alone move u.
        return max(pred + e, 0.0), SOURCE_WHEELS
    lo = -A_FAST * dt
    hi = A_FAST * dt
    if slip_biased:
        # Slip makes a braked wheel slow and a driven wheel fast.
        if braking:
            lo = -A_SLOW * dt
        else:
            hi = A_SLOW * dt
    e = min(max(e, lo), hi)
    return max(pred + e, 0.0), SOURCE_WHEELS


def corrected_wheel_speeds(wheel_speed_m_s, yaw_rate_rad_s, delta1_rad, delta2_rad,
                           hub_y1_m_s, hub_y2_m_s, params, out_m_s) -> None:
    """Fill ``out_m_s`` (4,) with the wheel speeds moved to the CG, sideslip-kalman-thesis §6.2.

    ``hub_y1_m_s``, ``hub_y2_m_s``: lateral hub speed of each axle (v + a1 r, v − a2 r) [m/s], NaN
    for the thesis' w cos δ form.
    """
    _corrected_wheel_speeds(wheel_speed_m_s, float(yaw_rate_rad_s), float(delta1_rad),
                            float(delta2_rad), float(hub_y1_m_s), float(hub_y2_m_s), params, out_m_s)


def wheel_candidate(u_wheel_m_s, valid, driven, braking: bool) -> tuple[float, bool]:
    """(reference wheel speed [m/s], slip_biased) by braking / driving state; (NaN, False) without
    a valid wheel.

    ``slip_biased`` is True for the fastest wheel while braking and for the slowest driven wheel
    when no valid wheel is free: the candidates that ``speed_update`` may move only at ``A_SLOW``.
    """
    candidate, slip_biased = _wheel_candidate(u_wheel_m_s, valid, driven, bool(braking))
    return candidate, bool(slip_biased)


def speed_update(u_prev_m_s, candidate_m_s, braking, slip_biased, u_dot_m_s2, u_dot_ok, dt_s,
                 ref_m_s, ref_ok, lag_m_s=0.0):
    """One step of the speed estimate: returns (u [m/s], source code ``SOURCE_*``).

    ``slip_biased``: as returned by ``wheel_candidate`` with the candidate; the wheels then move u
    at most ``A_SLOW`` down while ``braking``, up otherwise. Without ``u_dot_ok`` (no a_x) the
    wheels move u unbounded, through ``TAU_S`` alone. ``lag_m_s``: u − LP(u), how far the
    low-passed wheels lag the car.
    """
    return _speed_update(float(u_prev_m_s), float(candidate_m_s), float(lag_m_s), bool(braking),
                         bool(slip_biased), float(u_dot_m_s2), bool(u_dot_ok), float(dt_s), float(ref_m_s),
                         bool(ref_ok))
