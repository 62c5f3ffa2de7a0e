# Range Rover Evoque, sideslip-kalman-thesis Table 1 ("Prototype Parameters") and §7.2.
# Values the thesis does not give are marked with where they come from.
name: Range Rover Evoque
mass_kg: 2290.0
a1_m: 1.365                      # front semi-wheelbase
wheelbase_m: 2.665
track_front_m: 1.616             # Table 1 gives one track width w
track_rear_m: 1.616
cg_height_m: 0.55
roll_axis_height_m: 0.15         # "d no roll axis height"
roll_stiffness_front_n_m_rad: 102600.0
roll_stiffness_rear_n_m_rad: 87400.0
yaw_inertia_kg_m2: 2761.0
pitch_stiffness_n_m_rad: 272000.0  # not in the thesis: ride frequencies 1.2 / 1.4 Hz (Gillespie §5)
steering_ratio: 10.56            # "transmission ratio" tau
wheel_radius_m: 0.364
wheel_inertia_kg_m2: 1.2         # not in the thesis: typical 19-inch SUV wheel with brake disc
rolling_resistance: 0.012        # not in the thesis: passenger-car tyre on asphalt
drag_coefficient: 0.36           # not in the thesis (C_x of eq. 35): published Evoque figure
frontal_area_m2: 2.69
air_density_kg_m3: 1.225
pacejka_lateral:                 # §7.2, eq. (48), fitted on this vehicle
  B: 9.81376
  C: 1.57817
  a1: -0.0000197392
  a2: 1.09568
  E: 0.0
  mu_slip_exponent: 0.0          # not in the thesis: the fitted tyre's μ scaling, peak slip ∝ μ^p; 0 = D ∝ μ at fixed B as the simulator's default; 0.53 Burckhardt (sim/tyre.py)
pacejka_longitudinal:            # not in the thesis: typical dry-asphalt shape, simulator only
  B: 11.0
  C: 1.65
  E: 0.3
