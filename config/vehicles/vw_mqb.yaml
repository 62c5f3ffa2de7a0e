# Signal map for Volkswagen MQB cars described by commaai/opendbc's vw_mqb.dbc (MIT, copied
# into dbc/, see dbc/LICENSE.opendbc). cantools only parses this file with strict=False
# (PLA_01 has overlapping signals; it is not mapped here), so loading logs a warning.
# A full config: load_config("config/vehicles/vw_mqb.yaml"); what it leaves out takes the
# defaults of config/default.yaml. There is no VW parameter set yet, so `vehicle` points at the
# Evoque: replace it before running on a VW.
#
# What the DBC says and what the signs are (checked in the DBC file itself and in openpilot's
# opendbc/car/volkswagen/carstate.py, which reads these same signals):
# - VW sends magnitudes with a separate sign bit ("VZ", Vorzeichen). openpilot recombines them as
#   value * (1, -1)[VZ]: VZ = 1 means negative, hence sign_negative_value: 1.
# - LWI_01.LWI_Lenkradwinkel: 0..800 deg magnitude (0.1 deg), sign LWI_VZ_Lenkradwinkel. With that
#   rule it is openpilot's CarState.steeringAngleDeg, positive to the left: ISO 8855, no invert.
#   The DBC comment: the angle includes the variable-ratio (progressive) steering effect.
# - ESP_02.ESP_Gierrate: 0..163.82 deg/s magnitude, sign ESP_VZ_Gierrate; openpilot builds
#   CarState.yawRate from it with the same rule. Taken left-positive like the steering angle
#   (no source found that states it directly). Check on a drive: steady left turn r > 0.
# - ESP_02.ESP_Querbeschleunigung: unit "Unit_ForceOfGravi", 0.01 g, offset -1.27 (signed by
#   offset, no sign bit): factor 9.80665 to m/s^2. No source found for its sign; assumed
#   ISO 8855 / DIN 70000 (positive left). Check: steady left turn a_y ~ v*r > 0.
# - ESP_02.ESP_Laengsbeschl: m/s^2, 0.03125, offset -16; assumed positive forward.
# - ESP_19.ESP_xx_Radgeschw_02: km/h, unsigned; VL/VR/HL/HR = front left/front right/rear
#   left/rear right. Direction of travel per wheel (ESP_10.ESP_xx_Fahrtrichtung) is not used.
# - ESP_05.ESP_Bremsdruck: brake pressure in bar, 0.3 bar, offset -30, so it can decode below 0;
#   one value for all wheels. Brake torque = gain * p with the same assumed, NOT vehicle-specific
#   gains as hyundai_ccan.yaml: front 27.6 N*m/bar, rear 11.3 N*m/bar.
# - ESP_21.ESP_v_Signal: ESP vehicle reference speed, km/h in 0.01 steps.
# - No rear-wheel steering and no per-wheel drive torque mapped: those slots stay unmapped.
# Timeouts: 5 message periods, as in default.yaml. Periods from openpilot's VW MQB CAN parser:
# LWI_01 and ESP_19 100 Hz; ESP_02, ESP_05 and ESP_21 50 Hz. The step tests take two samples to
# span at least their message's cycle (the DBC has no GenMsgCycleTime to check it against):
# ESP_02's 20 ms below; wheel speeds and steering 10 ms, the defaults.
vehicle: evoque.yaml
dbc:
  - ../../dbc/vw_mqb.dbc
  - ../../dbc/estimator_rt.dbc     # EST_* output frames 0x300-0x304 (no MQB message uses them)

signals:
  yaw_rate: {message: ESP_02, signal: ESP_Gierrate, sign_signal: ESP_VZ_Gierrate, sign_negative_value: 1, factor: 0.017453292519943295, timeout_s: 0.1}
  accel_x: {message: ESP_02, signal: ESP_Laengsbeschl, timeout_s: 0.1}
  accel_y: {message: ESP_02, signal: ESP_Querbeschleunigung, factor: 9.80665, timeout_s: 0.1}
  steering_wheel_angle: {message: LWI_01, signal: LWI_Lenkradwinkel, sign_signal: LWI_VZ_Lenkradwinkel, sign_negative_value: 1, factor: 0.017453292519943295, timeout_s: 0.05}
  wheel_speed_fl: {message: ESP_19, signal: ESP_VL_Radgeschw_02, factor: 0.2777777777777778, timeout_s: 0.05}
  wheel_speed_fr: {message: ESP_19, signal: ESP_VR_Radgeschw_02, factor: 0.2777777777777778, timeout_s: 0.05}
  wheel_speed_rl: {message: ESP_19, signal: ESP_HL_Radgeschw_02, factor: 0.2777777777777778, timeout_s: 0.05}
  wheel_speed_rr: {message: ESP_19, signal: ESP_HR_Radgeschw_02, factor: 0.2777777777777778, timeout_s: 0.05}
  brake_torque_fl: {message: ESP_05, signal: ESP_Bremsdruck, factor: 27.6, timeout_s: 0.1}
  brake_torque_fr: {message: ESP_05, signal: ESP_Bremsdruck, factor: 27.6, timeout_s: 0.1}
  brake_torque_rl: {message: ESP_05, signal: ESP_Bremsdruck, factor: 11.3, timeout_s: 0.1}
  brake_torque_rr: {message: ESP_05, signal: ESP_Bremsdruck, factor: 11.3, timeout_s: 0.1}
  reference_speed: {message: ESP_21, signal: ESP_v_Signal, factor: 0.2777777777777778, timeout_s: 0.1}

friction:
  imu_period_s: 0.02             # ESP_02 (yaw rate, a_x, a_y), 50 Hz
