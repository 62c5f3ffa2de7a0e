"""Simulator-only vehicle and actuator parameters that ``VehicleConfig`` does not hold.

Every default says where it comes from; none of these reach the filters.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class ChassisOptions:
    """Roll, load-transfer and actuator parameters of the simulated car."""

    #: Roll inertia of the body about the roll axis [kg·m²]. Not in the thesis: a mid-size SUV
    #: has I_xx ≈ 700 kg·m² about its CG; plus m(h − d)² = 366 kg·m² for the Evoque's axis.
    roll_inertia_kg_m2: float = 1070.0
    #: Damping ratio of the roll mode [-]; passenger-car dampers give 0.3–0.6 (Gillespie,
    #: Fundamentals of Vehicle Dynamics, §7). Split front/rear like the roll stiffness.
    roll_damping_ratio: float = 0.5
    #: Time constant of the inertial load transfer [s]; stands in for the pitch and heave modes
    #: (≈ 1.3 Hz body modes) so the loads lag the accelerations instead of an algebraic loop.
    load_transfer_lag_s: float = 0.03
    #: Pitch mode (``vehicle``: body pitch about a ground-level axis, stiffness
    #: ``VehicleConfig.pitch_stiffness_n_m_rad``) and the IMU tilted with it. Off by default: it
    #: changes every accuracy table, and switching it on is the lead's call (issue #8, item 5).
    pitch_mode: bool = False
    #: Pitch inertia of the body about its transverse axis [kg·m²]. Not in the thesis: a
    #: dynamic index k_y²/(a1·a2) ≈ 1, typical of passenger cars (Gillespie, Fundamentals of
    #: Vehicle Dynamics, §5), gives m·a1·a2 = 2290 · 1.365 · 1.300 = 4064 kg·m².
    pitch_inertia_kg_m2: float = 4064.0
    #: Damping ratio of the pitch mode [-], as the roll mode's (Gillespie §7: 0.3–0.6).
    pitch_damping_ratio: float = 0.5
    #: Exponent p of the tyre's road friction scaling (``tyre``): F(κ; μ) = μ·F_ref(κ/μ^p), so
    #: the peak slip is ∝ μ^p and the slip stiffness ∝ μ^(1−p). 0 (default): D alone scales with
    #: μ, the peak slip is the dry one on every road. ``tyre.BURCKHARDT_MU_SLIP_EXPONENT`` = 0.53 is the
    #: least-squares slope of log peak slip on log peak μ over Burckhardt's dry asphalt, wet
    #: asphalt, snow and ice curves (Burckhardt 1993; fit in the ``tyre`` docstring), i.e. closer
    #: to measured tyres; the default stays 0 because the filters' tables and acceptance tests
    #: are built on that tyre. What 0.53 changes is measured by ``bench accuracy``'s tyre
    #: sensitivity (README, *Sensitivity: the tyre's μ scaling*).
    tyre_mu_slip_exponent: float = 0.0
    #: Driven axles: "fwd" (the friction paper's car is front-wheel driven), "rwd", or "awd"
    #: (50/50); torque split equally left/right (open differential).
    drivetrain: Literal["fwd", "rwd", "awd"] = "fwd"
    #: Share of brake torque on the front axle. Ideal braking at 0.8 g on the Evoque needs
    #: (a2 + h·z)/l = 0.65 front.
    brake_front_share: float = 0.65
    #: Rate of brake torque build-up and release at one wheel without ABS [N·m/s]: a full stop
    #: torque of ~3 kN·m in ~0.15 s, typical of a hydraulic booster.
    brake_rate_n_m_s: float = 20000.0
    #: ABS logic (``actuators``): "slip_window" (default) releases below ``abs_slip_release``
    #: and re-applies above ``abs_slip_reapply`` (hysteresis, both negative; the longitudinal
    #: magic formula peaks near κ = −0.14 at p = 0). "wheel_decel" releases when the wheel
    #: decelerates faster than the car by more than ``abs_wheel_decel_m_s2`` (it has passed its
    #: force peak, wherever that lies on this road), ``abs_slip_release`` as a backstop, and
    #: re-applies once the slip has recovered to ``abs_reapply_slip_fraction`` of the slip at
    #: release: the logic for a tyre whose peak slip moves with μ (p > 0). Below the peak the
    #: wheel's excess deceleration is v·dκ/dt ≲ 5 m/s² at the full brake rate (C_κ ≈ B·C·F_z);
    #: past it the torque surplus decelerates the wheel by tens to hundreds of m/s². The
    #: fraction 0.375 is the fixed pair −0.06 / −0.16.
    abs_enabled: bool = True
    abs_mode: Literal["slip_window", "wheel_decel"] = "slip_window"
    abs_slip_release: float = -0.16
    abs_slip_reapply: float = -0.06
    abs_wheel_decel_m_s2: float = 20.0
    abs_reapply_slip_fraction: float = 0.375
    #: ABS pressure dump and re-apply rates [N·m/s]: dump fast, re-apply slower (ABS valve logic).
    abs_release_rate_n_m_s: float = 40000.0
    abs_apply_rate_n_m_s: float = 8000.0
    #: Below this speed the ABS stays out (the reference speed is too uncertain) [m/s].
    abs_min_speed_m_s: float = 1.0
    #: Traction control: cut engine torque while a driven wheel's slip exceeds the first value,
    #: restore it below the second (the longitudinal magic formula peaks near κ = 0.14).
    tcs_enabled: bool = True
    tcs_slip_cut: float = 0.12
    tcs_slip_restore: float = 0.06
    #: Torque factor cut and restore rates [1/s]: an engine-intervention TCS acts within ~0.2 s.
    tcs_cut_rate_1_s: float = 5.0
    tcs_restore_rate_1_s: float = 1.5
    #: Engine: maximum total wheel torque in first gear [N·m] and power at the wheels [W]
    #: (a 2.0 l petrol Evoque: 177 kW at the crank, ≈ 150 kW at the wheels).
    max_drive_torque_n_m: float = 3400.0
    max_power_w: float = 150000.0
    #: Lag of the drive torque behind the demand [s] (throttle and turbo response).
    drive_lag_s: float = 0.08


#: Front-axle share of drive torque for each ``drivetrain``.
DRIVE_FRONT_SHARE = {"fwd": 1.0, "rwd": 0.0, "awd": 0.5}
