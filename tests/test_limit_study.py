"""Issue #8 acceptance: β near the handling limit with the default (peaked) sideslip filter.

The suite is simulated once (seed 0, sensor noise on); the tables are the ones
``estimator-rt bench limit`` writes, at 10 particles only to keep the file fast.
"""

from pathlib import Path

import numpy as np
import pytest

from estimator_rt.accuracy import run_case, simulate_suite
from estimator_rt.config import load_config
from estimator_rt.limit_study import (
    LIMIT_MANOEUVRES,
    MODELS,
    accuracy_table,
    binned_table,
    perturbations,
    step_times,
)
from estimator_rt.report import sideslip_metrics

ROOT = Path(__file__).resolve().parent.parent
CFG = load_config(ROOT / "config" / "default.yaml")


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    return simulate_suite(LIMIT_MANOEUVRES, CFG, tmp_path_factory.mktemp("limit"), 0)


@pytest.fixture(scope="module")
def table(cases):
    return accuracy_table(CFG, cases, counts=(10,), progress=lambda s: None)


def test_default_is_the_peaked_model():
    assert CFG.sideslip.model == "peaked" and CFG.sideslip.particles == 10


def test_default_beta_rmse_near_the_limit(table):
    _, records, _ = table
    peaked = {r["manoeuvre"]: r for r in records if r["model"] == "peaked"}
    assert set(peaked) == set(LIMIT_MANOEUVRES)
    for name, r in peaked.items():
        assert r["beta_valid_fraction"] > 0.95, name
        assert r["beta_rmse_deg"] <= 0.30, name  # issue #8: every manoeuvre
    assert np.mean([r["beta_rmse_deg"] for r in peaked.values()]) <= 0.15  # issue #8: the mean


def test_mu_floor_keeps_a_too_low_mu_from_running_away_while_braking_in_a_turn(cases):
    """The robustness row μ −0.2 (fixed μ 0.8 on μ = 1) of cornering_braking: 3.51° without the
    μ floor, 1.16° (seed 0) / 1.14° (seed 1) with it (README, "Sideslip near the handling limit")."""
    log, truth, _ = cases["cornering_braking"]
    a, _ = run_case(log, truth, perturbations(CFG)["μ −0.2"])
    assert sideslip_metrics(a)["beta_rmse_deg"] <= 1.5
    # The floor is what lifted the μ: above the fixed 0.8 where the car demands more.
    assert np.max(a.est["mu_rear_used"]) > 0.9 and np.min(a.est["mu_rear_used"]) == pytest.approx(0.8)


def test_paper_model_stays_selectable_and_is_tabled(table):
    md, records, runs = table
    paper = [r for r in records if r["model"] == "paper"]
    assert len(paper) == len(LIMIT_MANOEUVRES)
    assert all(np.isfinite(r["beta_rmse_deg"]) for r in paper)
    assert md.count("| paper | 10 |") == len(LIMIT_MANOEUVRES) + 1  # each manoeuvre and the mean


def test_binned_errors_cover_every_valid_tick(table):
    _, _, runs = table
    _, records = binned_table(runs)
    for model in MODELS:
        n_valid = sum(int(np.sum(runs[(model, n)].est["sideslip_valid"] > 0.5)) for n in LIMIT_MANOEUVRES)
        for by in {r["by"] for r in records}:
            assert sum(r["samples"] for r in records if r["model"] == model and r["by"] == by) == n_valid


def test_step_time_at_10_particles_under_10_us():
    for row in step_times(CFG, n_steps=5000):
        assert row["particles"] == 10
        assert row["median_us"] < 10.0, row["model"]


def test_weights_derived_from_the_residuals_at_the_true_state(tmp_path):
    """Item 4: W = 1/(2σ²) of the residuals at the simulator's true state, σ over the tuning manoeuvre."""
    from estimator_rt.limit_study import TUNING_MANOEUVRE, derive_weights

    log, truth, _ = simulate_suite((TUNING_MANOEUVRE,), CFG, tmp_path, 0)[TUNING_MANOEUVRE]
    peaked, paper = (derive_weights(CFG, log, truth, m) for m in ("peaked", "paper"))
    for d in (peaked, paper):
        assert d["ticks"] > 5000
        assert d["sensor_weight_a_y"] == pytest.approx(1.0 / (2 * 2.99e-4))
        assert d["weight_a_y"] == pytest.approx(1.0 / (2 * d["rms_e_ay"] ** 2))
        # One-step model errors: small against the hand-tuned process noise (0.02 m/s, 0.007 rad/s).
        assert 0.0 < d["std_w_v"] < 0.02 and 0.0 < d["std_w_r"] < 0.01
    assert peaked["rms_e_r"] == paper["rms_e_r"]  # r's residual does not depend on the tyre
    # The peaked tyre predicts a_y at the true state far better than eq. (3) on the ramp.
    assert peaked["rms_e_ay"] < 0.2 * paper["rms_e_ay"]


def test_understeer_fit_recovers_a_known_gradient():
    from estimator_rt.limit_study import understeer_fit

    v = CFG.vehicle
    t = np.arange(0.0, 40.0, 0.01)
    u = 5.0 + 0.25 * t
    r = u / 30.0
    ay = u * r
    k_true = np.radians(0.5) / 9.81
    delta = v.wheelbase_m * r / u + k_true * ay
    truth = {"t_s": t, "v_x_m_s": u, "yaw_rate_rad_s": r, "a_y_m_s2": ay,
             "steering_wheel_angle_rad": delta * v.steering_ratio}
    k, res = understeer_fit(truth, v)
    assert abs(k - 0.5) < 1e-6 and res < 1e-9
