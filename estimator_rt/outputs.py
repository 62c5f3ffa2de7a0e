"""Estimator outputs: one preallocated float64 vector per cycle, named by ``Out``.

A flat vector keeps the hot path free of Python objects and makes the offline CSV a plain
dump of it. Bit fields are stored as exact small integers in float64.
"""

from enum import IntEnum

import numpy as np


class Out(IntEnum):
    BETA = 0             #: [rad] sideslip angle at the CG, atan2(v_y, v_x)
    V_Y = 1              #: [m/s] lateral velocity at the CG
    YAW_RATE = 2         #: [rad/s] filtered yaw rate r̂
    SIGMA_BETA = 3       #: [rad] particle spread of β (weighted standard deviation)
    V_X = 4              #: [m/s] longitudinal speed used by the filters
    MU_FL = 5            #: [-] μ̂_max per wheel
    MU_FR = 6
    MU_RL = 7
    MU_RR = 8
    MU_CONF_FL = 9       #: [0..1] confidence in μ̂_max per wheel (0: not observable)
    MU_CONF_FR = 10
    MU_CONF_RL = 11
    MU_CONF_RR = 12
    MU_FRONT_USED = 13   #: [-] μ used by the sideslip filter's front tyre saturation
    MU_REAR_USED = 14    #: [-] μ used by the sideslip filter's rear tyre saturation
    SIDESLIP_VALID = 15  #: 1 when β̂, v̂_y, r̂ can be trusted, else 0
    FRICTION_VALID = 16  #: bit i set when wheel i's μ̂ comes from a live update this cycle
    INPUT_VALID = 17     #: bit s set when input slot s is present and younger than its timeout
    MU_STATE_FL = 18     #: availability per wheel: 0 not observable, 1 lower bound only, 2 estimated
    MU_STATE_FR = 19
    MU_STATE_RL = 20
    MU_STATE_RR = 21
    MU_LOWER_FL = 22     #: [-] lower bound μ_max ≥ this per wheel, from the measured |F_x|/F_z
                         #: (meaningful when MU_STATE ≥ 1)
    MU_LOWER_FR = 23
    MU_LOWER_RL = 24
    MU_LOWER_RR = 25
    MU_LOWER_AXLE_FRONT = 26  #: [-] lower bound on the front axle's higher μ_max, max(μ_FL, μ_FR) ≥ this,
                              #: from the axle's combined F_x and F_y (``filters.axle_bound``; both wheels
                              #: on a uniform road, never the low wheel of a μ-split)
    MU_LOWER_AXLE_REAR = 27   #: [-] the same for the rear axle, max(μ_RL, μ_RR) ≥ this
    FIXED_MU_USED = 28   #: 1 when the sideslip filter's grip of some wheel or axle is ``sideslip.fixed_mu``
                         #: (no confident friction estimate behind it), else 0


N_OUT = len(Out)
MU_CONF = np.array([Out.MU_CONF_FL + i for i in range(4)], dtype=np.int64)
MU_STATE = np.array([Out.MU_STATE_FL + i for i in range(4)], dtype=np.int64)
MU_LOWER = np.array([Out.MU_LOWER_FL + i for i in range(4)], dtype=np.int64)
MU_LOWER_AXLE = np.array([Out.MU_LOWER_AXLE_FRONT, Out.MU_LOWER_AXLE_REAR], dtype=np.int64)
COLUMNS = tuple(o.name.lower() for o in Out)


def new_outputs() -> np.ndarray:
    """Preallocated output vector, NaN estimates and cleared validity."""
    out = np.full(N_OUT, np.nan)
    out[[Out.SIDESLIP_VALID, Out.FRICTION_VALID, Out.INPUT_VALID]] = 0.0
    out[MU_STATE] = 0.0
    out[MU_LOWER] = 0.0
    out[MU_LOWER_AXLE] = 0.0
    out[Out.FIXED_MU_USED] = 0.0
    return out
