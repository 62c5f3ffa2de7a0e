"""Configuration: YAML files → frozen dataclasses, validated once at start-up.

A config file may name any subset of the sections below; what it leaves out takes the
dataclass default, and ``config/default.yaml`` spells every default out (a test keeps the two
equal). Relative paths (``vehicle``, ``dbc``) are resolved against the directory of the file
that names them. Every problem is one ``ConfigError`` naming the file and the dotted key.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from .errors import ConfigError
from .slots import SLOT_KEYS

G = 9.80665  # [m/s²] standard gravity
#: Largest filter seed: the generators keep 64 bits of it (``filters.rng.new_state``), so a larger
#: seed would silently give the stream of a smaller one.
SEED_MAX = 2**64 - 1


def _range(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False) -> dict:
    return {"lo": lo, "hi": hi, "lo_open": lo_open}


def _positive() -> dict:
    return _range(0.0, None, lo_open=True)


@dataclass(frozen=True)
class PacejkaLateral:
    """Pacejka magic formula for lateral force, sideslip-kalman-thesis §7.2 eq. (48).

    F_y = D sin(C atan(B α − E (B α − atan(B α)))), D = (a1·F_z + a2)·F_z.
    """

    B: float = field(default=9.81376, metadata=_positive())
    C: float = field(default=1.57817, metadata=_positive())
    a1: float = field(default=-0.0000197392, metadata=_range(-1e-3, 1e-3))  #: [1/N]
    a2: float = field(default=1.09568, metadata=_positive())  #: [-] peak friction at zero load
    E: float = field(default=0.0, metadata=_range(-10.0, 1.0))
    #: [-] The fitted tyre's μ scaling: on a road of friction μ the curve is μ·F_y0(α/μ^p)
    #: (``models.tyre_peaked``), peak slip ∝ μ^p, cornering stiffness ∝ μ^(1−p). 0 (default):
    #: D ∝ μ at fixed B, as the simulator's default tyre (``sim.options``). 0.53: Burckhardt's
    #: dry/wet/snow/ice μ-slip curves (``sim.tyre``), the tyre sensitivity of ``bench accuracy``.
    mu_slip_exponent: float = field(default=0.0, metadata=_range(0.0, 1.0))


@dataclass(frozen=True)
class PacejkaLongitudinal:
    """Pacejka magic formula for longitudinal force, F_x = μ·F_z·sin(C atan(B κ − E(B κ − atan B κ))).

    The thesis gives no longitudinal coefficients; the defaults are Pacejka's typical dry-asphalt
    passenger-car values (Pacejka, Tire and Vehicle Dynamics, 3rd ed., Table 4.2 shape) used only by
    the simulator.
    """

    B: float = field(default=11.0, metadata=_positive())
    C: float = field(default=1.65, metadata=_positive())
    E: float = field(default=0.3, metadata=_range(-10.0, 1.0))


@dataclass(frozen=True)
class VehicleConfig:
    """Vehicle parameters. Defaults: Range Rover Evoque, sideslip-kalman-thesis Table 1."""

    name: str = "Range Rover Evoque"
    mass_kg: float = field(default=2290.0, metadata=_positive())
    a1_m: float = field(default=1.365, metadata=_positive())  #: CG to front axle
    wheelbase_m: float = field(default=2.665, metadata=_positive())
    track_front_m: float = field(default=1.616, metadata=_positive())
    track_rear_m: float = field(default=1.616, metadata=_positive())
    cg_height_m: float = field(default=0.55, metadata=_positive())
    roll_axis_height_m: float = field(default=0.15, metadata=_range(0.0, None))
    roll_stiffness_front_n_m_rad: float = field(default=102600.0, metadata=_positive())
    roll_stiffness_rear_n_m_rad: float = field(default=87400.0, metadata=_positive())
    yaw_inertia_kg_m2: float = field(default=2761.0, metadata=_positive())
    #: Pitch stiffness of the suspension about a ground-level transverse axis [N·m/rad]. Not in
    #: the thesis: Σ k_i x_i² of wheel rates k_i = (F_z,i/g)(2π f_i)² for ride frequencies of
    #: 1.2 Hz front and 1.4 Hz rear, typical of passenger cars with the rear above the front
    #: (Gillespie, Fundamentals of Vehicle Dynamics, §5); no anti-dive or anti-squat geometry.
    pitch_stiffness_n_m_rad: float = field(default=272000.0, metadata=_positive())
    steering_ratio: float = field(default=10.56, metadata=_positive())
    wheel_radius_m: float = field(default=0.364, metadata=_positive())
    #: Wheel + half-shaft + brake disc inertia; not in the thesis: a typical 19" SUV wheel.
    wheel_inertia_kg_m2: float = field(default=1.2, metadata=_positive())
    #: Rolling resistance coefficient f_r, M_R = f_r·F_z·r_s (friction-particle-filter §2.2).
    rolling_resistance: float = field(default=0.012, metadata=_range(0.0, 0.1))
    drag_coefficient: float = field(default=0.36, metadata=_range(0.0, 2.0))
    frontal_area_m2: float = field(default=2.69, metadata=_positive())
    air_density_kg_m3: float = field(default=1.225, metadata=_positive())
    pacejka_lateral: PacejkaLateral = field(default_factory=PacejkaLateral)
    pacejka_longitudinal: PacejkaLongitudinal = field(default_factory=PacejkaLongitudinal)

    @property
    def a2_m(self) -> float:
        """CG to rear axle [m]."""
        return self.wheelbase_m - self.a1_m

    @property
    def static_axle_load_n(self) -> tuple[float, float]:
        """Static axle loads (F_z1,0, F_z2,0) [N], sideslip-particle-filter-4ws §2."""
        w = self.mass_kg * G / self.wheelbase_m
        return w * self.a2_m, w * self.a1_m

    @property
    def roll_gradient_rad_per_m_s2(self) -> float:
        """Steady-state roll angle per unit lateral acceleration [rad/(m/s²)].

        φ = m (h − d) a_y / (K_φ − m g (h − d)), the rigid-body roll equilibrium about the roll
        axis with the thesis' h, d and K_φ = K_φ1 + K_φ2 (Table 1).
        """
        arm = self.cg_height_m - self.roll_axis_height_m
        k = self.roll_stiffness_front_n_m_rad + self.roll_stiffness_rear_n_m_rad
        return self.mass_kg * arm / (k - self.mass_kg * G * arm)

    @property
    def pitch_gradient_rad_per_m_s2(self) -> float:
        """Steady-state pitch angle per unit *measured* longitudinal acceleration [rad/(m/s²)].

        The pitch equilibrium about a ground-level axis, K_θ θ = −m h (a_x cos θ − g sin θ), has
        the accelerometer's own reading a_x,m = a_x cos θ − g sin θ on its right-hand side, so
        θ = −(m h / K_θ) a_x,m exactly (nose down, θ > 0, while braking); this returns m h / K_θ.
        """
        return self.mass_kg * self.cg_height_m / self.pitch_stiffness_n_m_rad


@dataclass(frozen=True)
class SignalConfig:
    """Where one input slot comes from on the bus, and how to make it SI.

    value_SI = sign · (factor · physical + offset), physical as cantools decodes it from the DBC;
    sign is −1 when ``invert`` (right-positive sensors) and also −1 when ``sign_signal`` (VW-style
    magnitude + sign bit) decodes to ``sign_negative_value``.
    """

    message: str
    signal: str
    factor: float = 1.0
    offset: float = 0.0
    invert: bool = False
    sign_signal: str | None = None
    sign_negative_value: int = 1
    timeout_s: float = field(default=0.1, metadata=_positive())
    #: File name of the DBC holding ``message`` when several DBCs define the same name.
    dbc: str | None = None
    #: Decode a physical value outside the DBC signal's [min|max] as NaN (received but not
    #: usable). On by default; off for a DBC whose ranges are known to be wrong.
    range_check: bool = True


@dataclass(frozen=True)
class MessageCheckConfig:
    """End-to-end checks of one input message (opendbc-style): a frame failing one is dropped.

    ``checksum`` is computed over every payload byte but the one holding ``checksum_signal``
    (an 8-bit, byte-aligned field), in payload order: ``crc8_j1850`` is CRC-8/SAE-J1850
    (estimator_rt.io.e2e), ``xor`` the XOR of those bytes. With ``counter_signal`` set, a frame
    repeating the previous frame's counter is dropped (a stuck or replayed sender); a counter that
    skips values is accepted and counted (frames get lost on a real bus). A frame arriving sooner
    than ``min_interval_s`` after the previous accepted one is counted as early (0: off); both
    counts are in the loop's summary line.
    """

    checksum: Literal["none", "crc8_j1850", "xor"] = "none"
    checksum_signal: str | None = None
    counter_signal: str | None = None
    min_interval_s: float = field(default=0.0, metadata=_range(0.0))


@dataclass(frozen=True)
class BusConfig:
    """The CAN bus: any python-can interface (``socketcan`` in the car, ``virtual`` in tests)."""

    interface: str = "virtual"
    channel: str = "vcan0"
    #: Passed to interfaces that set it themselves; SocketCAN takes it from ``ip link``.
    bitrate: int = field(default=500000, metadata=_positive())
    #: Open the bus for CAN FD; required when a mapped or output message is longer than 8 bytes.
    fd: bool = False
    #: Reopen back-off after a bus failure: first wait, doubled per failed attempt up to the last.
    retry_initial_s: float = field(default=0.1, metadata=_positive())
    retry_max_s: float = field(default=5.0, metadata=_positive())
    #: A bus fault stays reported (EST_Health.BusFault, bus-healthy bit cleared) this long after
    #: its newest occurrence, so that several 100 ms status frames carry it.
    fault_hold_s: float = field(default=1.0, metadata=_range(0.0, None))


@dataclass(frozen=True)
class LoopConfig:
    period_s: float = field(default=0.004, metadata=_range(0.0005, 1.0))
    #: Window of the max / p99 CPU time and the max lateness in EST_Status and EST_Health.
    stats_window_s: float = field(default=1.0, metadata=_positive())
    #: Period of the one-line log summary (cycles, misses, CPU p99) and of the systemd STATUS=.
    summary_period_s: float = field(default=10.0, metadata=_positive())


@dataclass(frozen=True)
class RealtimeConfig:
    """Real-time setup of ``run``, each step best effort: a refused step is a warning."""

    #: SCHED_FIFO priority of the loop thread, 1..99; 0 keeps the default scheduler.
    priority: int = field(default=40, metadata=_range(0, 99))
    #: CPUs the process may run on; empty keeps the inherited affinity.
    cpus: tuple[int, ...] = ()
    #: mlockall(MCL_CURRENT | MCL_FUTURE) after warm-up, so no page fault stalls a cycle.
    lock_memory: bool = True
    #: prctl(PR_SET_TIMERSLACK) [ns]: how late the kernel may wake a receive timeout (Linux
    #: default 50 µs; SCHED_FIFO threads get none anyway); 0 keeps the default.
    timer_slack_ns: int = field(default=1000, metadata=_range(0, 1_000_000_000))
    #: After warm-up: gc.freeze() the start-up objects and gc.disable(); collect only in slack
    #: time, every gc_interval_s (0: never collect).
    gc_freeze: bool = True
    gc_interval_s: float = field(default=1.0, metadata=_range(0.0, None))
    #: numba cache directory (NUMBA_CACHE_DIR) for a read-only installation, relative to the
    #: config file; null keeps numba's choice (the environment's NUMBA_CACHE_DIR, else
    #: __pycache__ beside the sources).
    numba_cache_dir: str | None = None


@dataclass(frozen=True)
class BaselineConfig:
    """Tuning of the literature's sideslip estimators (issue 7), used when ``estimator`` names one.

    Defaults are the documents' own values: sideslip-kalman-thesis §6.2 (kinematic KF), §7.1.2
    and §7.2.2 (EKF R, Q, P0 and C_α) and sideslip-washout-ukf-lab Task 1.c (T = 3 s), Task 1.f
    (adaptive T: bounds from the T range of Task 1.c) and Task 2.c (UKF R and Q). Q is per step
    as in the documents, whose loggers ran at other rates than the 4 ms loop.
    """

    #: "u": §6.2, one measurement (yaw-corrected mean wheel speed); "u_vint": §6.2.3, plus the
    #: direct integral of the lateral acceleration as a measurement of v.
    kinematic_measurements: Literal["u", "u_vint"] = "u"
    kinematic_r_u: float = field(default=0.0170, metadata=_positive())  #: σ_u² [(m/s)²], §6.2
    kinematic_r_vint: float = field(default=2.99e-4, metadata=_positive())  #: σ_acc² [(m/s)²], §6.2
    kinematic_q: float = field(default=2.9929e-4, metadata=_positive())  #: σ_Q² per state, §6.2
    #: Cornering stiffness of each tyre of the linear two-track EKF [N/rad], §7.1.
    ekf_linear_cornering_stiffness_n_rad: float = field(default=70000.0, metadata=_positive())
    #: diag R over (u_mean, r), diag Q and diag P0 over (u, v, r): §7.1.2 (linear), §7.2.2 (Pacejka).
    ekf_linear_r: tuple[float, ...] = (0.172, 0.0172)
    ekf_linear_q: tuple[float, ...] = (2.99e-2, 2.99e-2, 3.0462e-1)
    ekf_linear_p0: tuple[float, ...] = (2.99e-4, 2.99e-2, 3.0462e-1)
    ekf_pacejka_r: tuple[float, ...] = (0.0172, 0.0172)
    ekf_pacejka_q: tuple[float, ...] = (2.99e-3, 2.99e-3, 3.0462e-1)
    ekf_pacejka_p0: tuple[float, ...] = (2.99e-5, 2.99e-5, 3.000507)
    #: diag R over (v_x, a_y, r) and diag Q over (v_x, v_y, r), Task 2.c; P0 = Q (Task 2.a's
    #: P0 = 0 has no Cholesky factor).
    ukf_r: tuple[float, ...] = (47.4, 12.3, 0.0243)
    ukf_q: tuple[float, ...] = (0.1, 0.0075, 0.1)
    #: Sigma-point parameters: Task 2.c kept the toolbox defaults α = 1, β = 0, κ = 3 − n. Below
    #: α = 1e-4, n + λ = α²(n + κ) rounds to 0 next to n and the weights divide by it.
    ukf_alpha: float = field(default=1.0, metadata=_range(1e-4, None))
    ukf_beta: float = field(default=0.0, metadata=_range(0.0, None))
    ukf_kappa: float = field(default=0.0, metadata=_range(0.0, None))
    #: Washout time constant T [s] (Task 1.c) and the adaptive T of Task 1.f: T rises linearly
    #: with the smoothed |da_y/dt| from t_min at 0 to t_max at washout_jerk_full_m_s3.
    washout_time_constant_s: float = field(default=3.0, metadata=_positive())
    washout_adaptive: bool = False
    washout_t_min_s: float = field(default=1.0, metadata=_positive())
    washout_t_max_s: float = field(default=5.0, metadata=_positive())
    washout_jerk_full_m_s3: float = field(default=10.0, metadata=_positive())


@dataclass(frozen=True)
class SideslipConfig:
    """Sideslip particle filter, sideslip-particle-filter-4ws §3."""

    particles: int = field(default=10, metadata=_range(1, 1_000_000))
    resampling: Literal["paper", "systematic"] = "paper"
    seed: int = field(default=1, metadata=_range(0, SEED_MAX))
    #: Process noise std per step of v_y [m/s] and r [rad/s] (n_x in eq. 4a).
    process_noise_v_y_m_s: float = field(default=0.02, metadata=_range(0.0, None))
    process_noise_r_rad_s: float = field(default=0.002, metadata=_range(0.0, None))
    #: Diagonal of W_e in eq. (5): weights on the a_y* [(m/s²)⁻²] and r [(rad/s)⁻²] errors.
    weight_a_y: float = field(default=1.0, metadata=_range(0.0, None))
    weight_r: float = field(default=500.0, metadata=_range(0.0, None))
    #: Spread of the paper's resampling "around the recent best estimate" (step 7).
    resample_spread_v_y_m_s: float = field(default=0.02, metadata=_range(0.0, None))
    resample_spread_r_rad_s: float = field(default=0.002, metadata=_range(0.0, None))
    #: Cut-off of the causal first-order low-pass on a_x, a_y and r (replaces the paper's
    #: non-causal phase-lag-free prefilters); 0 disables it.
    prefilter_cutoff_hz: float = field(default=10.0, metadata=_range(0.0, None))
    #: "friction": tyre saturation uses μ̂ per axle from the friction filter; "fixed": fixed_mu.
    mu_source: Literal["friction", "fixed"] = "friction"
    fixed_mu: float = field(default=1.0, metadata=_range(0.05, 2.0))
    #: Below this speed β is undefined and the output is flagged invalid.
    min_speed_m_s: float = field(default=2.0, metadata=_range(0.0, None))
    #: The steering-angle message's cycle [s] (the reference DBC's SteeringAngle, 10 ms): the
    #: least time two of its samples are taken to span in the step test (``conditioning._step_check``).
    steering_period_s: float = field(default=0.01, metadata=_positive())
    #: The same for the rear-wheel angle's message (the reference DBC's RearSteer, 20 ms).
    rear_steer_period_s: float = field(default=0.02, metadata=_positive())
    #: Spread of the initial particles around (v = 0, r = r_meas), step 1 of §3.
    initial_spread_v_y_m_s: float = field(default=0.1, metadata=_range(0.0, None))
    initial_spread_r_rad_s: float = field(default=0.01, metadata=_range(0.0, None))
    #: A wheel's μ̂ feeds the tyre saturation only at or above this friction confidence.
    friction_confidence_min: float = field(default=0.5, metadata=_range(0.0, 1.0))
    #: "reference": the ESC reference speed is u whenever it is mapped and valid, the wheel
    #: speeds are the fallback; "wheels": u always comes from the wheel speeds.
    speed_source: Literal["reference", "wheels"] = "wheels"
    #: "static": eq. (3) as the paper writes it, each axle at its static load F_zi,0;
    #: "measured": stiffness and saturation scale with the axle load from the measured a_x
    #: (longitudinal load transfer, sideslip-kalman-thesis §7.2), which braking shifts forwards.
    axle_load: Literal["static", "measured"] = "measured"
    #: Correct the measured a_x for the steady-state pitch angle, θ = −(m h / K_θ) a_x,m
    #: (``models.pitch``), before it feeds the wheel loads and the speed integration.
    pitch_correction: bool = False
    #: Roll (and, with ``pitch_correction``, pitch) angle behind the a_y* of eq. (6) and the a_x*:
    #: "gradient", the steady state (the paper's); "dynamic", the second-order body modes driven
    #: by the measured accelerations (``models.roll``), with the frequencies and damping below.
    attitude_model: Literal["gradient", "dynamic"] = "gradient"
    #: Undamped natural frequency √(K/I) [Hz] and damping ratio of the roll and pitch modes. Not in
    #: the thesis: K_φ of Table 1 over I_φ = 1070 kg·m² (a mid-size SUV's I_xx ≈ 700 plus
    #: m(h − d)²), ζ = 0.5 net of the pendulum term (Gillespie §7: 0.3–0.6); K_θ =
    #: ``VehicleConfig.pitch_stiffness_n_m_rad`` over I_θ = m·a1·a2 (dynamic index 1, Gillespie §5).
    roll_frequency_hz: float = field(default=2.12, metadata=_positive())
    roll_damping_ratio: float = field(default=0.49, metadata=_range(0.0, None))
    pitch_frequency_hz: float = field(default=1.30, metadata=_positive())
    pitch_damping_ratio: float = field(default=0.49, metadata=_range(0.0, None))
    #: Tyre of the filter's f and h: "paper" is eq. (3) (with ``axle_load``); "peaked" is the
    #: vehicle's lateral magic formula per wheel on the measured loads (thesis eqs. 48, 49),
    #: μ̂ as its peak and the friction ellipse on F_x (issue #8, ``models.tyre_peaked``).
    model: Literal["paper", "peaked"] = "peaked"
    #: With ``model: peaked``, the process noise and the paper resampling spread of r per step
    #: [rad/s] and W_ay [(m/s²)⁻²], in place of ``process_noise_r_rad_s``,
    #: ``resample_spread_r_rad_s`` and ``weight_a_y`` (which stay the paper model's). The peaked
    #: tyre's yaw moment near the limit is wrong by more than the paper tuning lets r follow.
    peaked_noise_r_rad_s: float = field(default=0.007, metadata=_range(0.0, None))
    peaked_weight_a_y: float = field(default=8.0, metadata=_range(0.0, None))
    #: With ``model: peaked``, the μ of each axle is at least this margin times the least μ with
    #: which the filter's tyre carries the axle forces the measured a_y* and F_x demand
    #: (``models.mu_floor``); 0 disables the floor. An invalid a_y gives no floor.
    mu_floor_margin: float = field(default=1.03, metadata=_range(0.0, 3.0))
    #: With ``model: peaked``, the yaw moment of unequal left / right wheel F_x
    #: (``single_track._track_yaw_moment``) is shrunk towards 0 by this much [N·m] before the
    #: filter and the μ floor use it: 3× its 113 N·m rms error on the handling suite, where the
    #: true moment stays below 150 N·m and the measured one is wheel-equilibrium noise.
    track_moment_deadband_n_m: float = field(default=340.0, metadata=_range(0.0, 1e5))
    #: With ``model: peaked``, a rear wheel that is not confident takes the confident μ̂ of the
    #: front wheel on its side unless its own lower bound μ_lo exceeds it by this margin; else a
    #: wheel that is not confident takes its confident axle neighbour's μ̂ unless its μ_lo or
    #: |F_x| / F_z exceeds that μ̂ by this margin: then it is on the higher-μ side of a μ-split and
    #: takes ``fixed_mu`` (``estimator._wheel_mu``).
    mu_split_margin: float = field(default=0.1, metadata=_range(0.0, 3.0))
    #: Which sideslip estimator runs: this particle filter, or one of the literature's
    #: (issue 7; ``sideslip_estimators.ESTIMATORS``), tuned by ``baselines``.
    estimator: Literal["particle_filter", "kinematic_kf", "ekf_linear", "ekf_pacejka", "ukf", "washout",
                       "linear_bicycle"] = "particle_filter"
    baselines: BaselineConfig = field(default_factory=BaselineConfig)


@dataclass(frozen=True)
class FrictionConfig:
    """μ_max particle filter per wheel, friction-particle-filter §2."""

    particles: int = field(default=50, metadata=_range(1, 1_000_000))
    strategy: Literal["fixed", "sampled"] = "sampled"
    seed: int = field(default=2, metadata=_range(0, SEED_MAX))
    mu_min: float = field(default=0.1, metadata=_range(0.0, 5.0))
    mu_max: float = field(default=1.2, metadata=_range(0.0, 5.0, lo_open=True))
    #: Std of the F_x "measurement" from the wheel equilibrium, eq. (4) [N].
    force_noise_n: float = field(default=400.0, metadata=_positive())
    #: Observability gate: least |longitudinal slip| [-] and least excitation E (in units of
    #: force_noise_n) at which a wheel is updated; see filters/friction_pf.py.
    slip_min: float = field(default=0.01, metadata=_range(0.0, 1.0))
    #: Error of the measured slip [-] the gate allows for: E is evaluated at |κ| − this.
    slip_uncertainty: float = field(default=0.02, metadata=_range(0.0, 1.0))
    #: Speed error [m/s] behind it: below speed_uncertainty_m_s / slip_uncertainty the gate
    #: allows for a slip error of speed_uncertainty_m_s / v instead.
    speed_uncertainty_m_s: float = field(default=0.12, metadata=_range(0.0, None))
    excitation_min: float = field(default=2.0, metadata=_range(0.0, None))
    #: Once open, the gate stays open while E ≥ this (hysteresis): E sits near excitation_min
    #: through a traction-controlled phase, and a gate that re-decides on every sample updates
    #: only on samples whose noise made the slip look larger and the force smaller.
    excitation_hold: float = field(default=1.0, metadata=_range(0.0, None))
    #: Combined-slip condition of the gate: no update where the wheel's axle carries more lateral
    #: force than this, as g |F_y,axle| / F_z,axle [m/s²] (|a_y| in steady cornering), where the
    #: pure-longitudinal tyre model would read μ low (filters/friction_pf.py, issue #9).
    lateral_accel_max_m_s2: float = field(default=1.0, metadata=_range(0.0, None))
    #: Confidence from which μ̂ is claimed as the value (availability state 2, "estimated").
    claim_confidence: float = field(default=0.5, metadata=_range(0.0, 1.0, lo_open=True))
    #: Lower bound μ ≥ (|F_x| − k·force_noise_n)/F_z: k [-], and the time constant [s] with which
    #: the held bound decays while the wheel is not excited.
    lower_bound_sigma: float = field(default=2.0, metadata=_range(0.0, None))
    lower_bound_decay_s: float = field(default=1.0, metadata=_positive())
    #: Time constants [s] of the confidence rising while excited and decaying while not.
    confidence_rise_s: float = field(default=0.2, metadata=_positive())
    confidence_decay_s: float = field(default=1.0, metadata=_positive())
    #: "sampled": std of the μ jitter per update, fraction of particles re-drawn uniformly per
    #: update, and the collapse test (best particle further than collapse_sigma·force_noise_n
    #: from z for collapse_steps updates in a row) that re-initialises the wheel.
    jitter: float = field(default=0.01, metadata=_range(0.0, 1.0))
    reinject_fraction: float = field(default=0.04, metadata=_range(0.0, 1.0))
    collapse_sigma: float = field(default=4.0, metadata=_positive())
    collapse_steps: int = field(default=3, metadata=_range(1, 1000))
    #: Below this speed longitudinal slip is undefined and no wheel is updated [m/s].
    min_speed_m_s: float = field(default=2.0, metadata=_range(0.0, None))
    #: Cut-off of the first-order low-pass on each wheel speed [Hz]; 0 disables it.
    wheel_speed_cutoff_hz: float = field(default=5.0, metadata=_range(0.0, None))
    #: Cut-off [Hz] of the low-pass on wheel speed and torques of the second F_x that the lower
    #: bound and the test of a held μ̂ against the force use (conditioning.py); 0 disables it.
    bound_force_cutoff_hz: float = field(default=10.0, metadata=_range(0.0, None))
    #: Stated IMU noise (1σ, white) behind the axle lower bound's σ (``filters.axle_bound``) and the
    #: step test of a_x, a_y and r (``conditioning._step_check``): sideslip-kalman-thesis §6.2,
    #: σ² = 2.99e-4 for a_y [m/s²] and r [rad/s], sampled every ``imu_period_s`` [s] (the
    #: reference DBC's IMU_Data cycle).
    lateral_accel_noise_m_s2: float = field(default=0.0173, metadata=_range(0.0, None))
    yaw_rate_noise_rad_s: float = field(default=0.0173, metadata=_range(0.0, None))
    imu_period_s: float = field(default=0.01, metadata=_positive())
    #: Test for stuck sensors: a_x, a_y and r for a run of identical samples that their stated noise
    #: makes a near impossibility (``conditioning._step_check``), a held hand-wheel angle against
    #: the yaw rate (``conditioning._held_steering_check``). Off for logs of perfect sensors
    #: (``simulate --no-noise``), which repeat their values.
    stuck_sensor_check: bool = True
    #: Stated wheel-speed noise (1σ per wheel, white) and the wheel-speed message's cycle [s],
    #: behind the plausibility test of each wheel-speed sample against its torques
    #: (``conditioning``, ``filters.friction_pf`` "Implausible forces"): sideslip-kalman-thesis
    #: §6.2, σ² = 0.017 (m/s)² on the mean of four wheels, so 4 × 0.017 on one (as the
    #: simulator); the reference DBC's WheelSpeeds cycle, 10 ms.
    wheel_speed_noise_m_s: float = field(default=0.26, metadata=_range(0.0, None))
    wheel_speed_period_s: float = field(default=0.01, metadata=_positive())
    #: Low-pass [Hz] of the ṙ that moves J_z ṙ / l between the axles in the axle lower bound's
    #: split of m a_y*; 0: the steady-state split (ṙ = 0).
    axle_bound_yaw_accel_cutoff_hz: float = field(default=5.0, metadata=_range(0.0, None))


@dataclass(frozen=True)
class OutputsConfig:
    sideslip_message: str = "EST_Sideslip"
    friction_message: str = "EST_Friction"
    #: Availability state and lower bound per wheel, every cycle beside ``friction_message``.
    friction_state_message: str = "EST_FrictionState"
    status_message: str = "EST_Status"
    #: Second status frame, sent with ``status_message`` (bus fault, stale inputs, counters).
    health_message: str = "EST_Health"
    status_period_s: float = field(default=0.1, metadata=_positive())


@dataclass(frozen=True)
class Config:
    """Everything one estimator-rt process needs, from one YAML file."""

    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    dbc: tuple[Path, ...] = ()
    signals: dict[str, SignalConfig] = field(default_factory=dict)
    #: Per input message name, its counter/checksum checks (none when left out).
    checks: dict[str, MessageCheckConfig] = field(default_factory=dict)
    bus: BusConfig = field(default_factory=BusConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    sideslip: SideslipConfig = field(default_factory=SideslipConfig)
    friction: FrictionConfig = field(default_factory=FrictionConfig)
    outputs: OutputsConfig = field(default_factory=OutputsConfig)
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)
    #: The file this config was read from (for messages); not a YAML key.
    source: Path | None = field(default=None, metadata={"internal": True})


# --------------------------------------------------------------------------- loading


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads YAML 1.2 numbers such as ``4e-3`` as floats.

    YAML 1.1 (PyYAML) wants a dot in the mantissa and would make ``period_s: 4e-3`` a string.
    """


_Loader.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9]+[eE][-+]?[0-9]+$"),
                              list("-+0123456789"))


def _check_unique_keys(node: yaml.Node, path: Path, prefix: str, seen: set[int]) -> None:
    # PyYAML keeps the last of two equal keys without a word; the first one may be the one meant.
    if id(node) in seen:  # an alias: checked where its anchor is, and may be recursive
        return
    seen.add(id(node))
    if isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _check_unique_keys(item, path, f"{prefix}[{i}]", seen)
    elif isinstance(node, yaml.MappingNode):
        lines: dict[str, int] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode) or key_node.tag == "tag:yaml.org,2002:merge":
                continue
            dotted = f"{prefix}.{key_node.value}" if prefix else str(key_node.value)
            line = key_node.start_mark.line + 1
            if key_node.value in lines:
                raise ConfigError(path, dotted, f"given twice, at lines {lines[key_node.value]} and {line}")
            lines[key_node.value] = line
            _check_unique_keys(value_node, path, dotted, seen)


def _read_yaml(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(path, "", f"cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(path, "", f"not UTF-8 text (byte {exc.start}): a config file is YAML in UTF-8"
                          ) from exc
    try:
        loader = _Loader(text)  # the reader refuses control characters here already
        try:
            node = loader.get_single_node()
            if node is not None:
                _check_unique_keys(node, path, "", set())
            data = loader.construct_document(node) if node is not None else None
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or getattr(exc, "reason", None)
        raise ConfigError(path, "", f"not valid YAML{where}" + (f": {problem}" if problem else "")) from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(path, "", f"expected a mapping at top level, got {type(data).__name__}")
    return data


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp).replace("typing.", ""))


def _check_range(value: float, meta: dict, file: Path, key: str) -> None:
    lo, hi = meta.get("lo"), meta.get("hi")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(file, key, f"must be finite, got {value}")
    if lo is not None and (value <= lo if meta.get("lo_open") else value < lo):
        raise ConfigError(file, key, f"must be {'>' if meta.get('lo_open') else '≥'} {lo}, got {value}")
    if hi is not None and value > hi:
        raise ConfigError(file, key, f"must be ≤ {hi}, got {value}")


def _convert(tp: Any, raw: Any, file: Path, key: str, base_dir: Path) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if raw is None:
            return None
        return _convert(args[0], raw, file, key, base_dir)
    if origin is Literal:
        choices = typing.get_args(tp)
        if raw not in choices:
            raise ConfigError(file, key, f"must be one of {', '.join(map(str, choices))}; got {raw!r}")
        return raw
    if origin is tuple:
        (item_tp, _ellipsis) = typing.get_args(tp)
        items = raw if isinstance(raw, list) else [raw]
        return tuple(_convert(item_tp, v, file, f"{key}[{i}]", base_dir) for i, v in enumerate(items))
    if origin is dict:
        _key_tp, val_tp = typing.get_args(tp)
        if not isinstance(raw, dict):
            raise ConfigError(file, key, f"expected a mapping, got {type(raw).__name__}")
        return {str(k): _convert(val_tp, v, file, f"{key}.{k}", base_dir) for k, v in raw.items()}
    if dataclasses.is_dataclass(tp):
        if not isinstance(raw, dict):
            raise ConfigError(file, key, f"expected a mapping, got {type(raw).__name__}")
        return _build(tp, raw, file, key, base_dir)
    if tp is Path:
        if not isinstance(raw, str):
            raise ConfigError(file, key, f"expected a file path, got {type(raw).__name__}")
        return _existing_file(base_dir, raw, file, key)
    if tp is bool:
        if not isinstance(raw, bool):
            raise ConfigError(file, key, f"expected true or false, got {raw!r}")
        return raw
    if tp is int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise ConfigError(file, key, f"expected an integer, got {raw!r}")
        return raw
    if tp is float:
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            raise ConfigError(file, key, f"expected a number, got {raw!r}")
        return float(raw)
    if tp is str:
        if not isinstance(raw, str):
            raise ConfigError(file, key, f"expected a string, got {raw!r}")
        return raw
    raise ConfigError(file, key, f"unsupported type {_type_name(tp)}")  # a programming error


def _build(cls: type, raw: dict, file: Path, prefix: str, base_dir: Path) -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}
    for k in raw:
        if k not in fields:
            dotted = f"{prefix}.{k}" if prefix else str(k)
            raise ConfigError(file, dotted, f"unknown key (known: {', '.join(fields)})")
    kwargs = {}
    for name, f in fields.items():
        dotted = f"{prefix}.{name}" if prefix else name
        if name not in raw:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(file, dotted, "missing (required)")
            continue
        value = _convert(hints[name], raw[name], file, dotted, base_dir)
        if isinstance(value, int | float) and not isinstance(value, bool):
            _check_range(value, f.metadata, file, dotted)
        kwargs[name] = value
    return cls(**kwargs)


def _existing_file(base_dir: Path, raw: str, file: Path, key: str) -> Path:
    path = (base_dir / raw).resolve()
    if not path.is_file():
        raise ConfigError(file, key, f"not a file: {path}" if path.exists() else f"no such file: {path}")
    return path


def _load_vehicle(raw: Any, file: Path) -> VehicleConfig:
    if isinstance(raw, str):
        vfile = _existing_file(file.parent, raw, file, "vehicle")
        vehicle, vfile, prefix = _build(VehicleConfig, _read_yaml(vfile), vfile, "", vfile.parent), vfile, ""
    elif isinstance(raw, dict):
        vehicle, vfile, prefix = _build(VehicleConfig, raw, file, "vehicle", file.parent), file, "vehicle."
    else:
        raise ConfigError(file, "vehicle", "expected a file path or a mapping of vehicle parameters")
    _check_vehicle(vehicle, vfile, prefix)
    return vehicle


def _check_vehicle(v: VehicleConfig, file: Path, prefix: str) -> None:
    """Parameters each in range that together describe no car: the models would divide by ≤ 0."""
    if v.a1_m >= v.wheelbase_m:
        raise ConfigError(file, f"{prefix}a1_m", f"must be below wheelbase_m ({v.wheelbase_m})")
    tipping = v.mass_kg * G * (v.cg_height_m - v.roll_axis_height_m)
    if v.roll_stiffness_front_n_m_rad + v.roll_stiffness_rear_n_m_rad <= tipping:
        raise ConfigError(file, f"{prefix}roll_stiffness_front_n_m_rad",
                          "plus roll_stiffness_rear_n_m_rad must exceed m·g·(cg_height_m − "
                          f"roll_axis_height_m) = {tipping:.0f} N·m/rad, else the body has no roll "
                          "equilibrium")
    pl = v.pacejka_lateral
    fz_max = max(v.static_axle_load_n)  # the heavier axle on one wheel: the most a tyre carries cornering
    if pl.a1 * fz_max + pl.a2 <= 0:
        raise ConfigError(file, f"{prefix}pacejka_lateral.a1",
                          f"with a2 = {pl.a2} gives a peak friction a1·F_z + a2 ≤ 0 at F_z = {fz_max:.0f} N "
                          "(the heavier axle's static load on one wheel)")


def load_config(path: str | Path) -> Config:
    """Read and validate one config file.

    Raises
    ------
    ConfigError
        Naming the file and the key, for an unknown key, a wrong type, an out-of-range value,
        a missing file, or an inconsistency between sections.
    """
    file = Path(path).resolve()
    raw = dict(_read_yaml(file))
    vehicle = _load_vehicle(raw.pop("vehicle"), file) if "vehicle" in raw else VehicleConfig()
    cfg = _build(Config, raw, file, "", file.parent)
    cfg = dataclasses.replace(cfg, vehicle=vehicle, source=file)
    cache = cfg.realtime.numba_cache_dir
    if cache == "":
        raise ConfigError(file, "realtime.numba_cache_dir", "must not be empty (null: numba's own cache)")
    if cache is not None:
        # Relative to the config file, as the vehicle and DBC paths: the service's cwd is /.
        cfg = dataclasses.replace(cfg, realtime=dataclasses.replace(
            cfg.realtime, numba_cache_dir=str(file.parent / Path(cache).expanduser())))
    _check_consistency(cfg, file)
    return cfg


def _check_consistency(cfg: Config, file: Path) -> None:
    for key, sig in cfg.signals.items():
        if key not in SLOT_KEYS:
            raise ConfigError(file, f"signals.{key}", f"unknown input slot (known: {', '.join(SLOT_KEYS)})")
        if sig.factor == 0:
            raise ConfigError(file, f"signals.{key}.factor",
                              "must not be 0: every value would read as the offset")
    if cfg.friction.mu_min >= cfg.friction.mu_max:
        raise ConfigError(file, "friction.mu_min", f"must be below friction.mu_max ({cfg.friction.mu_max})")
    if cfg.friction.excitation_hold > cfg.friction.excitation_min:
        raise ConfigError(file, "friction.excitation_hold",
                          f"must be at most friction.excitation_min ({cfg.friction.excitation_min})")
    for name, chk in cfg.checks.items():
        if (chk.checksum != "none") != (chk.checksum_signal is not None):
            raise ConfigError(file, f"checks.{name}.checksum_signal",
                              "needed exactly when checksum is not none")
    if cfg.signals and not cfg.dbc:
        raise ConfigError(file, "dbc", "a signal map needs at least one DBC file")
    if cfg.bus.retry_max_s < cfg.bus.retry_initial_s:
        raise ConfigError(file, "bus.retry_max_s",
                          f"must be at least bus.retry_initial_s ({cfg.bus.retry_initial_s})")
    if cfg.outputs.status_period_s < cfg.loop.period_s:
        raise ConfigError(file, "outputs.status_period_s",
                          f"must be at least loop.period_s ({cfg.loop.period_s})")
    if cfg.loop.stats_window_s < cfg.loop.period_s:
        raise ConfigError(file, "loop.stats_window_s",
                          f"must be at least loop.period_s ({cfg.loop.period_s})")
    if any(c < 0 for c in cfg.realtime.cpus):
        raise ConfigError(file, "realtime.cpus", f"CPU numbers must be ≥ 0, got {list(cfg.realtime.cpus)}")
    _check_baselines(cfg.sideslip.baselines, file)


def _check_baselines(b: BaselineConfig, file: Path) -> None:
    for name, n in (("ekf_linear_r", 2), ("ekf_linear_q", 3), ("ekf_linear_p0", 3), ("ekf_pacejka_r", 2),
                    ("ekf_pacejka_q", 3), ("ekf_pacejka_p0", 3), ("ukf_r", 3), ("ukf_q", 3)):
        v = getattr(b, name)
        if len(v) != n or not all(math.isfinite(x) and x > 0 for x in v):
            raise ConfigError(file, f"sideslip.baselines.{name}",
                              f"must be {n} positive numbers, got {list(v)}")
    if b.washout_t_min_s > b.washout_t_max_s:
        raise ConfigError(file, "sideslip.baselines.washout_t_min_s",
                          f"must be at most washout_t_max_s ({b.washout_t_max_s})")


def config_as_dict(obj: Any) -> Any:
    """Plain-YAML form of a config (paths as strings); used to compare with default.yaml."""
    if dataclasses.is_dataclass(obj):
        return {
            f.name: config_as_dict(getattr(obj, f.name))
            for f in dataclasses.fields(obj)
            if not f.metadata.get("internal")
        }
    if isinstance(obj, dict):
        return {k: config_as_dict(v) for k, v in obj.items()}
    if isinstance(obj, tuple):
        return [config_as_dict(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj
