"""The simulator's manoeuvre names, in its table's order, without importing the simulator.

The command line lists them in its help; importing ``sim.manoeuvres`` for that would decorate
the simulator's numba kernels before the service has chosen its numba cache directory
(``realtime.apply_numba_cache_dir``). ``tests/test_sim.py`` keeps this tuple equal to the table.
"""

MANOEUVRE_NAMES = (
    "sine_steer", "sine_sweep", "steady_cornering", "cornering_braking", "steering_pad_ramp",
    "steering_pad_ramp_medium_mu", "fast_lane_change", "acceleration", "braking_mu_step_strong",
    "braking_mu_step_gentle", "braking_mu_step_low_high", "braking_mu_split", "straight",
)
