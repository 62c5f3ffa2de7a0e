"""Powertrain, brakes and ABS: driver demands → wheel torques.

Drive torque lags the demand (first order) and is split by the drivetrain's front share, equal
left/right. Brake torque is split by the brake balance and follows its demand at the hydraulic
rate limit. The ABS is per wheel, in the classic three phases of pressure hold/build, reduction
and re-build (Burckhardt, Fahrwerktechnik: Radschlupf-Regelsysteme, 1993, ch. 4; Bosch
Automotive Handbook, "Antilock braking system"): dump pressure when the wheel runs towards
locking, re-apply at a slower rate once it has recovered, follow the driver again when the
demand is reached. ``ChassisOptions.abs_mode`` chooses what "towards locking" and "recovered" are:

* ``"slip_window"`` (default): the textbook two-threshold logic, release below a fixed slip,
  re-apply above a second one; the pair is set around the dry peak κ_pk ≈ −0.14, where the
  default tyre (p = 0, ``tyre``) peaks on every road.
* ``"wheel_decel"``: release when the wheel decelerates faster than the car by a margin (it has
  passed the peak of its force curve, wherever that lies on this road), the fixed release slip
  as a backstop; re-apply once the slip has recovered to a fraction of the slip at which it was
  released. Needed with a tyre whose peak slip shrinks with μ (p = 0.53): there the dry window
  lets the wheels run far past their peak slip on μ = 0.3 (README, *Sensitivity: the tyre's μ
  scaling*).

Traction control is a slip-threshold idea on the engine: a torque factor falls while a driven
wheel slips beyond a threshold and recovers below a lower one.
The ABS reads the true wheel speeds and slips of the previous step and the car's (lagged)
acceleration: it is an actuator model here, not an estimator.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .driver import C_BRAKE, C_DRIVE
from .options import ChassisOptions
from .vehicle import P_DRIVE_FRONT, P_RW, U_TB, U_TD, W_KAPPA, X_AXF, X_VX, X_W

(AP_BRAKE_FRONT, AP_BRAKE_RATE, AP_ABS_ON, AP_ABS_MODE, AP_SLIP_RELEASE, AP_SLIP_REAPPLY,
 AP_WHEEL_DECEL, AP_REAPPLY_FRACTION, AP_RELEASE_RATE, AP_APPLY_RATE, AP_ABS_V_MIN, AP_DRIVE_LAG,
 AP_TCS_ON, AP_TCS_CUT, AP_TCS_RESTORE, AP_TCS_CUT_RATE, AP_TCS_RESTORE_RATE) = range(17)
N_ACT = 17

# Actuator state: total drive torque, TCS torque factor, per wheel the ABS mode (ABS_*), the
# wheel speed ω of the previous step [rad/s] and the slip at the last ABS release [-].
AS_DRIVE = 0
AS_TCS = 1
AS_MODE = 2
AS_OMEGA = 6
AS_KREF = 10
N_ACT_STATE = 14

ABS_FOLLOW, ABS_DUMP, ABS_REAPPLY = 0, 1, 2
#: ``AP_ABS_MODE`` values, one per ``ChassisOptions.abs_mode``.
ABS_SLIP_WINDOW, ABS_WHEEL_DECEL = 0.0, 1.0
ABS_MODES = {"slip_window": ABS_SLIP_WINDOW, "wheel_decel": ABS_WHEEL_DECEL}


def actuator_params(chassis: ChassisOptions) -> np.ndarray:
    """Actuator vector (layout ``AP_*``)."""
    a = np.zeros(N_ACT)
    a[AP_BRAKE_FRONT] = chassis.brake_front_share
    a[AP_BRAKE_RATE] = chassis.brake_rate_n_m_s
    a[AP_ABS_ON] = 1.0 if chassis.abs_enabled else 0.0
    a[AP_ABS_MODE] = ABS_MODES[chassis.abs_mode]
    a[AP_SLIP_RELEASE] = chassis.abs_slip_release
    a[AP_SLIP_REAPPLY] = chassis.abs_slip_reapply
    a[AP_WHEEL_DECEL] = chassis.abs_wheel_decel_m_s2
    a[AP_REAPPLY_FRACTION] = chassis.abs_reapply_slip_fraction
    a[AP_RELEASE_RATE] = chassis.abs_release_rate_n_m_s
    a[AP_APPLY_RATE] = chassis.abs_apply_rate_n_m_s
    a[AP_ABS_V_MIN] = chassis.abs_min_speed_m_s
    a[AP_DRIVE_LAG] = chassis.drive_lag_s
    a[AP_TCS_ON] = 1.0 if chassis.tcs_enabled else 0.0
    a[AP_TCS_CUT] = chassis.tcs_slip_cut
    a[AP_TCS_RESTORE] = chassis.tcs_slip_restore
    a[AP_TCS_CUT_RATE] = chassis.tcs_cut_rate_1_s
    a[AP_TCS_RESTORE_RATE] = chassis.tcs_restore_rate_1_s
    return a


def actuator_state() -> np.ndarray:
    """Fresh actuator state: no torque, TCS factor 1, ABS following the driver, wheels at rest."""
    st = np.zeros(N_ACT_STATE)
    st[AS_TCS] = 1.0
    return st


@njit(cache=True)
def _actuate(cmd, x, wh_prev, p, ap, st, u, dt):
    """Wheel torques into u[U_TD..], u[U_TB..] from the driver's commands; updates ``st``.

    Parameters
    ----------
    cmd : (N_CMD,) driver commands; x : vehicle state; wh_prev : (N_WHEEL_OUT, 4) wheel outputs
    of the previous step (its slips drive the ABS); x[X_W..] the wheel speeds, x[X_AXF] the car's
    lagged acceleration, against which the ``"wheel_decel"`` ABS measures a wheel's deceleration;
    p : vehicle parameters; ap : (N_ACT,);
    st : (N_ACT_STATE,) actuator state, in place; u : (N_INPUT,) vehicle inputs, in place.
    """
    st[AS_DRIVE] += dt / ap[AP_DRIVE_LAG] * (cmd[C_DRIVE] - st[AS_DRIVE])
    front = p[P_DRIVE_FRONT]
    slip_driven = -1.0
    for i in range(4):
        share = front if i < 2 else 1.0 - front
        if share > 0.0:
            slip_driven = max(slip_driven, wh_prev[W_KAPPA, i])
    if ap[AP_TCS_ON] > 0.0:
        if slip_driven > ap[AP_TCS_CUT]:
            st[AS_TCS] = max(st[AS_TCS] - ap[AP_TCS_CUT_RATE] * dt, 0.0)
        elif slip_driven < ap[AP_TCS_RESTORE]:
            st[AS_TCS] = min(st[AS_TCS] + ap[AP_TCS_RESTORE_RATE] * dt, 1.0)
    for i in range(4):
        share = front if i < 2 else 1.0 - front
        u[U_TD + i] = 0.5 * share * st[AS_DRIVE] * st[AS_TCS]

    abs_live = ap[AP_ABS_ON] > 0.0 and x[X_VX] > ap[AP_ABS_V_MIN]
    wheel_decel = ap[AP_ABS_MODE] == ABS_WHEEL_DECEL
    rw = p[P_RW]
    for i in range(4):
        share = ap[AP_BRAKE_FRONT] if i < 2 else 1.0 - ap[AP_BRAKE_FRONT]
        demand = 0.5 * share * cmd[C_BRAKE]
        tb = u[U_TB + i]
        mode = int(st[AS_MODE + i])
        kappa = wh_prev[W_KAPPA, i]
        omega = x[X_W + i]
        locking = kappa < ap[AP_SLIP_RELEASE]
        if wheel_decel:
            # How much faster than the car the wheel's circumference decelerates [m/s²].
            excess = x[X_AXF] - (omega - st[AS_OMEGA + i]) * rw / dt
            locking = locking or excess > ap[AP_WHEEL_DECEL]
            reapply_above = ap[AP_REAPPLY_FRACTION] * st[AS_KREF + i]
        else:
            reapply_above = ap[AP_SLIP_REAPPLY]
        st[AS_OMEGA + i] = omega
        if not abs_live or demand <= 0.0:
            mode = ABS_FOLLOW
        elif mode != ABS_DUMP and locking:
            mode = ABS_DUMP
            st[AS_KREF + i] = kappa
        elif mode == ABS_DUMP and kappa > reapply_above:
            mode = ABS_REAPPLY
        if mode == ABS_DUMP:
            tb = max(tb - ap[AP_RELEASE_RATE] * dt, 0.0)
        elif mode == ABS_REAPPLY:
            tb = min(tb + ap[AP_APPLY_RATE] * dt, demand)
            if tb >= demand:
                mode = ABS_FOLLOW
        else:
            rate = ap[AP_BRAKE_RATE] * dt
            tb = min(max(demand, tb - rate), tb + rate)
        u[U_TB + i] = tb
        st[AS_MODE + i] = mode
