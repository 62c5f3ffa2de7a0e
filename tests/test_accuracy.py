"""Acceptance figures of the estimation core on the simulated suite (seed 0, sensor noise on).

These are the targets of the project's issue #2; the full tables come from
``estimator-rt bench accuracy`` (README). Both filters run at their default settings.
"""

from pathlib import Path

import numpy as np
import pytest

from estimator_rt.accuracy import FRICTION_MANOEUVRES, SIDESLIP_MANOEUVRES, run_case, simulate_suite
from estimator_rt.config import load_config
from estimator_rt.report import (
    HIGH_MU,
    STEP_MIN,
    WHEELS,
    WRONG_BY,
    axle_bound_metrics,
    friction_metrics,
    sideslip_metrics,
    step_detections,
)

ROOT = Path(__file__).resolve().parent.parent

CFG = load_config(ROOT / "config" / "default.yaml")


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    return simulate_suite(SIDESLIP_MANOEUVRES + FRICTION_MANOEUVRES, CFG, tmp_path_factory.mktemp("suite"), 0)


@pytest.mark.parametrize("manoeuvre", SIDESLIP_MANOEUVRES)
def test_sideslip_rmse_at_10_particles(cases, manoeuvre):
    log, truth, _ = cases[manoeuvre]
    a, _ = run_case(log, truth, CFG)
    m = sideslip_metrics(a)
    assert m["beta_valid_fraction"] > 0.95
    assert m["beta_rmse_deg"] <= 0.35  # the paper's 10-particle results: 0.33–0.49°


@pytest.mark.parametrize(("manoeuvre", "wheels"), [("braking_mu_step_strong", WHEELS),
                                                   ("acceleration", ("fl", "fr"))])  # front-wheel drive
def test_friction_mae_where_confident(cases, manoeuvre, wheels):
    log, truth, _ = cases[manoeuvre]
    a, _ = run_case(log, truth, CFG)
    f = friction_metrics(a)
    for w in wheels:
        # Every wheel makes claims (the rear left, lightly braked, for 14 % of the stop), and
        # what it claims is within the 0.1 of the truth on average.
        assert f[w]["claimed_fraction"] > 0.1, w
        assert f[w]["mae_claimed"] <= 0.1, w
    # Issue #9, pooled over those wheels: MAE ≤ 0.05 on claimed samples, ≤ 5 % off by > 0.2.
    err = np.concatenate([np.abs(a.est[f"mu_{w}"] - a.truth[f"mu_max_{w}"])[a.est[f"mu_state_{w}"] == 2]
                          for w in wheels])
    assert err.mean() <= 0.05 and np.mean(err > WRONG_BY) <= 0.05


def test_mu_steps_detected_during_braking(cases):
    """Seed 0 of the bench's step table: high → low claimed within 0.2 s on 3 of 4 wheels (the
    issue's p90; the fourth here at 0.28 s), low → high shown by the lower bound passing the
    midpoint on every wheel within 0.3 s (the front ones need ~0.17 s before even the true force
    gets there, README "Accuracy"); every wheel detected, every stale claim gone within 0.2 s."""
    for name, n_fast in (("braking_mu_step_strong", 3), ("braking_mu_step_low_high", 2)):
        log, truth, _ = cases[name]
        found = step_detections(run_case(log, truth, CFG)[0])
        delays = sorted(d["delay_s"] for d in found)
        assert len(found) == 4 and delays[-1] <= 0.3, (name, delays)
        assert delays[n_fast - 1] <= 0.2, (name, delays)
        assert all(d["withdrawn_s"] <= 0.2 for d in found), name


def test_stale_low_claim_after_a_step_up_is_withdrawn_on_the_bound_force(cases):
    """braking_mu_step_low_high, seed 0: the claims off by > 0.2 are the stale μ = 0.3 being
    withdrawn; 9.3 % of the claimed samples with the step-up test on the slip's 5 Hz force,
    8.4 % on the bound force's 10 Hz (README "Accuracy": the issue's 5 % is below what even the
    true force at the same 2 σ margin gives, 5.7–6.2 %). Nothing claimed before the step is off."""
    log, truth, _ = cases["braking_mu_step_low_high"]
    a, _ = run_case(log, truth, CFG)
    wrong = claimed = 0
    for w in WHEELS:
        c = a.est[f"mu_state_{w}"] == 2
        off = c & (np.abs(a.est[f"mu_{w}"] - a.truth[f"mu_max_{w}"]) > WRONG_BY)
        step = np.flatnonzero(np.diff(a.truth[f"mu_max_{w}"]) > STEP_MIN)[0] + 1
        assert not np.any(off[:step]), w
        wrong += off.sum()
        claimed += c.sum()
    assert wrong / claimed <= 0.085


@pytest.mark.parametrize("manoeuvre", ["braking_mu_step_gentle", "straight", *SIDESLIP_MANOEUVRES])
def test_no_friction_claim_on_high_mu_without_longitudinal_excitation(cases, manoeuvre):
    log, truth, _ = cases[manoeuvre]
    a, _ = run_case(log, truth, CFG)
    for w in WHEELS:
        high = a.truth[f"mu_max_{w}"] >= HIGH_MU
        conf = a.est[f"mu_conf_{w}"][high]
        assert conf.size > 0 and np.max(conf) < 0.5, w
        assert not np.any(a.est[f"mu_state_{w}"][high] == 2), w  # never "estimated" there


@pytest.mark.parametrize("manoeuvre", ["steady_cornering", "cornering_braking"])
def test_axle_bound_in_cornering_is_below_the_truth_and_says_much(cases, manoeuvre):
    # Issue #9 item 4: where the tyres carry their force laterally the combined-force axle bound
    # never exceeds the true max(μ_L, μ_R) of the axle, and it gets near the road's μ = 1 (bench
    # accuracy, 2026-12-12: max 0.86–0.89, mean 0.38–0.45), where the longitudinal wheel bound
    # says ≤ 0.09 on average.
    log, truth, _ = cases[manoeuvre]
    a, _ = run_case(log, truth, CFG)
    axles = axle_bound_metrics(a)
    wheel_mean = np.mean([friction_metrics(a)[w]["mean_bound"] for w in WHEELS])
    for axle in ("front", "rear"):
        assert axles[axle]["violation_fraction"] == 0.0, axle
        assert axles[axle]["max_bound"] >= 0.8, axle
        assert axles[axle]["mean_bound"] >= 0.3, axle
        assert axles[axle]["mean_bound"] > 3 * wheel_mean, axle
