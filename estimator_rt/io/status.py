"""Health of the loop as sent in EST_Status and EST_Health: the status vector and input groups.

The loop owns one preallocated status vector (``new_status``) and updates it in place; the
output encoder reads it. EST_Status carries the first five entries, EST_Health (a second 8-byte
frame in the same cycle, because EST_Status has no free bit on classic CAN) the rest. The groups
follow the comment of EST_Status.InputsValid in dbc/estimator_rt.dbc: bit0 IMU, bit1 steering
wheel angle, bit2 rear wheel angle, bit3 wheel speeds, bit4 brake torques, bit5 drive torques,
bit6 reference speed, bit7 bus healthy.
"""

from enum import IntEnum

import numpy as np

from ..slots import BRAKE_TORQUE, DRIVE_TORQUE, WHEEL_SPEED, Slot
from ._codec_kernels import _inputs_valid_groups


class Status(IntEnum):
    CYCLE_COUNTER = 0     #: [-] cycles since start (sent modulo 2^16)
    MISSED_DEADLINES = 1  #: [-] ticks that overran their deadline since start (sent saturated)
    CPU_TIME_MAX_S = 2    #: [s] longest cycle compute time over ``loop.stats_window_s``
    CPU_TIME_P99_S = 3    #: [s] 99th percentile of the cycle compute time over that window
    BUS_HEALTHY = 4       #: 1 when the bus is open and error-free, else 0
    BUS_FAULT = 5         #: io.bus.BusFault code of the newest bus fault while it is held, else 0
    STALE_INPUTS = 6      #: bit s set when mapped input slot s is invalid (``Out.INPUT_VALID``)
    BUS_ERRORS = 7        #: [-] bus errors since start (sent saturated)
    FILTER_REINITS = 8    #: [-] filter re-initialisations since start, all filters (sent saturated)
    LATENESS_MAX_S = 9    #: [s] largest tick lateness over the status window


N_STATUS = len(Status)

#: Input slots of each InputsValid group, in bit order (the bus-healthy bit follows them).
INPUT_GROUPS: tuple[tuple[Slot, ...], ...] = (
    (Slot.YAW_RATE, Slot.ACCEL_X, Slot.ACCEL_Y),
    (Slot.STEERING_WHEEL_ANGLE,),
    (Slot.REAR_WHEEL_ANGLE,),
    tuple(Slot(int(s)) for s in WHEEL_SPEED),
    tuple(Slot(int(s)) for s in BRAKE_TORQUE),
    tuple(Slot(int(s)) for s in DRIVE_TORQUE),
    (Slot.REFERENCE_SPEED,),
)

#: Bit mask over Out.INPUT_VALID (bit s = slot s) of each group, int64 for the kernels.
GROUP_MASKS = np.array([sum(1 << int(s) for s in g) for g in INPUT_GROUPS], dtype=np.int64)


def new_status() -> np.ndarray:
    """Preallocated status vector, all zero (bus not yet healthy)."""
    return np.zeros(N_STATUS)


def inputs_valid_groups(input_valid_mask: int, bus_healthy: bool) -> int:
    """EST_Status.InputsValid from the Out.INPUT_VALID bit mask.

    Parameters
    ----------
    input_valid_mask : int
        Bit s set when input slot s is valid (``Out.INPUT_VALID``: present, younger than its
        timeout, and passing the range, step and frozen-sensor checks).
    bus_healthy : bool
        Sets the last bit (bit 7).

    Returns
    -------
    int
        Bit g set when every slot of ``INPUT_GROUPS[g]`` is valid; a group with one invalid or
        unmapped slot reads 0.
    """
    return int(_inputs_valid_groups(int(input_valid_mask), GROUP_MASKS, bool(bus_healthy)))
