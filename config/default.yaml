# estimator-rt default configuration: every key with its default value.
# A config file may name only what it changes; the rest takes these values, except dbc: and
# signals:, which describe the car's bus and must be named (copy these for the reference bus).
vehicle: vehicles/evoque.yaml
dbc:
  - ../dbc/estimator_rt.dbc

# Input slot -> DBC signal. value_SI = sign * (factor * physical + offset); physical is what
# cantools decodes from the DBC. sign is -1 with invert: true (right-positive sensors) and also
# -1 when sign_signal decodes to sign_negative_value (VW-style magnitude + sign bit).
# Keys left out of an entry take the SignalConfig defaults: factor 1.0, offset 0.0, invert false,
# sign_signal null, sign_negative_value 1, timeout_s 0.1, dbc null, and range_check true (a
# physical value outside the DBC signal's [min|max] decodes as NaN, because raw codes past the
# range, often all ones, commonly mark a fault; set false for a DBC whose ranges are wrong).
signals:
  yaw_rate: {message: IMU_Data, signal: YawRate, factor: 0.017453292519943295, timeout_s: 0.05}
  accel_x: {message: IMU_Data, signal: AccelX, timeout_s: 0.05}
  accel_y: {message: IMU_Data, signal: AccelY, timeout_s: 0.05}
  steering_wheel_angle: {message: SteeringAngle, signal: SteeringWheelAngle, factor: 0.017453292519943295, timeout_s: 0.05}
  rear_wheel_angle: {message: RearSteer, signal: RearWheelAngle, factor: 0.017453292519943295, timeout_s: 0.1}
  wheel_speed_fl: {message: WheelSpeeds, signal: WheelSpeedFL, factor: 0.2777777777777778, timeout_s: 0.05}
  wheel_speed_fr: {message: WheelSpeeds, signal: WheelSpeedFR, factor: 0.2777777777777778, timeout_s: 0.05}
  wheel_speed_rl: {message: WheelSpeeds, signal: WheelSpeedRL, factor: 0.2777777777777778, timeout_s: 0.05}
  wheel_speed_rr: {message: WheelSpeeds, signal: WheelSpeedRR, factor: 0.2777777777777778, timeout_s: 0.05}
  brake_torque_fl: {message: BrakeTorques, signal: BrakeTorqueFL, timeout_s: 0.1}
  brake_torque_fr: {message: BrakeTorques, signal: BrakeTorqueFR, timeout_s: 0.1}
  brake_torque_rl: {message: BrakeTorques, signal: BrakeTorqueRL, timeout_s: 0.1}
  brake_torque_rr: {message: BrakeTorques, signal: BrakeTorqueRR, timeout_s: 0.1}
  drive_torque_fl: {message: DriveTorques, signal: DriveTorqueFL, timeout_s: 0.1}
  drive_torque_fr: {message: DriveTorques, signal: DriveTorqueFR, timeout_s: 0.1}
  drive_torque_rl: {message: DriveTorques, signal: DriveTorqueRL, timeout_s: 0.1}
  drive_torque_rr: {message: DriveTorques, signal: DriveTorqueRR, timeout_s: 0.1}
  reference_speed: {message: VehicleSpeed, signal: ReferenceSpeed, factor: 0.2777777777777778, timeout_s: 0.1}

# Input message -> end-to-end checks (MessageCheckConfig; a message left out is not checked).
# checksum: none | crc8_j1850 | xor, over every byte but checksum_signal's (an 8-bit byte);
# a mismatch drops the frame. counter_signal: a repeat of the previous counter drops the frame,
# a skip is counted. min_interval_s: frames sooner than this are counted as early (0: off); the
# service's summary line reports both counts ("N counter skips, M early").
# Off by default: the reference bus seals every input with counter + CRC-8 (dbc/estimator_rt.dbc,
# io/e2e.py), but frames built by hand in tests are unsealed. For the reference bus use (min
# interval = half the DBC GenMsgCycleTime):
#   checks:
#     SteeringAngle: {checksum: crc8_j1850, checksum_signal: SAS_Checksum, counter_signal: SAS_Counter, min_interval_s: 0.005}
#     RearSteer: {checksum: crc8_j1850, checksum_signal: RWS_Checksum, counter_signal: RWS_Counter, min_interval_s: 0.01}
#     IMU_Data: {checksum: crc8_j1850, checksum_signal: IMU_Checksum, counter_signal: IMU_Counter, min_interval_s: 0.005}
#     WheelSpeeds: {checksum: crc8_j1850, checksum_signal: WS_Checksum, counter_signal: WS_Counter, min_interval_s: 0.005}
#     BrakeTorques: {checksum: crc8_j1850, checksum_signal: BT_Checksum, counter_signal: BT_Counter, min_interval_s: 0.01}
#     DriveTorques: {checksum: crc8_j1850, checksum_signal: DT_Checksum, counter_signal: DT_Counter, min_interval_s: 0.01}
#     VehicleSpeed: {checksum: crc8_j1850, checksum_signal: VS_Checksum, counter_signal: VS_Counter, min_interval_s: 0.01}
checks: {}

bus:
  interface: virtual               # socketcan in the car; virtual works in-process everywhere
  channel: vcan0
  bitrate: 500000                  # reference bus; SocketCAN takes it from `ip link` instead
  fd: false                        # the reference DBC has no frame longer than 8 bytes
  retry_initial_s: 0.1             # reopen 25 cycles after a failure ...
  retry_max_s: 5.0                 # ... doubling to 5 s: a missing can0 costs one try per 5 s
  fault_hold_s: 1.0                # a fault shows in about 10 status frames (100 ms period)

loop:
  period_s: 0.004
  stats_window_s: 1.0              # "over the last second" (issue 3: EST_Status CPU max and p99)
  summary_period_s: 10.0           # one log line per 10 s: 6 a minute in the journal

sideslip:
  particles: 10
  resampling: paper
  seed: 1
  process_noise_v_y_m_s: 0.02
  process_noise_r_rad_s: 0.002
  weight_a_y: 1.0                  # tuned on steering_pad_ramp over W_ay {1,2,4,8} x W_r {500,2000,8000}
  weight_r: 500.0                  # (same grid; evaluated on the other manoeuvres, README)
  resample_spread_v_y_m_s: 0.02
  resample_spread_r_rad_s: 0.002
  prefilter_cutoff_hz: 10.0
  mu_source: friction
  fixed_mu: 1.0
  min_speed_m_s: 2.0
  steering_period_s: 0.01          # reference DBC SteeringAngle cycle, 10 ms: the shortest step two samples are taken to span (step test)
  rear_steer_period_s: 0.02        # reference DBC RearSteer cycle, 20 ms (step test)
  initial_spread_v_y_m_s: 0.1      # step 1 of §3; about the |v| of moderate cornering
  initial_spread_r_rad_s: 0.01     # step 1 of §3; a few times the yaw-rate sensor noise
  friction_confidence_min: 0.5     # half-way up the friction confidence scale
  speed_source: wheels             # simulator: the ESC reference reads ~0.3 m/s high braking
  axle_load: measured              # load transfer from a_x; "static" is eq. (3) as published
  pitch_correction: false          # issue 8 item 5: a_x for steady-state pitch; measured, README
  attitude_model: gradient         # eq. (6) as the paper: steady-state roll; "dynamic": roll/pitch modes
  roll_frequency_hz: 2.12          # sqrt(K_phi / I_phi), I_phi = 1070 kg m^2 (mid-size SUV), thesis K_phi
  roll_damping_ratio: 0.49         # 0.5 net of the pendulum term (Gillespie §7: 0.3-0.6)
  pitch_frequency_hz: 1.30         # sqrt(K_theta / I_theta), I_theta = m a1 a2 (dynamic index 1, Gillespie §5)
  pitch_damping_ratio: 0.49        # as the roll mode
  model: peaked                    # issue 8: magic-formula tyre on the eq. 49 wheel loads; "paper" is eq. (3)
  peaked_noise_r_rad_s: 0.007      # issue 8: tuned on steering_pad_ramp, noise_r {.002..0.04} x W_ay {1..16}
  peaked_weight_a_y: 8.0           # (same grid; evaluated on the other manoeuvres, README)
  mu_floor_margin: 1.03             # grid 0.9..1.5 on steering_pad_ramp (mu -0.2 row vs nominal); 1.05 cost fast_lane_change 0.008 deg, README
  track_moment_deadband_n_m: 340.0  # 3x the 113 N.m rms error of the left/right F_x yaw moment on the handling suite (seed 0), README
  mu_split_margin: 0.1             # issue 8 item 5: the first value tried, not tuned (braking_mu_split seeds 0-3, README)
  estimator: particle_filter       # or kinematic_kf, ekf_linear, ekf_pacejka, ukf, washout, linear_bicycle (issue 7)
  baselines:                       # the literature's estimators, used when `estimator` names one
    kinematic_measurements: u      # sideslip-kalman-thesis §6.2; u_vint adds the a_y integral (§6.2.3)
    kinematic_r_u: 0.017           # §6.2: sigma_u^2 measured at constant speed
    kinematic_r_vint: 0.000299     # §6.2: sigma_acc^2
    kinematic_q: 0.00029929        # §6.2: sigma_Q^2 per state, P0 = Q
    ekf_linear_cornering_stiffness_n_rad: 70000.0   # §7.1: C_alpha per tyre
    ekf_linear_r: [0.172, 0.0172]  # §7.1.2: R over (u_mean, r)
    ekf_linear_q: [0.0299, 0.0299, 0.30462]          # §7.1.2: Q over (u, v, r)
    ekf_linear_p0: [0.000299, 0.0299, 0.30462]       # §7.1.2: P_k0
    ekf_pacejka_r: [0.0172, 0.0172]                  # §7.2.2
    ekf_pacejka_q: [0.00299, 0.00299, 0.30462]       # §7.2.2
    ekf_pacejka_p0: [2.99e-05, 2.99e-05, 3.000507]   # §7.2.2: 0.985 * 3.0462 for r
    ukf_r: [47.4, 12.3, 0.0243]    # sideslip-washout-ukf-lab Task 2.c: R over (v_x, a_y, r)
    ukf_q: [0.1, 0.0075, 0.1]      # Task 2.c: Q over (v_x, v_y, r); P0 = Q
    ukf_alpha: 1.0                 # Task 2.c kept the toolbox's sigma-point defaults
    ukf_beta: 0.0
    ukf_kappa: 0.0                 # 3 - n with n = 3 states
    washout_time_constant_s: 3.0   # Task 1.c: T = 3 s
    washout_adaptive: false        # Task 1.f: T from |da_y/dt| instead
    washout_t_min_s: 1.0           # Task 1.c: T ~ 1 s best on the steady tests ...
    washout_t_max_s: 5.0           # ... T ~ 5 s best on the step steer
    washout_jerk_full_m_s3: 10.0   # |da_y/dt| at which T reaches t_max: a 0.4 Hz, 4 m/s^2 sine peaks here

friction:
  particles: 50
  strategy: sampled
  seed: 2
  mu_min: 0.1
  mu_max: 1.2
  force_noise_n: 400.0
  slip_min: 0.01                   # ~5x the slip noise of 0.05 km/h wheel-speed steps at 10 m/s
  slip_uncertainty: 0.02           # ~2x the simulated v_x error rms at 10 m/s (simulator suite)
  speed_uncertainty_m_s: 0.12      # ~1.2x the simulated v_x error rms where a wheel slips > 0.02 (0.10 m/s); 0.1 let sine_steer claim mu 0.12 on dry road
  excitation_min: 2.0              # hypotheses 2 sigma apart: a single step can tell them
  excitation_hold: 1.0             # hysteresis: stays open while E >= 1; re-deciding at 2 on each sample selected noise (acceleration: slip +0.015, F_x -50 N on updated samples)
  lateral_accel_max_m_s2: 1.0      # friction circle, on g*Fy_axle/Fz_axle (a_y in steady cornering): pure-slip model reads mu low by <= 0.02 at mu 0.3 (issue 9)
  claim_confidence: 0.5            # half-way up the confidence scale, as sideslip.friction_confidence_min
  lower_bound_sigma: 2.0           # bound holds at 2 sigma of the F_x noise (one-sided 97.7 %)
  lower_bound_decay_s: 1.0         # as confidence_decay_s: about 20 m of road at 20 m/s
  confidence_rise_s: 0.2           # ~50 updates at 4 ms to reach 63 %
  confidence_decay_s: 1.0          # an estimate stays usable for about a second unexcited
  jitter: 0.01                     # sampled: keeps ~0.1 of spread over 100 updates
  reinject_fraction: 0.04          # sampled: 2 of 50 particles, enough to catch a mu step
  collapse_sigma: 4.0              # sampled: re-init when even the best particle is 4 sigma off
  collapse_steps: 3                # ... for 3 updates in a row (12 ms), not on one outlier
  min_speed_m_s: 2.0               # as sideslip.min_speed_m_s: slip undefined near standstill
  wheel_speed_cutoff_hz: 5.0       # group delay 32 ms; cuts per-wheel speed noise ~3x at 100 Hz
  bound_force_cutoff_hz: 10.0      # lower bound + step-up test only: 16 ms delay; 5/10/20/raw measured, README "Friction output"
  lateral_accel_noise_m_s2: 0.0173 # axle lower bound's sigma: thesis §6.2 sigma^2 = 2.99e-4 (as the simulator)
  yaw_rate_noise_rad_s: 0.0173     # the same for r
  imu_period_s: 0.01               # reference DBC IMU_Data cycle, 10 ms
  stuck_sensor_check: true        # a_x, a_y, r repeating beyond their noise, a held wheel against r: stuck; false for noise-free logs
  wheel_speed_noise_m_s: 0.26      # thesis §6.2: sigma^2 = 4 x 0.017 per wheel (as the simulator); wheel-speed sample plausibility
  wheel_speed_period_s: 0.01       # reference DBC WheelSpeeds cycle, 10 ms: the shortest step a sample pair is taken to span
  axle_bound_yaw_accel_cutoff_hz: 5.0  # J_z r_dot / l in the axle split; 0: steady-state split. README "Friction output"

outputs:
  sideslip_message: EST_Sideslip
  friction_message: EST_Friction
  friction_state_message: EST_FrictionState  # reference DBC: availability state + lower bound per wheel (issue 9), EST_Friction has no free bit
  status_message: EST_Status
  health_message: EST_Health       # reference DBC: the EST_Status half that did not fit in 8 bytes
  status_period_s: 0.1

realtime:
  priority: 40                     # SCHED_FIFO below PREEMPT_RT's IRQ threads (50): the CAN IRQ preempts us
  cpus: []                         # keep the inherited affinity; an ECU pins e.g. [1]
  lock_memory: true
  timer_slack_ns: 1000             # 1 us instead of the kernel's 50 us default
  gc_freeze: true
  gc_interval_s: 1.0               # a full collection over the unfrozen objects costs ~0.1 ms; once a second in slack
  numba_cache_dir: null            # the systemd unit sets NUMBA_CACHE_DIR to its CacheDirectory
