import numpy as np
import pytest

from estimator_rt.outputs import COLUMNS
from estimator_rt.report import (
    align,
    detection_percentiles,
    friction_metrics,
    mae,
    max_abs,
    rmse,
    sideslip_metrics,
    step_detections,
)


def test_metrics_on_known_errors():
    e = np.array([1.0, -2.0, 2.0])
    assert rmse(e) == pytest.approx(np.sqrt(3.0))
    assert mae(e) == pytest.approx(5.0 / 3.0)
    assert max_abs(e) == 2.0
    assert np.isnan(rmse(np.array([])))


def _estimates(t, **cols):
    est = {"t_s": t}
    est.update({c: np.zeros_like(t) for c in COLUMNS})
    est.update(cols)
    return est


def test_align_interpolates_truth_and_sideslip_uses_valid_ticks_only():
    t = np.arange(0.0, 1.0, 0.004) + 0.002
    truth = {"t_s": np.arange(0.0, 1.0, 0.001), "beta_rad": np.arange(0.0, 1.0, 0.001) * 0.01}
    valid = (t > 0.5).astype(float)
    # σ_β of 0.04° on the first half of the valid ticks, 0.06° on the rest: the 0.1° error is
    # within ±2σ_β on the second half only
    sigma = np.radians(np.where(t < 0.75, 0.04, 0.06))
    est = _estimates(t, beta=t * 0.01 + np.radians(0.1), sideslip_valid=valid, sigma_beta=sigma)
    a = align(est, truth)
    m = sideslip_metrics(a)
    assert m["beta_rmse_deg"] == pytest.approx(0.1, rel=1e-6)
    assert m["beta_within_2sigma_fraction"] == pytest.approx(np.mean(t[t > 0.5] >= 0.75))
    assert m["beta_valid_fraction"] == pytest.approx(np.mean(a.est["sideslip_valid"]))
    assert 0.4 < m["beta_valid_fraction"] < 0.6


def test_align_refuses_disjoint_time_bases():
    with pytest.raises(ValueError, match="do not overlap"):
        align(_estimates(np.array([100.0, 100.004])), {"t_s": np.array([0.0, 1.0]), "beta_rad": np.zeros(2)})


def test_friction_metrics_separate_claimed_samples():
    t = np.arange(0.0, 1.0, 0.01)
    truth = {"t_s": t, "beta_rad": 0 * t}
    truth.update({f"mu_max_{w}": np.full_like(t, 1.0) for w in ("fl", "fr", "rl", "rr")})
    conf = (t >= 0.5).astype(float)
    state = np.where(t >= 0.5, 2.0, np.where(t >= 0.3, 1.0, 0.0))
    mu = np.where(t >= 0.5, np.where(t >= 0.9, 0.75, 0.95), 0.2)
    bound = np.where(t >= 0.3, np.where(t < 0.35, 1.1, 0.5), 0.0)
    cols = {}
    for w in ("fl", "fr", "rl", "rr"):
        cols.update({f"mu_{w}": mu, f"mu_conf_{w}": conf, f"mu_state_{w}": state, f"mu_lower_{w}": bound})
    f = friction_metrics(align(_estimates(t, **cols), truth))["fl"]
    assert f["mae"] == pytest.approx(0.5 * 0.8 + 0.4 * 0.05 + 0.1 * 0.25)
    assert f["mae_claimed"] == pytest.approx((0.4 * 0.05 + 0.1 * 0.25) / 0.5)
    assert f["max_claimed"] == pytest.approx(0.25)
    assert f["claimed_fraction"] == pytest.approx(0.5)
    assert f["wrong_fraction"] == pytest.approx(0.2)  # 0.9–1.0 s of the claimed 0.5–1.0 s
    assert f["bound_fraction"] == pytest.approx(0.2)
    assert f["bound_violation_fraction"] == pytest.approx(0.05)


def test_step_up_detected_by_the_lower_bound_past_the_midpoint():
    t = np.arange(0.0, 2.0, 0.004)
    truth = {"t_s": t, "beta_rad": 0 * t}
    truth.update({f"mu_max_{w}": np.where(t >= 1.0, 1.0, 0.3) for w in ("fl", "fr", "rl", "rr")})
    # Claims 0.3 until 1.08 s (stale), then a bound rising 0.5 → 0.7 (midpoint 0.65 at 1.3 s);
    # the rear wheels publish the bound in state 0 (below mu_min in the filter): no detection.
    state = np.where(t < 1.08, 2.0, 1.0)
    bound = np.where(t < 1.08, 0.0, np.where(t < 1.3, 0.5, 0.7))
    cols = {"friction_valid": np.where(t >= 1.0, 15.0, 0.0)}
    for w in ("fl", "fr", "rl", "rr"):
        st = state if w in ("fl", "fr") else np.where(t < 1.08, 2.0, 0.0)
        cols.update({f"mu_{w}": np.full(t.size, 0.3), f"mu_conf_{w}": st / 2, f"mu_state_{w}": st,
                     f"mu_lower_{w}": bound})
    found = {d["wheel"]: d for d in step_detections(align(_estimates(t, **cols), truth))}
    for w in ("fl", "fr"):
        assert found[w]["claim_s"] == float("inf")  # the new μ is never claimed
        assert found[w]["bound_s"] == found[w]["delay_s"] == pytest.approx(0.3, abs=0.005)
        assert found[w]["withdrawn_s"] == pytest.approx(0.08, abs=0.005)
    assert found["rl"]["delay_s"] == found["rr"]["delay_s"] == float("inf")


def test_step_detection_times_and_withdrawal():
    t = np.arange(0.0, 2.0, 0.004)
    truth = {"t_s": t, "beta_rad": 0 * t}
    truth.update({f"mu_max_{w}": np.where(t >= 1.0, 0.3, 1.0) for w in ("fl", "fr", "rl", "rr")})
    # Claims 1.0 until 1.1 s (stale), then lower bound only, then claims 0.32 from 1.2 s.
    mu = np.where(t < 1.1, 1.0, np.where(t < 1.2, 0.6, 0.32))
    state = np.where(t < 1.1, 2.0, np.where(t < 1.2, 1.0, 2.0))
    cols = {"friction_valid": np.where(t >= 1.0, 15.0, 0.0)}
    for w in ("fl", "fr", "rl", "rr"):
        cols.update({f"mu_{w}": mu, f"mu_conf_{w}": state / 2, f"mu_state_{w}": state,
                     f"mu_lower_{w}": 0 * t})
    found = step_detections(align(_estimates(t, **cols), truth))
    assert len(found) == 4
    for d in found:
        assert d["mu_before"] == 1.0 and d["mu_after"] == 0.3 and d["excited"]
        assert d["delay_s"] == d["claim_s"] == pytest.approx(0.2, abs=0.005)
        assert d["bound_s"] == float("inf")  # a lower bound never shows a step down
        assert d["withdrawn_s"] == pytest.approx(0.1, abs=0.005)
    assert detection_percentiles([0.1, 0.2, 0.3, float("inf")]) == (0.2, float("inf"))


def _claims_drive():
    """A synthetic drive: FL claims from 0.6 s, bounds only 0.3–0.6 s, nothing before; μ = 1."""
    t = np.arange(0.0, 1.0, 0.004)
    truth = {"t_s": t, "beta_rad": 0 * t}
    truth.update({f"mu_max_{w}": np.full_like(t, 1.0) for w in ("fl", "fr", "rl", "rr")})
    state = np.where(t >= 0.6, 2.0, np.where(t >= 0.3, 1.0, 0.0))
    cols = {"mu_lower_axle_front": np.where(t >= 0.3, 0.8, 0.0), "mu_lower_axle_rear": 0 * t}
    for w in ("fl", "fr", "rl", "rr"):
        cols.update({f"mu_{w}": np.full_like(t, 0.9), f"mu_conf_{w}": state / 2,
                     f"mu_state_{w}": state, f"mu_lower_{w}": np.where(t >= 0.3, 0.5, 0.0)})
    return t, _estimates(t, **cols), truth


def _plotted(monkeypatch, a, tmp_path, name):
    """plot_evaluation's figure (kept open) and the size of the PNG it wrote."""
    import matplotlib.pyplot as plt

    from estimator_rt.report import plot_evaluation

    monkeypatch.setattr(plt, "close", lambda fig: None)
    png = tmp_path / f"{name}.png"
    plot_evaluation(a, png)
    fig = plt.gcf()
    monkeypatch.undo()
    return fig, png.stat().st_size


def _line(ax, label):
    (line,) = [ln for ln in ax.get_lines() if ln.get_label() == label]
    return np.asarray(line.get_ydata(), dtype=float)


def test_plot_draws_claims_bounds_axle_bound_and_states(monkeypatch, tmp_path):
    plt = pytest.importorskip("matplotlib.pyplot")

    t, est, truth = _claims_drive()
    fig, size = _plotted(monkeypatch, align(est, truth), tmp_path, "claims")
    try:
        assert size > 10_000
        front = next(ax for ax in fig.axes if ax.get_ylabel() == "μ, front axle")
        claimed = _line(front, "μ̂ FL claimed")
        assert np.all(np.isnan(claimed[t < 0.6])) and np.all(claimed[t >= 0.6] == 0.9)
        held = _line(front, "μ̂ FL held, not claimed")
        assert np.all(held[t < 0.6] == 0.9) and np.all(np.isnan(held[t >= 0.6]))
        bound = _line(front, "lower bound FL")
        assert np.all(np.isnan(bound[t < 0.3])) and np.all(bound[t >= 0.3] == 0.5)
        axle = _line(front, "max(μ_FL, μ_FR) ≥ axle bound")
        assert np.all(np.isnan(axle[t < 0.3])) and np.all(axle[t >= 0.3] == 0.8)
        rear = next(ax for ax in fig.axes if ax.get_ylabel() == "μ, rear axle")
        assert np.all(np.isnan(_line(rear, "max(μ_RL, μ_RR) ≥ axle bound")))  # 0 says nothing
        strip = fig.axes[fig.axes.index(front) + 1]
        (img,) = strip.get_images()
        assert np.array_equal(img.get_array()[0], est["mu_state_fl"])
        assert [lb.get_text() for lb in strip.get_yticklabels()] == ["FL", "FR"]
    finally:
        plt.close(fig)


def _older_csv(est, tmp_path, dropped):
    old = {k: v for k, v in est.items() if not k.startswith(dropped)}
    path = tmp_path / "old_estimates.csv"
    np.savetxt(path, np.column_stack(list(old.values())), delimiter=",", header=",".join(old),
               comments="", fmt="%.17g")
    return path


def test_plot_and_metrics_of_a_csv_without_state_and_bounds(monkeypatch, tmp_path):
    """An estimates CSV from before the availability state still evaluates and plots."""
    plt = pytest.importorskip("matplotlib.pyplot")
    from estimator_rt.offline import read_csv
    from estimator_rt.report import evaluation_table

    t, est, truth = _claims_drive()
    a = align(read_csv(_older_csv(est, tmp_path, ("mu_state_", "mu_lower_"))), truth)
    f = friction_metrics(a)["fl"]
    assert f["mae"] == pytest.approx(0.1)
    assert np.isnan(f["claimed_fraction"]) and np.isnan(f["mae_claimed"]) and np.isnan(f["mean_bound"])
    assert "| FL | 0.100 | 0.100 | – | – | – |" in evaluation_table(a)
    fig, size = _plotted(monkeypatch, a, tmp_path, "old")
    try:
        assert size > 10_000
        front = next(ax for ax in fig.axes if ax.get_ylabel() == "μ, front axle")
        assert np.all(_line(front, "μ̂ FL (no state in CSV)") == 0.9)
        assert not any("bound" in ln.get_label() for ln in front.get_lines())
        strip = fig.axes[fig.axes.index(front) + 1]
        assert not strip.get_images()
        assert [x.get_text() for x in strip.texts] == ["no availability state in this CSV"]
    finally:
        plt.close(fig)


def test_plot_of_a_csv_without_the_axle_bound(monkeypatch, tmp_path):
    """A CSV from before the axle bound: the wheel claims are drawn, the axle line is left out."""
    plt = pytest.importorskip("matplotlib.pyplot")
    from estimator_rt.offline import read_csv

    t, est, truth = _claims_drive()
    a = align(read_csv(_older_csv(est, tmp_path, ("mu_lower_axle_",))), truth)
    fig, _ = _plotted(monkeypatch, a, tmp_path, "no_axle")
    try:
        front = next(ax for ax in fig.axes if ax.get_ylabel() == "μ, front axle")
        assert np.all(_line(front, "μ̂ FL claimed")[t >= 0.6] == 0.9)
        assert not any(ln.get_label().startswith("axle bound") for ln in front.get_lines())
    finally:
        plt.close(fig)
