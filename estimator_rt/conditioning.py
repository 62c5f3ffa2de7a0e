"""Input conditioning: one tick's InputState → validated SI quantities for both filters.

Runs once per cycle before the filters (docs/DESIGN.md, "conditioning"): input validity and its
bitmask, the step length, road-wheel angles, causal prefilters on a_x, a_y and r, roll-corrected
a_y* (eq. 6; roll from the roll gradient or from the roll mode, ``models.roll``), optionally
pitch-corrected a_x* (``models.pitch``), vertical wheel loads (thesis eq. 49), longitudinal tyre
forces from the wheel equilibrium (friction paper eq. 4) and their left / right yaw moment
(``single_track._track_yaw_moment``), the longitudinal speed (thesis §6.2,
robust selection) and the longitudinal slip of each wheel. It writes the sideslip filter's input
vector ``q`` (all but μ), the friction filter's ``meas`` and the estimator state ``st``; it
allocates nothing.

Prefilters. The paper's phase-lag-free filters are non-causal. Here a first-order low-pass
y += (1 − e^{−Δt/τ}) (x − y), τ = 1/(2π f_c), runs on a_x, a_y and r; its group delay at DC is
τ = 1/(2π f_c), 16 ms at the default f_c = 10 Hz (4 cycles), and its phase lag at a 1 Hz steering
input is atan(1/10) = 5.7°. f_c = 0 passes the signals through. Each wheel speed gets the same
low-pass at ``friction.wheel_speed_cutoff_hz``, stepped at its own samples: ESC wheel speeds
are noisy, and both the maximum of four noisy wheels (u while braking) and the slip and ω̇
would otherwise inherit that noise. Brake and drive torques get the same low-pass, so that the
two sides of the wheel equilibrium (torque now, speed filtered) do not drift apart in time.
The friction filter's lower bound and its test of a held μ̂ against the force get a second F_x
from the same equilibrium with its own low-pass on speed and torques,
``friction.bound_force_cutoff_hz``: they compare the force with μ̂ F_z and never with the slip,
so they need not share the slip's filter and its lag. The friction filter's plausibility test
gets a third, on the samples as received (``_sample_force``): a low-pass spreads one wrong sample
under the ceiling that the sample's own force is far above.

Validity. Slot s is valid when it is mapped, finite, inside its plausible range (``SLOT_LIMITS``)
and younger than its timeout, and, for a_x, a_y, r and the steering angles, when its newest sample
did not step from the last good one faster than the car can (``_step_check``); bit s of
``INPUT_VALID`` says so. A slot that the signal map does
not map is not an error when a known default stands in for it: rear-wheel angle δ2 = 0 (a
front-steered car) and drive torque 0 (a wheel without a drive signal). Invalid values are
never used: angles and filtered signals hold their last valid value, the filters coast.
"""

import math

import numpy as np
from numba import njit

from .config import Config
from .filters import friction_pf as fpf
from .filters import sideslip_pf as spf
from .filters.axle_bound import most_yaw_accel
from .models.longitudinal_speed import (
    SOURCE_REFERENCE,
    SOURCE_WHEELS,
    _corrected_wheel_speeds,
    _speed_update,
    _wheel_candidate,
)
from .models.params import (
    A1,
    A2,
    FZ1_0,
    FZ2_0,
    I_W,
    PITCH_GRADIENT,
    R_S,
    STEERING_RATIO,
    TRACK_F,
    TRACK_R,
    WHEELBASE,
    vehicle_params,
)
from .models.pitch import _ax_star, _pitch_corrected_ax
from .models.roll import _ay_star, _body_mode_step, _roll_corrected_ay, _roll_gain_measured
from .models.single_track import _track_yaw_moment
from .models.wheel_equilibrium import _wheel_force
from .models.wheel_loads import _wheel_loads
from .outputs import Out
from .slots import N_SLOTS, Slot

#: Plausible range per slot (SI): outside it a value is treated as invalid. Wide physical
#: bounds, not tuning: yaw rate ±3 rad/s (172°/s), accelerations ±30 m/s² (3 g), hand wheel
#: ±15 rad (2.4 turns), rear wheel ±0.5 rad, speeds 0–100 m/s, brake 0–20 kN·m, drive ±10 kN·m.
SLOT_LIMITS = {
    Slot.YAW_RATE: (-3.0, 3.0),
    Slot.ACCEL_X: (-30.0, 30.0),
    Slot.ACCEL_Y: (-30.0, 30.0),
    Slot.STEERING_WHEEL_ANGLE: (-15.0, 15.0),
    Slot.REAR_WHEEL_ANGLE: (-0.5, 0.5),
    Slot.REFERENCE_SPEED: (0.0, 100.0),
}
for _i in range(4):
    SLOT_LIMITS[Slot(Slot.WHEEL_SPEED_FL + _i)] = (0.0, 100.0)
    SLOT_LIMITS[Slot(Slot.BRAKE_TORQUE_FL + _i)] = (0.0, 20000.0)
    SLOT_LIMITS[Slot(Slot.DRIVE_TORQUE_FL + _i)] = (-10000.0, 10000.0)

# Rows of the per-slot input table ``inp`` (4, N_SLOTS).
I_TIMEOUT = 0  #: [s]
I_MAPPED = 1  #: 1 when the signal map provides the slot
I_LO = 2
I_HI = 3
N_I = 4

# Estimator constants ``ec``.
EC_PERIOD = 0  #: [s] nominal loop period
EC_DT_MAX = 1  #: [s] longer steps are treated as a gap: the nominal period is used instead
EC_CUTOFF = 2  #: [Hz] prefilter cut-off, 0: off
EC_USE_REF = 3  #: 1: ESC reference speed is the primary u
EC_MIN_SPEED_SS = 4  #: [m/s]
EC_MIN_SPEED_FR = 5  #: [m/s]
EC_MU_FIXED = 6  #: [-] fixed μ for the sideslip filter
EC_MU_FROM_FRICTION = 7  #: 1: μ̂ per axle from the friction filter
EC_CONF_MIN = 8  #: [-] friction confidence needed to use μ̂
EC_WHEEL_CUTOFF = 9  #: [Hz] prefilter cut-off on each wheel speed, 0: off
EC_AXLE_LOAD = 10  #: 1: the sideslip tyres scale with the measured axle loads, 0: static (eq. 3)
EC_PITCH = 11  #: 1: a_x is corrected for the pitch angle (``models.pitch``)
EC_ATT_DYNAMIC = 12  #: 1: roll and pitch from their second-order body modes, 0: gradients
EC_ROLL_OMEGA = 13  #: [rad/s] undamped roll natural frequency √(K_φ / I_φ)
EC_ROLL_ZETA = 14  #: [-] roll damping ratio
EC_PITCH_OMEGA = 15  #: [rad/s] undamped pitch natural frequency √(K_θ / I_θ)
EC_PITCH_ZETA = 16  #: [-] pitch damping ratio
EC_FORCE_CUTOFF = 17  #: [Hz] low-pass of the bound force's wheel speed and torques, 0: off
EC_MU_FLOOR_MARGIN = 18  #: [-] sideslip μ ≥ this × the μ the measured forces need, 0: no floor
EC_MZ_DEADBAND = 19  #: [N·m] shrinkage of the left / right F_x yaw moment; < 0: the moment is off
EC_MU_SPLIT_MARGIN = 20  #: [-] a wheel's μ_lo or |F_x|/F_z this far above its neighbour's μ̂: a μ-split
EC_WS_NOISE = 21  #: [N·s] the sample force's shrink times the pair's time step (``_sample_force``)
EC_WS_PERIOD = 22  #: [s] wheel-speed message cycle: the least time a pair of samples is taken to span
EC_STEP_RATE = 23  #: (5) most rate of change of each of ``STEP_SLOTS`` [SI/s]
EC_STEP_NOISE = 28  #: (5) what each of ``STEP_SLOTS`` may step beyond its rate: ``STEP_SIGMAS`` √2 σ [SI]
EC_STEP_CYCLE = 33  #: [s] (5) its message cycle: the least time two of its samples are taken to span
EC_MU_READ = 38  #: which μ the sideslip estimator reads, ``MU_READ_*``
EC_FROZEN_N = 39  #: (5) identical samples in a row that make each of ``STEP_SLOTS`` frozen; 0: not tested
EC_STEER_CHECK = 44  #: 1: ``_held_steering_check`` tests a held hand-wheel angle against the yaw rate
N_EC = 45

#: ``EC_MU_READ``: the baselines read no μ, the paper model the axles' μ, the peaked one the wheels' too.
MU_READ_NONE, MU_READ_AXLES, MU_READ_WHEELS = 0.0, 1.0, 2.0

#: Brake torque above which a wheel counts as braked [N·m] (~2 % of a full stop, above the
#: 2 N·m resolution of the reference bus); drive torque above which a wheel counts as driven.
BRAKE_ON_N_M = 50.0
DRIVE_ON_N_M = 20.0
#: A step longer than this many periods is a gap (paused process, clock jump): the filters
#: step by one nominal period instead of extrapolating the model over it.
DT_MAX_PERIODS = 25
#: Longest gap between two wheel-speed samples still used for ω̇ [s] (10 frames at 20 ms).
OMEGA_DOT_MAX_GAP_S = 0.2
#: The raw-sample force of the plausibility test is shrunk by this many σ of what the noise of
#: two wheel-speed samples makes of it (``_sample_force``).
SAMPLE_FORCE_SIGMAS = 6.0
#: The slots whose samples are tested for a step faster than the car can make (``_step_check``).
STEP_SLOTS = (Slot.YAW_RATE, Slot.ACCEL_X, Slot.ACCEL_Y, Slot.STEERING_WHEEL_ANGLE, Slot.REAR_WHEEL_ANGLE)
#: Most rate of change of a measured body acceleration [m/s³]: 6× the largest step of the
#: simulated suite (0.83 m/s² in one 10 ms IMU cycle, ``sine_sweep``), where a hand wheel turns
#: at up to 800 °/s. A step beyond it is a fault of the sample, or a shock no model here describes.
JERK_MAX_M_S3 = 500.0
#: Most hand-wheel rate [rad/s], 2000 °/s: twice what drivers reach in an evasive manoeuvre
#: (~1000 °/s; the simulated suite's fastest is 800 °/s, ``sine_sweep``).
STEERING_RATE_MAX_RAD_S = math.radians(2000.0)
#: Most rear-wheel steering rate [rad/s], 200 °/s: several times what rear-steer actuators turn
#: their few degrees at.
REAR_STEER_RATE_MAX_RAD_S = math.radians(200.0)
#: Noise of a steering-angle sensor [rad], 1σ: the hand wheel's 0.1° resolution (the reference
#: DBC's, and common; its rear angle's is 0.002°): without it a wheel turning at exactly the most
#: rate is refused on quantisation.
ANGLE_NOISE_RAD = math.radians(0.1)
#: A step may exceed the most rate of change by this many σ of the difference of two samples.
STEP_SIGMAS = 6.0
#: A sensor whose noise σ spans many quanta q of its signal sends two identical samples in a row
#: with a chance P ≈ q / (2 σ √π) (the difference of two samples, σ√2, falling within one quantum);
#: a run of n identical samples, P^(n−1), is taken for a frozen sensor where that is below this
#: (``_frozen_samples``) ...
FROZEN_CHANCE = 1e-12
#: ... for a sensor this many times quieter than its stated noise (the stated σ is a tuning value
#: of the filters; a parked car's accelerometer reads well below it), ...
FROZEN_QUIET_FACTOR = 5.0
#: ... and never before this many identical samples (100 ms at the reference IMU's 10 ms): a value
#: frozen this briefly moves β̂ little.
FROZEN_MIN_SAMPLES = 10
#: A sensor that would repeat with a chance above this per sample (noise below about a quantum: a
#: hand-wheel angle held still, a coarse signal) is not tested for freezing.
FROZEN_MAX_REPEAT_CHANCE = 0.5
#: A hand-wheel angle held to the last bit this long [s] while driving is tested against the
#: yaw rate (``_held_steering_check``): a driver rarely holds the wheel that still, a stuck sensor
#: always does.
STEER_HELD_S = 0.3
#: The yaw rate a held wheel is said to disagree with: beyond this factor of the kinematic
#: u (δ1 − δ2) / l through a first-order lag of the car's yaw response (``STEER_YAW_LAG_S``), plus
#: the margin, in its direction (or the margin against it, going forwards) ...
STEER_YAW_FACTOR = 1.5
STEER_YAW_MARGIN_RAD_S = math.radians(3.0)
STEER_YAW_LAG_S = 0.2
#: ... for this long [s], ...
STEER_DISAGREE_S = 0.1
#: ... while the yaw moment of unequal left / right wheel forces stays below this [N·m] (split
#: braking turns the car under a held wheel).
STEER_MZ_MAX_N_M = 1000.0

# Estimator state ``st``.
S_T_PREV = 0  #: [s] time of the previous step (NaN before the first)
S_DT = 1  #: [s] this step's length
S_AX = 2  #: [m/s²] prefiltered a_x
S_AY = 3  #: [m/s²] prefiltered a_y
S_R = 4  #: [rad/s] prefiltered r
S_DELTA1 = 5  #: [rad] last valid front road-wheel angle
S_DELTA2 = 6  #: [rad] last valid rear road-wheel angle
S_U = 7  #: [m/s] longitudinal speed (NaN until known)
S_SPEED_SOURCE = 8  #: ``longitudinal_speed.SOURCE_*``
S_SS_INPUTS_OK = 9  #: 1 when every input the sideslip estimate needs is valid
S_AX_SEEN = 10  #: 1 once a_x has a valid sample (prefilter started)
S_AY_SEEN = 11
S_R_SEEN = 12
S_W = 13  #: [m/s] (4) newest wheel-speed sample
S_W_PREV = 17  #: [m/s] (4) the one before
S_W_T = 21  #: [s] (4) receive time of S_W
S_W_DT = 25  #: [s] (4) time between S_W_PREV and S_W (0: no pair yet)
S_SS_REINIT_SEEN = 29  #: sideslip re-initialisation count at the previous step
S_FX = 30  #: [N] (4) F_x per wheel from eq. (4), NaN when not available
S_FZ = 34  #: [N] (4) vertical loads
S_W_OK = 38  #: (4) 1 when the wheel speed is valid this step
S_DRIVEN = 42  #: (4) 1 when the wheel carries drive torque
S_W_CG = 46  #: [m/s] (4) wheel speeds moved to the CG
S_TB = 50  #: [N·m] (4) prefiltered brake torque
S_TD = 54  #: [N·m] (4) prefiltered drive torque
S_PHI = 58  #: [rad] roll angle of the dynamic attitude model (left side up > 0)
S_PHID = 59  #: [rad/s] its rate
S_PHI_INIT = 60  #: 1 once the roll mode has started
S_THETA = 61  #: [rad] pitch angle of the dynamic attitude model (nose down > 0)
S_THETAD = 62  #: [rad/s] its rate
S_THETA_INIT = 63  #: 1 once the pitch mode has started
S_WB = 64  #: [m/s] (4) newest wheel-speed sample through the bound force's low-pass
S_WB_PREV = 68  #: [m/s] (4) the one before
S_TBB = 72  #: [N·m] (4) brake torque through the bound force's low-pass
S_TDB = 76  #: [N·m] (4) drive torque through the bound force's low-pass
S_FXB = 80  #: [N] (4) F_x per wheel from eq. (4) on those, NaN when not available
S_U_LAG = 84  #: [m/s] u through the wheel speeds' low-pass (the instant of the filtered wheels)
S_MZ = 85  #: [N·m] M_x of all four wheel forces, no dead band (axles' lateral forces); NaN if one is unknown
S_FXR = 86  #: [N] (4) plausibility force per wheel (``_sample_force``), NaN when not available
S_WR = 90  #: [m/s] (4) newest wheel-speed sample as received
S_WR_PREV = 94  #: [m/s] (4) the one before
S_STEP_ACC = 98  #: [SI] (5) last sample of each of ``STEP_SLOTS`` that passed ``_step_check``
S_STEP_ACC_T = 103  #: [s] (5) its receive time (NaN: none yet)
S_STEP_RAW = 108  #: [SI] (5) last sample received, passed or not
S_STEP_RAW_T = 113  #: [s] (5) its receive time
S_STEP_BAD = 118  #: (5) 1 while the newest sample is the one that failed
S_STEP_FAULTS = 123  #: number of samples of ``STEP_SLOTS`` that failed
S_STEP_REPEAT = 124  #: (5) how many samples in a row of each of ``STEP_SLOTS`` equal the one before
S_FROZEN_FAULTS = 129  #: number of times one of ``STEP_SLOTS`` froze (``EC_FROZEN_N`` samples alike)
S_STEER_DISAGREE = 130  #: [s] how long a held hand-wheel angle has disagreed with the yaw rate
S_STEER_STUCK = 131  #: 1 from that disagreement's ``STEER_DISAGREE_S`` until the angle changes
S_STEER_FAULTS = 132  #: number of times a held hand-wheel angle was taken for a stuck one
S_STEER_R_REF = 133  #: [rad/s] the hand wheel's kinematic yaw rate through the yaw lag (NaN: restart)
S_STEER_HELD = 134  #: [s] how long the hand-wheel angle has been held to the last bit while driving
N_ST = 135


@njit(cache=True)
def _lowpass(y, x, dt, cutoff_hz):
    if cutoff_hz <= 0.0:
        return x
    tau = 1.0 / (2.0 * math.pi * cutoff_hz)
    return y + (1.0 - math.exp(-dt / tau)) * (x - y)


@njit(cache=True)
def _input_validity(values, t_rx, t, inp, valid):
    """valid[s] per slot; returns the INPUT_VALID bitmask as an exact float."""
    bits = 0.0
    for s in range(values.size):
        v = values[s]
        age = t - t_rx[s]
        ok = (
            inp[I_MAPPED, s] > 0.5
            and math.isfinite(v)
            and age <= inp[I_TIMEOUT, s]
            and v >= inp[I_LO, s]
            and v <= inp[I_HI, s]
        )
        valid[s] = 1.0 if ok else 0.0
        if ok:
            bits += 2.0**s
    return bits


@njit(cache=True)
def _frozen(ec, st, j):
    """Whether the ``j``-th of ``STEP_SLOTS`` is frozen now: ``EC_FROZEN_N`` samples alike."""
    frozen_n = ec[EC_FROZEN_N + j]
    return frozen_n > 0.0 and st[S_STEP_REPEAT + j] + 1.0 >= frozen_n


@njit(cache=True)
def _step_check(values, t_rx, inp, ec, st, valid, bits):
    """``valid`` and the INPUT_VALID bitmask ``bits`` with each of ``STEP_SLOTS`` invalid while its
    newest sample is one that stepped faster than the car can, or while it is frozen (returned:
    the new bitmask).

    A new sample passes when it lies within rate · max(Δt, its cycle) + ``STEP_SIGMAS`` √2 σ
    of the last sample that passed, Δt between their receive times (the cycle guards against
    stamps bunched by a stalled host), or of the sample before it when that one failed: two
    samples that agree are a level the car is at, so a level is never refused for good. Without
    a passed sample in the timeout, any valid sample passes.

    A slot is frozen from the ``EC_FROZEN_N``-th sample in a row identical to the one before
    until a different sample arrives: its noise makes that run a near impossibility for a live
    sensor (``FROZEN_CHANCE``), while a stuck one sends it with a running counter and in range,
    past every other check."""
    for j in range(len(STEP_SLOTS)):
        s = STEP_SLOTS[j]
        if valid[s] > 0.5 and t_rx[s] != st[S_STEP_RAW_T + j]:
            v = values[s]
            rate = ec[EC_STEP_RATE + j]
            noise = ec[EC_STEP_NOISE + j]
            cycle = ec[EC_STEP_CYCLE + j]
            t_acc = st[S_STEP_ACC_T + j]
            ok = not (t_rx[s] - t_acc <= inp[I_TIMEOUT, s])  # NaN: none yet
            if not ok:
                ok = abs(v - st[S_STEP_ACC + j]) <= rate * max(t_rx[s] - t_acc, cycle) + noise
            if not ok and st[S_STEP_BAD + j] > 0.5:
                t_raw = st[S_STEP_RAW_T + j]
                ok = abs(v - st[S_STEP_RAW + j]) <= rate * max(t_rx[s] - t_raw, cycle) + noise
            st[S_STEP_REPEAT + j] = st[S_STEP_REPEAT + j] + 1.0 if v == st[S_STEP_RAW + j] else 0.0
            if st[S_STEP_REPEAT + j] + 1.0 == ec[EC_FROZEN_N + j]:
                st[S_FROZEN_FAULTS] += 1.0
            st[S_STEP_RAW + j] = v
            st[S_STEP_RAW_T + j] = t_rx[s]
            st[S_STEP_BAD + j] = 0.0 if ok else 1.0
            if ok:
                st[S_STEP_ACC + j] = v
                st[S_STEP_ACC_T + j] = t_rx[s]
            else:
                st[S_STEP_FAULTS] += 1.0
        if valid[s] > 0.5 and (st[S_STEP_BAD + j] > 0.5 or _frozen(ec, st, j)):
            valid[s] = 0.0
            bits -= 2.0**s
    return bits


@njit(cache=True)
def _filtered(st, k_value, k_seen, x, ok, dt, cutoff):
    if ok:
        st[k_value] = _lowpass(st[k_value], x, dt, cutoff) if st[k_seen] > 0.5 else x
        st[k_seen] = 1.0


@njit(cache=True)
def _sample_force(drive, brake, st, i, ec, p):
    """Wheel ``i``'s force [N] for friction_pf's plausibility test: of eq. (4) on the torques as
    received with the bound's low-passed ω̇, and eq. (4) on torques and wheel-speed samples as
    received, shrunk by SAMPLE_FORCE_SIGMAS σ of its wheel-speed noise, the larger.

    The low-passes spread one wrong sample under the ceiling that the sample itself is far above.
    The sample pair is taken to span at least one message cycle: receive stamps bunched by a
    stalled host (one frame in five 9.5 ms late) would otherwise read as tens of kN."""
    r = p[R_S]
    fz = st[S_FZ + i]
    f_torque = _wheel_force(drive, brake, st[S_WB + i] / r, st[S_WB_PREV + i] / r, st[S_W_DT + i], fz, p)
    dt = max(st[S_W_DT + i], ec[EC_WS_PERIOD])
    f_samples = _wheel_force(drive, brake, st[S_WR + i] / r, st[S_WR_PREV + i] / r, dt, fz, p)
    noise = ec[EC_WS_NOISE] / dt
    shrunk = math.copysign(max(abs(f_samples) - noise, 0.0), f_samples)
    return shrunk if abs(shrunk) > abs(f_torque) else f_torque


@njit(cache=True)
def _held_steering_check(values, ec, st, valid, bits, p, dt):
    """``bits`` (returned) and ``valid`` with the hand-wheel angle invalid while a held value of it
    is taken for a stuck sensor.

    Its noise is below its resolution, so a held angle repeats and the frozen test cannot tell it
    from a stuck one. The yaw rate can, in part: with the angle held to the last bit for
    ``STEER_HELD_S`` of driving, a yaw rate (measured, prefiltered, of the last step) beyond
    ``STEER_YAW_FACTOR`` times the kinematic u (δ1 − δ2) / l through the yaw lag plus
    ``STEER_YAW_MARGIN_RAD_S`` in its direction, or beyond the margin against it while a_y* says
    the car goes forwards (reversing turns it against the wheel, and the unsigned wheel speeds do
    not tell), for ``STEER_DISAGREE_S``, is a car turned by more than that wheel turns it, or
    against it (unless unequal wheel forces do, ``STEER_MZ_MAX_N_M``; an unknown moment is no
    test). A yaw rate short of the angle's is what understeer looks like, so a sensor stuck
    above the true angle is not caught. Cleared when the angle changes. The hold and the yaw lag
    start afresh whenever the car is below the sideslip filter's speed or the angle invalid."""
    s = Slot.STEERING_WHEEL_ANGLE
    j = 3  # its place in STEP_SLOTS
    if ec[EC_STEER_CHECK] < 0.5:
        return bits
    u = st[S_U]
    if not (valid[s] > 0.5 and u >= ec[EC_MIN_SPEED_SS]):
        st[S_STEER_R_REF] = np.nan
        st[S_STEER_HELD] = 0.0
        st[S_STEER_DISAGREE] = 0.0
        st[S_STEER_STUCK] = 0.0
        return bits
    r_kin = u * (values[s] / p[STEERING_RATIO] - st[S_DELTA2]) / p[WHEELBASE]
    if math.isfinite(st[S_STEER_R_REF]):
        st[S_STEER_R_REF] += (1.0 - math.exp(-dt / STEER_YAW_LAG_S)) * (r_kin - st[S_STEER_R_REF])
    else:  # starting afresh: as if the wheel had been where it is
        st[S_STEER_R_REF] = r_kin
    st[S_STEER_HELD] = st[S_STEER_HELD] + dt if st[S_STEP_REPEAT + j] > 0.5 else 0.0
    if st[S_STEER_HELD] < STEER_HELD_S:
        st[S_STEER_DISAGREE] = 0.0
        st[S_STEER_STUCK] = 0.0
        return bits
    if st[S_STEER_STUCK] < 0.5:
        r = st[S_R]
        along = st[S_STEER_R_REF] if r >= 0.0 else -st[S_STEER_R_REF]  # the expected r in r's direction
        # Turning against the wheel is a stuck sensor only going forwards: reversing does it too, and
        # the unsigned wheel speeds do not tell; a_y* = u r says forwards, −u r backwards.
        forwards = along >= 0.0 or st[S_AY] * r > 0.0
        disagree = (valid[Slot.YAW_RATE] > 0.5 and st[S_R_SEEN] > 0.5 and abs(st[S_MZ]) < STEER_MZ_MAX_N_M
                    and forwards and abs(r) > STEER_YAW_FACTOR * max(along, 0.0) + STEER_YAW_MARGIN_RAD_S)
        st[S_STEER_DISAGREE] = st[S_STEER_DISAGREE] + dt if disagree else 0.0
        if st[S_STEER_DISAGREE] >= STEER_DISAGREE_S:
            st[S_STEER_STUCK] = 1.0
            st[S_STEER_FAULTS] += 1.0
    if st[S_STEER_STUCK] > 0.5:
        valid[s] = 0.0
        bits -= 2.0**s
    return bits


@njit(cache=True)
def _condition(values, t_rx, t, inp, p, ec, st, valid, ss_q, ss_est, fr_meas, out):
    # Step length from the caller's clock, guarded against jumps and repeats.
    dt = t - st[S_T_PREV]
    if not (dt > 0.0 and dt <= ec[EC_DT_MAX]):
        dt = ec[EC_PERIOD]
    if math.isfinite(t):
        st[S_T_PREV] = t
    st[S_DT] = dt
    bits = _step_check(values, t_rx, inp, ec, st, valid, _input_validity(values, t_rx, t, inp, valid))
    out[Out.INPUT_VALID] = _held_steering_check(values, ec, st, valid, bits, p, dt)

    yaw_ok = valid[Slot.YAW_RATE] > 0.5
    ay_ok = valid[Slot.ACCEL_Y] > 0.5
    ax_ok = valid[Slot.ACCEL_X] > 0.5
    steer_ok = valid[Slot.STEERING_WHEEL_ANGLE] > 0.5
    rear_mapped = inp[I_MAPPED, Slot.REAR_WHEEL_ANGLE] > 0.5
    rear_ok = valid[Slot.REAR_WHEEL_ANGLE] > 0.5 or not rear_mapped
    cutoff = ec[EC_CUTOFF]
    _filtered(st, S_AX, S_AX_SEEN, values[Slot.ACCEL_X], ax_ok, dt, cutoff)
    _filtered(st, S_AY, S_AY_SEEN, values[Slot.ACCEL_Y], ay_ok, dt, cutoff)
    _filtered(st, S_R, S_R_SEEN, values[Slot.YAW_RATE], yaw_ok, dt, cutoff)
    if steer_ok:
        st[S_DELTA1] = values[Slot.STEERING_WHEEL_ANGLE] / p[STEERING_RATIO]
    if not rear_mapped:
        st[S_DELTA2] = 0.0
    elif valid[Slot.REAR_WHEEL_ANGLE] > 0.5:
        st[S_DELTA2] = values[Slot.REAR_WHEEL_ANGLE]
    d1 = st[S_DELTA1]
    d2 = st[S_DELTA2]
    a_x = st[S_AX] if st[S_AX_SEEN] > 0.5 else 0.0
    a_y = st[S_AY] if st[S_AY_SEEN] > 0.5 else 0.0
    r = st[S_R] if st[S_R_SEEN] > 0.5 else 0.0
    a_x_now = values[Slot.ACCEL_X]
    dynamic = ec[EC_ATT_DYNAMIC] > 0.5
    if ec[EC_PITCH] > 0.5:
        if dynamic:
            theta = 0.0
            if st[S_AX_SEEN] > 0.5:
                theta = _body_mode_step(st, S_THETA, S_THETAD, S_THETA_INIT, a_x, -p[PITCH_GRADIENT],
                                        ec[EC_PITCH_OMEGA], ec[EC_PITCH_ZETA], dt)
            a_x = _ax_star(a_x, theta, p)
            a_x_now = _ax_star(a_x_now, theta, p)
        else:
            a_x = _pitch_corrected_ax(a_x, p)
            a_x_now = _pitch_corrected_ax(a_x_now, p)
    if dynamic:
        phi = 0.0
        if st[S_AY_SEEN] > 0.5:
            phi = _body_mode_step(st, S_PHI, S_PHID, S_PHI_INIT, a_y, _roll_gain_measured(p),
                                  ec[EC_ROLL_OMEGA], ec[EC_ROLL_ZETA], dt)
        a_y_star = _ay_star(a_y, phi, p)
    else:
        a_y_star = _roll_corrected_ay(a_y, p)

    # Vertical loads from the measured accelerations (thesis eq. 49).
    _wheel_loads(a_x, a_y, p, st[S_FZ:S_FZ + 4])

    # Wheel speeds: keep the two newest distinct samples of each wheel for ω̇ (eq. 4).
    braking = False
    for i in range(4):
        s_w = Slot.WHEEL_SPEED_FL + i
        if valid[s_w] > 0.5 and t_rx[s_w] != st[S_W_T + i]:
            gap = t_rx[s_w] - st[S_W_T + i]
            if gap > 0.0 and gap <= OMEGA_DOT_MAX_GAP_S:
                st[S_W_PREV + i] = st[S_W + i]
                st[S_W_DT + i] = gap
                st[S_W + i] = _lowpass(st[S_W + i], values[s_w], gap, ec[EC_WHEEL_CUTOFF])
                st[S_WB_PREV + i] = st[S_WB + i]
                st[S_WB + i] = _lowpass(st[S_WB + i], values[s_w], gap, ec[EC_FORCE_CUTOFF])
                st[S_WR_PREV + i] = st[S_WR + i]
                st[S_WR + i] = values[s_w]
            else:
                st[S_W_PREV + i] = values[s_w]
                st[S_W_DT + i] = 0.0
                st[S_W + i] = values[s_w]
                st[S_WB_PREV + i] = values[s_w]
                st[S_WB + i] = values[s_w]
                st[S_WR_PREV + i] = values[s_w]
                st[S_WR + i] = values[s_w]
            st[S_W_T + i] = t_rx[s_w]
        s_b = Slot.BRAKE_TORQUE_FL + i
        s_d = Slot.DRIVE_TORQUE_FL + i
        brake_ok = valid[s_b] > 0.5
        drive_ok = valid[s_d] > 0.5 or inp[I_MAPPED, s_d] < 0.5
        drive = values[s_d] if valid[s_d] > 0.5 else 0.0
        if brake_ok and values[s_b] > BRAKE_ON_N_M:
            braking = True
        # The torques get the wheel speeds' low-pass so both sides of eq. (4) lag alike.
        if brake_ok:
            st[S_TB + i] = _lowpass(st[S_TB + i], values[s_b], dt, ec[EC_WHEEL_CUTOFF])
            st[S_TBB + i] = _lowpass(st[S_TBB + i], values[s_b], dt, ec[EC_FORCE_CUTOFF])
        if drive_ok:
            st[S_TD + i] = _lowpass(st[S_TD + i], drive, dt, ec[EC_WHEEL_CUTOFF])
            st[S_TDB + i] = _lowpass(st[S_TDB + i], drive, dt, ec[EC_FORCE_CUTOFF])
        fx = math.nan
        fx_b = math.nan
        fx_r = math.nan
        if valid[s_w] > 0.5 and brake_ok and drive_ok and st[S_W_DT + i] > 0.0:
            fx = _wheel_force(st[S_TD + i], st[S_TB + i], st[S_W + i] / p[R_S],
                              st[S_W_PREV + i] / p[R_S], st[S_W_DT + i], st[S_FZ + i], p)
            fx_b = _wheel_force(st[S_TDB + i], st[S_TBB + i], st[S_WB + i] / p[R_S],
                                st[S_WB_PREV + i] / p[R_S], st[S_W_DT + i], st[S_FZ + i], p)
            fx_r = _sample_force(drive, values[s_b], st, i, ec, p)
        st[S_FX + i] = fx
        st[S_FXB + i] = fx_b
        st[S_FXR + i] = fx_r

    # Longitudinal speed (thesis §6.2 with robust wheel selection).
    u_prev = st[S_U]
    v_hat = ss_est[spf.E_V_Y]
    if ss_est[spf.E_INITIALISED] > 0.5 and u_prev > ec[EC_MIN_SPEED_SS]:
        hub_y1 = v_hat + p[A1] * r
        hub_y2 = v_hat - p[A2] * r
    else:
        hub_y1 = math.nan
        hub_y2 = math.nan
    # Masks for the candidate, which alone decides whether slip biases it (longitudinal_speed);
    # S_W_OK also gates each wheel's slip below.
    for i in range(4):
        s_d = Slot.DRIVE_TORQUE_FL + i
        st[S_W_OK + i] = valid[Slot.WHEEL_SPEED_FL + i]
        st[S_DRIVEN + i] = 1.0 if (valid[s_d] > 0.5 and values[s_d] > DRIVE_ON_N_M) else 0.0
    _corrected_wheel_speeds(st[S_W:S_W + 4], r, d1, d2, hub_y1, hub_y2, p, st[S_W_CG:S_W_CG + 4])
    candidate, slip_biased = _wheel_candidate(st[S_W_CG:S_W_CG + 4], st[S_W_OK:S_W_OK + 4],
                                              st[S_DRIVEN:S_DRIVEN + 4], braking)
    ref_ok = ec[EC_USE_REF] > 0.5 and valid[Slot.REFERENCE_SPEED] > 0.5
    u_dot = a_x_now + v_hat * r
    # The wheels are low-passed: compare them with u at their instant (longitudinal_speed).
    lag = u_prev - st[S_U_LAG] if (math.isfinite(u_prev) and math.isfinite(st[S_U_LAG])) else 0.0
    u, source = _speed_update(u_prev, candidate, lag, braking, slip_biased, u_dot, ax_ok, dt,
                              values[Slot.REFERENCE_SPEED], ref_ok)
    st[S_U] = u
    if math.isfinite(u):
        st[S_U_LAG] = _lowpass(st[S_U_LAG], u, dt, ec[EC_WHEEL_CUTOFF]) if math.isfinite(st[S_U_LAG]) else u
    else:
        st[S_U_LAG] = math.nan
    u_lag = st[S_U_LAG]
    st[S_SPEED_SOURCE] = source
    speed_ok = source == SOURCE_WHEELS or source == SOURCE_REFERENCE

    # Longitudinal slip per wheel against the hub speed in the wheel plane, at the instant of the
    # low-passed wheel speed and force: u through the same low-pass.
    fr_ok = speed_ok and u >= ec[EC_MIN_SPEED_FR]
    for i in range(4):
        front = i < 2
        half_t = 0.5 * (p[TRACK_F] if front else p[TRACK_R])
        side = 1.0 if i % 2 == 0 else -1.0
        delta = d1 if front else d2
        hub_x = u_lag - side * r * half_t
        hub_y = v_hat + (p[A1] * r if front else -p[A2] * r)
        v_plane = hub_x * math.cos(delta) + hub_y * math.sin(delta)
        fx = st[S_FX + i]
        ok = (fr_ok and st[S_W_OK + i] > 0.5 and math.isfinite(fx) and math.isfinite(st[S_FXB + i])
              and v_plane > 0.0)
        fr_meas[i, fpf.M_FX] = fx if ok else 0.0
        fr_meas[i, fpf.M_FX_BOUND] = st[S_FXB + i] if ok else 0.0
        fr_meas[i, fpf.M_FX_RAW] = st[S_FXR + i] if ok else 0.0
        fr_meas[i, fpf.M_SLIP] = (st[S_W + i] - v_plane) / v_plane if ok else 0.0
        fr_meas[i, fpf.M_FZ] = st[S_FZ + i]
        fr_meas[i, fpf.M_OK] = 1.0 if ok else 0.0
        fr_meas[i, fpf.M_SPEED] = v_plane if ok else 0.0

    # Sideslip filter inputs (μ is added after the friction step).
    fx1 = 0.0
    fx2 = 0.0
    for i in range(4):
        if math.isfinite(st[S_FX + i]):
            if i < 2:
                fx1 += st[S_FX + i]
            else:
                fx2 += st[S_FX + i]
    ss_q[spf.Q_U] = u if math.isfinite(u) else 0.0
    ss_q[spf.Q_DELTA1] = d1
    ss_q[spf.Q_DELTA2] = d2
    ss_q[spf.Q_FX1] = fx1
    ss_q[spf.Q_FX2] = fx2
    ss_q[spf.Q_AY] = a_y_star
    ss_q[spf.Q_R] = r
    ss_q[spf.Q_AY_OK] = 1.0 if ay_ok else 0.0
    ss_q[spf.Q_R_OK] = 1.0 if yaw_ok else 0.0
    ss_q[spf.Q_DT] = dt
    if ec[EC_AXLE_LOAD] > 0.5:
        ss_q[spf.Q_K1] = (st[S_FZ] + st[S_FZ + 1]) / p[FZ1_0]
        ss_q[spf.Q_K2] = (st[S_FZ + 2] + st[S_FZ + 3]) / p[FZ2_0]
    else:
        ss_q[spf.Q_K1] = 1.0
        ss_q[spf.Q_K2] = 1.0
    for i in range(4):
        ss_q[spf.Q_FZ_FL + i] = st[S_FZ + i]
    # The axle F_x split by load, not each wheel's own: the measured wheel F_x in the grip cost
    # cornering_braking 0.086 -> 0.116 deg (README, item 5); each wheel keeps its own μ.
    for axle in range(2):
        fz = st[S_FZ + 2 * axle] + st[S_FZ + 2 * axle + 1]
        share = st[S_FZ + 2 * axle] / fz if fz > 0.0 else 0.5
        fx = fx1 if axle == 0 else fx2
        ss_q[spf.Q_FX_FL + 2 * axle] = fx * share
        ss_q[spf.Q_FX_FL + 2 * axle + 1] = fx * (1.0 - share)
    # Shrunk by the dead band, not cut: the moment stays continuous in the wheel forces.
    mz_track = _track_yaw_moment(st[S_FX], st[S_FX + 1], st[S_FX + 2], st[S_FX + 3], d1, d2, p)
    deadband = ec[EC_MZ_DEADBAND]
    ss_q[spf.Q_MZ] = math.copysign(max(abs(mz_track) - deadband, 0.0), mz_track) if deadband >= 0.0 else 0.0
    # The axles' lateral forces (friction gate, axle bound) take the whole moment whatever the
    # sideslip model, and none where a wheel's share of it is unknown: an axle left out of M_x
    # would move its force to the other axle.
    all_fx = (math.isfinite(st[S_FX]) and math.isfinite(st[S_FX + 1]) and math.isfinite(st[S_FX + 2])
              and math.isfinite(st[S_FX + 3]))
    st[S_MZ] = mz_track if all_fx else math.nan
    inputs_ok = yaw_ok and ay_ok and steer_ok and rear_ok and speed_ok
    st[S_SS_INPUTS_OK] = 1.0 if inputs_ok else 0.0
    out[Out.V_X] = u


def input_table(timeouts_s: np.ndarray, mapped: np.ndarray) -> np.ndarray:
    """Per-slot table ``inp`` (layout ``I_*``, shape (N_I, N_SLOTS)) for ``_condition``."""
    timeouts_s = np.asarray(timeouts_s, dtype=np.float64)
    mapped = np.asarray(mapped, dtype=bool)
    if timeouts_s.shape != (N_SLOTS,) or mapped.shape != (N_SLOTS,):
        raise ValueError(f"timeouts_s and mapped must have shape ({N_SLOTS},)")
    inp = np.zeros((N_I, N_SLOTS))
    inp[I_TIMEOUT] = timeouts_s
    inp[I_MAPPED] = mapped
    inp[I_LO] = -np.inf
    inp[I_HI] = np.inf
    for slot, (lo, hi) in SLOT_LIMITS.items():
        inp[I_LO, slot] = lo
        inp[I_HI, slot] = hi
    return inp


def _frozen_samples(sigma: float, quantum: float) -> int:
    """Identical samples in a row that make a sensor of stated noise ``sigma`` and resolution
    ``quantum`` [both SI] frozen (``FROZEN_CHANCE`` for one ``FROZEN_QUIET_FACTOR`` times quieter);
    0 (not tested) when either is unknown or such a noise is too small against the quantum to tell
    a held value from a frozen one."""
    if not (sigma > 0.0 and quantum > 0.0 and math.isfinite(quantum)):
        return 0
    repeat = quantum * FROZEN_QUIET_FACTOR / (2.0 * sigma * math.sqrt(math.pi))
    if repeat > FROZEN_MAX_REPEAT_CHANCE:
        return 0
    return max(FROZEN_MIN_SAMPLES, 1 + math.ceil(math.log(FROZEN_CHANCE) / math.log(repeat)))


def estimator_constants(cfg: Config, params: np.ndarray | None = None,
                        quanta_si: np.ndarray | None = None) -> np.ndarray:
    """Constants vector ``ec`` (layout ``EC_*``) from the config and its vehicle parameters
    (``models.params.vehicle_params``; computed here when not given). ``quanta_si`` (N_SLOTS,) is
    each slot's resolution in SI (``io.codec.InputDecoder.quanta_si``); without it (hand-built
    inputs, which repeat their values), or with ``friction.stuck_sensor_check`` off, no slot is
    tested for a stuck sensor (frozen IMU, held hand wheel)."""
    ec = np.zeros(N_EC)
    ec[EC_PERIOD] = cfg.loop.period_s
    ec[EC_DT_MAX] = DT_MAX_PERIODS * cfg.loop.period_s
    ec[EC_CUTOFF] = cfg.sideslip.prefilter_cutoff_hz
    ec[EC_USE_REF] = 1.0 if cfg.sideslip.speed_source == "reference" else 0.0
    ec[EC_MIN_SPEED_SS] = cfg.sideslip.min_speed_m_s
    ec[EC_MIN_SPEED_FR] = cfg.friction.min_speed_m_s
    ec[EC_MU_FIXED] = cfg.sideslip.fixed_mu
    ec[EC_MU_FROM_FRICTION] = 1.0 if cfg.sideslip.mu_source == "friction" else 0.0
    ec[EC_CONF_MIN] = cfg.sideslip.friction_confidence_min
    ec[EC_AXLE_LOAD] = 1.0 if cfg.sideslip.axle_load == "measured" else 0.0
    ec[EC_PITCH] = 1.0 if cfg.sideslip.pitch_correction else 0.0
    ec[EC_ATT_DYNAMIC] = 1.0 if cfg.sideslip.attitude_model == "dynamic" else 0.0
    ec[EC_ROLL_OMEGA] = 2.0 * math.pi * cfg.sideslip.roll_frequency_hz
    ec[EC_ROLL_ZETA] = cfg.sideslip.roll_damping_ratio
    ec[EC_PITCH_OMEGA] = 2.0 * math.pi * cfg.sideslip.pitch_frequency_hz
    ec[EC_PITCH_ZETA] = cfg.sideslip.pitch_damping_ratio
    ec[EC_WHEEL_CUTOFF] = cfg.friction.wheel_speed_cutoff_hz
    ec[EC_FORCE_CUTOFF] = cfg.friction.bound_force_cutoff_hz
    # The floor is the peaked tyre's (``models.mu_floor``); the paper model stays eq. (3) as published.
    ec[EC_MU_FLOOR_MARGIN] = cfg.sideslip.mu_floor_margin if cfg.sideslip.model == "peaked" else 0.0
    # Likewise the yaw moment of unequal left / right F_x: the paper's eq. (1b) has none.
    ec[EC_MZ_DEADBAND] = cfg.sideslip.track_moment_deadband_n_m if cfg.sideslip.model == "peaked" else -1.0
    if cfg.sideslip.estimator != "particle_filter":
        ec[EC_MU_READ] = MU_READ_NONE
    else:
        ec[EC_MU_READ] = MU_READ_WHEELS if cfg.sideslip.model == "peaked" else MU_READ_AXLES
    ec[EC_MU_SPLIT_MARGIN] = cfg.sideslip.mu_split_margin
    if params is None:
        params = vehicle_params(cfg.vehicle)
    # The shrink of two samples' noise, as a force: 6 √2 σ_v of speed, times I / r_s², over Δt.
    ec[EC_WS_NOISE] = (SAMPLE_FORCE_SIGMAS * math.sqrt(2.0) * cfg.friction.wheel_speed_noise_m_s
                       * params[I_W] / params[R_S] ** 2)
    ec[EC_WS_PERIOD] = cfg.friction.wheel_speed_period_s
    ec[EC_STEP_RATE:EC_STEP_RATE + 5] = (most_yaw_accel(cfg.friction, params), JERK_MAX_M_S3,
                                         JERK_MAX_M_S3, STEERING_RATE_MAX_RAD_S, REAR_STEER_RATE_MAX_RAD_S)
    # The thesis' σ of a_y (§6.2) stands for a_x too: one sensor, one noise.
    sigmas = np.array((cfg.friction.yaw_rate_noise_rad_s, cfg.friction.lateral_accel_noise_m_s2,
                       cfg.friction.lateral_accel_noise_m_s2, ANGLE_NOISE_RAD, ANGLE_NOISE_RAD))
    ec[EC_STEP_NOISE:EC_STEP_NOISE + 5] = STEP_SIGMAS * math.sqrt(2.0) * sigmas
    if quanta_si is not None and cfg.friction.stuck_sensor_check:
        ec[EC_STEER_CHECK] = 1.0
        # Only the IMU's noise is stated; the steering angles' σ is their resolution (held still,
        # they repeat), so they are not tested.
        for j in range(3):
            ec[EC_FROZEN_N + j] = _frozen_samples(float(sigmas[j]), float(quanta_si[STEP_SLOTS[j]]))
    ec[EC_STEP_CYCLE:EC_STEP_CYCLE + 5] = (cfg.friction.imu_period_s, cfg.friction.imu_period_s,
                                           cfg.friction.imu_period_s, cfg.sideslip.steering_period_s,
                                           cfg.sideslip.rear_steer_period_s)
    return ec


def new_state() -> np.ndarray:
    """Estimator state ``st`` before the first step."""
    st = np.zeros(N_ST)
    st[S_T_PREV] = np.nan
    st[S_U] = np.nan
    st[S_U_LAG] = np.nan
    st[S_STEER_R_REF] = np.nan
    st[S_W_T:S_W_T + 4] = np.nan
    st[S_FX:S_FX + 4] = np.nan
    st[S_FXB:S_FXB + 4] = np.nan
    st[S_FXR:S_FXR + 4] = np.nan
    st[S_STEP_ACC_T:S_STEP_ACC_T + 5] = np.nan
    st[S_STEP_RAW_T:S_STEP_RAW_T + 5] = np.nan
    st[S_MZ] = np.nan
    return st
