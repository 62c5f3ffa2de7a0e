# Signal map for Hyundai/Kia cars on the C-CAN described by commaai/opendbc's
# hyundai_2015_ccan.dbc (MIT, copied into dbc/, see dbc/LICENSE.opendbc).
# A full config: load_config("config/vehicles/hyundai_ccan.yaml"); what it leaves out takes the
# defaults of config/default.yaml. There is no Hyundai parameter set yet, so `vehicle` points at
# the Evoque: replace it before running on a Hyundai.
#
# What the DBC says and what the signs are (checked in the DBC file itself and in openpilot's
# opendbc/car/hyundai/carstate.py, which reads these same signals):
# - SAS11.SAS_Angle: 16 bit signed, 0.1 "Deg". openpilot copies it unchanged into
#   CarState.steeringAngleDeg, which openpilot takes as positive to the left: left-positive,
#   as ISO 8855, so no invert.
# - ESP12.YAW_RATE: the DBC gives no unit; 13 bit, 0.01, offset -40.95, so +-40.95, which is a
#   yaw rate in deg/s (in rad/s that range would mean nothing for a car). openpilot copies it
#   unchanged into CarState.yawRate. No source found states its sign; taken left-positive like
#   the steering angle. Check on a drive: in a steady left turn r > 0.
# - ESP12.LAT_ACCEL / LONG_ACCEL: m/s^2, 11 bit offset-binary (raw 0 = -10.23). No source found
#   for the sign; assumed ISO 8855 (a_y positive left, a_x positive forward). Check on a drive:
#   steady left turn a_y ~ v*r > 0, braking a_x < 0.
# - WHL_SPD11.WHL_SPD_xx: km/h, unsigned (no direction); factor 1/3.6 to m/s.
# - ESP12.CYL_PRES: master-cylinder pressure in bar, one value for all four wheels; it is the
#   wheel pressure only while ESC/ABS do not modulate. Brake torque = gain * p with gains that are
#   NOT vehicle data: T/p = 2 faces * mu_pad 0.4 * piston area * effective radius, front
#   piston 57 mm, r_eff 0.135 m -> 27.6 N*m/bar; rear piston 38 mm, r_eff 0.125 m -> 11.3 N*m/bar.
# - EMS11.VS: km/h in 1 km/h steps from the engine ECU; the DBC has no ESC reference speed.
# - No rear-wheel steering and no per-wheel drive torque in this DBC: those slots stay unmapped.
# Timeouts: 5 message periods, as in default.yaml. Periods from openpilot's Hyundai CAN parser:
# ESP12 and SAS11 100 Hz, WHL_SPD11 50 Hz. EMS11's rate is not listed there; 0.2 s is a guess.
# The step tests take two samples to span at least their message's cycle (the DBC has no
# GenMsgCycleTime to check it against): WHL_SPD11's 20 ms below; IMU and steering 10 ms, the defaults.
vehicle: evoque.yaml
dbc:
  - ../../dbc/hyundai_2015_ccan.dbc
  - ../../dbc/estimator_rt.dbc     # EST_* output frames 0x300-0x304 (no Hyundai message uses them)

signals:
  yaw_rate: {message: ESP12, signal: YAW_RATE, factor: 0.017453292519943295, timeout_s: 0.05}
  accel_x: {message: ESP12, signal: LONG_ACCEL, timeout_s: 0.05}
  accel_y: {message: ESP12, signal: LAT_ACCEL, timeout_s: 0.05}
  steering_wheel_angle: {message: SAS11, signal: SAS_Angle, factor: 0.017453292519943295, timeout_s: 0.05}
  wheel_speed_fl: {message: WHL_SPD11, signal: WHL_SPD_FL, factor: 0.2777777777777778, timeout_s: 0.1}
  wheel_speed_fr: {message: WHL_SPD11, signal: WHL_SPD_FR, factor: 0.2777777777777778, timeout_s: 0.1}
  wheel_speed_rl: {message: WHL_SPD11, signal: WHL_SPD_RL, factor: 0.2777777777777778, timeout_s: 0.1}
  wheel_speed_rr: {message: WHL_SPD11, signal: WHL_SPD_RR, factor: 0.2777777777777778, timeout_s: 0.1}
  brake_torque_fl: {message: ESP12, signal: CYL_PRES, factor: 27.6, timeout_s: 0.05}
  brake_torque_fr: {message: ESP12, signal: CYL_PRES, factor: 27.6, timeout_s: 0.05}
  brake_torque_rl: {message: ESP12, signal: CYL_PRES, factor: 11.3, timeout_s: 0.05}
  brake_torque_rr: {message: ESP12, signal: CYL_PRES, factor: 11.3, timeout_s: 0.05}
  reference_speed: {message: EMS11, signal: VS, factor: 0.2777777777777778, timeout_s: 0.2}

friction:
  wheel_speed_period_s: 0.02     # WHL_SPD11, 50 Hz
